"""
ROS message classes and their CDR bytes: rclpy's serializer, and the canonical padding.

:func:`canonical_cdr` gives the bytes the nodes publish (every alignment padding byte zero,
the message padded to a multiple of 4), so that a simulated log and a ROS log are identical.
ROS (rclpy, rosidl) is imported on first use, so that the layers below the nodes import
without a sourced ROS environment.
"""
from __future__ import annotations

import importlib
import re
from typing import Any


class MessageDefinitionError(LookupError):
    """A message type name is malformed, or its .msg file cannot be found."""


_TYPE_RE = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:(msg|srv|action)/)?([A-Za-z][A-Za-z0-9_]*)$')


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """``'sensor_msgs/msg/JointState'`` or ``'sensor_msgs/JointState'`` -> (pkg, 'msg', Type)."""
    if not isinstance(type_name, str):
        raise MessageDefinitionError(f'message type name must be a str, got {type_name!r}')
    m = _TYPE_RE.match(type_name.strip())
    if m is None:
        raise MessageDefinitionError(
            f"message type name {type_name!r} is not of the form 'pkg/msg/Type' or 'pkg/Type'")
    pkg, ns, name = m.group(1), m.group(2) or 'msg', m.group(3)
    return pkg, ns, name


def normalize_type_name(type_name: str) -> str:
    """Canonical ROS 2 name ``'pkg/msg/Type'`` (accepts ``'pkg/Type'``)."""
    pkg, ns, name = split_type_name(type_name)
    return f'{pkg}/{ns}/{name}'


def serialize(msg: Any) -> bytes:
    """CDR bytes of a ROS message, exactly what rclpy publishes (``serialize_message``)."""
    from rclpy.serialization import serialize_message    # rclpy on first use (module docstring)
    return bytes(serialize_message(msg))


_CLASS_CACHE: dict[str, type] = {}


def get_message_class(type_name: str) -> type:
    """Python class of a ROS message type (``'sensor_msgs/msg/JointState'`` or ``pkg/Type``)."""
    full = normalize_type_name(type_name)
    cls = _CLASS_CACHE.get(full)
    if cls is not None:
        return cls
    try:
        from rosidl_runtime_py.utilities import get_message  # type: ignore[import-not-found]
    except ImportError:
        get_message = None
    try:
        if get_message is not None:
            cls = get_message(full)
        else:
            pkg, ns, name = full.split('/')
            cls = getattr(importlib.import_module(f'{pkg}.{ns}'), name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise LookupError(f'cannot import ROS message class for {type_name!r}: {exc}') from None
    _CLASS_CACHE[full] = cls
    return cls


def deserialize(data: bytes, type_name: str) -> Any:
    """Decode CDR bytes into an instance of the ROS message class of ``type_name``."""
    from rclpy.serialization import deserialize_message    # rclpy on first use
    return deserialize_message(bytes(data), get_message_class(type_name))


_PRIMITIVE_SIZES = {
    'boolean': 1, 'octet': 1, 'char': 1, 'uint8': 1, 'int8': 1,
    'int16': 2, 'uint16': 2, 'wchar': 2,
    'int32': 4, 'uint32': 4, 'float': 4,
    'int64': 8, 'uint64': 8, 'double': 8,
}


def zero_cdr_padding(data: bytes, msg_class) -> bytes:
    """
    Return the CDR ``data`` in the form the DDS path gives it.

    ``data`` (plain little/big-endian CDR of a ``msg_class`` message, with its 4-byte
    encapsulation header) in the form the DDS path gives it: every alignment padding byte zero,
    the message ended at its last field, padded with zeros to a multiple of 4 bytes (rclpy's
    serializer may append 4 more). The values are untouched; the result decodes alike.
    """
    # rosidl on first use (module docstring)
    from rosidl_parser.definition import (AbstractNestedType, AbstractString, AbstractWString,
                                          Array, BasicType, NamespacedType)

    buf = bytearray(data)
    if len(buf) < 4 or buf[0] != 0 or buf[1] not in (0, 1):
        raise ValueError(f'not plain CDR (encapsulation {bytes(buf[:4]).hex()})')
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
        value = int.from_bytes(buf[pos:pos + 4], 'little' if little else 'big')
        pos += 4
        return value

    def element(t):
        nonlocal pos
        if isinstance(t, BasicType):
            size = _PRIMITIVE_SIZES.get(t.typename)
            if size is None:
                raise ValueError(f'unsupported CDR primitive {t.typename!r}')
            align(size)
            pos += size
        elif isinstance(t, AbstractWString):
            raise ValueError('wstring fields are not supported')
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
            message(get_message_class('/'.join([*t.namespaces, t.name])))
        else:
            raise ValueError(f'unsupported field type {t!r}')

    def message(cls):
        for t in cls.SLOT_TYPES:
            element(t)

    message(msg_class)
    if pos > len(buf):
        raise ValueError(f'CDR data ends at byte {len(buf)}, the message needs {pos}')
    end = pos + (-pos) % 4
    return bytes(buf[:pos]) + bytes(end - pos)


def canonical_cdr(msg) -> bytes:
    """CDR bytes of ``msg`` as the nodes send them: :func:`serialize`, padding zeroed."""
    return zero_cdr_padding(serialize(msg), type(msg))
