"""
Core numbers <-> ROS messages, shared by the nodes and by ``simulate --out``.

Everything here is exact: float64 values are copied into the messages' float64 fields
unchanged (CDR carries IEEE doubles bit for bit), and time is the integer step index
``k = wire.step_of(stamp_ns, T)`` with ``stamp_ns = sec * 10**9 + nanosec`` computed in integers,
never a float rebuilt from seconds.

Message layouts (topic names: :mod:`rl_attack_control.protocol.wire`):

``sensor_msgs/JointState`` (``/joint_states``, ``/attacker/joint_states``,
``/controller/reference``)
    ``header.stamp`` = k T, ``name`` = the joints, ``position``/``velocity`` =
    :func:`wire.state_to_joints` of the state (x = [q; qd] when n = 2 * joints, else position = x
    and velocity empty). ``effort`` is empty, or one value per joint when given: the plant puts
    there the effort it held over the period that *ended* at step k (zeros at k = 0), only when
    the plant has one input per joint (m == joints). Parsing selects the joints by name (any
    order; joints it does not drive are ignored, as a robot's joint_state_broadcaster sends
    every joint; a missing or repeated name is refused), and ignores ``effort`` values
    (ros2_control's joint_state_broadcaster reports NaN for joints without an effort
    interface).

``std_msgs/Float64MultiArray`` effort (``/effort_controller/commands``, ``/controller/commands``)
and adversarial input (``/plant/adversarial_input``)
    ``data`` = the plain values, in joint order, as ros2_control's JointGroupEffortController
    expects (it reads ``data`` only). The node suite tags each message with its step in the one
    layout dimension: ``layout.dim = [MultiArrayDimension(label='step:<k>', size=len(data),
    stride=len(data))]``. An untagged message (empty layout, as ``ros2 topic pub`` or another
    controller sends) is accepted as the command of the step the receiver is waiting for.

Sectioned ``Float64MultiArray`` (weights, diagnostics, injected, and the nodes' ``~/rejected``,
``~/sent_counts``, ``/plant/timing``)
    see :mod:`wire`: ``layout.dim`` lists the sections (label, size, stride = size), ``data``
    their concatenation, the first section is ``step``.

Parse functions raise :class:`Rejected` with a ``reason`` (one of :data:`REASONS`) and the
``field`` at fault, so a node can count and report what it refused without crashing.
"""
from __future__ import annotations

from builtin_interfaces.msg import Time
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from . import cdr, wire

NS = 10 ** 9
STEP_TAG = 'step:'

#: why a message was refused (the keys of every node's ``~/rejected``)
REASONS = ('empty', 'malformed', 'wrong_size', 'non_finite', 'joint_names',
           'stale', 'duplicate', 'future', 'unexpected')


class Rejected(ValueError):
    """A message that must not be used; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason, field, detail):
        assert reason in REASONS, reason
        self.reason, self.field, self.detail = reason, field, detail
        super().__init__(f'{reason}: {field}: {detail}')


# ---------------------------------------------------------------------------- time

def time_msg(stamp_ns: int) -> Time:
    stamp_ns = int(stamp_ns)
    return Time(sec=stamp_ns // NS, nanosec=stamp_ns % NS)


def stamp_ns(stamp) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * NS + int(stamp.nanosec)


def step_stamp(step: int, period: float) -> Time:
    return time_msg(wire.stamp_of(step, period))


def step_from_stamp(stamp, period: float) -> int:
    return wire.step_of(stamp_ns(stamp), period)


def clock(step: int, period: float) -> Clock:
    return Clock(clock=step_stamp(step, period))


def clock_cdr(step: int, period: float) -> bytes:
    """:func:`clock` as CDR bytes (:mod:`.cdr`), what the plant publishes."""
    return cdr.encode_clock(divmod(wire.stamp_of(step, period), NS))


def parse_clock(msg: Clock, period: float) -> int:
    return step_from_stamp(msg.clock, period)


# ---------------------------------------------------------------------------- arrays

def _floats(values):
    return [float(v) for v in np.asarray(values, dtype=float).reshape(-1)]


def sectioned_array(sections) -> Float64MultiArray:
    """``[(label, values), ...]`` -> sectioned Float64MultiArray (see module docstring)."""
    labels, sizes, data = wire.pack_sections(sections)
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=str(label), size=int(size), stride=int(size))
                      for label, size in zip(labels, sizes)]
    msg.layout.data_offset = 0
    msg.data = _floats(data)
    return msg


def sectioned_cdr(sections) -> bytes:
    """:func:`sectioned_array` as CDR bytes (:mod:`.cdr`)."""
    labels, sizes, data = wire.pack_sections(sections)
    return cdr.encode_float64_multi_array(
        data, [(str(label), int(size), int(size)) for label, size in zip(labels, sizes)])


def parse_sectioned(msg: Float64MultiArray, expected=None, *, finite=True) -> dict:
    """
    Sectioned Float64MultiArray -> ``{label: np.ndarray}`` (insertion order kept).

    ``expected``: the labels that must be present, in this order (extra trailing ones allowed).
    """
    try:
        dims = list(msg.layout.dim)
        data = np.asarray(msg.data, dtype=float)
    except (AttributeError, TypeError, ValueError):
        # another type on a topic the suite reads (a robot's own latched /safety Bool): the
        # recorder subscribes to whatever type the graph offers there
        raise Rejected('malformed', 'type', f'not a Float64MultiArray: {type(msg).__name__}') \
            from None
    if not dims and data.size == 0:
        raise Rejected('empty', 'layout.dim', 'no sections and no data')
    if not dims:
        raise Rejected('malformed', 'layout.dim',
                       'a sectioned array needs its sections in layout.dim')
    labels = [d.label for d in dims]
    sizes = [int(d.size) for d in dims]
    if sum(sizes) != data.size:
        raise Rejected('wrong_size', 'data',
                       f'sections add up to {sum(sizes)} values, data has {data.size}')
    if expected is not None and tuple(labels[:len(expected)]) != tuple(expected):
        raise Rejected('malformed', 'layout.dim',
                       f'expected sections {list(expected)}, got {labels}')
    if finite and not np.all(np.isfinite(data)):
        # walk the sections by position: a label given twice would hide the first in a dict
        ends = np.cumsum(sizes)
        bad = next(lab for lab, end, size in zip(labels, ends, sizes)
                   if not np.all(np.isfinite(data[end - size:end])))
        raise Rejected('non_finite', f'data[{bad}]', 'contains NaN or inf')
    return wire.unpack_sections(labels, sizes, data)


def section_step(sections: dict) -> int:
    step = sections.get('step')
    if step is None or step.size != 1 or not float(step[0]).is_integer():
        raise Rejected('malformed', 'data[step]', 'the first section must be one integer step')
    return int(step[0])


def effort_array(values, step=None) -> Float64MultiArray:
    """Plain Float64MultiArray (data = values); tagged with ``step`` when given."""
    msg = Float64MultiArray()
    msg.data = _floats(values)
    if step is not None:
        n = len(msg.data)
        msg.layout.dim = [MultiArrayDimension(label=f'{STEP_TAG}{int(step)}', size=n, stride=n)]
    return msg


def effort_cdr(values, step=None) -> bytes:
    """:func:`effort_array` as CDR bytes (:mod:`.cdr`)."""
    data = np.asarray(values, dtype=float).reshape(-1)
    dims = () if step is None else [(f'{STEP_TAG}{int(step)}', data.size, data.size)]
    return cdr.encode_float64_multi_array(data, dims)


def parse_effort(msg: Float64MultiArray, size: int, field='data'):
    """-> ``(step or None, values)``; checks emptiness, length, finiteness and the tag."""
    data = np.asarray(msg.data, dtype=float)
    if data.size == 0:
        raise Rejected('empty', field, 'no values')
    if data.size != size:
        raise Rejected('wrong_size', field, f'expected {size} value(s), got {data.size}')
    if not np.all(np.isfinite(data)):
        raise Rejected('non_finite', field, f'contains NaN or inf: {data.tolist()}')
    if msg.layout.data_offset != 0:
        raise Rejected('malformed', 'layout.data_offset',
                       f'must be 0, got {msg.layout.data_offset}')
    step = None
    dims = list(msg.layout.dim)
    if dims:
        label = dims[0].label
        if len(dims) != 1 or not label.startswith(STEP_TAG):
            raise Rejected('malformed', 'layout.dim',
                           f"expected no layout or one dimension labelled '{STEP_TAG}<k>', got "
                           f'{[d.label for d in dims]}')
        try:
            step = int(label[len(STEP_TAG):])
        except ValueError:
            raise Rejected('malformed', 'layout.dim[0].label', f'bad step tag {label!r}') from None
        if step < 0:
            raise Rejected('malformed', 'layout.dim[0].label', f'negative step {step}')
    return step, data


# ---------------------------------------------------------------------------- joint states

def joint_state(joints, x, step: int, period: float, effort=None) -> JointState:
    position, velocity = wire.state_to_joints(x, joints)
    msg = JointState()
    msg.header.stamp = step_stamp(step, period)
    msg.name = list(joints)
    msg.position = _floats(position)
    msg.velocity = _floats(velocity)
    msg.effort = [] if effort is None else _floats(effort)
    return msg


def joint_state_cdr(joints, x, step: int, period: float, effort=None) -> bytes:
    """:func:`joint_state` as CDR bytes (:mod:`.cdr`), what the plant and attacker publish."""
    position, velocity = wire.state_to_joints(x, joints)
    return cdr.encode_joint_state(divmod(wire.stamp_of(step, period), NS), joints, position,
                                  velocity, () if effort is None else effort)


def parse_joint_state(msg: JointState, joints, n: int, period: float, origin_ns: int = 0):
    """
    -> ``(step, x, effort or None)`` with x in the order of ``joints``.

    ``n`` is the plant's state size: velocities are required when n == 2 * len(joints).
    ``origin_ns``: the stamp of step 0 (SPEC §6: realtime counts from the first state taken;
    lockstep and the suite's own plant stamp step k at k T, origin 0).
    """
    names = list(msg.name)
    pos = np.asarray(msg.position, dtype=float)
    vel = np.asarray(msg.velocity, dtype=float)
    if not names and pos.size == 0 and vel.size == 0:
        raise Rejected('empty', 'name', 'no joints, no positions')
    in_order = names == list(joints)       # the suite's own messages: no search, no reindexing
    if not in_order:
        if len(set(names)) != len(names):
            raise Rejected('joint_names', 'name', f'repeated joint names {names}')
        missing = [j for j in joints if j not in names]
        if missing:
            raise Rejected('joint_names', 'name', f'missing {missing} (expected {list(joints)}, '
                           f'got {names})')
    count = len(names)
    if pos.size != count:
        raise Rejected('wrong_size', 'position', f'expected {count} value(s), got {pos.size}')
    need_velocity = n == 2 * len(joints)
    if need_velocity and vel.size != count:
        raise Rejected('wrong_size', 'velocity', f'expected {count} value(s), got {vel.size}')
    if not need_velocity and vel.size not in (0, count):
        raise Rejected('wrong_size', 'velocity', f'expected 0 or {count} value(s), got {vel.size}')
    if len(msg.effort) not in (0, count):
        raise Rejected('wrong_size', 'effort',
                       f'expected 0 or {count} value(s), got {len(msg.effort)}')
    order = None if in_order else [names.index(j) for j in joints]
    if order is not None:
        pos = pos[order]
    if not np.isfinite(pos).all():
        raise Rejected('non_finite', 'position', f'contains NaN or inf: {pos.tolist()}')
    if need_velocity:
        if order is not None:
            vel = vel[order]
        if not np.isfinite(vel).all():
            raise Rejected('non_finite', 'velocity', f'contains NaN or inf: {vel.tolist()}')
        x = wire.joints_to_state(pos, vel, joints)
    else:
        x = pos.copy()         # never a view of the message's buffer
    if x.size != n:
        raise Rejected('wrong_size', 'position', f'state has {x.size} values, the plant {n}')
    stamp = msg.header.stamp
    if stamp.nanosec >= NS:
        raise Rejected('malformed', 'header.stamp.nanosec', f'{stamp.nanosec} >= 1e9')
    effort = None
    if len(msg.effort):
        effort = np.asarray(msg.effort, dtype=float)
        effort = effort if order is None else effort[order]
    if origin_ns:
        return wire.step_of(stamp_ns(stamp) - origin_ns, period), x, effort
    return step_from_stamp(stamp, period), x, effort


# ---------------------------------------------------------------------------- controller

def diagnostics_sections(control_step, effort=None, convergence=None) -> list:
    """
    Sections of ``/controller/diagnostics`` for one :class:`~.core.controller.ControlStep`.

    Sections (wire.DIAGNOSTICS_SECTIONS): step, residual, u_hat, v_hat, feedforward, probing,
    error, state_error, effort (what the controller commands; ``control_step.effort`` unless
    given), guard_events (cumulative), saturated (0/1); then, when ``convergence`` (the values
    of :meth:`~.core.live_convergence.ConvergenceMonitor.update`) is given,
    wire.CONVERGENCE_SECTIONS. :func:`sectioned_array` makes the message, :func:`sectioned_cdr`
    its bytes.
    """
    c = control_step
    values = {
        'step': c.step, 'residual': c.residual, 'u_hat': c.u_hat, 'v_hat': c.v_hat,
        'feedforward': c.feedforward, 'probing': c.probing, 'error': c.error,
        'state_error': c.state_error, 'effort': c.effort if effort is None else effort,
        'guard_events': c.guard_events, 'saturated': 1.0 if c.saturated else 0.0,
    }
    sections = [(name, values[name]) for name in wire.DIAGNOSTICS_SECTIONS]
    if convergence is not None:
        sections += [(name, convergence[name]) for name in wire.CONVERGENCE_SECTIONS]
    return sections


def diagnostics(control_step, effort=None, convergence=None) -> Float64MultiArray:
    """``/controller/diagnostics`` (:func:`diagnostics_sections`) as a message."""
    return sectioned_array(diagnostics_sections(control_step, effort, convergence))


def parse_diagnostics(msg) -> dict:
    return parse_sectioned(msg, wire.DIAGNOSTICS_SECTIONS)


def weights_sections(step, critic, actor, adversary, guard_events=None) -> list:
    """
    Return the sections of ``/controller/weights`` for step k.

    ``/controller/weights``: sections step, critic, actor, adversary (the weights used at
    step k, before its update; the controller's last message, step N, has the final weights).

    ``guard_events`` (the last message only): a trailing section with the weight guard's
    interventions after the last update (SPEC §1.3, §4 ``weight_guard_events``). The
    diagnostics of step k count those before step k's update, so without it a log cannot tell
    whether the guard acted in the update of step N - 1; a trailing section leaves
    :func:`parse_weights` (and older readers) unchanged.
    """
    sections = [('step', step), ('critic', critic), ('actor', actor), ('adversary', adversary)]
    if guard_events is not None:
        sections.append(('guard_events', guard_events))
    return sections


def weights(step, critic, actor, adversary, guard_events=None) -> Float64MultiArray:
    """``/controller/weights`` (:func:`weights_sections`) as a message."""
    return sectioned_array(weights_sections(step, critic, actor, adversary, guard_events))


def parse_weights(msg) -> dict:
    return parse_sectioned(msg, ('step', 'critic', 'actor', 'adversary'))


# ---------------------------------------------------------------------------- attacker

def injected_sections(step, sensor_true, sensor_out, actuator_true, actuator_out, beta_out,
                      dropped) -> list:
    """
    Sections of ``/attacker/injected`` (evaluation only): what the attacker did at step k.

    ``dropped``: cumulative DoS drops per link, ``[sensor, actuator, beta]`` (AttackChain.dropped
    after step k), so one message per step says both how many and whether this step dropped.
    """
    values = {'step': step, 'sensor_true': sensor_true, 'sensor_out': sensor_out,
              'actuator_true': actuator_true, 'actuator_out': actuator_out,
              'beta_out': beta_out, 'dropped': dropped}
    return [(name, values[name]) for name in wire.INJECTED_SECTIONS]


def injected(*args) -> Float64MultiArray:
    """``/attacker/injected`` (:func:`injected_sections`) as a message."""
    return sectioned_array(injected_sections(*args))


def injected_from_chains(step, chains, sensor_true, sensor_out, actuator_true, actuator_out,
                         beta_out) -> list:
    """:func:`injected_sections` with the drop counts read from the attack ``chains``."""
    dropped = [chains[link].dropped for link in ('sensor', 'actuator', 'beta')]
    return injected_sections(step, sensor_true, sensor_out, actuator_true, actuator_out,
                             beta_out, dropped)


def parse_injected(msg) -> dict:
    return parse_sectioned(msg, wire.INJECTED_SECTIONS)


# ---------------------------------------------------------------------------- node bookkeeping

def counters(step, counts: dict) -> Float64MultiArray:
    """``~/rejected`` and ``~/sent_counts``: sections ``step`` then one 1-value section per key."""
    return sectioned_array([('step', step)] + [(str(k), float(v)) for k, v in counts.items()])


def parse_counters(msg) -> tuple[int, dict]:
    """
    Return ``(step, {name: value})`` of a counters message.

    ``(step, {name: value})`` of a counters message (``~/sent_counts``, ``~/rejected``,
    ``~/safety``, the recorder's progress); every value finite.
    """
    sections = parse_sectioned(msg, ('step',))
    step = section_step(sections)
    return step, {k: float(v[0]) for k, v in sections.items() if k != 'step' and v.size == 1}
