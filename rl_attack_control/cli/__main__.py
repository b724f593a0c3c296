"""``python -m rl_attack_control.cli``."""
import sys

from .main import main

sys.exit(main())
