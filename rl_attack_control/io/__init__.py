"""I/O layer: MCAP run logs (``mcap_log``) and ROS 2 message definitions (``msgdefs``).

Nothing is imported here, so ``import rl_attack_control.io`` stays free of ROS imports;
import the submodules directly.
"""
