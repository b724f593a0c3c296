"""
Benchmark headless control steps per second against gymnasium's Pendulum-v1.

Headless control steps per second (issues 2 and 18): ``simulate`` end to end on the shipped
paper_manipulator scenario as it is (its 4 RK4 sub-steps) at T = 0.001 s, through the verb a
user runs (``rl-attack-control simulate ... --metrics M.json``, in-process: loading and
validating the scenario, building the objects, the loop, the metrics, writing them), against
gymnasium's Pendulum-v1 as its user runs it (``gym.make``, ``reset``, the same number of
``step`` calls with a random action), in the same process, repeats interleaved. Prints the
median of each, the ratio's median with its range over the repeats (goal: >= 1.0), and beside
it, to say where the time goes: ``simulate()`` of the scenario already loaded (building the
objects, the loop, the metrics; no YAML, no JSON) and the closed loop alone (the general loop's
run_step and plant simulator, as the nodes step: no metrics, no building), the figure earlier
rounds reported, each with its ratio to Pendulum-v1 in the same repeat.

Ours does more per step (RBF critic, three learning laws, error formulation, RK4 plant); the
baseline is a classic-control environment step.

    python benchmarks/headless.py            # 20 000 steps, 5 repeats (on a quiet machine)
    python benchmarks/headless.py --short    # 2 000 steps, 3 repeats: checks that it works
"""
from __future__ import annotations

import argparse
import contextlib
import io
import os
import statistics
import tempfile
import time

import numpy as np

from rl_attack_control.cli.main import main as cli_main
from rl_attack_control.core.scenario import build, load_scenario
from rl_attack_control.core.simulation import PlantSimulator, run_step, simulate
from rl_attack_control.io.scenarios import scenario_dir

try:
    import gymnasium as gym
except ImportError:         # the comparison is optional: ours is still measured
    gym = None


def scenario(steps: int) -> dict:
    return load_scenario(scenario_dir() / 'paper_manipulator.yaml',
                         ['timing.period=0.001', f'timing.duration={steps * 0.001}'])


def end_to_end(steps: int) -> float:
    """``rl-attack-control simulate paper_manipulator.yaml --set ... --metrics M.json``."""
    with tempfile.TemporaryDirectory() as folder:
        metrics = os.path.join(folder, 'metrics.json')
        argv = ['simulate', str(scenario_dir() / 'paper_manipulator.yaml'),
                '--set', 'timing.period=0.001', '--set', f'timing.duration={steps * 0.001}',
                '--metrics', metrics]
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            start = time.perf_counter()
            code = cli_main(argv)
            elapsed = time.perf_counter() - start
    assert code == 0, f'simulate exited {code}'
    return steps / elapsed


def in_process(steps: int) -> float:
    """``simulate(scenario, trace=False)`` of the loaded scenario: the verb after the YAML."""
    loaded = scenario(steps)
    start = time.perf_counter()
    simulate(loaded, trace=False)
    return steps / (time.perf_counter() - start)


def loop_only(steps: int) -> float:
    comp = build(scenario(steps))
    sim = PlantSimulator(comp.plant, comp.x0, comp.period, comp.substeps)
    start = time.perf_counter()
    for k in range(comp.steps):
        _, _, effort, v = run_step(k, sim, comp.controller, comp.attacks, comp.plant.p)
        sim.advance(effort, v)
    return comp.steps / (time.perf_counter() - start)


def pendulum(steps: int) -> float:
    """Pendulum-v1 as its user runs it: make, reset, ``steps`` steps with a random action."""
    actions = np.random.default_rng(0).uniform(-2, 2, size=(steps, 1)).astype(np.float32)
    start = time.perf_counter()
    env = gym.make('Pendulum-v1')
    env.reset(seed=0)
    for k in range(steps):
        env.step(actions[k])
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--steps', type=int, default=20000)
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--short', action='store_true', help='2000 steps, 3 repeats')
    args = parser.parse_args()
    steps, repeats = (2000, 3) if args.short else (args.steps, args.repeats)
    end_to_end(10)          # first use imports the verb's module: not a per-run cost
    if gym is not None:
        pendulum(10)
    figures = {'simulate end to end': end_to_end, 'simulate() in process': in_process,
               'closed loop alone': loop_only}
    rates = {name: [] for name in figures}
    base = []
    for _ in range(repeats):    # interleaved, so that a change in the machine's load hits all
        for name, measure in figures.items():
            rates[name].append(measure(steps))
        if gym is not None:
            base.append(pendulum(steps))
    print(f'paper_manipulator T=0.001 (4 sub-steps), {steps} steps, median (range) of '
          f'{repeats} repeats')
    for name, values in rates.items():
        line = f'  {name:24s} {statistics.median(values):9.0f} steps/s'
        if base:
            ratios = [a / b for a, b in zip(values, base)]
            line += (f'   / Pendulum-v1 {statistics.median(ratios):5.2f} '
                     f'({min(ratios):.2f}-{max(ratios):.2f})')
        print(line)
    if gym is None:
        print('gymnasium is not installed (pip install gymnasium): no Pendulum-v1 figure')
        return
    print(f'  {"gymnasium Pendulum-v1":24s} {statistics.median(base):9.0f} steps/s')
    print('goal: simulate end to end / Pendulum-v1 >= 1.0')


if __name__ == '__main__':
    main()
