"""
A run log read as steps: the alignment of its messages to steps 0..N, from the log alone.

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

A log with fewer steps than its scenario gets an ``incomplete`` entry.

Which message of a step is used, and what a broken log gives: :mod:`.log_messages`; the steps
used, lockstep and realtime: :mod:`.alignment`; the scenario record: :mod:`.log_scenario`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path

from mcap.exceptions import McapError
import numpy as np

from .alignment import _align_lockstep, _align_realtime, _stack
from .log_messages import _read_steps, REQUIRED, SECTIONED, STEPPED, TIMING, TOPIC_TYPES
from .log_scenario import python_parts, scenario_from_metadata, TRUST_OPTION
from .robot_log import realtime_origin_ns
from ..core.scenario import build_plant
from ..io.mcap.reader import McapRunReader, read_tolerantly
from ..protocol import wire

__all__ = ['is_realtime', 'load_run', 'python_parts', 'REQUIRED', 'RunLog',
           'scenario_from_metadata', 'SECTIONED', 'STEPPED', 'TIMING', 'TOPIC_TYPES',
           'TRUST_OPTION']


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
