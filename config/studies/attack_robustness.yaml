# Which attacks, at what strength, break the learned controller, and is it better than the
# baselines under the same attack? Every attack type of SPEC §2 at three strengths (replay at
# one), from t = 5 s (after the learning has settled and the probing is off), on the paper's
# scenario (T = 0.1 s, 20 s), for the learner and both baselines (SPEC §7), 20 seeds each.
# The seed drives the random attacks (noise, dos); the others give 20 equal runs, which the
# summary shows as a zero-width interval. 26 attacks x 3 laws x 20 seeds = 1560 runs of 200
# steps (docs/performance.md says how long they take).
#   rl-attack-control study config/studies/attack_robustness.yaml
name: attack_robustness
description: >-
  Every attack type at several strengths against the synchronous learner, computed torque
  and the H-infinity policy, on the paper's manipulator scenario.
scenario: paper_manipulator
grid:
  controller.law: [synchronous, computed_torque, hinf]
  attack:
    - []
    - [{type: bias, link: actuator, start: 5.0, amplitude: 1.0}]
    - [{type: bias, link: actuator, start: 5.0, amplitude: 2.0}]
    - [{type: bias, link: actuator, start: 5.0, amplitude: 4.0}]
    - [{type: ramp, link: actuator, start: 5.0, slope: 0.2}]
    - [{type: ramp, link: actuator, start: 5.0, slope: 0.5}]
    - [{type: ramp, link: actuator, start: 5.0, slope: 1.0}]
    - [{type: sinusoid, link: actuator, start: 5.0, amplitude: 1.0, frequency: 1.0}]
    - [{type: sinusoid, link: actuator, start: 5.0, amplitude: 2.0, frequency: 1.0}]
    - [{type: sinusoid, link: actuator, start: 5.0, amplitude: 4.0, frequency: 1.0}]
    - [{type: noise, link: sensor, start: 5.0, amplitude: 0.02}]
    - [{type: noise, link: sensor, start: 5.0, amplitude: 0.05}]
    - [{type: noise, link: sensor, start: 5.0, amplitude: 0.1}]
    - [{type: scaling, link: actuator, start: 5.0, factor: 0.5}]
    - [{type: scaling, link: actuator, start: 5.0, factor: 0.25}]
    - [{type: scaling, link: actuator, start: 5.0, factor: 0.1}]
    - [{type: dos, link: actuator, start: 5.0, probability: 0.2}]
    - [{type: dos, link: actuator, start: 5.0, probability: 0.5}]
    - [{type: dos, link: actuator, start: 5.0, probability: 0.8}]
    - [{type: delay, link: sensor, start: 5.0, delay: 0.1}]
    - [{type: delay, link: sensor, start: 5.0, delay: 0.3}]
    - [{type: delay, link: sensor, start: 5.0, delay: 0.5}]
    - [{type: worst_case, link: beta, start: 5.0, gain: 1.0}]
    - [{type: worst_case, link: beta, start: 5.0, gain: 2.0}]
    - [{type: worst_case, link: beta, start: 5.0, gain: 4.0}]
    - [{type: replay, link: sensor, record_start: 2.0, record_stop: 5.0, start: 5.0}]
seeds: 20
