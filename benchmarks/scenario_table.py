"""The README's table of measured results: every shipped scenario through `simulate`.

Prints a markdown table: late RMS position / velocity error, max late position error, cost,
weight settling time (SPEC §4). Deterministic: the same numbers on any machine up to float
rounding.
"""
from __future__ import annotations

import sys

from rl_attack_control.io.scenarios import scenario_dir
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate

EXTRA = [("paper_literal", ["timing.period=0.01"]), ("paper_manipulator", ["timing.period=0.01"])]


def row(name, overrides):
    scenario = load_scenario(scenario_dir() / f"{name}.yaml", overrides)
    m, _, _ = simulate(scenario)
    c = scenario["controller"]
    label = name + ("" if not overrides else " (" + ", ".join(overrides) + ")")
    settle = "never" if m["weights_converged_at"] is None else f"{m['weights_converged_at']:.1f}"
    attack = ", ".join(f"{a['link']} {a['type']}" for a in scenario["attack"]) or "none"
    return (f"| {label} | {c['law']} / {c['error']} / {c['feedforward']} | {attack} | "
            f"{m['rms_error_late'][0]:.4f} | {m['rms_error_late'][1]:.4f} | "
            f"{m['max_abs_error_late'][0]:.4f} | {m['cost']:.1f} | {settle} |")


def main():
    print("| scenario | law / error / feedforward | attack | late RMS q (rad) | late RMS qd (rad/s) "
          "| late max abs q (rad) | cost | weights settle (s) |")
    print("|---|---|---|---|---|---|---|---|")
    names = sorted(p.stem for p in scenario_dir().glob("*.yaml"))
    for name in names:
        print(row(name, []))
    for name, overrides in EXTRA:
        print(row(name, overrides))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
