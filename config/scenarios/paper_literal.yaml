# The paper's method as printed (SPEC §1.4): state error, no feedforward, Q = R(x) = g g',
# simultaneous gradient descent on phi^2 for all three weight vectors (eqs. 22-24 as intended).
# With g = [0; 1], g' eta = eta_2: the law has no position feedback at all. See the README for
# what it measurably does.
name: paper_literal
description: The paper's literal law on its own example.
plant: {type: manipulator, inertia: 1.0, damping: 2.0, mgl: 10.0, beta: [1.0, 1.0], x0: [4.0, 2.0]}
reference: {type: paper}
controller:
  law: paper
  error: state
  feedforward: none
  basis: {type: gaussian, centres: {start: -4.0, stop: 4.0, count: 12}, width: 1.0}
  delta: 1.0
  gamma: 10.0
  Q: ggT
  gains: {critic: 1.0, actor: 1.0, adversary: 1.0}
  initial_weights: 0.0
  probing: {amplitude: 0.2, until: 4.0}
timing: {period: 0.1, duration: 20.0, substeps: 4}
seed: 1
