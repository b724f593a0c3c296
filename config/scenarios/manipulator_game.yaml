# Ground truth (SPEC §1.6): the manipulator with state error and model feedforward leaves the
# double integrator e_dot = [e2; u_e] + [1; 1] v, a linear zero-sum game whose critic on the
# quadratic basis converges to the stabilising solution of the game Riccati equation.
name: manipulator_game
plant: {type: manipulator, x0: [1.0, 0.0]}
reference: {type: paper}
controller:
  law: synchronous
  error: state
  feedforward: model
  basis: {type: quadratic}
  delta: 0.0
  gamma: 5.0
  Q: identity
  # the default gains; the initial pair u = -(e1 + 2 e2)/2, v = 0.06 (e1 + e2) stabilises the
  # double integrator, as the law requires; the critic starts at the same weights
  initial_weights: [1.0, 1.0, 1.0]
  probing: {amplitude: 1.0, until: 45.0}
timing: {period: 0.01, duration: 60.0, substeps: 2}
seed: 0
