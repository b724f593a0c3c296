"""
A run log read as steps: the alignment of its messages to steps 0..N, from the log alone.

One concern, the alignment (lockstep and realtime, broken logs), hence its length.

:func:`load_run` reads a log written by ``simulate --out`` or ``run`` (its own reader, so a
log cut short by a crash is read up to its last complete chunk) into per-step arrays;
:func:`metrics_from_mcap` recomputes the SPEC §4 metrics from them with
:func:`rl_attack_control.core.metrics.compute_metrics`, exactly as ``simulate`` does, so they
equal the metrics ``simulate`` wrote for that run (bit for bit in practice); ``run`` computes
its metrics with this same :func:`metrics_from_mcap`:

=========================  =================================================================
metric input               from
=========================  =================================================================
scenario, period, Q, names MCAP metadata record ``scenario`` (``yaml``: the resolved scenario)
true state x[k]            ``/joint_states`` (stamp k T), steps 0..N-1
reference x_d(kT)          ``/controller/reference``
applied effort u[k]        ``/effort_controller/commands``: the message tagged ``step:<k>``
                           (an untagged k-th message is step k's); realtime: see below
weights W[k], W(end)       ``/controller/weights``: used at steps 0..N-1, then the final ones
                           (step N)
cost weight Q(x)           :func:`core.metrics.state_weight` with the plant of
                           :func:`core.scenario.build_plant`
weight_guard_events        the guard's interventions in the updates of the steps used: the
                           ``guard_events`` section of the final ``/controller/weights``
                           (after the last update), else ``/controller/diagnostics``
                           ``guard_events`` of the step after the last one used (cumulative
                           before that step's update), else of the last step (one update
                           short: older logs); null without diagnostics
timing                     ``/plant/timing`` (``run`` only; the last one in log order)
recorder                   MCAP metadata record ``recorder`` (``run`` only): ``complete``,
                           ``received`` and the messages lost per topic (:func:`recorder_block`)
=========================  =================================================================

A ``run`` log is the wire: the recorder writes everything published on the run's topics, so it
may hold messages no node accepted (a flood of malformed, non-finite, stale, duplicate or future
ones, from anyone on the domain). For each topic and step k (0..N; others are ignored) the value
used is that of the earliest published message (publish time, then log order) that the suite's
own parsers (:mod:`rl_attack_control.protocol.messages`) accept: a stale or duplicate copy of step
k can only be sent after the real one was (it names a step the loop has passed), and the nodes
accept the first valid message of a step in lockstep. Only when a step has no such message is a
message refused for non-finite values alone (an effort, weights, diagnostics) used: non-finite
weights or efforts in a log make ``finite`` false. Messages the parsers refuse otherwise are
skipped and counted in ``unreadable_messages``. A state that became non-finite is never in a
log (the plant node stops before publishing it, ``simulate`` before recording it): such a log
ends early and gets ``incomplete``; where ``simulate`` itself saw the divergence its metrics also
say ``finite`` false.

Lockstep: the steps used are 0..K-1 where K is the first step some input (state, reference,
applied effort, weights) is missing for (N for a complete log): every link carries one message
a step, so a gap is a real loss.

Realtime (scenario ``timing.mode: realtime``, or ``mode: realtime`` in the ``rl_attack_control``
metadata record the recorder writes): the nodes take only the newest message of a control link
(keep_last 1, as ros2_control's realtime buffer does), so after a scheduling hiccup the
controller skips stale states and some steps have no reference, weights, diagnostics or command,
while the plant publishes ``/joint_states`` for every step. Then:

- the steps used are 0..K-1 where K is the first step without a true state (``/joint_states``);
- the controller publishes its observer topics (reference, weights, diagnostics) at its
  ``state_publish_rate`` (default 50 Hz, nodes/controller.py), its command every step it
  answers. The reference x_d(kT) of a step without a reference message is the scenario's
  reference evaluated at kT (the function the controller evaluates, so the error and cost
  metrics are exact);
- every other stepped topic (weights, diagnostics, the commands on both sides of an
  attacker, the tampered state, the adversarial input, the attacker's record) is held over the
  steps it has no message for: a missing step takes the latest earlier step's value, the steps
  before its first message the first one (zero-order hold); the final weights are those of
  step N, else the held ones (so ``weights_converged_at`` is known to a publishing period);
- an untagged effort message (no ``step:<k>`` label, e.g. the controller's zero effort on a
  stale state) is the plant's input from when it is sent: it belongs to the step of the latest
  ``/joint_states`` published before it (none before the first);
- the applied effort u[k] is the ``effort`` field of the ``/joint_states`` of step k + 1 (what
  the plant really held over period k: a held command, zero after its ``command_timeout``, the
  clipped value) where it has m values (the plant reports it when m equals the number of
  joints), else the held command of step k;
- the metrics get a ``realtime`` block (realtime logs only, so lockstep keys are unchanged):
  ``controller_steps`` (steps with the controller's own command in the log: those it
  answered), ``held_steps`` (the others, whose command was held; the two add up to
  ``steps``), ``observer_steps`` (steps with a reference, weights and diagnostics message:
  about ``state_publish_rate`` x duration) and ``applied_effort_from``
  (``joint_states`` | ``commands``, or ``joint_states+commands`` when only some steps had the
  effort field, as in a log cut short, whose last step has no next state).

A log with fewer steps than its scenario gets an ``incomplete`` entry.

Broken logs (SPEC §3: a log must stay readable after a crash): a message whose bytes are not CDR
of its topic's type is skipped and counted in ``unreadable_messages`` like a refused one; a
channel of another type (or encoding) than the suite sends on a topic is an error for the
state, reference, applied effort and weights topics (naming the topic and both types), and
its messages are skipped and counted on the others. A file whose data cannot be read where
its summary points (altered bytes) is read again by the linear scan, which skips the broken
records and chunks; what it cannot read at all is a ``PATH: cannot read the log`` error.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass, field
import math
from pathlib import Path

from mcap.exceptions import McapError
import numpy as np
import yaml

from .robot_log import hold_state_gaps, realtime_origin_ns
from ..core.references import sample
from ..core.safety import saturate
from ..core.scenario import build_plant, build_reference, load_scenario, ScenarioError
from ..io.mcap.reader import corrupted_detail, McapRunReader, read_tolerantly
from ..protocol import messages, wire
from ..protocol.serialization import deserialize, normalize_type_name
from ..protocol.wire import F64, TOPIC_TYPES as SUITE_TOPIC_TYPES

TIMING = '/plant/timing'
TOPIC_TYPES = {**SUITE_TOPIC_TYPES, TIMING: F64}
# a lockstep step needs all four; without any of them there are no metrics
REQUIRED = (wire.JOINT_STATES, wire.REFERENCE, wire.COMMANDS, wire.WEIGHTS)


# ---------------------------------------------------------------------------- reading

@dataclass
class RunLog:
    """One run's log as per-step arrays (rows are steps 0..N-1 unless said otherwise)."""

    path: Path
    scenario: dict
    metadata: dict
    plant: object
    period: float
    expected_steps: int
    time: np.ndarray                 # (N,) k T
    state: np.ndarray                # (N, n) true x[k]
    reference: np.ndarray            # (N, n) x_d
    effort: np.ndarray               # (N, m) applied by the plant
    weights: dict                    # critic/actor/adversary -> (N + 1, L): used at k, then final
    weight_time: np.ndarray          # (N + 1,)
    final_state: np.ndarray | None   # x[N], when logged
    measured: np.ndarray | None      # (N, n) what the controller received (/attacker/joint_states)
    command: np.ndarray              # (N, m) the controller's own effort
    diagnostics: dict | None         # section -> (N, size)
    adversarial_input: np.ndarray | None  # (N, p)
    injected: dict | None            # section -> (N, size)
    guard_events: int | None = None  # weight_guard_events (see :func:`_guard_events`)
    timing: dict | None = None
    recorder: dict | None = None
    counts: dict = field(default_factory=dict)
    skipped: dict = field(default_factory=dict)   # topic -> messages that could not be parsed
    corrupted: dict | None = None   # McapRunReader.corrupted(): broken records a scan skipped
    realtime: dict | None = None     # realtime logs: the metrics' ``realtime`` block

    @property
    def steps(self) -> int:
        return int(self.time.size)

    @property
    def source(self) -> str:
        info = self.metadata.get('rl_attack_control', {})
        return info.get('source') or self.metadata.get('run', {}).get('command') or 'unknown'


TRUST_OPTION = '--trust-log'


def python_parts(raw, key='') -> list:
    """
    Return the dotted keys of the parts of a raw scenario that name Python code.

    Dotted keys (``plant.factory``, ``reference.factory``, ``controller.basis.factory``...)
    of the parts of a raw scenario that name Python code (``type: python`` or a ``factory``),
    anywhere in it: a schema that grows more of them is still covered.

    Each container is visited once: YAML aliases can make a 500-byte record a graph that a
    plain recursive walk would take for ever on, or a cycle it would never leave.
    """
    found, seen, todo = [], set(), [(key, raw)]
    while todo:
        where, node = todo.pop()
        if not isinstance(node, (dict, list)) or id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, dict):
            if 'factory' in node or node.get('type') == 'python':
                found.append(f'{where}.factory' if where else 'factory')
            items = node.items()
        else:
            items = enumerate(node)
        # reversed onto the stack: the parts come out in the record's order
        todo.extend(reversed([(f'{where}.{name}' if where else str(name), value)
                              for name, value in items]))
    return found


def scenario_from_metadata(metadata: dict, path='', trust: bool = False) -> dict:
    """
    Return the resolved scenario of a log's ``scenario`` metadata record.

    The resolved scenario of a log's ``scenario`` metadata record (SPEC §3: the run's full
    configuration is in the MCAP's metadata).

    A log is data, perhaps from someone else: a scenario part that names Python code
    (``type: python``, whose ``factory`` would be imported and called) is refused unless
    ``trust`` (``report --trust-log``). Errors say they come from that record, not from a
    scenario file of the user's.
    """
    record = f"{path}: the log's 'scenario' metadata record"
    text = metadata.get('scenario', {}).get('yaml')
    if not text:
        raise ValueError(f"{path}: no 'scenario' metadata record with the resolved scenario "
                         '(was it written by simulate --out or run?)')
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f'{record} is not valid YAML: {exc}') from None
    if not isinstance(raw, dict):
        # load_scenario would take a string for a file name to read: never from a log
        raise ValueError(f'{record} is not a mapping (got {type(raw).__name__})')
    if not trust:
        code = python_parts(raw)
        if code:
            raise ValueError(
                f"{record} names Python code to import and call ({', '.join(code)}); report does "
                f'not run code a log names: pass {TRUST_OPTION} if you trust where the log came '
                'from')
    try:
        return load_scenario(raw)
    except ScenarioError as exc:
        raise ValueError(f'{record}: {exc}') from None


def _effort(msg, size):
    """
    Parse an effort message as :func:`messages.parse_effort` does, keeping non-finite values.

    :func:`messages.parse_effort` -> ``(step or None, values, accepted)``, except that
    non-finite values are returned with ``accepted`` false instead of refused (they make the
    metrics' ``finite`` false instead of making the step disappear).
    """
    try:
        return (*messages.parse_effort(msg, size), True)
    except messages.Rejected as exc:
        if exc.reason != 'non_finite':
            raise
        data = np.asarray(msg.data, dtype=float)
        finite = type(msg)()
        finite.layout = msg.layout
        finite.data = [0.0] * data.size
        step, _ = messages.parse_effort(finite, size)
        return step, data, False


def _stepped_sections(msg, parse, labels):
    """
    Parse a stepped sectioned array into ``(step, sections, accepted)``.

    A stepped sectioned array -> ``(step, sections, accepted)``: ``parse`` is the suite's
    parser (sections ``labels``); a message it refuses only for non-finite values is returned
    with ``accepted`` false (see :func:`_effort`).
    """
    try:
        sections, accepted = parse(msg), True
    except messages.Rejected as exc:
        if exc.reason != 'non_finite':
            raise
        sections, accepted = messages.parse_sectioned(msg, labels, finite=False), False
    return messages.section_step(sections), sections, accepted


def _stack(rows, steps, width=None):
    if not rows:
        return np.zeros((steps, width or 0))
    return np.array([np.asarray(rows[k], dtype=float).reshape(-1) for k in range(steps)])


def load_run(path, scenario: dict | None = None, trust: bool = False,
             remap: dict | None = None) -> RunLog:
    """
    Read a run log into a :class:`RunLog`.

    Read a run log into a :class:`RunLog` (``scenario``: default, the log's metadata, with
    Python factories only if ``trust``: see :func:`scenario_from_metadata`; ``remap``: {the
    suite's topic: the topic it was recorded as}, for a robot's own topic names).
    """
    path = Path(path)
    try:
        return read_tolerantly(
            lambda use_summary: _load_run(path, scenario, trust, use_summary, remap))
    except McapError as exc:
        raise ValueError(f'{path}: cannot read the log: {exc}') from None


STEPPED = (wire.JOINT_STATES, wire.REFERENCE, wire.COMMANDS, wire.WEIGHTS, wire.DIAGNOSTICS,
           wire.TAMPERED_JOINT_STATES, wire.CONTROLLER_COMMANDS, wire.ADVERSARIAL_INPUT,
           wire.INJECTED)
SECTIONED = {wire.WEIGHTS: (messages.parse_weights, ('step', 'critic', 'actor', 'adversary')),
             wire.DIAGNOSTICS: (messages.parse_diagnostics, wire.DIAGNOSTICS_SECTIONS),
             wire.INJECTED: (messages.parse_injected, wire.INJECTED_SECTIONS)}


def is_realtime(scenario: dict, metadata: dict) -> bool:
    """
    Tell whether a log is a realtime run.

    Whether a log is a realtime run: its scenario's ``timing.mode``, or the ``mode`` the
    recorder wrote in the ``rl_attack_control`` metadata record; never a log of ``simulate``,
    which steps in lockstep whatever its scenario's mode.
    """
    written = metadata.get('rl_attack_control', {})
    if written.get('source') == 'simulate':
        return False
    return scenario['timing'].get('mode') == 'realtime' or written.get('mode') == 'realtime'


def _keep_earliest(table, step, rank, value, last):
    """Keep ``value`` as ``table[step]`` if it ranks before what is there (steps 0..last)."""
    if not 0 <= step <= last:
        return
    best = table.get(step)
    if best is None or rank < best[0]:
        table[step] = (rank, value)


def _place_by_publish_time(found, floating, last):
    """
    Place untagged efforts by their publish time (realtime).

    Realtime: an untagged effort is the plant's input from when it is sent (the latest one
    wins there), so it belongs to the step of the latest true state published before it;
    one sent before the first state is ignored (the plant was not stepping yet).
    """
    published = sorted((rank[1], k) for k, (rank, _) in found[wire.JOINT_STATES].items())
    times = [t for t, _ in published]
    for topic, rank, value in floating:
        i = bisect.bisect_right(times, rank[1]) - 1
        if i >= 0:
            _keep_earliest(found[topic], published[i][1], rank, value, last)


def _hold(table, steps, held, topic):
    """
    Zero-order hold a step table over steps 0..steps-1.

    Zero-order hold of a step table over steps 0..steps-1: a missing step takes the latest
    earlier value, the steps before the first message the first one there is; the steps filled
    are recorded in ``held[topic]``. An empty table stays empty.
    """
    if not table:
        return table
    filled, value = dict(table), table[min(table)]
    for k in range(steps):
        if k in table:
            value = table[k]
        else:
            filled[k] = value
            held.setdefault(topic, set()).add(k)
    return filled


def _realtime_steps(path, states, expected, weights):
    """
    Realtime: the steps are those with a true state, consecutive from 0 (at most N).

    The weights need one message at least; the reference none (:func:`_scenario_reference`).
    """
    steps = 0
    while steps < expected and steps in states:
        steps += 1
    if steps == 0:
        raise ValueError(f'{path}: no true state of step 0 ({wire.JOINT_STATES}) in the log')
    if not weights:
        raise ValueError(f'{path}: no {wire.WEIGHTS} message in the log')
    return steps


def _realtime_effort(path, steps, reported, held_commands, m):
    """
    Return the realtime applied effort u[k].

    Realtime applied effort u[k]: the effort field of the true state of step k + 1 (what the
    plant held over period k), else the held command of step k. -> (rows, ``applied_effort_from``
    entry).
    """
    rows, from_state = [], 0
    for k in range(steps):
        effort = reported.get(k + 1)
        # a robot's joint without an effort interface reports NaN: the command then
        if effort is not None and effort.size == m and np.isfinite(effort).all():
            rows.append(np.asarray(effort, dtype=float))
            from_state += 1
        elif k in held_commands:
            rows.append(np.asarray(held_commands[k], dtype=float).reshape(-1))
        else:
            raise ValueError(f'{path}: no applied effort for step {k} (no effort field on the '
                             f'{wire.JOINT_STATES} of step {k + 1}, no {wire.COMMANDS} message)')
    source = ('joint_states' if from_state == steps else
              'commands' if from_state == 0 else 'joint_states+commands')
    return np.array(rows).reshape(steps, m), {'applied_effort_from': source}


def _type_matches(found: str, expected: str) -> bool:
    if found == expected:
        return True
    try:
        return normalize_type_name(found) == expected      # 'pkg/Type' is 'pkg/msg/Type'
    except (ValueError, LookupError):
        return False


def _readable_topics(path, reader, counts, skipped) -> list:
    """
    Return the topics to read: those carrying the type the suite sends on them, in CDR.

    The topics to read: those of the log that carry the type the suite sends on them (SPEC
    §2) in CDR. A required topic without such a channel is an error naming both types; the
    messages of another topic without one are skipped and counted.
    """
    kinds = reader.channel_types()
    wanted = []
    for topic in STEPPED + (TIMING,):
        if topic not in counts:
            continue
        expected = TOPIC_TYPES[topic]
        if any(_type_matches(t, expected) and e == 'cdr' for t, e in kinds.get(topic, ())):
            wanted.append(topic)
            continue
        found = ', '.join(sorted({(t or 'no schema') + ('' if e == 'cdr' else f' ({e} encoding)')
                                  for t, e in kinds.get(topic, ())}))
        if topic in REQUIRED:
            raise ValueError(f"{path}: {topic} should carry {expected} (cdr), the log's channel "
                             f'has {found}')
        if counts[topic]:
            skipped[topic] = skipped.get(topic, 0) + counts[topic]
    return wanted


def _count(sections, label='guard_events'):
    value = sections.get(label) if sections is not None else None
    if value is None or value.size != 1 or not math.isfinite(value[0]):
        return None
    return int(value[0])


def _guard_events(diags, weights, steps):
    """
    Count the weight guard's interventions in the updates of steps 0..K-1.

    The weight guard's interventions in the updates of steps 0..K-1 (K = ``steps``), as
    ``simulate`` counts them (``controller.guard.events`` after the last update): the final
    weights message's ``guard_events`` (step K = N), else the diagnostics of step K (they count
    the updates before K's), else those of step K - 1, which miss K - 1's update (logs written
    before the weights carried it); None without diagnostics.
    """
    for value in (_count(weights.get(steps)), _count(diags.get(steps)),
                  _count(diags.get(steps - 1))):
        if value is not None:
            return value
    return None


def _no_complete_step(path, skipped, inputs, corrupted=None) -> str:
    """
    Return the error of a lockstep log without step 0.

    The error of a lockstep log without step 0: which input lacks it (the first, in the
    loop's order), the messages refused per topic (joint names or sizes that do not match
    the log's scenario make every message of a topic refused), and the corrupted records
    skipped (step 0 may have been in one).
    """
    missing = [topic for topic, table in inputs if 0 not in table]
    text = (f'{path}: no complete step: no usable message of step 0 on {missing[0]}'
            + (f" (nor on {', '.join(missing[1:])})" if missing[1:] else ''))
    if skipped:
        text += '; messages refused or undecodable: ' + ', '.join(
            f'{topic} {count}' for topic, count in sorted(skipped.items()))
    if corrupted:
        text += '; ' + corrupted_detail(corrupted)
    return text


def _load_run(path: Path, scenario: dict | None, trust: bool, use_summary: bool,
              remap: dict | None = None) -> RunLog:
    with McapRunReader(path, use_summary=use_summary, remap=remap) as reader:
        if remap:
            _check_remap(path, reader, remap)
        metadata = reader.metadata()
        counts = reader.message_counts()
        if scenario is None:
            scenario = scenario_from_metadata(metadata, path, trust)
        plant = build_plant(scenario['plant'])
        period = float(scenario['timing']['period'])
        expected = int(round(scenario['timing']['duration'] / period))
        realtime = is_realtime(scenario, metadata)
        # a robot's log: true and measured states stamped with ROS time (SPEC §6)
        origin = realtime_origin_ns(reader, period, expected) if realtime else 0
        found, timing, skipped = _read_steps(path, reader, counts, scenario, plant, period,
                                             expected, realtime, origin)
        corrupted = reader.corrupted()
    tables = {t: {k: v for k, (_, v) in found[t].items()} for t in STEPPED}
    if realtime:
        steps, applied, realtime_info, held = _align_realtime(path, tables, expected, scenario,
                                                              plant, period, origin)
    else:
        steps, applied = _align_lockstep(path, tables, expected, scenario, skipped, corrupted)
        realtime_info, held = None, {}
    return _run_log(path, scenario, metadata, plant, period, expected, steps, tables, applied,
                    timing, counts, skipped, realtime_info, corrupted, held)


def _check_remap(path, reader, remap):
    """Refuse a remap onto a topic the log does not hold (ValueError naming it)."""
    held = reader.topics()
    missing = [f'{name}:={recorded}' for name, recorded in remap.items() if name not in held]
    if missing:
        raise ValueError(f"{path}: --remap {', '.join(missing)}: no such topic in the log")


def _read_steps(path, reader, counts, scenario, plant, period, expected, realtime, origin=0):
    """
    Read every message of the stepped topics, by topic and step.

    Every message of the stepped topics, by topic and step: (found, timing, skipped), where
    found is topic -> step -> (rank, value) and skipped counts the messages refused per topic;
    ``origin``: the stamp of step 0 of the true and measured states (:mod:`.robot_log`).
    """
    joints = list(scenario['plant']['joints'])
    n, m = plant.n, plant.m

    def parse(topic, msg):
        """-> (step or None, value, accepted by the suite's parsers)."""
        if topic in (wire.JOINT_STATES, wire.REFERENCE, wire.TAMPERED_JOINT_STATES):
            step, x, effort = messages.parse_joint_state(
                msg, joints, n, period, 0 if topic == wire.REFERENCE else origin)
            # the true state keeps its effort field: a realtime run's applied effort
            return step, ((x, effort) if topic == wire.JOINT_STATES else x), True
        if topic in (wire.COMMANDS, wire.CONTROLLER_COMMANDS, wire.ADVERSARIAL_INPUT):
            return _effort(msg, plant.p if topic == wire.ADVERSARIAL_INPUT else m)
        return _stepped_sections(msg, *SECTIONED[topic])

    # topic -> step -> ((not accepted, publish time, order), value): the log is the wire,
    # so it may hold foreign, stale, duplicate or malformed copies of a step; of the
    # messages of a step the suite's parsers accept, the earliest published wins
    found = {t: {} for t in STEPPED}
    timing = None
    untagged = dict.fromkeys((wire.COMMANDS, wire.CONTROLLER_COMMANDS, wire.ADVERSARIAL_INPUT), 0)
    skipped = {}
    floating = []      # realtime: untagged efforts, placed by publish time after the loop
    wanted = _readable_topics(path, reader, counts, skipped)
    for order, rec in enumerate(reader.iter_raw(wanted)):
        topic = rec.topic
        try:
            # the log is the wire: bytes that are not CDR of the topic's type (anyone may
            # publish them, the recorder writes them) are skipped like a refused message
            if not _type_matches(rec.type_name, TOPIC_TYPES[topic]):
                raise TypeError(rec.type_name)
            msg = deserialize(rec.data, TOPIC_TYPES[topic])
        except Exception:
            skipped[topic] = skipped.get(topic, 0) + 1
            continue
        try:
            if topic == TIMING:
                s = messages.parse_sectioned(msg, finite=False)
                timing = {k: float(v[0]) for k, v in s.items() if v.size == 1}
                continue
            step, value, accepted = parse(topic, msg)
        except messages.Rejected:
            skipped[topic] = skipped.get(topic, 0) + 1
            continue
        rank = (not accepted, rec.publish_time_ns, order)
        if step is None and realtime:     # untagged: the step the plant is at when sent
            floating.append((topic, rank, value))
            continue
        if step is None:                  # an untagged effort: the step its receiver awaits
            step = untagged[topic]
            if accepted:
                untagged[topic] += 1
        _keep_earliest(found[topic], step, rank, value, expected)
    if floating:
        _place_by_publish_time(found, floating, expected)
    return found, timing, skipped


def _scenario_reference(refs, steps, scenario, plant, period):
    """
    Fill x_d(kT) from the scenario's reference for steps without a reference message.

    Realtime: x_d(kT) of the steps without a ``/controller/reference`` message (published at
    the controller's ``state_publish_rate``, or skipped), from the scenario's reference, the
    function the controller evaluates: the error and cost stay exact where a held value would
    lag by up to a publishing period.
    """
    reference = build_reference(scenario['reference'], plant)
    filled = dict(refs)
    for k in range(steps):
        if k not in filled:
            filled[k] = np.array(sample(reference, k * period)[0], dtype=float)
    return filled


def _align_realtime(path, tables, expected, scenario, plant, period, origin=0):
    """
    Align the tables of a realtime log (module docstring).

    Realtime (module docstring): the steps used, the applied effort, the ``realtime`` block
    and the topics whose steps were held; the tables' missing steps are filled in place (the
    reference from the scenario, the others by a zero-order hold), and a robot's (``origin``,
    :mod:`.robot_log`) states too.
    """
    states = tables[wire.JOINT_STATES]
    state_held = 0
    if origin:
        states, state_held = hold_state_gaps(states, expected)
    reported = {k: e for k, (_, e) in states.items()}      # the plant's effort field, or None
    tables[wire.JOINT_STATES] = states = {k: x for k, (x, _) in states.items()}
    refs, weights = tables[wire.REFERENCE], tables[wire.WEIGHTS]
    steps = _realtime_steps(path, states, expected, weights)
    observed = set(range(steps)).intersection(refs, weights, tables[wire.DIAGNOSTICS])
    tables[wire.REFERENCE] = _scenario_reference(refs, steps, scenario, plant, period)
    held = {}                                              # topic -> the steps filled by holding
    for topic in (wire.WEIGHTS, wire.DIAGNOSTICS, wire.COMMANDS,
                  wire.TAMPERED_JOINT_STATES, wire.CONTROLLER_COMMANDS, wire.ADVERSARIAL_INPUT,
                  wire.INJECTED):
        tables[topic] = _hold(tables[topic], steps, held, topic)
    applied, realtime_info = _realtime_effort(path, steps, reported, tables[wire.COMMANDS],
                                              plant.m)
    own = wire.CONTROLLER_COMMANDS if tables[wire.CONTROLLER_COMMANDS] else wire.COMMANDS
    held_steps = len(held.get(own, ()))
    robot = {'time_origin_ns': origin, 'state_held_steps': state_held} if origin else {}
    return steps, applied, {'controller_steps': steps - held_steps, 'held_steps': held_steps,
                            'observer_steps': len(observed), **realtime_info, **robot}, held


def _align_lockstep(path, tables, expected, scenario, skipped, corrupted):
    """Lockstep (module docstring): the steps used and the applied effort."""
    tables[wire.JOINT_STATES] = states = {k: x for k, (x, _) in tables[wire.JOINT_STATES].items()}
    refs, efforts, weights = tables[wire.REFERENCE], tables[wire.COMMANDS], tables[wire.WEIGHTS]
    steps = 0
    while steps < expected and steps in states and steps in refs and steps in efforts \
            and steps in weights:
        steps += 1
    if steps == 0:
        raise ValueError(_no_complete_step(path, skipped, (
            (wire.JOINT_STATES, states), (wire.REFERENCE, refs), (wire.COMMANDS, efforts),
            (wire.WEIGHTS, weights)), corrupted))
    # what the plant applied: the command it took, clipped to the torque limit as the plant
    # node clips it (only an actuator attack can push a command past the controller's own)
    applied, _ = saturate(_stack(efforts, steps),
                          scenario['controller'].get('effort_limit') or None)
    return steps, applied


def _run_log(path, scenario, metadata, plant, period, expected, steps, tables, applied,
             timing, counts, skipped, realtime_info, corrupted, held) -> RunLog:
    """
    Return the :class:`RunLog` of the aligned tables (steps 0..steps-1).

    The :class:`RunLog` of the aligned tables (steps 0..steps-1); ``held``: the topics
    whose missing steps were held (realtime).
    """
    states, refs, efforts, weights, diags, measured, commands, adv, injected = (
        tables[t] for t in STEPPED)
    final = weights.get(steps, weights[steps - 1])
    weight_rows = [weights[k] for k in range(steps)] + [final]
    W = {name: np.array([r[name] for r in weight_rows]) for name in ('critic', 'actor',
                                                                     'adversary')}

    def sections(table):
        if not all(k in table for k in range(steps)):
            return None
        labels = list(table[0])
        return {lab: np.array([table[k][lab] for k in range(steps)]) for lab in labels}

    diagnostics = sections(diags)
    if commands and all(k in commands for k in range(steps)):
        command = _stack(commands, steps)
    elif diagnostics is not None and 'effort' in diagnostics and wire.DIAGNOSTICS not in held:
        command = diagnostics['effort']
    else:
        command = _stack(efforts, steps)
    recorder = metadata.get('recorder')
    return RunLog(
        path=path, scenario=scenario, metadata=metadata, plant=plant, period=period,
        expected_steps=expected, time=np.arange(steps) * period,
        state=_stack(states, steps), reference=_stack(refs, steps), effort=applied,
        weights=W, weight_time=np.arange(steps + 1) * period,
        final_state=states.get(steps) if steps == expected else None,
        measured=_stack(measured, steps) if all(k in measured for k in range(steps)) else None,
        command=command, diagnostics=diagnostics,
        adversarial_input=_stack(adv, steps) if all(k in adv for k in range(steps)) else None,
        injected=sections(injected),
        guard_events=_guard_events(diags, weights, steps), timing=timing,
        recorder=recorder, counts=counts, skipped=skipped, realtime=realtime_info,
        corrupted=corrupted)
