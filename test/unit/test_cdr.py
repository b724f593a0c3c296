"""
rl_attack_control.protocol.cdr: plain CDR of JointState, Float64MultiArray and Clock without rclpy.

The contract (the module's docstring): the encoders give rclpy's ``serialize_message`` with its
padding zeroed (``canonical_cdr``); the decoders read little- and big-endian plain CDR, whatever
its padding bytes and trailing bytes, into read-only views the parsers of
:mod:`rl_attack_control.protocol.messages` treat exactly as the message objects; anything else is a
:class:`cdr.CdrError` naming the field, never another exception or a huge allocation.

Besides rclpy, the bytes are checked against :func:`reference_cdr`, a second CDR writer written
here from the CDR rules alone, which also writes big endian and non-zero padding.
"""
import math
import struct
import tracemalloc

from builtin_interfaces.msg import Time
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rl_attack_control.protocol import cdr
from rl_attack_control.protocol import messages
from rl_attack_control.protocol.serialization import canonical_cdr
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

SETTINGS = settings(deadline=None, max_examples=250,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
LE, BE = b'\x00\x01\x00\x00', b'\x00\x00\x00\x00'
UINT32_MAX = 2 ** 32 - 1


# ---------------------------------------------------------------------------- the three kinds

def kind(msg):
    """'clock', 'array' or 'joint_state', for a message object or a view alike."""
    if hasattr(msg, 'clock'):
        return 'clock'
    return 'array' if hasattr(msg, 'layout') else 'joint_state'


DECODE = {'clock': cdr.decode_clock, 'array': cdr.decode_float64_multi_array,
          'joint_state': cdr.decode_joint_state}
MSG_TYPE = {'clock': Clock, 'array': Float64MultiArray, 'joint_state': JointState}


def encode(msg):
    """Cdr.encode_* of a message object or a view."""
    if kind(msg) == 'clock':
        return cdr.encode_clock((msg.clock.sec, msg.clock.nanosec))
    if kind(msg) == 'array':
        return cdr.encode_float64_multi_array(
            msg.data, [(d.label, d.size, d.stride) for d in msg.layout.dim],
            msg.layout.data_offset)
    stamp = msg.header.stamp
    return cdr.encode_joint_state((stamp.sec, stamp.nanosec), msg.name, msg.position,
                                  msg.velocity, msg.effort, msg.header.frame_id)


def float_arrays(msg):
    if kind(msg) == 'clock':
        return []
    return [msg.data] if kind(msg) == 'array' else [msg.position, msg.velocity, msg.effort]


def strings(msg):
    if kind(msg) == 'clock':
        return []
    if kind(msg) == 'array':
        return [d.label for d in msg.layout.dim]
    return [msg.header.frame_id, *msg.name]


def bits(values):
    return np.asarray(values, dtype='<f8').tobytes()     # NaNs compare by their bits


def fields(msg):
    """Every value of a message object or a view, comparable with ==."""
    if kind(msg) == 'clock':
        return msg.clock.sec, msg.clock.nanosec
    if kind(msg) == 'array':
        return ([(d.label, d.size, d.stride) for d in msg.layout.dim], msg.layout.data_offset,
                bits(msg.data))
    stamp = msg.header.stamp
    return (stamp.sec, stamp.nanosec, msg.header.frame_id, list(msg.name),
            *[bits(a) for a in float_arrays(msg)])


def assert_view(view, msg):
    """``view`` (a decoder's result) has the values of ``msg``, its arrays float64 vectors."""
    assert fields(view) == fields(msg)
    for values in float_arrays(view):
        assert isinstance(values, np.ndarray) and values.dtype == np.float64 and values.ndim == 1


def reference_cdr(msg, little=True, pad=0):
    """
    Return the plain CDR of ``msg`` by the rules alone.

    Plain CDR of ``msg`` by the rules alone: each primitive aligned to its size (counted from
    the end of the 4-byte header), a sequence's elements aligned only when there are any,
    padding bytes = ``pad``, the whole padded to a multiple of 4.
    """
    order = '<' if little else '>'
    out = bytearray(LE if little else BE)

    def align(size):
        out.extend(bytes([pad]) * (-(len(out) - 4) % size))

    def put(fmt, value):
        align(struct.calcsize(fmt))
        out.extend(struct.pack(order + fmt, value))

    def string(text):
        raw = text.encode('utf-8')
        put('I', len(raw) + 1)
        out.extend(raw + b'\x00')

    def doubles(values):
        arr = np.asarray(values, dtype=order + 'f8')
        put('I', arr.size)
        if arr.size:
            align(8)
            out.extend(arr.tobytes())

    if kind(msg) == 'clock':
        put('i', msg.clock.sec)
        put('I', msg.clock.nanosec)
    elif kind(msg) == 'array':
        put('I', len(msg.layout.dim))
        for d in msg.layout.dim:
            string(d.label)
            put('I', d.size)
            put('I', d.stride)
        put('I', msg.layout.data_offset)
        doubles(msg.data)
    else:
        put('i', msg.header.stamp.sec)
        put('I', msg.header.stamp.nanosec)
        string(msg.header.frame_id)
        put('I', len(msg.name))
        for name in msg.name:
            string(name)
        for values in float_arrays(msg):
            doubles(values)
    align(4)
    return bytes(out)


# ---------------------------------------------------------------------------- strategies

def float_of_bits(b):
    return struct.unpack('<d', b.to_bytes(8, 'little'))[0]


#: any float64: hypothesis' floats (NaN, inf, -0.0, subnormals) and every bit pattern
#: (NaN payloads)
ANY_FLOAT = st.one_of(st.floats(), st.integers(0, 2 ** 64 - 1).map(float_of_bits),
                      st.sampled_from([-0.0, 5e-324, -2.2250738585072e-308, math.nan, -math.inf]))
#: text with non-ASCII and empty strings; no NUL: rclpy cuts a string at its first NUL, the
#: encoder does not (see test_embedded_nul_is_encoded_as_rclpy_does)
TEXT = st.text(st.characters(codec='utf-8', exclude_characters='\x00'), max_size=10)
UINT32 = st.integers(0, UINT32_MAX)
TIMES = st.builds(Time, sec=st.integers(-2 ** 31, 2 ** 31 - 1), nanosec=UINT32)


def float_lists(max_size):
    return st.lists(ANY_FLOAT, max_size=max_size)


@st.composite
def joint_states(draw, names=st.lists(TEXT, max_size=5), values=float_lists(6), times=TIMES):
    msg = JointState()
    msg.header.stamp = draw(times)
    msg.header.frame_id = draw(TEXT)
    msg.name = draw(names)
    msg.position, msg.velocity, msg.effort = draw(values), draw(values), draw(values)
    return msg


@st.composite
def float64_arrays(draw, labels=TEXT, sizes=UINT32, offsets=UINT32, values=float_lists(40),
                   max_dims=6):
    msg = Float64MultiArray()
    msg.layout.dim = draw(st.lists(st.builds(MultiArrayDimension, label=labels, size=sizes,
                                             stride=sizes), max_size=max_dims))
    msg.layout.data_offset = draw(offsets)
    msg.data = draw(values)
    return msg


CLOCKS = st.builds(Clock, clock=TIMES)
MESSAGES = st.one_of(joint_states(), float64_arrays(), CLOCKS)


# ---------------------------------------------------------------------------- 1, 2: equal to rclpy

def check_against_rclpy(msg):
    """Ours and rclpy's bytes are one, and each side reads the other's."""
    ours = encode(msg)
    assert ours == canonical_cdr(msg)
    assert ours == reference_cdr(msg)
    decode = DECODE[kind(msg)]
    assert_view(decode(serialize_message(msg)), msg)   # rclpy's padding and trailing bytes
    assert_view(decode(ours), msg)
    assert fields(deserialize_message(ours, type(msg))) == fields(msg)


@SETTINGS
@given(joint_states())
def test_joint_state_bytes_are_rclpys_and_decode_to_the_message(msg):
    check_against_rclpy(msg)


@SETTINGS
@given(float64_arrays())
def test_float64_multi_array_bytes_are_rclpys_and_decode_to_the_message(msg):
    check_against_rclpy(msg)


@SETTINGS
@given(CLOCKS)
def test_clock_bytes_are_rclpys_and_decode_to_the_message(msg):
    check_against_rclpy(msg)


@SETTINGS
@given(MESSAGES, st.sampled_from([0, 0xA5, 0xFF]))
def test_big_endian_and_any_padding_decode_to_the_same_values(msg, pad):
    for little in (True, False):
        assert_view(DECODE[kind(msg)](reference_cdr(msg, little, pad) + b'\xee' * 5), msg)


def test_a_big_endian_joint_state_written_out_by_hand():
    data = bytes.fromhex(
        '00000000' '00000007' '0000002a'              # header (BE), stamp 7 s 42 ns
        '00000002' '78000000'                         # frame_id 'x' + padding
        '00000003' '00000002' '61000000' '00000003' 'c3a90000'   # name ['a', 'é', 'abcd']
        '00000005' '61626364' '00000000'
        '00000001' '00000000' '3ff8000000000000'      # position [1.5] after 4 padding bytes
        '00000000'                                    # velocity []
        '00000002' 'c000000000000000' '7ff8000000000001')        # effort [-2.0, NaN payload 1]
    view = cdr.decode_joint_state(data)
    expected = JointState(name=['a', 'é', 'abcd'], position=[1.5], velocity=[],
                          effort=[-2.0, float_of_bits(0x7FF8000000000001)])
    expected.header.stamp, expected.header.frame_id = Time(sec=7, nanosec=42), 'x'
    assert_view(view, expected)
    assert data == reference_cdr(expected, little=False)


# ---------------------------------------------------------------------------- messages.* builders

PERIODS = st.sampled_from([0.1, 0.01, 0.001, 1 / 3, 0.05, 2.0])
STEPS = st.integers(0, 10 ** 7)
JOINT_LISTS = st.lists(TEXT, min_size=1, max_size=5)


@SETTINGS
@given(JOINT_LISTS, st.data(), STEPS, PERIODS)
def test_joint_state_cdr_is_canonical_cdr_of_joint_state(joints, data, step, period):
    size = data.draw(st.sampled_from([len(joints), 2 * len(joints)]))
    x = data.draw(st.lists(ANY_FLOAT, min_size=size, max_size=size))
    effort = data.draw(st.none() | st.lists(ANY_FLOAT, min_size=len(joints), max_size=len(joints)))
    assert messages.joint_state_cdr(joints, x, step, period, effort) == \
        canonical_cdr(messages.joint_state(joints, x, step, period, effort))


@SETTINGS
@given(float_lists(8), st.none() | STEPS)
def test_effort_cdr_is_canonical_cdr_of_effort_array(values, step):
    assert messages.effort_cdr(values, step) == canonical_cdr(messages.effort_array(values, step))


@SETTINGS
@given(st.lists(st.tuples(TEXT, ANY_FLOAT | float_lists(5)), max_size=6))
def test_sectioned_cdr_is_canonical_cdr_of_sectioned_array(sections):
    assert messages.sectioned_cdr(sections) == canonical_cdr(messages.sectioned_array(sections))


@SETTINGS
@given(STEPS, PERIODS)
def test_clock_cdr_is_canonical_cdr_of_clock(step, period):
    assert messages.clock_cdr(step, period) == canonical_cdr(messages.clock(step, period))


# ---------------------------------------------------------------------------- the layout cache

def array_msg(dims, data=(), offset=0):
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                      for label, size, stride in dims]
    msg.layout.data_offset = offset
    msg.data = [float(v) for v in data]
    return msg


def test_many_layouts_decode_right_every_time():
    """
    Check that more layouts than the cache keeps decode right every time.

    More layouts than the cache keeps (64 lengths, 64 per length), each decoded again and
    again from our bytes, rclpy's (other padding) and big endian, with other data each time.
    """
    layouts = ([[('x' * n, n, 2 * n)] for n in range(90)]                 # 90 layout lengths
               + [[(f'{i:04d}', i, i), ('é', 1, 1)] for i in range(90)]   # 90 of one length
               + [[], [('step:3', 1, 1)], [('', 0, 0)] * 3])
    for rnd in range(3):
        for i, dims in enumerate(layouts):
            msg = array_msg(dims, [i, -rnd, math.nan][:rnd + i % 2], offset=(i + rnd) % 3)
            for data in (encode(msg), serialize_message(msg), reference_cdr(msg, little=False)):
                assert_view(cdr.decode_float64_multi_array(data), msg)


def test_cached_little_endian_layout_is_not_used_for_big_endian_bytes():
    """The same layout bytes after a big-endian header are another layout (or none)."""
    le = array_msg([], [1.5], offset=0x01020304)
    be = array_msg([], [-2.5, 3.0], offset=0x04030201)
    layout_le, layout_be = encode(le)[4:12], reference_cdr(be, little=False)[4:12]
    assert layout_le == layout_be                     # the premise of this test
    for _ in range(2):                                # the second time the layout is cached
        assert_view(cdr.decode_float64_multi_array(encode(le)), le)
        assert_view(cdr.decode_float64_multi_array(reference_cdr(be, little=False)), be)
    one_dim = encode(array_msg([('a', 1, 1)], [1.0]))
    cdr.decode_float64_multi_array(one_dim)
    with pytest.raises(cdr.CdrError) as info:        # dim count 1 read big endian: 2**24
        cdr.decode_float64_multi_array(BE + one_dim[4:])
    assert info.value.field == 'layout.dim'


def views():
    stamp = Time(sec=3, nanosec=4)
    return [cdr.decode_float64_multi_array(encode(array_msg([('step:3', 2, 2)], [1.0, 2.0]))),
            cdr.decode_joint_state(encode(JointState(name=['a'], position=[1.0], velocity=[]))),
            cdr.decode_clock(encode(Clock(clock=stamp)))]


def attribute_owners(view):
    """(object, attribute) of every attribute of a view, nested ones too."""
    found = []
    for name, value in vars(view).items():
        found.append((view, name))
        for item in value if isinstance(value, list) else [value]:
            if hasattr(item, '__dict__'):            # a nested view, not a str or an array
                found.extend(attribute_owners(item))
    return found


def test_views_are_read_only():
    for view in views():
        before = fields(view)
        for owner, name in attribute_owners(view) + [(view, 'extra')]:
            with pytest.raises(AttributeError):
                setattr(owner, name, 0)
        assert fields(view) == before


def test_changing_a_views_list_or_array_does_not_change_the_next_decode():
    first, *_ = views()
    first.layout.dim.clear()
    try:
        first.data[:] = 0.0
    except ValueError:                                 # read-only arrays are fine as well
        pass
    again, *_ = views()
    assert fields(again) == ([('step:3', 2, 2)], 0, bits([1.0, 2.0]))


def test_attributes_of_a_view_cannot_be_deleted():
    # the DimensionViews of a cached layout are shared by every later message of that layout
    view, *_ = views()
    with pytest.raises(AttributeError):
        del view.layout.dim[0].label
    again, *_ = views()
    assert again.layout.dim[0].label == 'step:3'


# ---------------------------------------------------------------------------- 3: malformed input

def decode_or_refuse(decode, data):
    """
    Return ``decode(data)``, or None when it raises CdrError naming a field.

    ``decode(data)``, or None when it raises CdrError naming a field; any other exception
    fails the test. A decoded buffer holds no more values than it has bytes for, re-encodes and
    decodes again to the same values, and (strings without NUL) rclpy reads those bytes alike.
    """
    try:
        view = decode(data)
    except cdr.CdrError as exc:
        assert isinstance(exc.field, str) and exc.field, exc
        return None
    assert sum(a.size for a in float_arrays(view)) * 8 <= len(data)
    again = encode(view)
    assert fields(decode(again)) == fields(view)
    if not any('\x00' in s for s in strings(view)):
        assert fields(deserialize_message(again, MSG_TYPE[kind(view)])) == fields(view)
    return view


@settings(SETTINGS, max_examples=80)
@given(MESSAGES)
def test_every_truncation_is_refused_and_complete_prefixes_decode(msg):
    canonical, serialized = canonical_cdr(msg), serialize_message(msg)
    for decode in DECODE.values():                      # any decoder: no other exception
        for n in range(len(serialized) + 1):
            decode_or_refuse(decode, serialized[:n])
    decode = DECODE[kind(msg)]
    for n in range(len(canonical)):
        with pytest.raises(cdr.CdrError):
            decode(canonical[:n])
    for n in range(len(canonical), len(serialized) + 1):
        assert_view(decode(serialized[:n]), msg)


@st.composite
def damaged(draw):
    """Build a valid encoding (ours, rclpy's or big endian) with bytes or words overwritten."""
    msg = draw(MESSAGES)
    data = bytearray(draw(st.sampled_from([encode, serialize_message,
                                           lambda m: reference_cdr(m, little=False)]))(msg))
    for _ in range(draw(st.integers(1, 3))):
        at = draw(st.integers(0, len(data) - 1))
        if draw(st.booleans()):
            data[at] = draw(st.integers(0, 255))
        else:
            at -= at % 4
            word = draw(st.sampled_from([0, 1, 2, 7, 2 ** 31, UINT32_MAX, len(data)]))
            data[at:at + 4] = word.to_bytes(4, draw(st.sampled_from(['little', 'big'])))
    return bytes(data[:draw(st.integers(0, len(data)))] if draw(st.booleans()) else data)


BUFFERS = st.one_of(st.binary(max_size=120),
                    st.builds(lambda h, b: h + b, st.sampled_from([LE, BE]),
                              st.binary(max_size=120)),
                    damaged())


@settings(SETTINGS, max_examples=1000)
@given(BUFFERS)
def test_any_bytes_decode_consistently_or_raise_cdr_error(data):
    for decode in DECODE.values():
        decode_or_refuse(decode, data)


def u32(*values):
    return struct.pack(f'<{len(values)}I', *values)


STAMP = struct.pack('<iI', 1, 2)
FRAME_A = u32(2) + b'a\x00\x00\x00'                    # frame_id 'a' and padding
NO_NAMES = FRAME_A + u32(0)
BODY = {'joint_state': NO_NAMES + u32(0, 0, 0), 'array': u32(0, 0, 0), 'clock': STAMP}
HEADERS = [b'', b'\x00', b'\x00\x01\x00', b'\x00\x02\x00\x00', b'\x00\x03\x00\x00',
           b'\x00\x06\x00\x00', b'\x00\x0a\x00\x00', b'\x01\x00\x00\x00', b'\x01\x01\x00\x00']
CRAFTED = [   # (kind, bytes, field)
    *[(k, header + (BODY[k] if len(header) == 4 else b''), 'encapsulation')
      for k in DECODE for header in HEADERS],
    ('joint_state', LE + b'\xff\xff\xff\xff', 'header.stamp'),
    ('joint_state', LE + STAMP + u32(UINT32_MAX) + b'abc\x00', 'header.frame_id'),
    ('joint_state', LE + STAMP + u32(3) + b'abc' + u32(0, 0, 0, 0), 'header.frame_id'),  # no NUL
    ('joint_state', LE + STAMP + u32(3) + b'\xff\xfe\x00\x00' + u32(0, 0, 0, 0),
     'header.frame_id'),
    ('joint_state', LE + STAMP + FRAME_A + u32(UINT32_MAX) + bytes(16), 'name'),
    ('joint_state', LE + STAMP + FRAME_A + u32(1, 3) + b'\xc3\x28\x00\x00' + u32(0, 0, 0),
     'name[0]'),
    ('joint_state', LE + STAMP + FRAME_A + u32(2, 2) + b'a\x00\x00\x00' + u32(2) + b'bc',
     'name[1]'),
    ('joint_state', LE + STAMP + NO_NAMES + u32(UINT32_MAX) + bytes(16), 'position'),
    ('joint_state', LE + STAMP + NO_NAMES + u32(0, 2 ** 28, 0), 'velocity'),
    ('joint_state', LE + STAMP + NO_NAMES + u32(0, 0, 1) + bytes(4), 'effort'),
    ('joint_state', LE + STAMP + NO_NAMES + u32(0, 0), 'effort'),
    ('array', LE + b'\xff\xff\xff\xff', 'layout.dim'),
    ('array', LE + u32(2 ** 30) + bytes(64), 'layout.dim'),
    ('array', LE + u32(1, 2) + b'ab\x00\x00' + u32(1, 1, 0, 0), 'layout.dim[0].label'),  # no NUL
    ('array', LE + u32(1, 2) + b'\xc0\x00\x00\x00' + u32(1, 1, 0, 0), 'layout.dim[0].label'),
    ('array', LE + u32(1, UINT32_MAX) + bytes(12), 'layout.dim[0].label'),
    ('array', LE + u32(2, 1, 0, 1, 1, 5) + b'abcdef', 'layout.dim[1].label'),
    ('array', LE + u32(1, 1, 0, 1), 'layout.dim[0].stride'),
    ('array', LE + u32(1, 5) + b'abcd' + bytes(4), 'layout.dim[0].size'),
    ('array', LE + u32(0), 'layout.data_offset'),
    ('array', LE + u32(0, 0, UINT32_MAX) + bytes(16), 'data'),
    ('array', LE + u32(0, 0, 2) + bytes(12), 'data'),
    ('array', LE + u32(0, 0), 'data'),
    ('clock', LE + u32(1), 'clock'),
]


@pytest.mark.parametrize('which, data, field', CRAFTED,
                         ids=[f'{k}-{i}-{f}' for i, (k, _, f) in enumerate(CRAFTED)])
def test_crafted_malformed_bytes_raise_cdr_error_naming_the_field(which, data, field):
    tracemalloc.start()
    try:
        with pytest.raises(cdr.CdrError) as info:
            DECODE[which](data)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert info.value.field == field, info.value
    assert peak < 2 ** 20, f'{peak} bytes allocated decoding {len(data)}'


# ---------------------------------------------------------------------------- 4: the parsers

def normalized(value):
    """Return a parser's result comparable with == (arrays by dtype, shape and bits)."""
    if isinstance(value, np.ndarray):
        return value.dtype.str, value.shape, value.tobytes()
    if isinstance(value, dict):
        return [(k, normalized(v)) for k, v in value.items()]
    if isinstance(value, (tuple, list)):
        return [normalized(v) for v in value]
    return value


def outcome(parse, msg):
    try:
        return 'ok', normalized(parse(msg))
    except messages.Rejected as exc:
        return exc.reason, exc.field, exc.detail


def assert_parsers_agree(parse, msg):
    """``parse`` says the same of ``msg`` and of its decoded views; returns what it says."""
    expected = outcome(parse, msg)
    decode = DECODE[kind(msg)]
    for data in (serialize_message(msg), canonical_cdr(msg), reference_cdr(msg, little=False)):
        assert outcome(parse, decode(data)) == expected
    return expected


def js(names=('a', 'b'), position=(1.0, 2.0), velocity=(3.0, 4.0), effort=(), step=7,
       nanosec=None):
    msg = JointState(name=list(names), position=list(position), velocity=list(velocity),
                     effort=list(effort))
    msg.header.stamp = messages.step_stamp(step, 0.1)
    if nanosec is not None:
        msg.header.stamp.nanosec = nanosec
    return msg


def f64(values, *labels, offset=0):
    """Float64MultiArray with one dimension (label, len(values), len(values)) per label."""
    n = len(values)
    return array_msg([(label, n, n) for label in labels], values, offset)


JOINTS = ['a', 'b']
PARSE = {     # parser name -> parse(msg)
    'joint_state': lambda m: messages.parse_joint_state(m, JOINTS, 4, 0.1),
    'joint_state_n2': lambda m: messages.parse_joint_state(m, JOINTS, 2, 0.1),
    'effort': lambda m: messages.parse_effort(m, 2),
    'sectioned': lambda m: messages.parse_sectioned(m, ('step', 'critic')),
    'sectioned_any': lambda m: messages.parse_sectioned(m, finite=False),
    'counters': messages.parse_counters,
    'clock': lambda m: messages.parse_clock(m, 0.1),
}
PARSERS_OF = {'joint_state': ['joint_state', 'joint_state_n2'], 'clock': ['clock'],
              'array': ['effort', 'sectioned', 'sectioned_any', 'counters']}
PARSER_CASES = [   # (parser, message, what it says: 'ok' or the reason)
    ('joint_state', js(effort=(5.0, 6.0)), 'ok'),
    ('joint_state', js(), 'ok'),
    ('joint_state', js(names=['b', 'a'], effort=(5.0, math.nan)), 'ok'),        # reordered
    ('joint_state_n2', js(velocity=()), 'ok'),
    ('joint_state_n2', js(names=['b', 'a'], velocity=(3.0, 4.0)), 'ok'),
    ('joint_state', js(names=['a', 'c']), 'joint_names'),
    ('joint_state', js(names=['a'], position=[1.0], velocity=[1.0]), 'joint_names'),
    ('joint_state', js(names=['a', 'a']), 'joint_names'),
    ('joint_state', js(names=['a', 'b', 'a'], position=[1.0] * 3, velocity=[1.0] * 3),
     'joint_names'),
    ('joint_state', js(names=[]), 'joint_names'),
    ('joint_state', js(position=(1.0, math.nan)), 'non_finite'),
    ('joint_state', js(names=['b', 'a'], velocity=(-math.inf, 0.0)), 'non_finite'),
    ('joint_state', js(position=[1.0]), 'wrong_size'),
    ('joint_state', js(velocity=()), 'wrong_size'),
    ('joint_state_n2', js(velocity=[1.0]), 'wrong_size'),
    ('joint_state', js(effort=[1.0, 2.0, 3.0]), 'wrong_size'),
    ('joint_state', JointState(), 'empty'),
    ('joint_state', js(nanosec=10 ** 9), 'malformed'),
    ('joint_state', js(nanosec=UINT32_MAX), 'malformed'),
    ('effort', f64([1.0, 2.0], 'step:4'), 'ok'),
    ('effort', f64([1.0, -0.0]), 'ok'),
    ('effort', f64([]), 'empty'),
    ('effort', f64([1.0], 'step:4'), 'wrong_size'),
    ('effort', f64([1.0, math.nan], 'step:4'), 'non_finite'),
    ('effort', f64([1.0, 2.0], 'step:4', offset=1), 'malformed'),
    ('effort', f64([1.0, 2.0], 'stp:4'), 'malformed'),
    ('effort', f64([1.0, 2.0], 'step:four'), 'malformed'),
    ('effort', f64([1.0, 2.0], 'step:-1'), 'malformed'),
    ('effort', f64([1.0, 2.0], 'step:4', 'step:4'), 'malformed'),
    ('sectioned', messages.sectioned_array([('step', 3), ('critic', [1.0, 2.0])]), 'ok'),
    ('sectioned', messages.sectioned_array([('step', 3), ('critic', [1.0]), ('x', [])]), 'ok'),
    ('sectioned', Float64MultiArray(), 'empty'),
    ('sectioned', f64([1.0]), 'malformed'),
    ('sectioned', messages.sectioned_array([('step', 3), ('actor', [1.0])]), 'malformed'),
    ('sectioned', array_msg([('step', 1, 1), ('critic', 2, 2)], [3.0, 1.0]), 'wrong_size'),
    ('sectioned', messages.sectioned_array([('step', 3), ('critic', [1.0, math.inf])]),
     'non_finite'),
    ('sectioned_any', messages.sectioned_array([('step', 3), ('critic', [math.nan])]), 'ok'),
    ('counters', messages.counters(5, {'stale': 2.0, 'empty': 0.0}), 'ok'),
    ('counters', messages.sectioned_array([('step', 5), ('pair', [1.0, 2.0])]), 'ok'),
    ('counters', messages.sectioned_array([('step', 1.5)]), 'malformed'),
    ('counters', messages.sectioned_array([('stale', 1.0)]), 'malformed'),
    ('clock', messages.clock(12, 0.1), 'ok'),
    ('clock', Clock(clock=Time(sec=-3, nanosec=UINT32_MAX)), 'ok'),
]


@pytest.mark.parametrize('parser, msg, says', PARSER_CASES,
                         ids=[f'{p}-{i}-{s}' for i, (p, _, s) in enumerate(PARSER_CASES)])
def test_parsers_say_the_same_of_views_and_messages(parser, msg, says):
    assert assert_parsers_agree(PARSE[parser], msg)[0] == says


SMALL_FLOATS = st.lists(st.sampled_from([0.5, -1.0, 3.0, math.nan, math.inf]), max_size=4)


@SETTINGS
@given(st.one_of(
    joint_states(st.lists(st.sampled_from(['a', 'b', 'c', '']), max_size=3), SMALL_FLOATS,
                 st.builds(Time, sec=st.integers(-5, 5),
                           nanosec=st.sampled_from([0, 10 ** 8, 10 ** 9 - 1, 10 ** 9]))),
    float64_arrays(st.sampled_from(['step', 'step:3', 'step:-1', 'step:x', 'critic', '']),
                   st.integers(0, 3), st.sampled_from([0, 1]), SMALL_FLOATS, max_dims=3),
    CLOCKS))
def test_parsers_say_the_same_of_random_views_and_messages(msg):
    for name in PARSERS_OF[kind(msg)]:
        assert_parsers_agree(PARSE[name], msg)


# ---------------------------------------------------------------------------- findings

def test_embedded_nul_is_encoded_as_rclpy_does():
    # a CDR string is a C string: rclpy cuts it at its first NUL, writing and reading
    msg = JointState(name=['joint1\x00x'])
    assert encode(msg) == canonical_cdr(msg)
    raw = bytearray(cdr.encode_joint_state((0, 0), ['ab'], [1.0]))
    raw[raw.index(b'ab\x00') + 1] = 0                 # 'a\0\0': a NUL inside the string
    theirs = deserialize_message(bytes(raw), JointState).name
    assert cdr.decode_joint_state(bytes(raw)).name == theirs == ['a']


def test_a_non_finite_section_hidden_by_a_repeated_label_is_rejected():
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='a', size=1, stride=1),
                      MultiArrayDimension(label='a', size=1, stride=1)]
    msg.data = [float('nan'), 1.0]
    with pytest.raises(messages.Rejected) as info:
        messages.parse_sectioned(msg)
    assert info.value.reason == 'non_finite'
