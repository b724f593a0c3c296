"""Headless control steps per second (issue 2): ours on paper_manipulator at T = 0.001 s against
gymnasium's Pendulum-v1 in the same process, same machine, same run. Prints both and the ratio.

Ours does more per step (RBF critic, three learning laws, error formulation, RK4 plant); the
baseline is a classic-control environment step with a random action.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from rl_attack_control.io.scenarios import scenario_dir
from rl_attack_control.core.scenario import build, load_scenario
from rl_attack_control.core.simulation import PlantSimulator, run_step


def ours(steps: int) -> float:
    scenario = load_scenario(scenario_dir() / "paper_manipulator.yaml",
                             ["timing.period=0.001", f"timing.duration={steps * 0.001}", "timing.substeps=1"])
    comp = build(scenario)
    sim = PlantSimulator(comp.plant, comp.x0, comp.period, comp.substeps)
    start = time.perf_counter()
    for k in range(comp.steps):
        _, _, effort, v = run_step(k, sim, comp.controller, comp.attacks, comp.plant.p)
        sim.advance(effort, v)
    return comp.steps / (time.perf_counter() - start)


def pendulum(steps: int) -> float:
    import gymnasium as gym
    env = gym.make("Pendulum-v1")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-2, 2, size=(steps, 1)).astype(np.float32)
    start = time.perf_counter()
    for k in range(steps):
        env.step(actions[k])
    return steps / (time.perf_counter() - start)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    ours_rate = max(ours(args.steps) for _ in range(args.repeats))
    base_rate = max(pendulum(args.steps) for _ in range(args.repeats))
    print(f"rl_attack_control paper_manipulator T=0.001: {ours_rate:10.0f} steps/s")
    print(f"gymnasium Pendulum-v1:                       {base_rate:10.0f} steps/s")
    print(f"ratio (ours / Pendulum-v1):                  {ours_rate / base_rate:10.2f}")


if __name__ == "__main__":
    main()
