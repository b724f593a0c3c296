"""
ROS 2 message definitions (``ros2msg`` schema text) the way rosbag2 writes them into MCAP.

``message_definition('sensor_msgs/msg/JointState')`` returns the root ``.msg`` file text
unchanged (comments kept), followed, for every dependency, by::

    <newline>
    ================================================================================
    MSG: std_msgs/Header
    <text of std_msgs/msg/Header.msg>

Dependencies are resolved recursively, each type written once, depth first. Within one
``.msg`` file the dependencies are visited in sorted order of their resolved ``pkg/Type``
names, exactly as rosbag2_storage_mcap's ``MessageDefinitionCache`` does (it collects them in
a ``std::set``).

The ``.msg`` files are found through the ament index
(``ament_index_python.packages.get_package_share_directory``), so ``AMENT_PREFIX_PATH`` must
include the prefix that holds ``share/<pkg>/msg/*.msg``; failing that, this interpreter's own
prefix is used when it is an ament prefix holding the package (ROS 2 from PyPI in a venv that was
only activated). Results are cached.
"""

from __future__ import annotations

import functools
import json
import os
import re
import sys

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError

from ...protocol.serialization import (MessageDefinitionError, normalize_type_name,
                                       split_type_name)

__all__ = [
    'MessageDefinitionError',
    'PRIMITIVE_TYPES',
    'SEPARATOR',
    'message_definition',
    'msg_dependencies',
    'msg_file_text',
    'normalize_type_name',
    'split_type_name',
    'type_hash',
]

#: Line between two definitions (exactly 80 '=').
SEPARATOR = '=' * 80

#: Built-in field types of the .msg format; never dependencies.
PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char',
    'float32', 'float64',
    'int8', 'uint8', 'int16', 'uint16', 'int32', 'uint32', 'int64', 'uint64',
    'string', 'wstring',
    # ROS 1 built-ins that rosidl still maps (kept so an old-style file does not fail)
    'time', 'duration',
})

_NAME_RE = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')
# field type token: base type, optional string bound, optional array suffix
_FIELD_TYPE_RE = re.compile(r'^([A-Za-z][A-Za-z0-9_/]*)(<=\d+)?(\[[^\]]*\])?$')


def _own_prefix_share(pkg: str) -> str | None:
    """
    Return ``<sys.prefix>/share/<pkg>`` when this interpreter's prefix has ``pkg``.

    ``<sys.prefix>/share/<pkg>`` when this interpreter's prefix is an ament prefix that has
    ``pkg`` (a venv with ROS 2 from PyPI), whether or not AMENT_PREFIX_PATH names it: a user who
    only activated the venv has it unset.
    """
    marker = os.path.join(sys.prefix, 'share', 'ament_index', 'resource_index', 'packages', pkg)
    share = os.path.join(sys.prefix, 'share', pkg)
    return share if os.path.isfile(marker) and os.path.isdir(share) else None


def _share_dir(pkg: str, type_name: str) -> str:
    try:
        return get_package_share_directory(pkg)
    except PackageNotFoundError:
        problem = (f'package {pkg!r} (for message type {type_name!r}) is not in the ament index; '
                   f"AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')!r}")
    except (LookupError, ValueError, OSError) as exc:
        problem = f'cannot locate package {pkg!r} for message type {type_name!r}: {exc}'
    own = _own_prefix_share(pkg)
    if own is None:
        raise MessageDefinitionError(problem)
    return own


@functools.lru_cache(maxsize=None)
def msg_file_text(type_name: str) -> str:
    """
    Return the exact text of the type's ``.msg`` file.

    Bytes decoded as UTF-8, newlines untouched.
    """
    pkg, ns, name = split_type_name(type_name)
    path = os.path.join(_share_dir(pkg, type_name), ns, name + '.msg')
    try:
        with open(path, encoding='utf-8', newline='') as f:
            return f.read()
    except OSError as exc:
        raise MessageDefinitionError(
            f'no .msg definition for {type_name!r}: cannot read {path}: {exc.strerror}') from None


def _field_type(line: str) -> str | None:
    """Return the base type of a field or constant line, or None for blank/comment lines."""
    code = line.split('#', 1)[0].strip()
    if not code:
        return None
    token = code.split(None, 1)[0]
    m = _FIELD_TYPE_RE.match(token)
    if m is None:
        raise MessageDefinitionError(f'cannot parse field type in line {line!r}')
    return m.group(1)


def _resolve(base: str, package_context: str) -> str | None:
    """Resolve a field's base type to 'pkg/Type', or None for a primitive."""
    if base in PRIMITIVE_TYPES:
        return None
    if '/' not in base:
        if not _NAME_RE.match(base):
            raise MessageDefinitionError(f'bad field type {base!r} in package {package_context!r}')
        if base == 'Header':
            # ROS 1 style unqualified Header means std_msgs/Header
            return 'std_msgs/Header'
        return f'{package_context}/{base}'
    pkg, _ns, name = split_type_name(base)
    return f'{pkg}/{name}'


@functools.lru_cache(maxsize=None)
def msg_dependencies(type_name: str) -> tuple[str, ...]:
    """Direct non-primitive field types of a message, as sorted unique ``'pkg/Type'`` names."""
    pkg, _ns, _name = split_type_name(type_name)
    deps = set()
    for line in msg_file_text(type_name).splitlines():
        base = _field_type(line)
        if base is None:
            continue
        dep = _resolve(base, pkg)
        if dep is not None:
            deps.add(dep)
    return tuple(sorted(deps))


_MAX_DEPTH = 50


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """Full ros2msg schema text for MCAP (see module docstring for the layout)."""
    root = normalize_type_name(type_name)
    seen: set[str] = set()
    parts: list[str] = []

    def append(t: str, depth: int) -> None:
        if depth <= 0:
            raise MessageDefinitionError(
                f'recursion too deep resolving the definition of {root!r}')
        parts.append(msg_file_text(t))
        for dep in msg_dependencies(t):
            if dep in seen:
                continue
            seen.add(dep)
            parts.append(f'\n{SEPARATOR}\nMSG: {dep}\n')
            append(dep, depth - 1)

    append(root, _MAX_DEPTH)
    return ''.join(parts)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """
    Return the type's RIHS01 type-description hash.

    From ``share/<pkg>/msg/<Type>.json``, or ''.
    """
    try:
        pkg, ns, name = split_type_name(type_name)
        path = os.path.join(_share_dir(pkg, type_name), ns, name + '.json')
        with open(path, encoding='utf-8') as f:
            data = json.load(f)
    except (MessageDefinitionError, OSError, ValueError):
        return ''
    full = f'{pkg}/{ns}/{name}'
    for entry in data.get('type_hashes', ()):
        if entry.get('type_name') == full:
            return str(entry.get('hash_string', ''))
    return ''
