"""
``rl-attack-control simulate --out RUN.mcap``: the in-process loop, logged like ``run``.

:func:`simulate_to_mcap` runs :func:`rl_attack_control.core.simulation.simulate` with an
observer that writes, at every step, the messages the node suite publishes for that step, built
with :mod:`rl_attack_control.protocol.messages` and serialized with
:func:`rl_attack_control.protocol.serialization.serialize` (the CDR bytes rclpy sends), so that a
simulated log and a lockstep ``run`` log of the same scenario carry the same topics, types and
message bytes, and ``report`` reads both alike. Per step k (log time = publish time = k T), in
the order the nodes publish them::

    /clock                          plant       Clock(k T)
    /joint_states                   plant       true x[k]; effort = the effort held over the
                                                period that ended at k (zeros at k = 0), when
                                                the plant has one input per joint
    /attacker/joint_states          attacker    tampered x[k] (same stamp and effort)   [attacks]
    /controller/diagnostics         controller  residual, u_hat, v_hat, ... of step k, and
                                                the live convergence sections
    /controller/weights             controller  the weights used at step k
    /controller/reference           controller  x_d(k T)
    /controller/commands            controller  its effort (tag step:<k>)               [attacks]
      (/effort_controller/commands without attacks: the controller talks to the plant)
    /effort_controller/commands     attacker    tampered effort the plant applies        [attacks]
    /plant/adversarial_input        attacker    v of eq. (1)                             [attacks]
    /attacker/injected              attacker    what it did, cumulative DoS drops        [attacks]
    /controller/detection           controller  statistics, thresholds, alarms          [detection]

and after the last step N: ``/clock`` and ``/joint_states`` of step N (the plant's final state),
``/attacker/joint_states`` of step N (forwarded untouched) with attacks, and
``/controller/weights`` of step N (the final weights).

Differences from a ``run`` log, by design:

- the node-health topics (``/<node>/rejected``, ``/<node>/sent_counts``, ``/plant/timing``)
  are omitted: nothing is rejected or lost in one process, and wall-clock timing means nothing;
  there is no ``recorder`` metadata record either;
- publish time equals log time (the simulated stamp), where ``run`` records the DDS source
  timestamp (wall clock);
- channel QoS metadata is the QoS the nodes offer on their data topics
  (:data:`rl_attack_control.protocol.qos.CONTROL_QOS`: reliable, volatile, keep_last 1000, as
  :func:`~rl_attack_control.io.mcap.qos_yaml.qos_profile_yaml` writes it), where ``run`` records
  what DDS reports for the remote publishers (history ``unknown``, depth 0);
- if the state becomes non-finite (``simulate`` stops), the non-finite state is not written (the
  plant node would not publish it either) but the final weights still are, so ``report``
  recomputes the same metrics as ``simulate``.

Bytes: every message is built by the byte builders of :mod:`rl_attack_control.protocol.messages`
(``*_cdr``, on :mod:`rl_attack_control.protocol.cdr`), the ones the nodes publish, so the logged
bytes equal a ``run``'s bytes and the same scenario always gives the same file contents. They equal
:func:`~..protocol.serialization.canonical_cdr` of the message objects: rclpy's
``serialize_message`` (what :func:`~rl_attack_control.protocol.serialization.serialize` returns)
leaves the CDR alignment padding uninitialised (heap garbage);
:func:`~rl_attack_control.protocol.serialization.canonical_cdr` zeroes it
(``test/unit/test_cdr.py``).

The DoS drop counts of ``/attacker/injected`` are those of ``simulate``'s own attack chains,
which it hands to the observer after each step (:func:`..core.simulation.dropped_counts`).

Metadata records (the names the recorder node uses for ``run``): ``rl_attack_control``
(``version``, ``source: simulate``, ``mode``, ``time_source: sim``, plus the writer's own),
``scenario`` (``name``, ``yaml``: the resolved scenario, ``yaml.safe_dump(..., sort_keys=False)``)
and ``run`` (``command: simulate``, ``command_line`` as a JSON list).
"""
from __future__ import annotations

import json

import numpy as np
import yaml

from .mcap.qos_yaml import qos_profile_yaml
from .mcap.writer import McapRunWriter
from .. import __version__
from ..core.detection import detection_sections
from ..core.live_convergence import ConvergenceMonitor
from ..core.safety import saturate
from ..core.scenario import build
from ..core.simulation import simulate
from ..protocol import messages, wire
from ..protocol.qos import CONTROL_QOS


def data_topic_qos_yaml() -> str:
    """``offered_qos_profiles`` of the nodes' data topics (their CONTROL_QOS)."""
    reliability = CONTROL_QOS.reliability.name.lower()
    durability = CONTROL_QOS.durability.name.lower()
    history = CONTROL_QOS.history.name.lower()
    return qos_profile_yaml(reliability=reliability, durability=durability,
                            depth=int(CONTROL_QOS.depth), history=history)


def simulation_metadata(scenario: dict, command_line=None) -> dict:
    """MCAP metadata records of a simulated log (see the module docstring)."""
    run = {'command': 'simulate'}
    if command_line is not None:
        run['command_line'] = json.dumps([str(a) for a in command_line])
    return {
        'rl_attack_control': {'version': __version__, 'source': 'simulate',
                              # simulate steps in lockstep whatever timing.mode says (that
                              # is run's choice): report reads the log as the lockstep run it is
                              'mode': 'lockstep', 'time_source': 'sim'},
        'scenario': {'name': str(scenario['name']),
                     'yaml': yaml.safe_dump(scenario, sort_keys=False)},
        'run': run,
    }


class _Log:
    """Writes serialized messages, registering each topic (with the nodes' QoS) on first use."""

    def __init__(self, writer: McapRunWriter):
        self.writer = writer
        self.qos = data_topic_qos_yaml()

    def put(self, topic, data: bytes, stamp_ns):
        """
        Write ``data`` to ``topic`` at ``stamp_ns``.

        ``data``: the message's CDR bytes, from the byte builders the nodes publish with.
        """
        if not self.writer.has_topic(topic):
            self.writer.add_topic(topic, wire.TOPIC_TYPES[topic], self.qos)
        self.writer.write(topic, data, stamp_ns, stamp_ns)


def simulate_to_mcap(scenario: dict, path, command_line=None, progress=None) -> dict:
    """
    Run ``scenario`` in-process and write its MCAP log to ``path``.

    Run ``scenario`` (resolved, as :func:`load_scenario` returns it) in-process and write the
    MCAP log of the module docstring to ``path``. Returns ``simulate``'s SPEC §4 metrics.
    ``progress(steps_done)`` as :func:`~..core.simulation.simulate` calls it.

    Node-health topics (``~/rejected``, ``~/sent_counts``, ``/plant/timing``) are not written.
    """
    period = float(scenario['timing']['period'])
    joints = list(scenario['plant']['joints'])
    attacked = bool(scenario['attack'])
    command_topic = wire.CONTROLLER_COMMANDS if attacked else wire.COMMANDS
    comp = build(scenario)
    plant = comp.plant
    convergence = ConvergenceMonitor.for_run(scenario, comp)
    # the plant reports in JointState.effort the effort it held over the period that ended at
    # step k (zeros at k = 0), when it has one input per joint
    reports_effort = plant.m == len(joints)
    effort_limit = scenario['controller'].get('effort_limit') or None
    held = {'effort': np.zeros(plant.m) if reports_effort else None}

    with McapRunWriter(path, metadata=simulation_metadata(scenario, command_line)) as writer:
        log = _Log(writer)

        def observer(k, x, measured, out, effort, v, dropped):
            stamp = wire.stamp_of(k, period)
            log.put(wire.CLOCK, messages.clock_cdr(k, period), stamp)
            log.put(wire.JOINT_STATES,
                    messages.joint_state_cdr(joints, x, k, period, held['effort']), stamp)
            if attacked:
                log.put(wire.TAMPERED_JOINT_STATES,
                        messages.joint_state_cdr(joints, measured, k, period, held['effort']),
                        stamp)
            live, _ = convergence.update(out, measured)    # the node logs the warnings
            log.put(wire.DIAGNOSTICS, messages.sectioned_cdr(
                messages.diagnostics_sections(out, convergence=live)), stamp)
            log.put(wire.WEIGHTS, messages.sectioned_cdr(
                messages.weights_sections(k, out.critic, out.actor, out.adversary)), stamp)
            log.put(wire.REFERENCE, messages.joint_state_cdr(joints, out.reference, k, period),
                    stamp)
            log.put(command_topic, messages.effort_cdr(out.effort, k), stamp)
            if attacked:
                log.put(wire.COMMANDS, messages.effort_cdr(effort, k), stamp)
                log.put(wire.ADVERSARIAL_INPUT, messages.effort_cdr(v, k), stamp)
                log.put(wire.INJECTED, messages.sectioned_cdr(messages.injected_sections(
                    k, x, measured, out.effort, effort, v, dropped)), stamp)
            if reports_effort:
                # the plant node reports the effort it applied: clipped to the torque limit
                held['effort'] = saturate(effort, effort_limit)[0]

        metrics, trace, comp = simulate(scenario, observer, progress=progress, components=comp)

        steps_done = len(trace.time)
        final_step = steps_done
        stamp = wire.stamp_of(final_step, period)
        reason = metrics.get('incomplete', {}).get('reason')
        if reason is not None:
            # the diverged state is not logged (the plant node never publishes one): the log
            # says where the loop stopped, so that report's metrics say finite false as these do
            writer.add_metadata('stop', {'step': str(steps_done), 'state_non_finite': 'true',
                                         'reason': reason})
        monitor = getattr(comp.controller, 'monitor', None)
        if monitor is not None:
            # the controller's ~/detection of each step (published after its command)
            for row, k in enumerate(monitor.record.steps[:steps_done]):
                log.put(wire.DETECTION, messages.sectioned_cdr(detection_sections(monitor, row)),
                        wire.stamp_of(k, period))
        # the plant's reading of its state after the last step (simulate's PlantSimulator)
        final = np.asarray(trace.final, dtype=float)
        if np.all(np.isfinite(final)):
            log.put(wire.CLOCK, messages.clock_cdr(final_step, period), stamp)
            final_msg = messages.joint_state_cdr(joints, final, final_step, period, held['effort'])
            log.put(wire.JOINT_STATES, final_msg, stamp)
            if attacked:
                log.put(wire.TAMPERED_JOINT_STATES, final_msg, stamp)
        log.put(wire.WEIGHTS, messages.sectioned_cdr(messages.weights_sections(
            final_step, trace.critic[-1], trace.actor[-1], trace.adversary[-1],
            guard_events=comp.controller.guard.events)), stamp)
    return metrics
