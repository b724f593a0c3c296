# The paper's manipulator (paper_manipulator) with sensor and process noise and the residual
# detectors of SPEC §8, no attack: the base of the detection tests and of
# config/studies/detection_roc.yaml (add an attack with --set attack=...). docs/detection.md
# gives the false-alarm rates measured with these settings.
name: detection_paper
description: >-
  paper_manipulator with Gaussian process and measurement noise and the chi2, windowed chi2,
  CUSUM and repeat detectors, calibrated on the first 4 s; no attack.
plant:
  type: manipulator
  inertia: 1.0
  damping: 2.0
  mgl: 10.0
  beta: [1.0, 1.0]
  x0: [4.0, 2.0]
  joints: [joint1]
  # std per state [q, qd]: an encoder's 2 mrad, a velocity estimate's 0.02 rad/s, and a
  # torque disturbance of 0.2 N m integrated over the 0.1 s period
  noise: {process: [0.0, 0.02], measurement: [0.002, 0.02]}
reference:
  type: paper
controller:
  law: synchronous
  error: filtered
  filter_gain: 2.0
  feedforward: model
  basis:
    type: gaussian
    centres: {start: -4.0, stop: 4.0, count: 12}
    width: 1.0
  delta: 3.0
  gamma: 10.0
  Q: [[10.0]]
  gains: {critic: 20.0, actor: 2.0, adversary: 2.0, coupling: 1.0}
  initial_weights: 0.0
  probing: {amplitude: 0.2, until: 4.0}
  max_weight_norm: 1000.0
detection:
  calibration: {until: 4.0}       # every shipped attack starts at 5 s or later
  detectors:
    - {type: chi2, false_alarm_rate: 1.0e-3}
    - {type: chi2, window: 10, false_alarm_rate: 1.0e-3, name: chi2_w10}
    - {type: cusum, drift: 2.0, threshold: 20.0}
    - {type: repeat}
  on_alarm: continue
timing:
  period: 0.1
  duration: 20.0
  substeps: 4
  mode: lockstep
seed: 1
