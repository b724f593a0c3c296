"""
I/O layer: MCAP run logs (:mod:`.mcap`), scenario files, the files a verb writes.

Nothing is imported here, so ``import rl_attack_control.io`` stays free of ROS imports;
import the submodules directly.
"""  # noqa: A005 (the package name rl_attack_control.io is public; never imported as io)
