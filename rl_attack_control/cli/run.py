"""
``rl-attack-control run SCENARIO.yaml [--set key=value]...

[--out RUN.mcap]``: the node suite as separate processes over DDS, recorded to MCAP
(:mod:`rl_attack_control.orchestration`).
"""
from __future__ import annotations

from ..orchestration.suite import run_suite


def cmd_run(args) -> int:
    return run_suite(args)
