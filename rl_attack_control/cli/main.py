"""
``rl-attack-control``: the command line of SPEC §4 (the parser and the dispatcher).

    rl-attack-control simulate SCENARIO.yaml [--set key=value]... [--out RUN.mcap]
                               [--metrics M.json]
    rl-attack-control run      SCENARIO.yaml [--set key=value]... [--out RUN.mcap]
                               [--metrics M.json]
    rl-attack-control report   RUN.mcap [--metrics M.json] [--plots DIR]
    rl-attack-control replay   RUN.mcap [--rate R] [--topics T ...] [--loop]
                               [--wait-for-subscribers N]
    rl-attack-control study    STUDY.yaml [--out DIR] [--jobs N] [--scheduler ADDRESS |
                               --scheduler-file F] [--set key=value]...
"""
from __future__ import annotations

import argparse
import importlib
import math
import sys

from ..core.scenario import ScenarioError
from ..core.simulation import StepError
from ..io.files import check_writable, same_file
from ..protocol.serialization import MessageDefinitionError

DESCRIPTION = ('Online actor-critic-adversary learning of a tracking controller under attack: '
               'simulate in one process, run the ROS 2 node suite, report on a log, replay it, '
               'study a grid of scenarios and seeds.')
EPILOG = ('Metrics go to the --metrics file, else to stdout as JSON. Exit codes: 0 done, '
          "1 the run diverged (metrics 'finite' false) or failed (a node, or a user's Python "
          'plant, reference or basis raising at a step), 2 bad input (the message names the '
          'key, file or option), 128 + N stopped by signal N. A study exits 0 once every run '
          'is a row, whatever its status.')


def _scenario_args(parser):
    parser.add_argument('scenario', help='scenario YAML file (SPEC §5)')
    parser.add_argument('--set', dest='overrides', action='append', default=[],
                        metavar='KEY=VALUE',
                        help='override a dotted scenario key, VALUE parsed as YAML '
                             '(e.g. --set attack.0.amplitude=0.5); repeatable')
    parser.add_argument('--out', metavar='RUN.mcap', help='write the run to this MCAP file')
    parser.add_argument('--metrics', metavar='M.json',
                        help='write the metrics JSON here (default: print it on stdout)')


def build_parser():
    parser = argparse.ArgumentParser(prog='rl-attack-control', description=DESCRIPTION,
                                     epilog=EPILOG)
    sub = parser.add_subparsers(dest='verb', required=True)
    sim = sub.add_parser('simulate', help='the closed loop in one process, no ROS')
    _scenario_args(sim)
    run = sub.add_parser('run',
                         help='the node suite as separate processes over DDS, recorded to MCAP')
    _scenario_args(run)
    run.add_argument('--domain-id', type=int, default=None,
                     help='ROS_DOMAIN_ID for the run '
                          '(default: $ROS_DOMAIN_ID, else a private one)')
    run.add_argument('--timeout', type=_positive_seconds, default=None, metavar='S',
                     help='give up if the run has not finished after this many wall-clock seconds')
    run.add_argument('--observers', type=_whole_number(0), default=0, metavar='N',
                     help='before the first step, wait until N subscribers outside the suite (a '
                          'detector, rqt, ros2 topic echo) have matched every control link '
                          '(default 0)')
    run.add_argument('--realtime-priority', type=int, default=0, metavar='P',
                     help='realtime mode: run the plant, controller and attacker under SCHED_FIFO '
                          'priority P (1-99; ros2_control uses 50) if the system allows it '
                          '(default 0: normal scheduling; ignored in lockstep mode)')
    rep = sub.add_parser('report', help='metrics and figures from an MCAP log alone')
    rep.add_argument('mcap', help='RUN.mcap written by simulate --out or run')
    rep.add_argument('--metrics', metavar='M.json')
    rep.add_argument('--plots', metavar='DIR', help='write PNG figures and index.html here')
    rep.add_argument('--trust-log', action='store_true',
                     help="allow the log's scenario to name Python code (type: python factories), "
                          'which report then imports and calls; without it such a log is refused')
    rep.add_argument('--remap', action='append', default=[], metavar='TOPIC:=RECORDED',
                     help="read the suite's TOPIC from RECORDED, the name it was recorded under "
                          "(a robot's own topics, e.g. /joint_states:=/arm/joint_states); "
                          'repeatable')
    rpl = sub.add_parser('replay', help='republish a log onto ROS topics with its recorded timing')
    rpl.add_argument('mcap')
    rpl.add_argument('--rate', type=float, default=1.0, help='playback speed factor (default 1.0)')
    rpl.add_argument('--topics', nargs='+', default=None, help='only these topics')
    rpl.add_argument('--loop', action='store_true', help='start again at the end')
    rpl.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                     help='before starting, wait (up to 30 s) until every replayed topic has N '
                          'subscribers (default 0: start at once)')
    stu = sub.add_parser('study', help='many runs over a grid of scenario keys and seeds, on '
                                       'local processes or a Dask cluster, with a summary')
    stu.add_argument('study', help='study YAML file (SPEC §7)')
    stu.add_argument('--out', metavar='DIR', help='results folder (default runs/study-<name>); '
                                                  'one that holds results is resumed')
    stu.add_argument('--jobs', type=_whole_number(1), default=None, metavar='N',
                     help='local worker processes (default: one per CPU)')
    stu.add_argument('--scheduler', metavar='ADDRESS',
                     help='run on this Dask distributed scheduler (tcp://HOST:PORT)')
    stu.add_argument('--scheduler-file', metavar='F',
                     help='run on the Dask scheduler this scheduler file names')
    stu.add_argument('--set', dest='overrides', action='append', default=[],
                     metavar='KEY=VALUE',
                     help="override a scenario key of every run (after the study's set), or "
                          "the study's name, scenario or seeds; repeatable")
    stu.add_argument('--batch', type=_whole_number(1), default=None, metavar='N',
                     help='runs per task (default: about eight tasks per worker, at most 50)')
    return parser


def _whole_number(minimum):
    """
    Return the argparse type of a whole number >= ``minimum``.

    --jobs and --batch take 1 or more; --observers 0 or more (a negative count would take the
    recorder out of the plant's wait).
    """
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'expected a whole number, got {text!r}') from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f'expected a number >= {minimum}, got {value}')
        return value
    return parse


def _positive_seconds(text):
    """
    Parse --timeout: a finite number of seconds > 0 (argparse type).

    argparse type of --timeout: a finite number of seconds > 0 (0 or less would stop the
    nodes as they start; nan would mean no timeout).
    """
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected seconds, got {text!r}') from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f'expected a finite number of seconds > 0, got {text}')
    return value


def _os_error_text(exc: OSError) -> str:
    """
    Return the text of an OSError without its ``[Errno N]`` prefix.

    An OSError without its ``[Errno N]`` prefix: our own carry the whole message in
    strerror; the system's name the file and say what is wrong with it.
    """
    if not exc.strerror:
        return str(exc)
    return f'{exc.filename}: {exc.strerror}' if exc.filename else exc.strerror


def main(argv=None):
    args = build_parser().parse_args(argv)
    if args.verb in ('simulate', 'run') and same_file(args.out, args.metrics):
        print(f'rl-attack-control: error: --out and --metrics are the same file ({args.out}): '
              'the metrics would overwrite the log', file=sys.stderr)
        return 2
    try:
        if getattr(args, 'metrics', None) and args.verb in ('simulate', 'run', 'report'):
            # found now, not after the whole run
            check_writable(args.metrics, '--metrics')
        if args.verb == 'simulate' and args.out:
            check_writable(args.out, '--out', regular=True)
    except OSError as exc:
        print(f'rl-attack-control: error: {_os_error_text(exc)}', file=sys.stderr)
        return 2
    try:
        # the verb's module on first use: simulate and report never load rclpy and DDS
        verb = importlib.import_module(f'.{args.verb}', __package__)
        return getattr(verb, f'cmd_{args.verb}')(args)
    except KeyboardInterrupt:
        # Ctrl-C where a verb has no handler of its own (loading the scenario, reading a log)
        print('rl-attack-control: interrupted', file=sys.stderr)
        return 130
    except ScenarioError as exc:
        print(f'rl-attack-control: scenario error: {exc}', file=sys.stderr)
        return 2
    except StepError as exc:
        print(f'rl-attack-control: error: {exc}', file=sys.stderr)
        return 1
    # MessageDefinitionError: the .msg files of a log's schemas not found, an environment problem
    except OSError as exc:
        print(f'rl-attack-control: error: {_os_error_text(exc)}', file=sys.stderr)
        return 2
    except (ValueError, MessageDefinitionError) as exc:
        print(f'rl-attack-control: error: {exc}', file=sys.stderr)
        return 2
    return 2


if __name__ == '__main__':
    sys.exit(main())
