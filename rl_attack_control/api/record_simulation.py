"""``rl-attack-control simulate --out RUN.mcap``: the in-process loop, logged like ``run``.

:func:`simulate_to_mcap` runs :func:`rl_attack_control.core.simulation.simulate` with an
observer that writes, at every step, the messages the node suite publishes for that step, built
with :mod:`rl_attack_control.messages` and serialized with
:func:`rl_attack_control.io.mcap_log.serialize` (the CDR bytes rclpy sends), so that a
simulated log and a lockstep ``run`` log of the same scenario carry the same topics, types and
message bytes, and ``report`` reads both alike. Per step k (log time = publish time = k T), in
the order the nodes publish them::

    /clock                          plant       Clock(k T)
    /joint_states                   plant       true x[k]; effort = the effort held over the
                                                period that ended at k (zeros at k = 0), when
                                                the plant has one input per joint
    /attacker/joint_states          attacker    tampered x[k] (same stamp and effort)   [attacks]
    /controller/diagnostics         controller  residual, u_hat, v_hat, ... of step k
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
  (:data:`rl_attack_control.nodes.common.CONTROL_QOS`: reliable, volatile, keep_last 1000, as
  :func:`~rl_attack_control.io.mcap_log.qos_profile_yaml` writes it), where ``run`` records what
  DDS reports for the remote publishers (history ``unknown``, depth 0);
- if the state becomes non-finite (``simulate`` stops), the non-finite state is not written (the
  plant node would not publish it either) but the final weights still are, so ``report``
  recomputes the same metrics as ``simulate``.

Bytes: every message is built by the byte builders of :mod:`rl_attack_control.messages`
(``*_cdr``, on :mod:`rl_attack_control.io.cdr`), the ones the nodes publish, so the logged bytes
equal a ``run``'s bytes and the same scenario always gives the same file contents. They equal
:func:`canonical_cdr` of the message objects: rclpy's ``serialize_message`` (what
:func:`~rl_attack_control.io.mcap_log.serialize` returns) leaves the CDR alignment padding
uninitialised (heap garbage); :func:`canonical_cdr` zeroes it (``test/test_cdr.py``).

The DoS drop counts of ``/attacker/injected`` are read from a second set of attack chains built
from the same scenario and seed and fed the same signals as ``simulate``'s (the observer does
not see ``simulate``'s own chains); their outputs are checked against what ``simulate`` applied,
bit for bit.

Metadata records (the names the recorder node uses for ``run``): ``rl_attack_control``
(``version``, ``source: simulate``, ``mode``, ``time_source: sim``, plus the writer's own),
``scenario`` (``name``, ``yaml``: the resolved scenario, ``yaml.safe_dump(..., sort_keys=False)``)
and ``run`` (``command: simulate``, ``command_line`` as a JSON list).
"""
from __future__ import annotations

import json

import numpy as np
import yaml

from .. import __version__, messages
from ..core import wire
from ..core.attacks import build_attacks
from ..core.detection import detection_sections
from ..core.safety import saturate
from ..core.scenario import build_plant
from ..core.simulation import simulate
from ..io.mcap_log import McapRunWriter, qos_profile_yaml, serialize

JOINT_STATE = "sensor_msgs/msg/JointState"
F64 = "std_msgs/msg/Float64MultiArray"
CLOCK = "rosgraph_msgs/msg/Clock"

TOPIC_TYPES = {
    wire.CLOCK: CLOCK, wire.JOINT_STATES: JOINT_STATE, wire.TAMPERED_JOINT_STATES: JOINT_STATE,
    wire.DIAGNOSTICS: F64, wire.WEIGHTS: F64, wire.REFERENCE: JOINT_STATE,
    wire.CONTROLLER_COMMANDS: F64, wire.COMMANDS: F64, wire.ADVERSARIAL_INPUT: F64,
    wire.INJECTED: F64, wire.DETECTION: F64,
}


def data_topic_qos_yaml() -> str:
    """``offered_qos_profiles`` of the nodes' data topics (their CONTROL_QOS)."""
    from ..nodes.common import CONTROL_QOS
    reliability = CONTROL_QOS.reliability.name.lower()
    durability = CONTROL_QOS.durability.name.lower()
    history = CONTROL_QOS.history.name.lower()
    return qos_profile_yaml(reliability=reliability, durability=durability,
                            depth=int(CONTROL_QOS.depth), history=history)


def simulation_metadata(scenario: dict, command_line=None) -> dict:
    """MCAP metadata records of a simulated log (see the module docstring)."""
    run = {"command": "simulate"}
    if command_line is not None:
        run["command_line"] = json.dumps([str(a) for a in command_line])
    return {
        "rl_attack_control": {"version": __version__, "source": "simulate",
                              # simulate steps in lockstep whatever timing.mode says (that
                              # is run's choice): report reads the log as the lockstep run it is
                              "mode": "lockstep", "time_source": "sim"},
        "scenario": {"name": str(scenario["name"]),
                     "yaml": yaml.safe_dump(scenario, sort_keys=False)},
        "run": run,
    }


_PRIMITIVE_SIZES = {
    "boolean": 1, "octet": 1, "char": 1, "uint8": 1, "int8": 1,
    "int16": 2, "uint16": 2, "wchar": 2,
    "int32": 4, "uint32": 4, "float": 4,
    "int64": 8, "uint64": 8, "double": 8,
}


def zero_cdr_padding(data: bytes, msg_class) -> bytes:
    """``data`` (plain little/big-endian CDR of a ``msg_class`` message, with its 4-byte
    encapsulation header) in the form the DDS path gives it: every alignment padding byte zero,
    the message ended at its last field, padded with zeros to a multiple of 4 bytes (rclpy's
    serializer may append 4 more). The values are untouched; the result decodes alike."""
    from rosidl_parser.definition import (AbstractNestedType, AbstractString, AbstractWString,
                                          Array, BasicType, NamespacedType)

    from ..io.mcap_log import get_message_class

    buf = bytearray(data)
    if len(buf) < 4 or buf[0] != 0 or buf[1] not in (0, 1):
        raise ValueError(f"not plain CDR (encapsulation {bytes(buf[:4]).hex()})")
    little = buf[1] == 1
    pos = 4                      # alignment is relative to the end of the encapsulation header

    def align(size):
        nonlocal pos
        pad = (-(pos - 4)) % size
        buf[pos:pos + pad] = bytes(pad)
        pos += pad

    def uint32():
        nonlocal pos
        align(4)
        value = int.from_bytes(buf[pos:pos + 4], "little" if little else "big")
        pos += 4
        return value

    def element(t):
        nonlocal pos
        if isinstance(t, BasicType):
            size = _PRIMITIVE_SIZES.get(t.typename)
            if size is None:
                raise ValueError(f"unsupported CDR primitive {t.typename!r}")
            align(size)
            pos += size
        elif isinstance(t, AbstractWString):
            raise ValueError("wstring fields are not supported")
        elif isinstance(t, AbstractString):
            length = uint32()        # includes the terminating NUL
            pos += length
        elif isinstance(t, Array):
            for _ in range(t.size):
                element(t.value_type)
        elif isinstance(t, AbstractNestedType):       # bounded or unbounded sequence
            for _ in range(uint32()):
                element(t.value_type)
        elif isinstance(t, NamespacedType):
            message(get_message_class("/".join([*t.namespaces, t.name])))
        else:
            raise ValueError(f"unsupported field type {t!r}")

    def message(cls):
        for t in cls.SLOT_TYPES:
            element(t)

    message(msg_class)
    if pos > len(buf):
        raise ValueError(f"CDR data ends at byte {len(buf)}, the message needs {pos}")
    end = pos + (-pos) % 4
    return bytes(buf[:pos]) + bytes(end - pos)


def canonical_cdr(msg) -> bytes:
    """CDR bytes of ``msg`` as the nodes send them: :func:`serialize`, padding zeroed."""
    return zero_cdr_padding(serialize(msg), type(msg))


class _Log:
    """Writes serialized messages, registering each topic (with the nodes' QoS) on first use."""

    def __init__(self, writer: McapRunWriter):
        self.writer = writer
        self.qos = data_topic_qos_yaml()

    def put(self, topic, data: bytes, stamp_ns):
        """``data``: the message's CDR bytes, from the byte builders the nodes publish with."""
        if not self.writer.has_topic(topic):
            self.writer.add_topic(topic, TOPIC_TYPES[topic], self.qos)
        self.writer.write(topic, data, stamp_ns, stamp_ns)


class _AttackerReplica:
    """The attacker's chains, rebuilt from the scenario and fed what ``simulate`` fed its own
    (same order of calls as :func:`core.simulation.run_step`), for the cumulative drop counts."""

    def __init__(self, scenario, period):
        self.chains = build_attacks(scenario["attack"], period, scenario["seed"])

    def step(self, k, x, measured, u, effort, v, v_hat, p):
        sensor, actuator, beta = self.chains["sensor"], self.chains["actuator"], self.chains["beta"]
        m_out = sensor.apply(k, x) if sensor.attacks else x
        e_out, v_out = u, np.zeros(p)
        if actuator.attacks or beta.attacks:
            context = {"v_hat": v_hat}
            e_out = actuator.apply(k, u, context)
            v_out = beta.apply(k, v_out, context)
        for name, mine, theirs in (("sensor", m_out, measured), ("actuator", e_out, effort),
                                   ("beta", v_out, v)):
            if not np.array_equal(np.asarray(mine), np.asarray(theirs), equal_nan=True):
                raise RuntimeError(f"attack replica diverged from simulate on the {name} link at "
                                   f"step {k}: {np.asarray(mine).tolist()} != "
                                   f"{np.asarray(theirs).tolist()}")
        return [self.chains[link].dropped for link in ("sensor", "actuator", "beta")]


def simulate_to_mcap(scenario: dict, path, command_line=None) -> dict:
    """Run ``scenario`` (resolved, as :func:`load_scenario` returns it) in-process and write the
    MCAP log of the module docstring to ``path``. Returns ``simulate``'s SPEC §4 metrics.

    Node-health topics (``~/rejected``, ``~/sent_counts``, ``/plant/timing``) are not written.
    """
    period = float(scenario["timing"]["period"])
    joints = list(scenario["plant"]["joints"])
    attacked = bool(scenario["attack"])
    command_topic = wire.CONTROLLER_COMMANDS if attacked else wire.COMMANDS
    replica = _AttackerReplica(scenario, period) if attacked else None
    plant = build_plant(scenario["plant"])
    # the plant reports in JointState.effort the effort it held over the period that ended at
    # step k (zeros at k = 0), when it has one input per joint
    reports_effort = plant.m == len(joints)
    effort_limit = scenario["controller"].get("effort_limit") or None
    held = {"effort": np.zeros(plant.m) if reports_effort else None}

    with McapRunWriter(path, metadata=simulation_metadata(scenario, command_line)) as writer:
        log = _Log(writer)

        def observer(k, x, measured, out, effort, v):
            stamp = wire.stamp_of(k, period)
            log.put(wire.CLOCK, messages.clock_cdr(k, period), stamp)
            log.put(wire.JOINT_STATES,
                    messages.joint_state_cdr(joints, x, k, period, held["effort"]), stamp)
            if attacked:
                log.put(wire.TAMPERED_JOINT_STATES,
                        messages.joint_state_cdr(joints, measured, k, period, held["effort"]), stamp)
            log.put(wire.DIAGNOSTICS, messages.sectioned_cdr(messages.diagnostics_sections(out)), stamp)
            log.put(wire.WEIGHTS, messages.sectioned_cdr(
                messages.weights_sections(k, out.critic, out.actor, out.adversary)), stamp)
            log.put(wire.REFERENCE, messages.joint_state_cdr(joints, out.reference, k, period), stamp)
            log.put(command_topic, messages.effort_cdr(out.effort, k), stamp)
            if attacked:
                p = np.asarray(v).size
                dropped = replica.step(k, x, measured, out.effort, effort, v, out.v_hat, p)
                log.put(wire.COMMANDS, messages.effort_cdr(effort, k), stamp)
                log.put(wire.ADVERSARIAL_INPUT, messages.effort_cdr(v, k), stamp)
                log.put(wire.INJECTED, messages.sectioned_cdr(messages.injected_sections(
                    k, x, measured, out.effort, effort, v, dropped)), stamp)
            if reports_effort:
                # the plant node reports the effort it applied: clipped to the torque limit
                held["effort"] = saturate(effort, effort_limit)[0]

        metrics, trace, comp = simulate(scenario, observer)

        steps_done = len(trace.time)
        final_step = steps_done
        stamp = wire.stamp_of(final_step, period)
        reason = metrics.get("incomplete", {}).get("reason")
        if reason is not None:
            # the diverged state is not logged (the plant node never publishes one): the log
            # says where the loop stopped, so that report's metrics say finite false as these do
            writer.add_metadata("stop", {"step": str(steps_done), "state_non_finite": "true",
                                         "reason": reason})
        monitor = getattr(comp.controller, "monitor", None)
        if monitor is not None:
            # the controller's ~/detection of each step (published after its command)
            for row, k in enumerate(monitor.record.steps[:steps_done]):
                log.put(wire.DETECTION, messages.sectioned_cdr(detection_sections(monitor, row)),
                        wire.stamp_of(k, period))
        # the plant's reading of its state after the last step (simulate's PlantSimulator)
        final = np.asarray(trace.final, dtype=float)
        if np.all(np.isfinite(final)):
            log.put(wire.CLOCK, messages.clock_cdr(final_step, period), stamp)
            final_msg = messages.joint_state_cdr(joints, final, final_step, period, held["effort"])
            log.put(wire.JOINT_STATES, final_msg, stamp)
            if attacked:
                log.put(wire.TAMPERED_JOINT_STATES, final_msg, stamp)
        log.put(wire.WEIGHTS, messages.sectioned_cdr(messages.weights_sections(
            final_step, trace.critic[-1], trace.actor[-1], trace.adversary[-1],
            guard_events=comp.controller.guard.events)), stamp)
    return metrics
