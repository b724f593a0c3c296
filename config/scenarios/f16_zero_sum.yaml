# Ground truth (issue 16, stretch): the linearised F-16 short-period model of the zero-sum game
# in Vamvoudakis & Lewis 2012 (states angle of attack, pitch rate, elevator deflection; the
# input drives the elevator actuator, the disturbance the angle of attack). Q = I, gamma = 5:
# the critic on the quadratic basis converges to the stabilising solution of the game Riccati
# equation (test/test_ground_truth.py solves it with scipy).
name: f16_zero_sum
plant:
  type: linear
  A: [[-1.01887, 0.90506, -0.00215], [0.82225, -1.07741, -0.17555], [0.0, 0.0, -1.0]]
  B: [[0.0], [0.0], [1.0]]
  beta: [[1.0], [0.0], [0.0]]
  x0: [1.0, 1.0, 1.0]
reference: {type: zero}
controller:
  law: synchronous
  error: state
  feedforward: none
  basis: {type: quadratic}
  delta: 0.0
  gamma: 5.0
  Q: identity
  # the default gains; the plant is open-loop stable, so the zero policy pair is admissible
  initial_weights: 0.0
  # the input reaches the angle of attack through the elevator's 1 rad/s lag: slow sines
  # excite it, the default ones (up to 13 rad/s) hardly do (docs/results.md)
  probing: {amplitude: 5.0, until: 800.0, frequencies: [0.13, 0.31, 0.57, 0.83, 1.3, 2.1]}
timing: {period: 0.01, duration: 1000.0, substeps: 2}
seed: 0
