"""``rl-attack-control report RUN.mcap [--metrics M.json] [--plots DIR]``: from the log alone.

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
own parsers (:mod:`rl_attack_control.messages`) accept: a stale or duplicate copy of step k can
only be sent after the real one was (it names a step the loop has passed), and the nodes accept
the first valid message of a step in lockstep. Only when a step has no such message is a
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
- every other stepped topic (reference, weights, diagnostics, the commands on both sides of an
  attacker, the tampered state, the adversarial input, the attacker's record) is held over the
  steps it has no message for: a missing step takes the latest earlier step's value, the steps
  before its first message the first one (zero-order hold); the final weights are those of
  step N, else the held ones;
- an untagged effort message (no ``step:<k>`` label, e.g. the controller's zero effort on a
  stale state) is the plant's input from when it is sent: it belongs to the step of the latest
  ``/joint_states`` published before it (none before the first);
- the applied effort u[k] is the ``effort`` field of the ``/joint_states`` of step k + 1 (what
  the plant really held over period k: a held command, zero after its ``command_timeout``, the
  clipped value) where it has m values (the plant reports it when m equals the number of
  joints), else the held command of step k;
- the metrics get a ``realtime`` block (realtime logs only, so lockstep keys are unchanged):
  ``controller_steps`` (steps with a message on each of the controller's own topics in the
  log: reference, weights, diagnostics and its command), ``held_steps`` (the others: some of
  their values were held; the two add up to ``steps``) and ``applied_effort_from``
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

Figures (``--plots DIR``, matplotlib, Agg backend): PNGs and an ``index.html`` that gathers
them with the metrics. ``states.png`` (x against x_d, the paper's Fig. 2; with a sensor attack
also what the controller received), ``errors.png`` (x - x_d, Fig. 3), ``actor_weights.png``,
``adversary_weights.png``, ``critic_weights.png`` (Figs. 4-6), ``control.png`` (commanded vs
applied effort, model feedforward, learned u_hat), ``attack.png`` (what the attacker injected
on each attacked link, and the DoS drops), ``residual.png`` (Bellman residual |phi|). Attack
windows (from the scenario's attack list) are shaded on every time plot.
"""
from __future__ import annotations

import bisect
import html
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from mcap.exceptions import McapError

from .. import messages
from ..core import wire
from ..core.detection import attack_windows, detection_metrics, replay_monitor
from ..core.metrics import compute_metrics, state_weight
from ..core.safety import saturate
from ..core.scenario import ScenarioError, build_plant, load_scenario
from ..core.simulation import mark_diverged
from ..io.mcap_log import McapRunReader, deserialize, read_tolerantly
from ..io.msgdefs import normalize_type_name
from .record_simulation import F64, TOPIC_TYPES as SUITE_TOPIC_TYPES

TIMING = "/plant/timing"
TOPIC_TYPES = {**SUITE_TOPIC_TYPES, TIMING: F64}
# a lockstep step needs all four; without any of them there are no metrics
REQUIRED = (wire.JOINT_STATES, wire.REFERENCE, wire.COMMANDS, wire.WEIGHTS)
LINK_COLOURS = {"actuator": "tab:red", "sensor": "tab:orange", "beta": "tab:purple"}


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
        info = self.metadata.get("rl_attack_control", {})
        return info.get("source") or self.metadata.get("run", {}).get("command") or "unknown"


TRUST_OPTION = "--trust-log"


def python_parts(raw, key="") -> list:
    """Dotted keys (``plant.factory``, ``reference.factory``, ``controller.basis.factory``...)
    of the parts of a raw scenario that name Python code (``type: python`` or a ``factory``),
    anywhere in it: a schema that grows more of them is still covered.

    Each container is visited once: YAML aliases can make a 500-byte record a graph that a
    plain recursive walk would take for ever on, or a cycle it would never leave."""
    found, seen, todo = [], set(), [(key, raw)]
    while todo:
        where, node = todo.pop()
        if not isinstance(node, (dict, list)) or id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, dict):
            if "factory" in node or node.get("type") == "python":
                found.append(f"{where}.factory" if where else "factory")
            items = node.items()
        else:
            items = enumerate(node)
        # reversed onto the stack: the parts come out in the record's order
        todo.extend(reversed([(f"{where}.{name}" if where else str(name), value)
                              for name, value in items]))
    return found


def scenario_from_metadata(metadata: dict, path="", trust: bool = False) -> dict:
    """The resolved scenario of a log's ``scenario`` metadata record (SPEC §3: the run's full
    configuration is in the MCAP's metadata).

    A log is data, perhaps from someone else: a scenario part that names Python code
    (``type: python``, whose ``factory`` would be imported and called) is refused unless
    ``trust`` (``report --trust-log``). Errors say they come from that record, not from a
    scenario file of the user's."""
    record = f"{path}: the log's 'scenario' metadata record"
    text = metadata.get("scenario", {}).get("yaml")
    if not text:
        raise ValueError(f"{path}: no 'scenario' metadata record with the resolved scenario "
                         "(was it written by simulate --out or run?)")
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"{record} is not valid YAML: {exc}") from None
    if not isinstance(raw, dict):
        # load_scenario would take a string for a file name to read: never from a log
        raise ValueError(f"{record} is not a mapping (got {type(raw).__name__})")
    if not trust:
        code = python_parts(raw)
        if code:
            raise ValueError(
                f"{record} names Python code to import and call ({', '.join(code)}); report does "
                f"not run code a log names: pass {TRUST_OPTION} if you trust where the log came from")
    try:
        return load_scenario(raw)
    except ScenarioError as exc:
        raise ValueError(f"{record}: {exc}") from None


def _effort(msg, size):
    """:func:`messages.parse_effort` -> ``(step or None, values, accepted)``, except that
    non-finite values are returned with ``accepted`` false instead of refused (they make the
    metrics' ``finite`` false instead of making the step disappear)."""
    try:
        return (*messages.parse_effort(msg, size), True)
    except messages.Rejected as exc:
        if exc.reason != "non_finite":
            raise
        data = np.asarray(msg.data, dtype=float)
        finite = type(msg)()
        finite.layout = msg.layout
        finite.data = [0.0] * data.size
        step, _ = messages.parse_effort(finite, size)
        return step, data, False


def _stepped_sections(msg, parse, labels):
    """A stepped sectioned array -> ``(step, sections, accepted)``: ``parse`` is the suite's
    parser (sections ``labels``); a message it refuses only for non-finite values is returned
    with ``accepted`` false (see :func:`_effort`)."""
    try:
        sections, accepted = parse(msg), True
    except messages.Rejected as exc:
        if exc.reason != "non_finite":
            raise
        sections, accepted = messages.parse_sectioned(msg, labels, finite=False), False
    return messages.section_step(sections), sections, accepted


def _stack(rows, steps, width=None):
    if not rows:
        return np.zeros((steps, width or 0))
    return np.array([np.asarray(rows[k], dtype=float).reshape(-1) for k in range(steps)])


def load_run(path, scenario: dict | None = None, trust: bool = False) -> RunLog:
    """Read a run log into a :class:`RunLog` (``scenario``: default, the log's metadata, with
    Python factories only if ``trust``: see :func:`scenario_from_metadata`)."""
    path = Path(path)
    try:
        return read_tolerantly(lambda use_summary: _load_run(path, scenario, trust, use_summary))
    except McapError as exc:
        raise ValueError(f"{path}: cannot read the log: {exc}") from None


STEPPED = (wire.JOINT_STATES, wire.REFERENCE, wire.COMMANDS, wire.WEIGHTS, wire.DIAGNOSTICS,
           wire.TAMPERED_JOINT_STATES, wire.CONTROLLER_COMMANDS, wire.ADVERSARIAL_INPUT,
           wire.INJECTED)
SECTIONED = {wire.WEIGHTS: (messages.parse_weights, ("step", "critic", "actor", "adversary")),
             wire.DIAGNOSTICS: (messages.parse_diagnostics, wire.DIAGNOSTICS_SECTIONS),
             wire.INJECTED: (messages.parse_injected, wire.INJECTED_SECTIONS)}


def is_realtime(scenario: dict, metadata: dict) -> bool:
    """Whether a log is a realtime run: its scenario's ``timing.mode``, or the ``mode`` the
    recorder wrote in the ``rl_attack_control`` metadata record; never a log of ``simulate``,
    which steps in lockstep whatever its scenario's mode."""
    written = metadata.get("rl_attack_control", {})
    if written.get("source") == "simulate":
        return False
    return scenario["timing"].get("mode") == "realtime" or written.get("mode") == "realtime"


def _keep_earliest(table, step, rank, value, last):
    """Keep ``value`` as ``table[step]`` if it ranks before what is there (steps 0..last)."""
    if not 0 <= step <= last:
        return
    best = table.get(step)
    if best is None or rank < best[0]:
        table[step] = (rank, value)


def _place_by_publish_time(found, floating, last):
    """Realtime: an untagged effort is the plant's input from when it is sent (the latest one
    wins there), so it belongs to the step of the latest true state published before it;
    one sent before the first state is ignored (the plant was not stepping yet)."""
    published = sorted((rank[1], k) for k, (rank, _) in found[wire.JOINT_STATES].items())
    times = [t for t, _ in published]
    for topic, rank, value in floating:
        i = bisect.bisect_right(times, rank[1]) - 1
        if i >= 0:
            _keep_earliest(found[topic], published[i][1], rank, value, last)


def _hold(table, steps, held, topic):
    """Zero-order hold of a step table over steps 0..steps-1: a missing step takes the latest
    earlier value, the steps before the first message the first one there is; the steps filled
    are recorded in ``held[topic]``. An empty table stays empty."""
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


def _realtime_steps(path, states, expected, refs, weights):
    """Realtime: the steps are those with a true state, consecutive from 0 (at most N)."""
    steps = 0
    while steps < expected and steps in states:
        steps += 1
    if steps == 0:
        raise ValueError(f"{path}: no true state of step 0 ({wire.JOINT_STATES}) in the log")
    for topic, table in ((wire.REFERENCE, refs), (wire.WEIGHTS, weights)):
        if not table:
            raise ValueError(f"{path}: no {topic} message in the log")
    return steps


def _realtime_effort(path, steps, reported, held_commands, m):
    """Realtime applied effort u[k]: the effort field of the true state of step k + 1 (what the
    plant held over period k), else the held command of step k. -> (rows, ``applied_effort_from``
    entry)."""
    rows, from_state = [], 0
    for k in range(steps):
        effort = reported.get(k + 1)
        if effort is not None and effort.size == m:
            rows.append(np.asarray(effort, dtype=float))
            from_state += 1
        elif k in held_commands:
            rows.append(np.asarray(held_commands[k], dtype=float).reshape(-1))
        else:
            raise ValueError(f"{path}: no applied effort for step {k} (no effort field on the "
                             f"{wire.JOINT_STATES} of step {k + 1}, no {wire.COMMANDS} message)")
    source = ("joint_states" if from_state == steps else
              "commands" if from_state == 0 else "joint_states+commands")
    return np.array(rows).reshape(steps, m), {"applied_effort_from": source}


def _type_matches(found: str, expected: str) -> bool:
    if found == expected:
        return True
    try:
        return normalize_type_name(found) == expected      # 'pkg/Type' is 'pkg/msg/Type'
    except (ValueError, LookupError):
        return False


def _readable_topics(path, reader, counts, skipped) -> list:
    """The topics to read: those of the log that carry the type the suite sends on them (SPEC
    §2) in CDR. A required topic without such a channel is an error naming both types; the
    messages of another topic without one are skipped and counted."""
    kinds = reader.channel_types()
    wanted = []
    for topic in STEPPED + (TIMING,):
        if topic not in counts:
            continue
        expected = TOPIC_TYPES[topic]
        if any(_type_matches(t, expected) and e == "cdr" for t, e in kinds.get(topic, ())):
            wanted.append(topic)
            continue
        found = ", ".join(sorted({(t or "no schema") + ("" if e == "cdr" else f" ({e} encoding)")
                                  for t, e in kinds.get(topic, ())}))
        if topic in REQUIRED:
            raise ValueError(f"{path}: {topic} should carry {expected} (cdr), the log's channel "
                             f"has {found}")
        if counts[topic]:
            skipped[topic] = skipped.get(topic, 0) + counts[topic]
    return wanted


def _count(sections, label="guard_events"):
    value = sections.get(label) if sections is not None else None
    if value is None or value.size != 1 or not math.isfinite(value[0]):
        return None
    return int(value[0])


def _guard_events(diags, weights, steps):
    """The weight guard's interventions in the updates of steps 0..K-1 (K = ``steps``), as
    ``simulate`` counts them (``controller.guard.events`` after the last update): the final
    weights message's ``guard_events`` (step K = N), else the diagnostics of step K (they count
    the updates before K's), else those of step K - 1, which miss K - 1's update (logs written
    before the weights carried it); None without diagnostics."""
    for value in (_count(weights.get(steps)), _count(diags.get(steps)),
                  _count(diags.get(steps - 1))):
        if value is not None:
            return value
    return None


def _no_complete_step(path, skipped, inputs, corrupted=None) -> str:
    """The error of a lockstep log without step 0: which input lacks it (the first, in the
    loop's order), the messages refused per topic (joint names or sizes that do not match
    the log's scenario make every message of a topic refused), and the corrupted records
    skipped (step 0 may have been in one)."""
    from .common import corrupted_detail
    missing = [topic for topic, table in inputs if 0 not in table]
    text = (f"{path}: no complete step: no usable message of step 0 on {missing[0]}"
            + (f" (nor on {', '.join(missing[1:])})" if missing[1:] else ""))
    if skipped:
        text += "; messages refused or undecodable: " + ", ".join(
            f"{topic} {count}" for topic, count in sorted(skipped.items()))
    if corrupted:
        text += "; " + corrupted_detail(corrupted)
    return text


def _load_run(path: Path, scenario: dict | None, trust: bool, use_summary: bool) -> RunLog:
    with McapRunReader(path, use_summary=use_summary) as reader:
        metadata = reader.metadata()
        counts = reader.message_counts()
        if scenario is None:
            scenario = scenario_from_metadata(metadata, path, trust)
        plant = build_plant(scenario["plant"])
        period = float(scenario["timing"]["period"])
        expected = int(round(scenario["timing"]["duration"] / period))
        joints = list(scenario["plant"]["joints"])
        n, m = plant.n, plant.m

        def parse(topic, msg):
            """-> (step or None, value, accepted by the suite's parsers)."""
            if topic in (wire.JOINT_STATES, wire.REFERENCE, wire.TAMPERED_JOINT_STATES):
                step, x, effort = messages.parse_joint_state(msg, joints, n, period)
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
        realtime = is_realtime(scenario, metadata)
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
        states, refs, efforts, weights, diags, measured, commands, adv, injected = (
            {k: v for k, (_, v) in found[t].items()} for t in STEPPED)
        corrupted = reader.corrupted()
    reported = {k: e for k, (_, e) in states.items()}      # the plant's effort field, or None
    states = {k: x for k, (x, _) in states.items()}

    if realtime:
        steps = _realtime_steps(path, states, expected, refs, weights)
        held = {}                                          # topic -> the steps filled by holding
        refs, weights, diags, efforts, measured, commands, adv, injected = (
            _hold(table, steps, held, topic) for table, topic in (
                (refs, wire.REFERENCE), (weights, wire.WEIGHTS), (diags, wire.DIAGNOSTICS),
                (efforts, wire.COMMANDS), (measured, wire.TAMPERED_JOINT_STATES),
                (commands, wire.CONTROLLER_COMMANDS), (adv, wire.ADVERSARIAL_INPUT),
                (injected, wire.INJECTED)))
        applied, realtime_info = _realtime_effort(path, steps, reported, efforts, m)
        own = (wire.REFERENCE, wire.WEIGHTS, wire.DIAGNOSTICS,
               wire.CONTROLLER_COMMANDS if commands else wire.COMMANDS)
        held_steps = len(set().union(*(held.get(t, set()) for t in own)))
        realtime_info = {"controller_steps": steps - held_steps, "held_steps": held_steps,
                         **realtime_info}
    else:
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
                              scenario["controller"].get("effort_limit") or None)
        realtime_info = None
    final = weights.get(steps, weights[steps - 1])
    weight_rows = [weights[k] for k in range(steps)] + [final]
    W = {name: np.array([r[name] for r in weight_rows]) for name in ("critic", "actor", "adversary")}

    def sections(table):
        if not all(k in table for k in range(steps)):
            return None
        labels = list(table[0])
        return {lab: np.array([table[k][lab] for k in range(steps)]) for lab in labels}

    diagnostics = sections(diags)
    if commands and all(k in commands for k in range(steps)):
        command = _stack(commands, steps)
    elif diagnostics is not None and "effort" in diagnostics:
        command = diagnostics["effort"]
    else:
        command = _stack(efforts, steps)
    recorder = metadata.get("recorder")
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


# ---------------------------------------------------------------------------- metrics

def _finite_or_none(value):
    return value if value is not None and math.isfinite(value) else None


def timing_block(timing: dict) -> dict:
    """SPEC §4 ``timing`` from the plant's ``/plant/timing`` sections."""
    return {
        "steps_per_second": _finite_or_none(timing.get("steps_per_second")),
        "latency_ms": {"p50": _finite_or_none(timing.get("latency_p50_ms")),
                       "p99": _finite_or_none(timing.get("latency_p99_ms")),
                       "max": _finite_or_none(timing.get("latency_max_ms"))},
        "deadline_misses": int(timing.get("deadline_misses", 0) or 0),
        # lockstep flow control (nodes/plant.py): steps held while the recorder caught up
        "recorder_holds": int(timing.get("recorder_holds", 0) or 0),
        "recorder_hold_s": _finite_or_none(timing.get("recorder_hold_s", 0.0)),
    }


def recorder_block(record: dict) -> dict:
    """The metrics' ``recorder`` block from the MCAP's ``recorder`` metadata record:
    ``complete``, ``received`` (messages the recorder wrote) and ``lost`` {topic: what the nodes
    sent (``sent:<node>:<topic>``) - what the recorder counted as theirs (``accepted:<topic>``,
    else ``received:<topic>`` for logs of older recorders), where positive}."""
    sent, counted, received = {}, {}, 0
    for key, value in record.items():
        if key.startswith("sent:"):
            topic = key[len("sent:"):].split(":", 1)[-1]
            sent[topic] = sent.get(topic, 0) + int(value)
        elif key.startswith("accepted:"):
            counted[key[len("accepted:"):]] = int(value)
        elif key.startswith("received:"):
            received += int(value)
            counted.setdefault(key[len("received:"):], int(value))
    lost = {t: c - counted.get(t, 0) for t, c in sorted(sent.items()) if c > counted.get(t, 0)}
    return {"complete": record.get("complete") == "true", "received": received, "lost": lost}


def diverged_at(log: RunLog) -> int | None:
    """The step whose plant state became non-finite, when the log says the loop stopped there:
    the plant node's last ``/plant/timing`` (section ``state_non_finite``, its ``step``), or
    ``simulate --out``'s ``stop`` metadata record; else None."""
    timing = log.timing or {}
    if timing.get("state_non_finite") == 1.0 and math.isfinite(timing.get("step", math.nan)):
        return int(timing["step"])
    record = log.metadata.get("stop", {})
    if record.get("state_non_finite") == "true":
        try:
            return int(record["step"])
        except (KeyError, ValueError):
            return None
    return None


def metrics_from_run(log: RunLog) -> dict:
    """SPEC §4 metrics of a :class:`RunLog` (see the module docstring for the sources)."""
    Q = log.scenario["controller"]["Q"]
    cost_weights = np.array([state_weight(Q, log.plant, x) for x in log.state])
    weights = np.hstack([log.weights["critic"], log.weights["actor"], log.weights["adversary"]])
    metrics = compute_metrics(
        scenario_name=log.scenario["name"], period=log.period,
        state_error=log.state - log.reference, effort=log.effort, weight_times=log.weight_time,
        weights=weights, cost_weights=cost_weights, critic=log.weights["critic"][-1],
        actor=log.weights["actor"][-1], adversary=log.weights["adversary"][-1])
    # the key every verb writes (README), null when the log cannot tell
    metrics["weight_guard_events"] = log.guard_events
    if log.steps < log.expected_steps:
        metrics["incomplete"] = {"steps_logged": log.steps, "steps_expected": log.expected_steps}
    stop = diverged_at(log)
    if stop is not None:
        # the non-finite state itself is never in a log: the writer said where the loop stopped
        mark_diverged(metrics, stop, log.period, log.steps, log.expected_steps)
    if log.skipped:
        metrics["unreadable_messages"] = dict(log.skipped)
    if log.corrupted:
        metrics["corrupted_log"] = dict(log.corrupted)
    if log.timing is not None:
        metrics["timing"] = timing_block(log.timing)
    if log.recorder is not None:
        metrics["recorder"] = recorder_block(log.recorder)
    if log.realtime is not None:
        metrics["realtime"] = dict(log.realtime)
    metrics["detection"] = detection_from_run(log)
    return metrics


def run_monitor(log: RunLog):
    """The controller's detectors (SPEC §8) recomputed from the log: what it received (the
    tampered state, else the plant's) and what it sent; None without ``detection``."""
    spec = log.scenario.get("detection")
    if spec is None:
        return None
    measured = log.measured if log.measured is not None else log.state
    c = log.scenario["controller"]
    return replay_monitor(spec, log.plant, log.period, log.scenario["timing"]["substeps"],
                          c.get("effort_limit") or None, log.scenario["seed"], measured,
                          log.command)


def detection_from_run(log: RunLog) -> dict:
    monitor = run_monitor(log)
    if monitor is None:
        return {}
    return detection_metrics(monitor.names, monitor.record.alarms,
                             attack_windows(log.scenario["attack"], log.period, log.steps),
                             log.period)


def metrics_from_mcap(path, scenario: dict | None = None, trust: bool = False) -> dict:
    """SPEC §4 metrics recomputed from a run log alone (``scenario``: default, its metadata;
    ``run`` passes the scenario it ran, so its Python factories are its own)."""
    return metrics_from_run(load_run(path, scenario, trust))


# ---------------------------------------------------------------------------- figures

def _labels(log: RunLog):
    """(state labels, state units, input labels, input unit) for axis labels."""
    joints = list(log.scenario["plant"]["joints"])
    n, m = log.plant.n, log.plant.m
    mechanical = log.scenario["plant"]["type"] == "manipulator"
    if n == 2 * len(joints):
        states = [f"$q$ {j}" for j in joints] + [rf"$\dot q$ {j}" for j in joints]
        units = (["rad"] * len(joints) + ["rad/s"] * len(joints)) if mechanical else [""] * n
    else:
        states, units = [f"$x_{{{i + 1}}}$" for i in range(n)], [""] * n
    if m == len(joints):
        inputs = [rf"$\tau$ {j}" if mechanical else f"$u$ {j}" for j in joints]
    else:
        inputs = [f"$u_{{{i + 1}}}$" for i in range(m)]
    return states, units, inputs, ("N m" if mechanical else "")


def _with_unit(label, unit):
    return f"{label} ({unit})" if unit else label


def _attack_windows(log: RunLog):
    end = log.steps * log.period
    out = []
    for spec in log.scenario.get("attack", []):
        start = float(spec.get("start", 0.0))
        stop = spec.get("stop")
        stop = end if stop is None else min(float(stop), end)
        if start < end:
            out.append((spec["link"], spec["type"], start, stop))
    return out


def _shade(ax, log: RunLog, legend=True):
    seen = set()
    for link, kind, start, stop in _attack_windows(log):
        label = f"{kind} on {link} link" if legend and (link, kind) not in seen else None
        seen.add((link, kind))
        ax.axvspan(start, stop, color=LINK_COLOURS.get(link, "grey"), alpha=0.12, lw=0,
                   label=label)


def _legend(ax, ncol=1):
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, ncol=ncol,
              borderaxespad=0.0)


def _finish(fig, path):
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt
    plt.close(fig)
    return path


def _time_axes(plt, rows, title, log, height=2.4):
    fig, axes = plt.subplots(rows, 1, figsize=(9, 0.6 + height * rows), sharex=True,
                             squeeze=False, layout="constrained")
    axes = axes[:, 0]
    fig.suptitle(f"{title} — {log.scenario['name']} ({log.source})")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(0, max(log.steps * log.period, log.period))
    return fig, axes


def plot_states(plt, log, out):
    names, units, _, _ = _labels(log)
    fig, axes = _time_axes(plt, log.plant.n, "States and reference (cf. paper Fig. 2)", log)
    tampered = log.measured is not None and not np.array_equal(log.measured, log.state)
    for i, ax in enumerate(axes):
        _shade(ax, log, legend=(i == 0))
        ax.plot(log.time, log.state[:, i], color="tab:blue", lw=1.6, label="$x$ (true)")
        ax.plot(log.time, log.reference[:, i], color="black", lw=1.2, ls="--", label="$x_d$ (reference)")
        if tampered:
            ax.plot(log.time, log.measured[:, i], color="tab:orange", lw=1.0, alpha=0.9,
                    label="received by the controller")
        ax.set_ylabel(_with_unit(names[i], units[i]))
        _legend(ax)
    return _finish(fig, out / "states.png")


def plot_errors(plt, log, out):
    names, units, _, _ = _labels(log)
    fig, axes = _time_axes(plt, log.plant.n, r"Tracking errors $\eta = x - x_d$ (cf. paper Fig. 3)", log)
    err = log.state - log.reference
    for i, ax in enumerate(axes):
        _shade(ax, log, legend=(i == 0))
        ax.axhline(0.0, color="black", lw=0.6)
        ax.plot(log.time, err[:, i], color="tab:red", lw=1.4, label=rf"$\eta$: {names[i]}")
        ax.set_ylabel(_with_unit(rf"$\eta$ {names[i]}", units[i]))
        _legend(ax)
    return _finish(fig, out / "errors.png")


def _symlog(ax, peak):
    """Symmetric log y axis, linear within 0.1 % of ``peak``, a few labelled decades."""
    linthresh = peak * 1e-3
    ax.set_yscale("symlog", linthresh=linthresh, linscale=0.6)
    low, high = math.ceil(math.log10(linthresh)) + 1, math.ceil(math.log10(peak))
    decades = list(range(low, high + 1))
    if len(decades) > 3:
        decades = decades[::-1][::2][::-1]
    ticks = [-(10.0 ** d) for d in reversed(decades)] + [0.0] + [10.0 ** d for d in decades]
    limits = ax.get_ylim()
    ax.set_yticks(ticks)
    ax.set_ylim(limits)
    ax.set_yticks([], minor=True)


def plot_weights(plt, log, metrics, name, sub, figure, out):
    W = log.weights[name]
    symbol = f"W_{sub}"
    fig, axes = _time_axes(plt, 2, f"{name.capitalize()} weights ${symbol}$ (cf. paper Fig. {figure})",
                           log, height=3.2)
    colours = plt.get_cmap("tab20" if W.shape[1] > 10 else "tab10")
    settled = metrics.get("weights_converged_at")
    peak = float(np.nanmax(np.abs(W))) if W.size and np.any(np.isfinite(W)) else 0.0
    for row, ax in enumerate(axes):
        _shade(ax, log, legend=(row == 0))
        for j in range(W.shape[1]):
            ax.plot(log.weight_time, W[:, j], lw=1.2, color=colours(j % colours.N),
                    label=f"$W_{{{sub},{j + 1}}}$" if row == 0 else None)
        if settled is not None:
            ax.axvline(settled, color="black", ls=":", lw=1.2,
                       label=f"converged (within 5 % of W(end)) at {settled:.2f} s"
                       if row == 0 else None)
        if row == 1:
            if peak > 0:
                _symlog(ax, peak)
            ax.set_title("the same, symmetric log scale (linear within 0.1 % of the largest |W|)",
                         fontsize=9, loc="left")
        ax.set_ylabel(f"${symbol}$ (dimensionless)")
    _legend(axes[0], ncol=2 if W.shape[1] > 12 else 1)
    return _finish(fig, out / f"{name}_weights.png")


def plot_control(plt, log, out):
    _, _, inputs, unit = _labels(log)
    m = log.plant.m
    fig, axes = _time_axes(plt, m, "Control input", log, height=3.0)
    d = log.diagnostics or {}
    for i, ax in enumerate(axes):
        _shade(ax, log, legend=(i == 0))
        ax.plot(log.time, log.command[:, i], drawstyle="steps-post", color="tab:blue", lw=1.4,
                label="commanded by the controller")
        ax.plot(log.time, log.effort[:, i], drawstyle="steps-post", color="tab:red", lw=1.0,
                ls="--", label="applied by the plant")
        if "feedforward" in d and np.any(d["feedforward"][:, i] != 0):
            ax.plot(log.time, d["feedforward"][:, i], drawstyle="steps-post", color="tab:green",
                    lw=1.0, label="model feedforward $u_{ff}$")
        if "u_hat" in d:
            ax.plot(log.time, d["u_hat"][:, i], drawstyle="steps-post", color="tab:gray", lw=0.9,
                    alpha=0.8, label=r"learned $\hat u$")
        ax.set_ylabel(_with_unit(inputs[i], unit))
        _legend(ax)
    return _finish(fig, out / "control.png")


def plot_attack(plt, log, out):
    links = sorted({spec["link"] for spec in log.scenario.get("attack", [])},
                   key=["sensor", "actuator", "beta"].index)
    if not links:
        return None
    names, units, inputs, unit = _labels(log)
    inj = log.injected
    fig, axes = _time_axes(plt, len(links), "Injected attack per link", log, height=2.8)
    for ax, link in zip(axes, links):
        _shade(ax, log)
        ax.axhline(0.0, color="black", lw=0.6)
        if link == "sensor":
            true = inj["sensor_true"] if inj else log.state
            tampered = inj["sensor_out"] if inj else log.measured
            labels = [_with_unit(n, u) for n, u in zip(names, units)]
            ylabel = _with_unit("received - true state", ", ".join(dict.fromkeys(u for u in units if u)))
        elif link == "actuator":
            true = inj["actuator_true"] if inj else log.command
            tampered = inj["actuator_out"] if inj else log.effort
            labels, ylabel = inputs, _with_unit("applied - commanded", unit)
        else:
            tampered = inj["beta_out"] if inj else log.adversarial_input
            true = np.zeros_like(tampered) if tampered is not None else None
            labels = [f"$v_{{{j + 1}}}$" for j in range(log.plant.p)]
            ylabel = r"adversarial input $v$ of eq. (1)"
        if tampered is None:
            ax.text(0.5, 0.5, "not in the log", transform=ax.transAxes, ha="center")
            continue
        delta = tampered - true
        for j in range(delta.shape[1]):
            ax.plot(log.time, delta[:, j], drawstyle="steps-post", lw=1.3, label=labels[j])
        if inj is not None and "dropped" in inj:
            idx = ["sensor", "actuator", "beta"].index(link)
            counts = inj["dropped"][:, idx]
            new = np.diff(np.concatenate([[0.0], counts])) > 0
            if new.any():
                ax.plot(log.time[new], np.zeros(int(new.sum())), "x", color="black", ms=5,
                        label=f"dropped ({int(counts[-1])} messages)")
        ax.set_ylabel(ylabel)
        ax.set_title(f"{link} link", fontsize=10, loc="left")
        _legend(ax)
    return _finish(fig, out / "attack.png")


def plot_residual(plt, log, out):
    if log.diagnostics is None or "residual" not in log.diagnostics:
        return None
    fig, axes = _time_axes(plt, 1, r"Bellman residual $\varphi$", log, height=3.0)
    ax = axes[0]
    _shade(ax, log)
    r = np.abs(log.diagnostics["residual"][:, 0])
    ax.semilogy(log.time, np.where(r > 0, r, np.nan), color="tab:brown", lw=1.2,
                label=r"$|\varphi|$")
    ax.set_ylabel(r"$|\varphi|$ (cost rate units)")
    _legend(ax)
    return _finish(fig, out / "residual.png")


def plot_detection(plt, log, out):
    """Each detector's statistic against its threshold (SPEC §8), recomputed from the log."""
    monitor = run_monitor(log)
    if monitor is None or not monitor.names:
        return None
    rec = monitor.record
    statistics, thresholds = np.array(rec.statistics, float), np.array(rec.thresholds, float)
    alarms = np.array(rec.alarms, bool)
    time = np.array(rec.steps) * log.period
    fig, axes = _time_axes(plt, len(monitor.names), "Detectors: statistic against threshold",
                           log, height=2.2)
    for i, (ax, detector) in enumerate(zip(axes, monitor.detectors)):
        _shade(ax, log, legend=(i == 0))
        ax.plot(time, statistics[:, i], color="tab:blue", lw=1.1, label="statistic")
        ax.plot(time, np.where(np.isfinite(thresholds[:, i]), thresholds[:, i], np.nan),
                color="black", ls="--", lw=1.0, label="threshold")
        if alarms[:, i].any():
            ax.plot(time[alarms[:, i]], statistics[alarms[:, i], i], "o", color="tab:red", ms=3,
                    label=f"alarm ({int(alarms[:, i].sum())} steps)")
        if detector.kind in ("chi2", "cusum") and np.nanmax(statistics[:, i]) > 0:
            ax.set_yscale("symlog", linthresh=1.0)
        ax.set_ylabel(monitor.names[i])
        _legend(ax)
    return _finish(fig, out / "detection.png")


FIGURES = (
    ("states.png", "States x (true) against the reference x_d, the paper's Fig. 2."),
    ("errors.png", "Tracking errors eta = x - x_d, the paper's Fig. 3."),
    ("actor_weights.png", "Actor weights Wa, the paper's Fig. 4."),
    ("adversary_weights.png", "Adversary weights Wv, the paper's Fig. 5."),
    ("critic_weights.png", "Critic weights Wc, the paper's Fig. 6."),
    ("control.png", "Effort commanded by the controller and applied by the plant, model "
                    "feedforward and the learned part u_hat."),
    ("attack.png", "What the attacker injected on each attacked link (tampered - true); "
                   "crosses mark dropped messages."),
    ("residual.png", "Magnitude of the Bellman residual phi."),
    ("detection.png", "Each detector's statistic against its threshold (SPEC §8; recomputed "
                      "from the states received and the commands sent), alarms marked."),
)


def write_plots(log: RunLog, metrics: dict, directory) -> list[Path]:
    """Draw the figures of the module docstring into ``directory``; returns the files written
    (the PNGs, then index.html)."""
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    with plt.rc_context({"font.size": 10, "axes.titlesize": 11, "figure.titlesize": 12}):
        files = [plot_states(plt, log, out), plot_errors(plt, log, out),
                 plot_weights(plt, log, metrics, "actor", "a", 4, out),
                 plot_weights(plt, log, metrics, "adversary", "v", 5, out),
                 plot_weights(plt, log, metrics, "critic", "c", 6, out),
                 plot_control(plt, log, out), plot_attack(plt, log, out),
                 plot_residual(plt, log, out), plot_detection(plt, log, out)]
    files = [f for f in files if f is not None]
    files.append(write_index(log, metrics, out, [f.name for f in files]))
    return files


def _fmt(value):
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if value is None:
        return "—"
    return str(value)


DETECTION_COLUMNS = ("detected", "first_alarm", "delay", "alarm_steps", "false_alarms")


def write_index(log: RunLog, metrics: dict, out: Path, names) -> Path:
    esc = html.escape
    rows = []
    for key in ("steps", "duration", "rms_error", "rms_error_late", "max_abs_error_late", "cost",
                "weights_converged_at", "finite", "weight_guard_events"):
        if key in metrics:
            rows.append(f"<tr><th>{esc(key)}</th><td>{esc(_fmt(metrics[key]))}</td></tr>")
    for key in ("timing", "recorder", "realtime", "incomplete"):
        if key in metrics:
            rows.append(f"<tr><th>{esc(key)}</th><td><code>{esc(json.dumps(metrics[key]))}"
                        "</code></td></tr>")
    attacks = log.scenario.get("attack", [])
    attack_text = "; ".join(
        f"{a['type']} on the {a['link']} link from {a.get('start', 0.0)} s"
        + (f" to {a['stop']} s" if a.get("stop") is not None else "") for a in attacks) or "none"
    detection = metrics.get("detection") or {}
    detection_rows = "".join(
        f"<tr><th>{esc(name)}</th>" + "".join(f"<td>{esc(_fmt(d[key]))}</td>" for key in
                                              DETECTION_COLUMNS) + "</tr>"
        for name, d in detection.items())
    detection_table = (
        "<h2>Detection (SPEC §8)</h2><table><tr><th>detector</th>"
        + "".join(f"<th>{esc(key)}</th>" for key in DETECTION_COLUMNS) + "</tr>"
        + detection_rows + "</table>") if detection else ""
    captions = dict(FIGURES)
    figures = "\n".join(
        f'<figure><img src="{esc(name)}" alt="{esc(name)}"><figcaption>{esc(captions.get(name, name))}'
        "</figcaption></figure>" for name in names)
    c = log.scenario["controller"]
    text = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>{esc(log.scenario['name'])} — rl_attack_control report</title>
<style>
body {{ font-family: sans-serif; max-width: 1100px; margin: 1em auto; padding: 0 1em; }}
table {{ border-collapse: collapse; }} th, td {{ border: 1px solid #ccc; padding: 3px 8px;
text-align: left; vertical-align: top; }} img {{ max-width: 100%; }}
figure {{ margin: 1.5em 0; }} figcaption {{ color: #444; }}
</style></head><body>
<h1>Run report: {esc(log.scenario['name'])}</h1>
<p>Log <code>{esc(log.path.name)}</code> (source: {esc(log.source)}, {log.steps} steps of
{log.period} s). Controller: law {esc(str(c['law']))}, error {esc(str(c['error']))}, feedforward
{esc(str(c['feedforward']))}. Attacks: {esc(attack_text)} (shaded on the time plots).</p>
<h2>Metrics (SPEC §4)</h2>
<table>{''.join(rows)}</table>
{detection_table}
<h2>Figures</h2>
{figures}
</body></html>
"""
    path = out / "index.html"
    path.write_text(text, encoding="utf-8")
    return path


# ---------------------------------------------------------------------------- the verb

def cmd_report(args) -> int:
    """SPEC §4 ``report``: metrics (and figures) of a log; exit 0, 1 when not finite, 2 for
    bad input (raised as ValueError/OSError, which the command line turns into exit 2)."""
    import sys

    from .common import corrupted_text, emit_metrics, same_file, say_wrote

    metrics_path = getattr(args, "metrics", None)
    if same_file(metrics_path, args.mcap):
        raise ValueError(f"--metrics {metrics_path} is the log being read: it would overwrite it")
    log = load_run(args.mcap, trust=getattr(args, "trust_log", False))
    metrics = metrics_from_run(log)
    incomplete = metrics.get("incomplete")
    if incomplete:
        # the metrics are those of the logged steps (rms_error_late: the second half of them):
        # say so where a person sees it, not only in a key of the JSON
        print(f"rl-attack-control: warning: {args.mcap} holds {incomplete['steps_logged']} of the "
              f"{incomplete['steps_expected']} steps of its scenario (incomplete log); the metrics "
              "are those of the logged steps", file=sys.stderr)
    if log.corrupted:
        print(f"rl-attack-control: warning: {corrupted_text(args.mcap, log.corrupted)}; the "
              "metrics are those of what could be read", file=sys.stderr)
    recorder = metrics.get("recorder")
    if recorder is not None and not recorder["complete"]:
        lost = recorder["lost"]
        detail = (": it lost " + ", ".join(f"{t} {c}" for t, c in lost.items()) if lost else
                  ": its nodes did not all report they were done (stopped early?)")
        print(f"rl-attack-control: warning: the recorder did not get everything the nodes sent"
              f"{detail}; the metrics are those of what was logged", file=sys.stderr)
    emit_metrics(metrics, metrics_path)
    if getattr(args, "plots", None):
        files = write_plots(log, metrics, args.plots)
        say_wrote(f"{len(files)} files to {args.plots} (open {Path(args.plots) / 'index.html'})",
                  metrics_path)
    return 0 if metrics["finite"] else 1
