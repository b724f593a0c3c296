"""
The ``rl-attack-control study`` verb of SPEC §7.

``rl-attack-control study STUDY.yaml``: the verb of SPEC §7 over :mod:`..orchestration.study`.
"""
from __future__ import annotations

from pathlib import Path
import signal
import sys

from ..io.scenarios import find_scenario
from ..orchestration.study.engines import EngineError, open_engine
from ..orchestration.study.runner import default_folder, run_study
from ..orchestration.study.spec import load_study, StudyError


def cmd_study(args) -> int:
    try:
        # config/studies/x.yaml is found in the package's share directory, as scenarios are
        study = load_study(find_scenario(args.study), args.overrides)
    except StudyError as exc:
        print(f'rl-attack-control: study error: {exc}', file=sys.stderr)
        return 2
    folder = Path(args.out) if args.out else default_folder(study)
    try:
        engine = open_engine(args.jobs, args.scheduler, args.scheduler_file)
    except EngineError as exc:
        print(f'rl-attack-control: error: {exc}', file=sys.stderr)
        return 2
    outcome = run_study(study, folder, engine, batch=args.batch)
    counts = ', '.join(f'{status} {count}' for status, count in sorted(outcome.counts.items()))
    if outcome.interrupted is not None:
        name = signal.Signals(outcome.interrupted).name
        print(f'rl-attack-control: study {study.name} stopped by {name}: {outcome.done} of '
              f'{outcome.total} runs done ({counts or "none"}) in {folder}; the same command '
              f'does the rest', file=sys.stderr)
        return 128 + outcome.interrupted
    pace = f'; {outcome.ran} ran in {outcome.seconds:.1f} s ' \
        f'({outcome.ran / outcome.seconds:.1f} runs/s)' if outcome.ran and outcome.seconds else ''
    print(f'study {study.name}: {outcome.done} runs ({counts}){pace}; summary in '
          f'{folder / "summary.md"}', file=sys.stderr)
    return 0
