# paper_manipulator with Gaussian noise on the measured state from 5 s: 0.05 rad on q and 0.2 rad/s
# on qd (a poor encoder and a differentiated velocity), seeded.
name: sensor_noise
plant:
  type: manipulator
  inertia: 1.0
  damping: 2.0
  mgl: 10.0
  beta: [1.0, 1.0]        # the paper's adversary gain
  x0: [4.0, 2.0]
  joints: [joint1]
reference:
  type: paper
controller:
  law: synchronous
  error: filtered
  filter_gain: 2.0        # Lambda: e_q decays at 2 rad/s once z = 0
  feedforward: model
  basis:
    type: gaussian
    centres: {start: -4.0, stop: 4.0, count: 12}
    width: 1.0
  # delta carries most of the value (J = delta z^2 + W'S(z)); the scalar game z_dot = u + 3 v
  # with Q = 10, gamma = 10 has J* = 3.32 z^2, so the RBFs learn the remaining 0.32 z^2.
  delta: 3.0
  # gamma must exceed |C beta| = 1 + Lambda = 3 for the game to have a value; 10 leaves margin.
  gamma: 10.0
  Q: [[10.0]]
  gains: {critic: 20.0, actor: 2.0, adversary: 2.0, coupling: 1.0}
  initial_weights: 0.0
  probing: {amplitude: 0.2, until: 4.0}
  max_weight_norm: 1000.0
attack:
  - {type: noise, link: sensor, start: 5.0, amplitude: [0.05, 0.2]}
timing:
  period: 0.1
  duration: 20.0
  substeps: 4
  mode: lockstep
seed: 1
