"""
Every parameter of the suite's nodes, written once.

Name, type, default, range or choices, description. The specs drive the nodes' declarations
(:mod:`.parameters`), ``SUITE_PARAMETERS`` (a name of another node is not a misspelling), the
check of ``config/params/*.yaml`` and the parameter tables of ``docs/nodes.md`` (between
``<!-- parameters:NODE:begin -->`` and ``<!-- parameters:NODE:end -->``)::

    python -m rl_attack_control.nodes.parameter_spec --markdown [NODE]
    python -m rl_attack_control.nodes.parameter_spec --write docs/nodes.md

Plain Python (no rclpy), so that the docs and the params files are checked without ROS.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import math
from pathlib import Path
import re
import sys

INF = float('inf')
#: the recorder's default niceness in realtime
NICENESS = 10


@dataclass(frozen=True)
class Spec:
    """One parameter. ``default`` None: computed at start (``default_text`` says how)."""

    name: str
    type: str               # noqa: A003 public field; bool | int | double | string | string[]
    default: object
    description: str
    range: tuple = None     # noqa: A003 public field; (low, high), both included (int, double)
    constraints: str = ''   # the choices of a string, as ``ros2 param describe`` shows them
    default_text: str = ''

    @property
    def choices(self):
        """Return the values a string takes when its constraints list them (``a | b``), or None."""
        if self.type != 'string' or not self.constraints:
            return None
        return tuple('' if c == 'empty' else c for c in self.constraints.split(' | '))


#: parameters every node declares (nodes/base.py)
COMMON = (
    Spec('scenario', 'string', '',
         'resolved scenario as a YAML string (yaml.safe_dump of load_scenario); takes precedence '
         'over scenario_file'),
    Spec('scenario_file', 'string', '',
         'scenario YAML file; relative paths are looked up in the CWD, the package share '
         'directory, then the source tree'),
    Spec('overrides', 'string[]', (), "'key=value' overrides applied to scenario_file, as --set"),
    Spec('joints', 'string[]', (),
         "joint names, in state order (default: the scenario's plant.joints)"),
    Spec('mode', 'string', '',
         "'lockstep' or 'realtime' (default: the scenario's timing.mode)",
         constraints='lockstep | realtime | empty'),
    Spec('wait_for_subscribers', 'string[]', None,
         "'topic=count': wait until each of these publishers has matched count subscriptions "
         'before the first message',
         default_text='per node (its default_wait_for)'),
    Spec('discovery_timeout', 'double', 0.0,
         'seconds to wait for wait_for_subscribers (0 = forever)',
         range=(0.0, 3600.0)),
    Spec('status_period', 'double', 1.0,
         'seconds between ~/sent_counts and ~/rejected publications',
         range=(0.01, 60.0)),
    Spec('wait_for_peers', 'bool', True,
         'lockstep: before the first message on a reply link, wait until every reader the graph '
         'knows of is matched and one of them is the node that answers'),
    Spec('ack_timeout', 'double', 5.0,
         'seconds to wait, at the end, for reliable subscribers to acknowledge',
         range=(0.0, 60.0)),
    Spec('executor', 'string', None,
         "executor that spins this node: 'events' (rclpy.experimental.EventsExecutor) or "
         "'single_threaded' (SingleThreadedExecutor)",
         constraints='events | single_threaded',
         default_text="per node: 'events' (recorder: 'single_threaded')"),
    Spec('realtime_priority', 'int', 0,
         "realtime mode: SCHED_FIFO priority of every thread of this node's process (0 = normal "
         'scheduling)',
         range=(0, 99)),
)

PLANT = (
    Spec('expect_adversarial_input', 'bool', False,
         'apply plant/adversarial_input (true when an attacker runs; lockstep: wait for each '
         "step's before advancing); false: v = 0 and a message there is dropped as unexpected"),
    Spec('step_timeout', 'double', 0.0,
         "lockstep: give up (exit 4) after waiting this many seconds for one step's inputs (0 = "
         'wait forever)',
         range=(0.0, 3600.0)),
    Spec('effort_limit', 'double', None,
         "clip every applied effort to [-limit, limit] (default: the scenario's "
         'controller.effort_limit; 0 = no limit)',
         range=(0.0, INF), default_text="the scenario's controller.effort_limit, else 0"),
    Spec('command_timeout', 'double', None,
         'realtime: apply zero effort after this many seconds without a valid command (default '
         '10 control periods; 0 = never)',
         range=(0.0, 3600.0), default_text='10 control periods'),
    Spec('state_bound', 'double', 0.0,
         'stop the run (exit 5) when a state component leaves [-bound, bound] or becomes '
         'non-finite (0 = only non-finite)',
         range=(0.0, INF)),
    Spec('recorder_window', 'int', 500,
         'lockstep: hold a step while the recorder is more than this many steps behind (its '
         'recorder_progress_topic); 0 = never wait for it',
         range=(0, 900)),
    Spec('recorder_progress_topic', 'string', '/recorder/progress',
         'latched step up to which the recorder has everything (recorder_window)'),
)

CONTROLLER = (
    Spec('effort_limit', 'double', None,
         "clip the commanded effort to [-limit, limit] (default: the scenario's "
         'controller.effort_limit; 0 = no limit)',
         range=(0.0, INF), default_text="the scenario's controller.effort_limit, else 0"),
    Spec('stale_timeout', 'double', None,
         'realtime: seconds without a new valid state before the state is stale (default 5 '
         'control periods; 0 = never)',
         range=(0.0, 3600.0), default_text='5 control periods'),
    Spec('on_stale', 'string', 'zero',
         "realtime, stale state: 'zero' publishes a zero effort every period, 'hold' publishes "
         'nothing',
         constraints='zero | hold'),
    Spec('state_publish_rate', 'double', 50.0,
         'realtime: Hz at which ~/weights, ~/reference and ~/diagnostics are published, as '
         "ros2_control's state_publish_rate (0 = every step; ~/diagnostics every step with a "
         'worst_case attack; lockstep: every step)',
         range=(0.0, 1e6)),
)

ATTACKER = (
    Spec('use_diagnostics', 'bool', None,
         'wait for controller/diagnostics of each step and pass its v_hat to the attacks '
         '(default: true when the scenario has a worst_case attack)',
         default_text='true when the scenario has a worst_case attack'),
)

RECORDER = (
    Spec('output', 'string', None,
         'MCAP file to write',
         default_text='runs/recording_<date>_<time>.mcap'),
    Spec('topics', 'string[]', (), 'topics to record (empty: all discovered)'),
    Spec('exclude', 'string[]', ('/rosout', '/parameter_events'), 'topics never recorded'),
    Spec('expect_nodes', 'string[]', (), 'nodes whose ~/sent_counts end the recording'),
    Spec('finish_timeout', 'double', 10.0,
         'seconds to wait for missing messages once every expected node is done, and for an '
         'expected node that left without reporting done',
         range=(0.0, 3600.0)),
    Spec('discovery_period', 'double', 0.5,
         'seconds between topic scans when recording all topics',
         range=(0.01, 60.0)),
    Spec('time_source', 'string', 'auto',
         'log time: sim | wall | auto',
         constraints='sim | wall | auto'),
    Spec('metadata', 'string', '', 'YAML mapping of extra MCAP metadata records'),
    Spec('niceness', 'int', None,
         "added to the recorder's nice value at start, so that the control loop gets the CPU "
         f'first (default {NICENESS} in realtime; 0 in lockstep, where the loop waits for the '
         'recorder anyway)',
         range=(0, 19), default_text=f'{NICENESS} in realtime, 0 in lockstep'),
)

REPLAY = (
    Spec('input', 'string', '', 'MCAP file to replay'),
    Spec('rate', 'double', 1.0, 'playback speed factor', range=(0.001, 1000000.0)),
    Spec('topics', 'string[]', (), 'topics to replay (empty: all)'),
    Spec('loop', 'bool', False, 'start again at the end of the log'),
)

#: the parameters of each node: the common ones, then its own
SPECS = {'plant': COMMON + PLANT, 'controller': COMMON + CONTROLLER,
         'attacker': COMMON + ATTACKER, 'recorder': COMMON + RECORDER, 'replay': COMMON + REPLAY,
         'detector': COMMON}     # the detector (SPEC §8) has no parameter of its own

#: every parameter some node of the suite declares: a name of another node, in a params file
#: shared by nodes, is not a misspelling of one of this node's
SUITE_PARAMETERS = frozenset(spec.name for specs in SPECS.values() for spec in specs)
#: parameters rclpy or ROS tools handle themselves (quality-of-service overrides and the like)
OTHER_PARAMETER_PREFIXES = ('qos_overrides.', 'use_sim_time', 'start_type_description_service')


def node_specs(node) -> dict:
    """``{name: Spec}`` of ``node`` (plant, controller, attacker, recorder, replay, detector)."""
    return {spec.name: spec for spec in SPECS[node]}


def _type_ok(spec, value) -> bool:
    if spec.type == 'bool':
        return isinstance(value, bool)
    if spec.type == 'int':
        return isinstance(value, int) and not isinstance(value, bool)
    if spec.type == 'double':
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if spec.type == 'string':
        return isinstance(value, str)
    return isinstance(value, list) and all(isinstance(v, str) for v in value)


def check_values(node, values: dict) -> list:
    """
    Return what is wrong with ``values``, one line each.

    ``values`` is a params file's ``ros__parameters`` for ``node``: unknown names, wrong
    types, values out of range or not among the choices.
    """
    specs = node_specs(node)
    problems = []
    for name, value in values.items():
        spec = specs.get(name)
        if spec is None:
            if not str(name).startswith(OTHER_PARAMETER_PREFIXES):
                problems.append(f'{node}: {name}: not a parameter of {node}')
            continue
        if not _type_ok(spec, value):
            problems.append(f'{node}: {name}: expected {spec.type}, got {value!r}')
        elif spec.range is not None and not spec.range[0] <= value <= spec.range[1]:
            problems.append(f'{node}: {name}: {value} is outside [{spec.range[0]}, '
                            f'{spec.range[1]}]')
        elif spec.choices is not None and value not in spec.choices:
            problems.append(f'{node}: {name}: {value!r} is not one of {spec.constraints}')
    return problems


def _default_text(spec) -> str:
    if spec.default is None:
        return spec.default_text
    if spec.type == 'string[]':
        return '[' + ', '.join(spec.default) + ']'
    if spec.type == 'bool':
        return 'true' if spec.default else 'false'
    if spec.type == 'string':
        return f"'{spec.default}'"
    return f'{spec.default:g}' if isinstance(spec.default, float) else str(spec.default)


def _range_text(spec) -> str:
    if spec.range is not None:
        low, high = spec.range
        show = (lambda v: 'inf' if math.isinf(v) else f'{v:g}')
        return f'{show(low)} .. {show(high)}'
    return spec.constraints


def markdown_table(node) -> str:
    """Return the parameter table of ``node`` (Markdown), its own parameters first."""
    own = [s for s in SPECS[node] if s not in COMMON]
    rows = ['| parameter | type | default | range / choices | description |',
            '|---|---|---|---|---|']
    for spec in [*own, *COMMON]:
        cells = [f'`{spec.name}`', spec.type, _default_text(spec), _range_text(spec),
                 spec.description]
        rows.append('| ' + ' | '.join(c.replace('|', '\\|') for c in cells) + ' |')
    return '\n'.join(rows) + '\n'


_MARKERS = re.compile(r'(<!-- parameters:(\w+):begin -->\n)(.*?)(<!-- parameters:\2:end -->)',
                      re.S)


def update_markdown(text: str) -> str:
    """``text`` with the table of each node between its markers brought up to date."""
    def table(match):
        node = match.group(2)
        if node not in SPECS:
            raise ValueError(f'parameters:{node}: no such node (expected one of '
                             f'{", ".join(SPECS)})')
        return match.group(1) + markdown_table(node) + match.group(4)
    return _MARKERS.sub(table, text)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='python -m rl_attack_control.nodes.parameter_spec',
                                     description='The parameter tables of the nodes.')
    parser.add_argument('--markdown', nargs='?', const='', metavar='NODE',
                        help='print the table of NODE (default: of every node)')
    parser.add_argument('--write', metavar='FILE.md',
                        help='bring the tables between the markers of FILE.md up to date')
    args = parser.parse_args(argv)
    if args.write:
        path = Path(args.write)
        text = path.read_text(encoding='utf-8')
        new = update_markdown(text)
        if new != text:
            path.write_text(new, encoding='utf-8')
            print(f'wrote {path}')
        return 0
    nodes = [args.markdown] if args.markdown else list(SPECS)
    for node in nodes:
        if node not in SPECS:
            print(f'no node {node!r} (expected one of {", ".join(SPECS)})', file=sys.stderr)
            return 2
        print(f'### {node}\n\n{markdown_table(node)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
