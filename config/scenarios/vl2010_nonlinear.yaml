# Ground truth (SPEC §1.6): the nonlinear example of Vamvoudakis & Lewis, Automatica 2010.
# Optimal critic on [x1^2, x1 x2, x2^2] is [0.5, 0, 1]; u* = -(cos 2x1 + 2) x2. No adversary.
name: vl2010_nonlinear
plant:
  type: python
  factory: rl_attack_control.examples.vamvoudakis_lewis:make
  x0: [1.0, -1.0]
reference: {type: zero}
controller:
  law: synchronous
  error: state
  feedforward: none
  basis: {type: quadratic}
  delta: 0.0
  gamma: 5.0
  Q: identity
  # the default gains; the initial policy u = -(c/2)(x1 + 2 x2) is admissible, as the law
  # requires, and the critic starts at its weights (docs/method.md: an actor pulled towards a
  # critic far from its own value can leave admissibility)
  initial_weights: [1.0, 1.0, 1.0]
  probing: {amplitude: 0.5, until: 60.0}
timing: {period: 0.01, duration: 80.0, substeps: 2}
seed: 0
