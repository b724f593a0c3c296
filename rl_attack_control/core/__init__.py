"""
ROS-free numeric core of rl_attack_control (numpy only).

Everything that computes lives here: plants, references, bases, tracking
formulations, learning laws, attacks, metrics, the scenario schema and the
in-process closed loop. The ROS nodes are thin shells that call these objects,
so `simulate` and `run` compute with the same code.
"""
