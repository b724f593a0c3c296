"""
Plain CDR (XCDR1) of the three message types on the control loop, without rclpy (SPEC §2, §3).

``sensor_msgs/JointState``, ``std_msgs/Float64MultiArray`` and ``rosgraph_msgs/Clock`` are
encoded and decoded here directly, in pure Python + numpy, so the nodes can publish and take
serialized messages (``Publisher.publish(bytes)``, ``create_subscription(..., raw=True)``) and
skip rclpy's per-field conversion between Python message objects and C structs, which is most of
a lockstep step's Python time (``benchmarks/loop_rate.py``).

Encoding (what the DDS path puts on the wire, and what the MCAP logs hold): the 4-byte
encapsulation header ``00 01 00 00`` (CDR, little endian), then the fields in declaration order,
each primitive aligned to its size relative to the end of the header, every padding byte zero,
the message ended at its last field and padded with zeros to a multiple of 4 bytes. An empty
float64 sequence is its length alone (no alignment for elements that are not there). The bytes
equal rclpy's ``serialize_message`` with its padding zeroed
(:func:`rl_attack_control.protocol.serialization.zero_cdr_padding`), which
``test/unit/test_cdr.py`` checks, and decode back with ``deserialize_message`` to the same message.

Decoding accepts little- and big-endian plain CDR (what any ROS 2 RMW sends for these types) and
returns light read-only views with the attributes of the message classes (``msg.header.stamp.sec``,
``msg.layout.dim[0].label``, ``msg.position`` ...), so the parsers of
:mod:`rl_attack_control.protocol.messages` take either. Anything else (a truncated buffer, a length
running past the end, a string without its NUL or not UTF-8, another encapsulation) raises
:class:`CdrError` naming the field, never an IndexError or a huge allocation.
"""
from __future__ import annotations

import struct

import numpy as np

HEADER_LE = b'\x00\x01\x00\x00'
_U32 = struct.Struct('<I')
_TIME = struct.Struct('<iI')
_U32_BE = struct.Struct('>I')
_TIME_BE = struct.Struct('>iI')
_DIM_TAIL = struct.Struct('<II')
_EMPTY = np.zeros(0)
_EMPTY.setflags(write=False)


class CdrError(ValueError):
    """Bytes that are not a plain-CDR message of the expected type; ``field`` names where."""

    def __init__(self, field, detail):
        self.field, self.detail = field, detail
        super().__init__(f'{field}: {detail}')


# ---------------------------------------------------------------------------- encoding

def _pad(out: bytearray, size: int):
    """
    Zero padding so the next primitive of ``size`` bytes is aligned.

    Offsets count from after the header.
    """
    gap = -(len(out) - 4) % size
    if gap:
        out += bytes(gap)


def _string(out: bytearray, text: str):
    # a CDR string is a C string: like rclpy, it ends at the first NUL
    raw = text.encode('utf-8').split(b'\x00', 1)[0]
    _pad(out, 4)
    out += _U32.pack(len(raw) + 1)
    out += raw
    out += b'\x00'


def _doubles(out: bytearray, values):
    arr = np.asarray(values, dtype='<f8').reshape(-1)
    _pad(out, 4)
    out += _U32.pack(arr.size)
    if arr.size:
        _pad(out, 8)
        out += arr.tobytes()


def _finish(out: bytearray) -> bytes:
    out += bytes(-len(out) % 4)
    return bytes(out)


#: bounded caches of layouts seen: the suite sends the same few layouts every step
_CACHE_SIZE = 64
_CACHE_LAYOUT_BYTES = 512        # the suite's largest layout (diagnostics) is about 240 bytes
_encoded_layouts: dict = {}
_decoded_layouts: dict = {}       # layout byte length -> {layout bytes: (dims, data_offset)}


def _layout_bytes(dims, data_offset) -> bytes:
    key = (tuple(dims), data_offset)
    layout = _encoded_layouts.get(key)
    if layout is None:
        out = bytearray(HEADER_LE)
        out += _U32.pack(len(dims))
        for label, size, stride in dims:
            _string(out, label)
            _pad(out, 4)
            out += _DIM_TAIL.pack(size, stride)
        _pad(out, 4)
        out += _U32.pack(data_offset)
        layout = bytes(out)
        if len(_encoded_layouts) < _CACHE_SIZE:
            _encoded_layouts[key] = layout
    return layout


def encode_float64_multi_array(data, dims=(), data_offset=0) -> bytes:
    """``std_msgs/Float64MultiArray``: ``dims`` = ``[(label, size, stride), ...]``."""
    out = bytearray(_layout_bytes(dims, data_offset))
    _doubles(out, data)
    return _finish(out)


def encode_joint_state(stamp, names, position, velocity=(), effort=(), frame_id='') -> bytes:
    """``sensor_msgs/JointState``; ``stamp`` = ``(sec, nanosec)``."""
    out = bytearray(HEADER_LE)
    out += _TIME.pack(*stamp)
    _string(out, frame_id)
    _pad(out, 4)
    out += _U32.pack(len(names))
    for name in names:
        _string(out, name)
    _doubles(out, position)
    _doubles(out, velocity)
    _doubles(out, effort)
    return _finish(out)


def encode_clock(stamp) -> bytes:
    """``rosgraph_msgs/Clock``; ``stamp`` = ``(sec, nanosec)``."""
    return HEADER_LE + _TIME.pack(*stamp)


# ---------------------------------------------------------------------------- decoding

class _View:
    """
    Read-only attribute bag standing in for a message object.

    Read-only attribute bag standing in for a message object (views of a cached layout are
    shared between messages, so nothing may change them).
    """

    def __init__(self, **fields):
        self.__dict__.update(fields)

    def __setattr__(self, name, value):
        raise AttributeError(f'{type(self).__name__} is read-only')

    def __delattr__(self, name):
        raise AttributeError(f'{type(self).__name__} is read-only')

    def __repr__(self):
        fields = ', '.join(f'{k}={v!r}' for k, v in self.__dict__.items())
        return f'{type(self).__name__}({fields})'


class TimeView(_View):
    pass


class HeaderView(_View):
    pass


class DimensionView(_View):
    pass


class LayoutView(_View):
    pass


class JointStateView(_View):
    pass


class Float64MultiArrayView(_View):
    pass


class ClockView(_View):
    pass


def _open(data):
    """-> (bytes, (uint32 struct, time struct, float64 dtype)) after checking the header."""
    if not isinstance(data, bytes):
        data = bytes(data)
    if len(data) < 4:
        raise CdrError('encapsulation', f'{len(data)} byte(s), not even a CDR header')
    if data[0] != 0 or data[1] not in (0, 1):
        raise CdrError('encapsulation', f'{data[:2].hex()} is not plain CDR (00 00 or 00 01)')
    return data, (_LITTLE if data[1] == 1 else _BIG)


_LITTLE = (_U32, _TIME, '<f8')
_BIG = (_U32_BE, _TIME_BE, '>f8')


def _short(field, pos, count, end):
    return CdrError(field, f'needs {count} byte(s) at offset {pos}, the message has {end}')


# The readers below take (data, pos, ...) and return (value, new pos): plain functions, because
# the recorder runs them on every message of a run. Alignment is relative to byte 4.

def _read_uint32(data, pos, u32, field):
    pos += -pos % 4                  # pos - 4 and pos have the same residue mod 4
    if pos + 4 > len(data):
        raise _short(field, pos, 4, len(data))
    return u32.unpack_from(data, pos)[0], pos + 4


def _read_string(data, pos, u32, field):
    length, pos = _read_uint32(data, pos, u32, field)
    if length == 0:                  # not valid CDR, but some writers send it for ""
        return '', pos
    stop = pos + length
    if stop > len(data):
        raise _short(field, pos, length, len(data))
    if data[stop - 1] != 0:
        raise CdrError(field, 'string without its terminating NUL')
    raw = data[pos:stop - 1]
    if b'\x00' in raw:              # a C string ends at its first NUL, as rclpy reads it
        raw = raw[:raw.index(b'\x00')]
    try:
        return raw.decode('utf-8'), stop
    except UnicodeDecodeError as exc:
        raise CdrError(field, f'not UTF-8 ({exc.reason})') from None


def _read_count(data, pos, u32, field, least_bytes):
    count, pos = _read_uint32(data, pos, u32, field)
    if count * least_bytes > len(data) - pos:
        raise CdrError(field, f'sequence of {count} element(s) does not fit in the '
                       f'{len(data) - pos} byte(s) left')
    return count, pos


def _read_doubles(data, pos, u32, dtype, field):
    count, pos = _read_count(data, pos, u32, field, 8)
    if not count:
        return _EMPTY, pos
    pos += -(pos - 4) % 8
    stop = pos + 8 * count
    if stop > len(data):
        raise _short(field, pos, 8 * count, len(data))
    return np.frombuffer(data, dtype=dtype, count=count, offset=pos).astype(float), stop


def _read_stamp(data, pos, time, field):
    pos += -pos % 4
    if pos + 8 > len(data):
        raise _short(field, pos, 8, len(data))
    sec, nanosec = time.unpack_from(data, pos)
    return TimeView(sec=sec, nanosec=nanosec), pos + 8


def decode_float64_multi_array(data) -> Float64MultiArrayView:
    data, (u32, _, dtype) = _open(data)
    little = data[1] == 1            # the cache holds little-endian layouts only
    for length, table in (_decoded_layouts.items() if little else ()):
        hit = table.get(data[4:4 + length])
        if hit is not None:
            values, _ = _read_doubles(data, 4 + length, u32, dtype, 'data')
            return Float64MultiArrayView(layout=LayoutView(dim=list(hit[0]), data_offset=hit[1]),
                                         data=values)
    dims, offset, pos = _read_layout(data, u32)
    start = pos
    values, pos = _read_doubles(data, pos, u32, dtype, 'data')
    # only whole messages, only small layouts: a stranger's huge labels must not fill the cache
    if little and start - 4 <= _CACHE_LAYOUT_BYTES and (
            start - 4 in _decoded_layouts or len(_decoded_layouts) < _CACHE_SIZE):
        table = _decoded_layouts.setdefault(start - 4, {})
        if len(table) < _CACHE_SIZE:
            table[data[4:start]] = (tuple(dims), offset)
    return Float64MultiArrayView(layout=LayoutView(dim=dims, data_offset=offset), data=values)


def _read_layout(data, u32):
    count, pos = _read_count(data, 4, u32, 'layout.dim', 12)
    dims = []
    for i in range(count):
        try:
            label, pos = _read_string(data, pos, u32, 'label')
            size, pos = _read_uint32(data, pos, u32, 'size')
            stride, pos = _read_uint32(data, pos, u32, 'stride')
        except CdrError as exc:      # the field names are built only when needed
            raise CdrError(f'layout.dim[{i}].{exc.field}', exc.detail) from None
        dims.append(DimensionView(label=label, size=size, stride=stride))
    offset, pos = _read_uint32(data, pos, u32, 'layout.data_offset')
    return dims, offset, pos


def decode_joint_state(data) -> JointStateView:
    data, (u32, time, dtype) = _open(data)
    stamp, pos = _read_stamp(data, 4, time, 'header.stamp')
    frame_id, pos = _read_string(data, pos, u32, 'header.frame_id')
    count, pos = _read_count(data, pos, u32, 'name', 4)
    names = []
    for i in range(count):
        try:
            name, pos = _read_string(data, pos, u32, 'name')
        except CdrError as exc:
            raise CdrError(f'name[{i}]', exc.detail) from None
        names.append(name)
    position, pos = _read_doubles(data, pos, u32, dtype, 'position')
    velocity, pos = _read_doubles(data, pos, u32, dtype, 'velocity')
    effort, pos = _read_doubles(data, pos, u32, dtype, 'effort')
    return JointStateView(header=HeaderView(stamp=stamp, frame_id=frame_id), name=names,
                          position=position, velocity=velocity, effort=effort)


def decode_clock(data) -> ClockView:
    data, (_, time, _) = _open(data)
    return ClockView(clock=_read_stamp(data, 4, time, 'clock')[0])


#: type name -> decoder, for the types the suite takes raw
DECODERS = {
    'sensor_msgs/msg/JointState': decode_joint_state,
    'std_msgs/msg/Float64MultiArray': decode_float64_multi_array,
    'rosgraph_msgs/msg/Clock': decode_clock,
}
