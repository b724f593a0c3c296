"""
``rl-attack-control simulate SCENARIO.yaml [--set key=value]...

[--out RUN.mcap]``: the closed loop in one process, no ROS.
"""
from __future__ import annotations

import signal
import sys

from ..core.simulation import simulate
from ..io.files import emit_metrics, say_wrote
from ..io.scenarios import load_scenario_saying
from ..io.simulated_run import simulate_to_mcap
from ..orchestration.progress import Progress
from ..orchestration.signals import Interrupted, signals_interrupt


def cmd_simulate(args):
    scenario = load_scenario_saying(args.scenario, args.overrides)
    if scenario['timing']['mode'] == 'realtime':
        print("rl-attack-control: warning: timing.mode: 'realtime' is for run; simulate steps in "
              'lockstep (as run does in its default mode)', file=sys.stderr)
    steps = int(round(scenario['timing']['duration'] / scenario['timing']['period']))
    try:
        with signals_interrupt(), Progress(steps, 'step', scenario['name']) as bar:
            if args.out:
                metrics = simulate_to_mcap(scenario, args.out, command_line=sys.argv,
                                           progress=bar.update_to)
            else:
                # no log asked for: only what the metrics need is kept (the same metrics)
                metrics, _, _ = simulate(scenario, trace=False, progress=bar.update_to)
    except Interrupted as stop:
        # the log's writer has closed it on the way out (summary and all): report reads it as
        # the incomplete run it is
        name = signal.Signals(stop.signum).name
        print(f'rl-attack-control: simulate stopped by {name}'
              + (f'; {args.out} holds the steps done so far' if args.out else ''), file=sys.stderr)
        return 128 + stop.signum
    if args.out:
        say_wrote(args.out, args.metrics)
    emit_metrics(metrics, args.metrics)
    return 0 if metrics['finite'] else 1
