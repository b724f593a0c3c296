# Replay against a regulator at rest (Mo & Sinopoli 2009): the manipulator held at q = 0 with
# process and measurement noise, the sensor link recorded for 4 s and played back for 6 s.
# Data recorded from the same stationary loop look like live data to a residual test; the
# controller's Gaussian watermark on its command (std 0.3 N m) is what the replayed data lack.
# docs/detection.md gives the detection rate, the delay and the watermark's cost.
name: detection_replay
description: >-
  Manipulator regulated at rest with noise, a replay of 4 s of sensor data from 10 s to 16 s,
  the chi2 and watermark detectors.
plant:
  type: manipulator
  inertia: 1.0
  damping: 2.0
  mgl: 10.0
  beta: [1.0, 1.0]
  x0: [0.0, 0.0]
  joints: [joint1]
  noise: {process: [0.0, 0.02], measurement: [0.002, 0.02]}
reference:
  type: zero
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
attack:
  - {type: replay, link: sensor, record_start: 4.0, record_stop: 8.0, start: 10.0, stop: 16.0}
detection:
  calibration: {until: 4.0}
  detectors:
    - {type: chi2, false_alarm_rate: 1.0e-3}
    - {type: watermark, window: 20, false_alarm_rate: 1.0e-3}
  watermark: {std: [0.3]}
  on_alarm: continue
  fallback: {law: initial_policy, hold: 1.0, state: model}
timing:
  period: 0.1
  duration: 20.0
  substeps: 4
  mode: lockstep
seed: 1
