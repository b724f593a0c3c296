"""
The node suite of ``rl-attack-control run`` as separate processes over DDS, recorded to MCAP.

What it does:

1. load and validate the scenario (with ``--set`` overrides), exactly as ``simulate`` does;
2. write one ROS params file per node into a temporary directory, each holding the resolved
   scenario as the ``scenario`` string parameter, plus the discovery expectations of the graph
   (``wait_for_subscribers``: how many subscriptions each publisher must have matched before the
   run starts, see :mod:`rl_attack_control.nodes.base`);
3. start, as separate processes (``<venv>/bin/<node>`` when installed as console scripts, else
   ``python -m rl_attack_control.nodes.<node>``)::

       recorder   --ros-args --params-file DIR/recorder.yaml
       controller --ros-args --params-file DIR/controller.yaml
                  [-r joint_states:=/attacker/joint_states
                   -r effort_controller/commands:=/controller/commands]     (with attacks)
       attacker   --ros-args --params-file DIR/attacker.yaml                (with attacks)
       plant      --ros-args --params-file DIR/plant.yaml

   on a private ``ROS_DOMAIN_ID`` (``--domain-id``, else ``$ROS_DOMAIN_ID``, else a free one of
   1..101 in a random order, none with a participant up; one ``run`` a domain on a machine,
   see :func:`claim_domain`) with
   ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and, unless the caller set one, a
   Fast DDS profile file (``FASTRTPS_DEFAULT_PROFILES_FILE``) whose only setting is a 50 ms
   heartbeat period for reliable writers, so the final acknowledgements come at once instead
   of after Fast DDS's default 3 s; the environment variable ``RL_ATTACK_CONTROL_EXECUTOR``
   (``events`` | ``single_threaded``), when set, becomes the ``executor`` parameter of the
   loop's nodes (plant, controller, attacker; the recorder keeps its own default,
   ``single_threaded``, for the DDS source timestamps);
4. wait: the plant starts stepping once every node is matched, every node exits 0 when the
   run is done (plant: after the final state; controller/attacker: on the final state;
   recorder: when every node's final ``~/sent_counts`` has been matched by what it received);
5. read the MCAP back and compute the SPEC §4 metrics from it with ``report``'s
   :func:`~rl_attack_control.analysis.metrics.metrics_from_mcap` (true state from /joint_states,
   x_d from /controller/reference, the applied effort from /effort_controller/commands, the weights
   from /controller/weights; of several messages for one step, the earliest published one the
   nodes' parsers accept), plus the ``timing`` block measured by the plant (/plant/timing) and
   the ``recorder`` block {``complete``, ``received``, ``lost``} (messages sent by the nodes
   that the recorder did not write); a log that misses steps is an error. The nodes' refusal
   and safety counts are :func:`suite_counters` (printed, not in the metrics).

If a node exits with an error (or the run exceeds ``--timeout``, or SIGINT/SIGTERM arrives),
the other nodes are stopped with SIGINT (the recorder last, so it finishes the MCAP), the failing
node's exit code and last log lines are printed, and the command exits non-zero. Node logs are
kept in the temporary directory (printed) when something failed or when the environment variable
``RL_ATTACK_CONTROL_KEEP_LOGS`` is set, removed otherwise.
"""
from __future__ import annotations

import ctypes
import datetime as _dt
import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import time

from mcap.exceptions import McapError
import yaml

from .domains import claim_domain
from .executables import command_line, node_environment
from .params import node_parameters, START_ORDER
from .progress import Progress
from .signals import Interrupted, signals_interrupt
from ..analysis.metrics import metrics_from_mcap
from ..io.files import check_writable, emit_metrics, say_wrote
from ..io.mcap.progress import GrowingLog
from ..io.mcap.reader import McapRunReader
from ..io.scenarios import load_scenario_saying
from ..nodes.parameters import EXECUTORS
from ..protocol import messages

EXECUTOR_VARIABLE = 'RL_ATTACK_CONTROL_EXECUTOR'   # 'events' | 'single_threaded' for every node
LINGER = 20.0          # s: once one node has exited 0, the others must follow within this
STOP_GRACE = 5.0       # s: SIGINT to exit, before SIGKILL
PROGRESS_LOOK = 0.5    # s between two reads of the log for the progress bar (a terminal only)


# ---------------------------------------------------------------------------- graph


# ---------------------------------------------------------------------------- processes

def _die_with_parent():
    """
    Make the child SIGTERMed when ``run`` dies (Linux, before exec).

    In the child before exec (Linux): SIGTERM it when ``run`` dies, even by SIGKILL, so no node
    outlives the command (the nodes shut down cleanly on SIGTERM; the recorder closes its file).
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)        # PR_SET_PDEATHSIG
    except Exception:
        pass


def describe_exit(code) -> str:
    """'exit code 3', or 'killed by SIGKILL (exit code -9)' for a signal."""
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f'signal {-code}'
        return f'killed by {name} (exit code {code})'
    if code is not None and code > 128:
        try:
            return f'exit code {code} (stopped by {signal.Signals(code - 128).name})'
        except ValueError:
            pass
    return f'exit code {code}'


class Suite:
    """The node processes of one run."""

    def __init__(self, workdir: Path, env, commands, keep_fds=()):
        self.workdir, self.env, self.commands = workdir, env, commands
        self.keep_fds = tuple(keep_fds)      # inherited by every node (the domain's lock)
        self.procs, self.logs, self.exit = {}, {}, {}

    def start(self):
        for name in START_ORDER:
            if name not in self.commands:
                continue
            log = open(self.workdir / f'{name}.log', 'wb')
            self.logs[name] = log
            self.procs[name] = subprocess.Popen(self.commands[name], env=self.env, stdout=log,
                                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                                start_new_session=True, pass_fds=self.keep_fds,
                                                preexec_fn=_die_with_parent)

    def poll(self):
        for name, proc in self.procs.items():
            if name not in self.exit:
                code = proc.poll()
                if code is not None:
                    self.exit[name] = code
        return dict(self.exit)

    def running(self):
        self.poll()
        return [n for n in self.procs if n not in self.exit]

    def stop(self, grace=STOP_GRACE):
        """SIGINT the nodes (recorder last), SIGKILL whatever is left after ``grace``."""
        first = [n for n in self.running() if n != 'recorder']
        for name in first:
            self._signal(name, signal.SIGINT)
        self._wait(first, grace)
        if 'recorder' in self.running():
            self._signal('recorder', signal.SIGINT)
            self._wait(['recorder'], grace * 2)
        for name in self.running():
            self._signal(name, signal.SIGKILL)
        self._wait(list(self.procs), grace)

    def _signal(self, name, sig):
        try:
            self.procs[name].send_signal(sig)
        except ProcessLookupError:
            pass

    def _wait(self, names, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and any(n in self.running() for n in names):
            time.sleep(0.05)

    def close(self):
        for log in self.logs.values():
            log.close()

    def tail(self, name, lines=15):
        path = self.workdir / f'{name}.log'
        try:
            text = path.read_text(errors='replace').splitlines()
        except OSError:
            return ''
        return '\n'.join('    ' + line for line in text[-lines:])


# ---------------------------------------------------------------------------- metrics

def suite_counters(path) -> dict:
    """
    Return what the nodes refused and their safety events, from a run's MCAP.

    What the nodes refused and their safety events, from a run's MCAP: ``rejected``
    {node: {reason: count}} and ``safety`` {node: {kind: count}} (each node's latest
    ``~/rejected`` / ``~/safety``: counts only grow, so the one with the highest step and total),
    and ``foreign`` {topic: messages the recorder wrote that no suite node sent}.
    """
    best = {'rejected': {}, 'safety': {}}
    topics = [f'/{n}/{kind}' for n in ('plant', 'controller', 'attacker') for kind in best]
    with McapRunReader(path) as reader:
        record = reader.metadata().get('recorder', {})
        for rec in reader.iter_messages(topics):
            node, kind = rec.topic.rsplit('/', 1)
            try:
                step, counts = messages.parse_counters(rec.msg)
            except messages.Rejected:
                continue
            rank = (step, sum(counts.values()))
            if node not in best[kind] or rank >= best[kind][node][0]:
                best[kind][node] = (rank, {k: int(v) for k, v in counts.items()})
    out = {kind: {node: c for node, (_, c) in sorted(table.items())}
           for kind, table in best.items()}
    out['foreign'] = {k[len('foreign:'):]: int(v) for k, v in sorted(record.items())
                      if k.startswith('foreign:')}
    return out


def observer_loss_warning(recorder: dict | None) -> str:
    """
    Return the warning of a run whose recorder lost only observer messages.

    What a run whose recorder lost only observer messages (the control links complete: the
    recorder exits 0 then, in realtime) says about it; '' when nothing was lost.
    """
    if not recorder or not recorder.get('lost'):
        return ''
    lost = ', '.join(f'{t} {c}' for t, c in recorder['lost'].items())
    if not recorder.get('control_links_complete', False):
        return f'the recorder lost messages of the control links: {lost}'
    return (f'the recorder lost messages of observer topics (the states and commands are '
            f'complete, the metrics exact): {lost}')


def summary_lines(counters: dict) -> list:
    """Human-readable lines for the non-zero counts of :func:`suite_counters`."""
    lines = []
    for kind, title in (('rejected', 'refused messages'), ('safety', 'safety events')):
        for node, counts in counters[kind].items():
            nonzero = {k: v for k, v in counts.items() if v}
            if nonzero:
                lines.append(f'{node} {title}: '
                             + ', '.join(f'{k} {v}' for k, v in nonzero.items()))
    if counters['foreign']:
        lines.append('in the log but sent by none of the nodes: ' + ', '.join(
            f'{t} {c}' for t, c in counters['foreign'].items()))
    return lines


# ---------------------------------------------------------------------------- the verb

def default_output(scenario):
    stamp = _dt.datetime.now().strftime('%Y%m%d_%H%M%S')
    return Path('runs') / f"{scenario['name']}_{stamp}.mcap"


def run_suite(args) -> int:
    """Do ``run``'s work (the module docstring); return its exit code."""
    scenario = load_scenario_saying(args.scenario, args.overrides)
    attacked = bool(scenario['attack'])
    out = (Path(args.out) if args.out else default_output(scenario)).resolve()
    check_writable(out, '--out', regular=True)
    executor = os.environ.get(EXECUTOR_VARIABLE) or None
    if executor is not None and executor not in EXECUTORS:
        raise ValueError(f'{EXECUTOR_VARIABLE}={executor!r}: '
                         f"expected one of {', '.join(EXECUTORS)}")
    priority = getattr(args, 'realtime_priority', 0) or 0
    if not 0 <= priority <= 99:
        raise ValueError(f'--realtime-priority: expected 0 (off) or a SCHED_FIFO priority 1..99, '
                         f'got {priority}')
    domain_id, domain_lock = claim_domain(getattr(args, 'domain_id', None))
    try:
        return _run_on_domain(args, scenario, attacked, out, executor, priority, domain_id,
                              domain_lock)
    finally:
        os.close(domain_lock)


def _run_on_domain(args, scenario, attacked, out, executor, priority, domain_id,
                   domain_lock) -> int:
    timeout = getattr(args, 'timeout', None)
    workdir = Path(tempfile.mkdtemp(prefix='rl_attack_control_run_'))
    metadata = {'run': {'command': 'run', 'scenario_source': str(args.scenario),
                        'overrides': json.dumps(list(args.overrides)),
                        'command_line': json.dumps(sys.argv), 'domain_id': str(domain_id)}}
    params = node_parameters(scenario, attacked, out, metadata, executor,
                             getattr(args, 'observers', 0) or 0,
                             priority)
    commands = {}
    for name, values in params.items():
        path = workdir / f'{name}.yaml'
        path.write_text(yaml.safe_dump({name: {'ros__parameters': values}}, sort_keys=False))
        commands[name] = command_line(name, path, attacked)
    suite = Suite(workdir, node_environment(domain_id, workdir), commands, keep_fds=[domain_lock])

    stop = {'sig': None}

    def handler(signum, _frame):
        stop['sig'] = signum

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    failure = None
    failed = {}            # nodes that exited with an error on their own (before any stop)
    started = time.monotonic()
    steps = int(round(scenario['timing']['duration'] / scenario['timing']['period']))
    print(f"run {scenario['name']}: {', '.join(n for n in START_ORDER if n in commands)} on "
          f"ROS_DOMAIN_ID={domain_id} ({scenario['timing']['mode']}, {steps} steps)",
          file=sys.stderr)
    bar = Progress(steps, 'step', scenario['name'])
    watched, next_look = GrowingLog(out), 0.0
    try:
        suite.start()
        first_exit = None
        while True:
            if bar.bar is not None and time.monotonic() >= next_look:
                # the log's chunk headers say how far the recorder has got (sim time in
                # lockstep, wall clock in realtime: both start at the run's first step)
                span, next_look = watched.poll(), time.monotonic() + PROGRESS_LOOK
                if span is not None:
                    bar.update_to(min(steps, int((span[1] - span[0]) * 1e-9 / scenario[
                        'timing']['period'])))
            exits = suite.poll()
            failed = {n: c for n, c in exits.items() if c != 0}
            if failed:
                failure = '; '.join(f'{n} {describe_exit(c)}' for n, c in failed.items())
                break
            if len(exits) == len(suite.procs):
                break
            if exits and first_exit is None:
                first_exit = time.monotonic()
            if first_exit is not None and time.monotonic() - first_exit > LINGER:
                failure = (f"{', '.join(suite.running())} still running {LINGER:.0f} s after "
                           f"{', '.join(exits)} finished")
                break
            if stop['sig'] is not None:
                failure = f"stopped by {signal.Signals(stop['sig']).name}"
                break
            if timeout is not None and time.monotonic() - started > timeout:
                failure = f'timeout: the run did not finish within {timeout} s'
                break
            time.sleep(0.05)
    finally:
        bar.close()
        if suite.running():
            time.sleep(0.2)            # let the others notice a failure on their own first
            suite.poll()
            suite.stop()
        suite.close()
    try:
        # from here on a signal interrupts what is left (the metrics, the report of a failure);
        # one that came once the nodes were all done is in stop
        with signals_interrupt():
            if failure is None and stop['sig'] is not None:
                raise Interrupted(stop['sig'])
            return _after_run(args, scenario, out, workdir, started, failure, failed, suite, stop)
    except Interrupted as exc:
        if failure is None:
            shutil.rmtree(workdir, ignore_errors=True)
            print(f'rl-attack-control run: interrupted by {signal.Signals(exc.signum).name} '
                  f'while computing the metrics; the run is complete in {out} '
                  f'(rl-attack-control report {out})', file=sys.stderr)
        else:
            print(f'rl-attack-control run: interrupted by {signal.Signals(exc.signum).name}; '
                  f'node logs: {workdir}', file=sys.stderr)
        return 128 + exc.signum
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _after_run(args, scenario, out, workdir, started, failure, failed, suite, stop) -> int:
    """
    Say and write what ``run`` reports once its nodes have stopped.

    What ``run`` says and writes once its nodes have stopped: the failure and the node logs,
    or the metrics of the complete log (:func:`_finish_run`).
    """
    wall = time.monotonic() - started
    if failure is not None:
        print(f'rl-attack-control run: {failure}', file=sys.stderr)
        for name, code in failed.items():
            print(f'  {name}: {describe_exit(code)}; last log lines:\n{suite.tail(name)}',
                  file=sys.stderr)
        stopped = [n for n in suite.procs if n not in failed]
        if stopped:
            exits = ', '.join(f'{n} ({describe_exit(suite.exit.get(n))})' for n in stopped)
            print(f'  stopped: {exits}', file=sys.stderr)
        print(f'  node logs: {workdir}', file=sys.stderr)
        if out.exists():
            try:
                with McapRunReader(out) as reader:
                    closed = 'with its summary' if reader.has_summary else 'without a summary'
            except Exception as exc:          # a damaged file: say so, keep the exit code
                closed = f'unreadable: {exc}'
            print(f'wrote {out} (incomplete run; {closed})')
            try:
                for line in summary_lines(suite_counters(out)):
                    print(f'  {line}', file=sys.stderr)
            except Exception:
                pass
        if stop['sig'] is not None:
            return 128 + stop['sig']
        return 1

    return _finish_run(args, scenario, out, workdir, wall)


def _finish_run(args, scenario, out, workdir, wall) -> int:
    """Compute a finished run's metrics from its log (SPEC §4), its counters, and the output."""
    try:
        metrics = metrics_from_mcap(out, scenario)
        if 'incomplete' in metrics:
            raise ValueError(f"it holds {metrics['incomplete']['steps_logged']} of the "
                             f"{metrics['incomplete']['steps_expected']} steps")
    except (ValueError, OSError, LookupError) as exc:
        print(f'rl-attack-control run: cannot compute metrics from {out}: {exc}', file=sys.stderr)
        print(f'  node logs: {workdir}', file=sys.stderr)
        return 1
    # what the log holds that no parser accepts is what the nodes refused: suite_counters, below
    metrics.pop('unreadable_messages', None)
    warning = observer_loss_warning(metrics.get('recorder'))
    if warning:
        print(f'rl-attack-control run: warning: {warning}', file=sys.stderr)
    metrics.setdefault('timing', {})['wall_seconds'] = wall
    try:
        for line in summary_lines(suite_counters(out)):
            print(f'  {line}', file=sys.stderr)
    except (ValueError, OSError, LookupError, McapError):   # the counters are a courtesy
        pass
    if os.environ.get('RL_ATTACK_CONTROL_KEEP_LOGS'):
        print(f'node logs: {workdir}', file=sys.stderr)
    else:
        shutil.rmtree(workdir, ignore_errors=True)
    say_wrote(out, args.metrics)
    emit_metrics(metrics, args.metrics)
    return 0 if metrics['finite'] else 1
