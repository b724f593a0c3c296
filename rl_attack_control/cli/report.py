"""``rl-attack-control report RUN.mcap [--metrics M.json] [--plots DIR] [--remap T:=R]``."""
from __future__ import annotations

from pathlib import Path
import sys

from ..analysis.metrics import metrics_from_run
from ..analysis.runlog import load_run
from ..io.files import emit_metrics, same_file, say_wrote
from ..io.mcap.reader import corrupted_text
from ..protocol import wire
from ..report.figures import write_plots


def parse_remaps(values) -> dict:
    """``['/joint_states:=/arm/joint_states', ...]`` -> {suite topic: recorded topic}."""
    remap = {}
    for value in values:
        name, sep, recorded = value.partition(':=')
        if not sep or not name or not recorded:
            raise ValueError(f'--remap {value}: expected TOPIC:=RECORDED, e.g. '
                             '/joint_states:=/arm/joint_states')
        if name not in wire.TOPICS:
            known = ', '.join(wire.TOPICS)
            raise ValueError(f'--remap {value}: {name} is not a topic of the suite (one of '
                             f'{known})')
        if name in remap:
            raise ValueError(f'--remap {value}: {name} is remapped twice')
        remap[name] = recorded
    return remap


def cmd_report(args) -> int:
    """
    Run SPEC §4 ``report``: the metrics (and figures) of a log.

    SPEC §4 ``report``: metrics (and figures) of a log; exit 0, 1 when not finite, 2 for
    bad input (raised as ValueError/OSError, which the command line turns into exit 2).
    """
    metrics_path = getattr(args, 'metrics', None)
    if same_file(metrics_path, args.mcap):
        raise ValueError(f'--metrics {metrics_path} is the log being read: it would overwrite it')
    log = load_run(args.mcap, trust=getattr(args, 'trust_log', False),
                   remap=parse_remaps(getattr(args, 'remap', None) or []))
    metrics = metrics_from_run(log)
    incomplete = metrics.get('incomplete')
    if incomplete:
        # the metrics are those of the logged steps (rms_error_late: the second half of them):
        # say so where a person sees it, not only in a key of the JSON
        print(f"rl-attack-control: warning: {args.mcap} holds {incomplete['steps_logged']} of the "
              f"{incomplete['steps_expected']} steps of its scenario (incomplete log); the "
              'metrics are those of the logged steps', file=sys.stderr)
    if log.corrupted:
        print(f'rl-attack-control: warning: {corrupted_text(args.mcap, log.corrupted)}; the '
              'metrics are those of what could be read', file=sys.stderr)
    recorder = metrics.get('recorder')
    if recorder is not None and not recorder['complete']:
        lost = recorder['lost']
        detail = (': it lost ' + ', '.join(f'{t} {c}' for t, c in lost.items()) if lost else
                  ': its nodes did not all report they were done (stopped early?)')
        print(f'rl-attack-control: warning: the recorder did not get everything the nodes sent'
              f'{detail}; the metrics are those of what was logged', file=sys.stderr)
    emit_metrics(metrics, metrics_path)
    if getattr(args, 'plots', None):
        files = write_plots(log, metrics, args.plots)
        say_wrote(f"{len(files)} files to {args.plots} (open {Path(args.plots) / 'index.html'})",
                  metrics_path)
    return 0 if metrics['finite'] else 1
