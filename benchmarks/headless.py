"""
Benchmark headless control steps per second against gymnasium's Pendulum-v1.

Headless control steps per second (issues 2 and 18): ``simulate`` end to end on the shipped
paper_manipulator scenario as it is (its 4 RK4 sub-steps, building the objects and computing
the metrics included) at T = 0.001 s, against gymnasium's Pendulum-v1 in the same process,
same machine, same run. Prints both and the ratio (goal: >= 1.0). Also the closed loop alone
(no metrics, no building), the figure earlier rounds reported.

Ours does more per step (RBF critic, three learning laws, error formulation, RK4 plant); the
baseline is a classic-control environment step with a random action.

    python benchmarks/headless.py            # 20 000 steps, best of 3 (on a quiet machine)
    python benchmarks/headless.py --short    # 2 000 steps, once: checks that it works
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from rl_attack_control.core.scenario import build, load_scenario
from rl_attack_control.core.simulation import PlantSimulator, run_step, simulate
from rl_attack_control.io.scenarios import scenario_dir


def scenario(steps: int) -> dict:
    return load_scenario(scenario_dir() / 'paper_manipulator.yaml',
                         ['timing.period=0.001', f'timing.duration={steps * 0.001}'])


def end_to_end(steps: int) -> float:
    """Run simulate() as the verb runs it without --out: build, loop, metrics."""
    resolved = scenario(steps)
    start = time.perf_counter()
    metrics, _, _ = simulate(resolved, trace=False)
    elapsed = time.perf_counter() - start
    assert metrics['steps'] == steps
    return steps / elapsed


def loop_only(steps: int) -> float:
    comp = build(scenario(steps))
    sim = PlantSimulator(comp.plant, comp.x0, comp.period, comp.substeps)
    start = time.perf_counter()
    for k in range(comp.steps):
        _, _, effort, v = run_step(k, sim, comp.controller, comp.attacks, comp.plant.p)
        sim.advance(effort, v)
    return comp.steps / (time.perf_counter() - start)


def pendulum(steps: int) -> float:
    import gymnasium as gym
    env = gym.make('Pendulum-v1')
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-2, 2, size=(steps, 1)).astype(np.float32)
    start = time.perf_counter()
    for k in range(steps):
        env.step(actions[k])
    return steps / (time.perf_counter() - start)


def main():
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    parser.add_argument('--steps', type=int, default=20000)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--short', action='store_true', help='2000 steps, once')
    args = parser.parse_args()
    steps, repeats = (2000, 1) if args.short else (args.steps, args.repeats)
    ours = max(end_to_end(steps) for _ in range(repeats))
    loop = max(loop_only(steps) for _ in range(repeats))
    try:
        base = max(pendulum(steps) for _ in range(repeats))
    except ImportError:
        base = None
    print(f'rl_attack_control simulate, paper_manipulator T=0.001 (4 sub-steps, metrics): '
          f'{ours:10.0f} steps/s')
    print(f'  the closed loop alone:                                            {loop:10.0f} '
          f'steps/s')
    if base is None:
        print('gymnasium is not installed (pip install gymnasium): no Pendulum-v1 figure')
        return
    print(f'gymnasium Pendulum-v1:                                              {base:10.0f} '
          f'steps/s')
    print(f'ratio (simulate / Pendulum-v1, goal >= 1.0):                        '
          f'{ours / base:10.2f}')


if __name__ == '__main__':
    main()
