"""
The ``offered_qos_profiles`` YAML of rosbag2 Jazzy (bag metadata version 9).

The ``offered_qos_profiles`` YAML of rosbag2 Jazzy (bag metadata version 9): QoS profiles
to and from the text an MCAP channel carries.

rosbag2 Jazzy writes the policies as the lower-case names of rmw_qos_*_policy_to_str and the
durations as {sec, nsec}; its reader also accepts integers for history, and `rosbags` accepts
both forms. RMW_DURATION_INFINITE is {9223372036, 854775807}, which is what a DDS endpoint
reports for "no deadline / lifespan / lease".
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
import operator
from typing import Any

import yaml


INFINITE = (9223372036, 854775807)


_ENUMS: dict[str, dict[int, str]] = {
    'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
    'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                    4: 'best_available'},
    'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
                   4: 'best_available'},
    'liveliness': {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
                   5: 'best_available'},
}


_QOS_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
             'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')


_DURATION_KEYS = ('deadline', 'lifespan', 'liveliness_lease_duration')


def _enum_name(policy: str, value: Any) -> str:
    names = _ENUMS[policy]
    raw = getattr(value, 'value', value)  # rclpy enum -> int
    if isinstance(raw, bool):
        raise ValueError(f'QoS {policy}: bad value {value!r}')
    if isinstance(raw, int):
        if raw not in names:
            raise ValueError(f'QoS {policy}: unknown enum value {raw}')
        return names[raw]
    if isinstance(raw, str):
        key = raw.strip().lower()
        for prefix in ('rmw_qos_policy_' + policy + '_',):
            if key.startswith(prefix):
                key = key[len(prefix):]
        if key in names.values():
            return key
    raise ValueError(f'QoS {policy}: {value!r} is not one of {sorted(names.values())}')


def _duration(policy: str, value: Any) -> tuple[int, int]:
    if value is None:
        return INFINITE
    if hasattr(value, 'nanoseconds'):  # rclpy.duration.Duration
        value = int(value.nanoseconds)
    if isinstance(value, Mapping):
        try:
            return (int(value['sec']), int(value['nsec']))
        except (KeyError, TypeError, ValueError):
            raise ValueError(f'QoS {policy}: expected {{sec, nsec}}, got {value!r}') from None
    if isinstance(value, (tuple, list)) and len(value) == 2:
        return (int(value[0]), int(value[1]))
    if isinstance(value, bool):
        raise ValueError(f'QoS {policy}: bad duration {value!r}')
    try:
        ns = operator.index(value)
    except TypeError:
        raise ValueError(f'QoS {policy}: bad duration {value!r} (give ns, (sec, nsec), '
                         '{sec, nsec} or None for infinite)') from None
    if ns < 0:
        raise ValueError(f'QoS {policy}: negative duration {value!r}')
    return (ns // 1_000_000_000, ns % 1_000_000_000)


def _profile_dict(p: Any) -> dict[str, Any]:
    """Canonical rosbag2-v9 dict of one profile (a mapping, or an rclpy QoSProfile)."""
    if not isinstance(p, Mapping):
        if not (hasattr(p, 'reliability') and hasattr(p, 'durability')):
            raise TypeError(f'not a QoS profile: {p!r}')
        p = {k: getattr(p, k) for k in _QOS_KEYS if hasattr(p, k)}
    for key in p:
        if key not in _QOS_KEYS:
            raise ValueError(f'unknown QoS key {key!r} (expected {list(_QOS_KEYS)})')
    depth = p.get('depth', 0)
    if isinstance(depth, bool) or operator.index(depth) < 0:
        raise ValueError(f'QoS depth: bad value {depth!r}')
    return {
        'history': _enum_name('history', p.get('history', 'keep_last')),
        'depth': operator.index(depth),
        'reliability': _enum_name('reliability', p.get('reliability', 'reliable')),
        'durability': _enum_name('durability', p.get('durability', 'volatile')),
        'deadline': _duration('deadline', p.get('deadline')),
        'lifespan': _duration('lifespan', p.get('lifespan')),
        'liveliness': _enum_name('liveliness', p.get('liveliness', 'automatic')),
        'liveliness_lease_duration': _duration('liveliness_lease_duration',
                                               p.get('liveliness_lease_duration')),
        'avoid_ros_namespace_conventions': bool(p.get('avoid_ros_namespace_conventions', False)),
    }


def _emit_profiles(profiles: list[dict[str, Any]]) -> str:
    """YAML text in the layout yaml-cpp's ``YAML::Dump`` gives rosbag2 (no trailing newline)."""
    lines: list[str] = []
    for prof in profiles:
        first = True
        for key in _QOS_KEYS:
            lead = '- ' if first else '  '
            first = False
            val = prof[key]
            if key in _DURATION_KEYS:
                lines.append(f'{lead}{key}:')
                lines.append(f'    sec: {val[0]}')
                lines.append(f'    nsec: {val[1]}')
            elif isinstance(val, bool):
                lines.append(f'{lead}{key}: {"true" if val else "false"}')
            else:
                lines.append(f'{lead}{key}: {val}')
    return '\n'.join(lines)


def qos_profiles_yaml(profiles: Iterable[Any]) -> str:
    """``offered_qos_profiles`` YAML for several profiles (mappings or rclpy ``QoSProfile``s)."""
    return _emit_profiles([_profile_dict(p) for p in profiles])


def qos_profile_yaml(reliability: str = 'reliable', durability: str = 'volatile',
                     depth: int = 10, history: str = 'keep_last', *,
                     deadline: Any = None, lifespan: Any = None,
                     liveliness: str = 'automatic', liveliness_lease_duration: Any = None,
                     avoid_ros_namespace_conventions: bool = False) -> str:
    """
    ``offered_qos_profiles`` YAML (rosbag2 Jazzy format) for a single offered profile.

    Durations are nanoseconds, ``(sec, nsec)``, ``{'sec', 'nsec'}`` or None (= infinite, as a
    DDS endpoint reports it). Example output::

        - history: keep_last
          depth: 10
          reliability: reliable
          durability: volatile
          deadline:
            sec: 9223372036
            nsec: 854775807
          ...
          avoid_ros_namespace_conventions: false
    """
    return qos_profiles_yaml([{
        'history': history, 'depth': depth, 'reliability': reliability,
        'durability': durability, 'deadline': deadline, 'lifespan': lifespan,
        'liveliness': liveliness, 'liveliness_lease_duration': liveliness_lease_duration,
        'avoid_ros_namespace_conventions': avoid_ros_namespace_conventions,
    }])


def normalize_qos_yaml(text: str) -> tuple[str, list[dict[str, Any]]]:
    """Parse any rosbag2 QoS YAML (v8 integers or v9 names) -> (canonical v9 text, dicts)."""
    if text is None or not str(text).strip():
        return '', []
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f'offered_qos_profiles is not valid YAML: {exc}') from None
    if isinstance(data, Mapping):
        data = [data]
    if not isinstance(data, list):
        raise ValueError(f'offered_qos_profiles must be a YAML list of profiles, got {data!r}')
    profiles = []
    for item in data:
        if not isinstance(item, Mapping):
            raise ValueError(f'offered_qos_profiles entry is not a mapping: {item!r}')
        profiles.append(_profile_dict(item))
    return _emit_profiles(profiles), profiles


def _profiles_for_metadata(profiles: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for p in profiles:
        d = dict(p)
        for key in _DURATION_KEYS:
            d[key] = {'sec': p[key][0], 'nsec': p[key][1]}
        out.append(d)
    return out
