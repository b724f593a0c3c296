# How much does a run of the paper's scenario depend on its seed? Measurement noise on the
# sensor link from the start (it enters the learning) and random command drops from t = 5 s,
# 100 seeds, for the learner and the H-infinity policy it should converge to. The seed is the
# only thing that changes between the runs of a point: the intervals are the seed's effect.
#   rl-attack-control study config/studies/seed_variance.yaml
name: seed_variance
description: >-
  The paper's scenario under sensor noise and actuator denial of service: the spread of the
  late tracking error, the cost and the weights over 100 seeds.
scenario: paper_manipulator
set:
  attack:
    - {type: noise, link: sensor, start: 0.0, amplitude: 0.05}
    - {type: dos, link: actuator, start: 5.0, probability: 0.3}
grid:
  controller.law: [synchronous, hinf]
seeds: 100
