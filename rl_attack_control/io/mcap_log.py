"""MCAP run logs in the rosbag2 (Jazzy) layout, written and read without rosbag2.

Writing (:class:`McapRunWriter`): profile ``ros2``; one ``ros2msg`` schema per message type
holding the full definition text of :func:`rl_attack_control.io.msgdefs.message_definition`;
one ``cdr`` channel per topic whose metadata carries ``offered_qos_profiles`` (rosbag2 Jazzy
YAML, see :func:`qos_profile_yaml`) and ``topic_type_hash``; the raw CDR bytes as received;
caller metadata records (written at once, so they survive a crash); and on close a ``rosbag2``
metadata record (``serialized_metadata``: rosbag2 ``BagMetadata`` version 9) and the summary.

Crash behaviour: every completed chunk (``chunk_size`` bytes, or older than ``flush_interval``
seconds of wall clock, or on :meth:`McapRunWriter.flush`) goes straight to the OS with one
``write`` call (no user-space buffering), so a SIGKILL loses at most the open chunk (and what
was still queued). Such a file has no summary; :class:`McapRunReader` then scans it linearly
and returns every complete record. All mcap work runs in a background thread, so SIGINT's
``KeyboardInterrupt`` or a raising signal handler cannot corrupt the file, and
:meth:`McapRunWriter.close` is safe to call from a signal handler.

Reading (:class:`McapRunReader`, :func:`read_messages`, :func:`read_raw`,
:func:`read_metadata`): uses the summary when the file has a valid one, else a linear scan that
stops cleanly at the first incomplete record.

Only rclpy's serialization functions and the ament index are used from ROS (no ``rclpy.init``).
"""

from __future__ import annotations

import atexit
import functools
import importlib
import operator
import os
import queue
import sys
import threading
import time
import weakref
from collections.abc import Iterable, Iterator, Mapping
from io import BytesIO
from pathlib import Path
from typing import Any, NamedTuple

import yaml
from mcap import writer as _mcap_writer
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, breakup_chunk

from rl_attack_control import __version__
from rl_attack_control.io.msgdefs import message_definition, normalize_type_name, type_hash

__all__ = [
    'DEFAULT_CHUNK_SIZE',
    'DecodedMessage',
    'McapReadError',
    'McapRunReader',
    'McapRunWriter',
    'RawMessage',
    'deserialize',
    'get_message_class',
    'normalize_qos_yaml',
    'qos_profile_yaml',
    'qos_profiles_yaml',
    'read_messages',
    'read_metadata',
    'read_raw',
    'read_tolerantly',
    'replay_records',
    'serialize',
]

DEFAULT_CHUNK_SIZE = 256 * 1024
ROS_DISTRO = 'jazzy'
BAG_METADATA_VERSION = 9
MCAP_MAGIC = b'\x89MCAP0\r\n'

try:
    from importlib.metadata import version as _dist_version
    _MCAP_VERSION = _dist_version('mcap')
except Exception:  # pragma: no cover
    _MCAP_VERSION = 'unknown'

LIBRARY = f'rl_attack_control/{__version__} (mcap-python/{_MCAP_VERSION})'


# --------------------------------------------------------------------------- serialization

def serialize(msg: Any) -> bytes:
    """CDR bytes of a ROS message, exactly what rclpy publishes (``serialize_message``)."""
    from rclpy.serialization import serialize_message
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
    from rclpy.serialization import deserialize_message
    return deserialize_message(bytes(data), get_message_class(type_name))


# --------------------------------------------------------------------------- QoS YAML
#
# rosbag2 Jazzy (bag metadata version 9) writes the policies as the lower-case names of
# rmw_qos_*_policy_to_str and the durations as {sec, nsec}; its reader also accepts integers for
# history, and `rosbags` accepts both forms. RMW_DURATION_INFINITE is {9223372036, 854775807},
# which is what a DDS endpoint reports for "no deadline / lifespan / lease".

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
    """``offered_qos_profiles`` YAML (rosbag2 Jazzy format) for a single offered profile.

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


# --------------------------------------------------------------------------- writer

class _RawSink:
    """Unbuffered file sink: each write from the mcap Writer reaches the OS immediately."""

    def __init__(self, fileio):
        self._f = fileio
        self._pos = 0

    def write(self, data) -> int:
        mv = memoryview(data).cast('B')
        total = len(mv)
        while mv:
            n = self._f.write(mv)
            if n is None:  # pragma: no cover - only for non-blocking files
                continue
            mv = mv[n:]
        self._pos += total
        return total

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def fileno(self) -> int:
        return self._f.fileno()

    def close(self) -> None:
        self._f.close()


def _pick_compression(compression: str):
    ct = _mcap_writer.CompressionType
    if compression in ('auto', None):
        if getattr(_mcap_writer, 'zstandard', None) is not None:
            return ct.ZSTD, 'zstd'
        if getattr(_mcap_writer, 'lz4', None) is not None:
            return ct.LZ4, 'lz4'
        return ct.NONE, ''
    table = {'zstd': ct.ZSTD, 'lz4': ct.LZ4, 'none': ct.NONE, '': ct.NONE}
    if compression not in table:
        raise ValueError("compression must be 'auto', 'zstd', 'lz4' or 'none', "
                         f'got {compression!r}')
    return table[compression], ('' if table[compression] is ct.NONE else compression)


def _check_str_dict(what: str, data: Mapping) -> dict[str, str]:
    if not isinstance(data, Mapping):
        raise TypeError(f'{what} must be a dict of str to str, got {type(data).__name__}')
    out = {}
    for k, v in data.items():
        if not isinstance(k, str) or not isinstance(v, str):
            raise TypeError(f'{what}: key {k!r} -> {v!r}: MCAP metadata keys and values must be '
                            'str (serialize structured values, e.g. as YAML)')
        out[k] = v
    return out


def _as_time(what: str, value: Any) -> int:
    if isinstance(value, bool):
        raise TypeError(f'{what} must be an integer number of nanoseconds, got {value!r}')
    try:
        t = operator.index(value)
    except TypeError:
        raise TypeError(f'{what} must be an integer number of nanoseconds, '
                        f'got {value!r}') from None
    if not 0 <= t < 2 ** 64:
        raise ValueError(f'{what} out of range for MCAP (uint64 ns): {t}')
    return t


class _Topic(NamedTuple):
    channel_id: int
    type_name: str
    qos_yaml: str
    qos_profiles: list
    type_hash: str


_MSG, _TOPIC, _META, _FLUSH, _CLOSE = range(5)


def _close_at_exit(ref) -> None:
    writer = ref()
    if writer is not None:
        try:
            writer.close()
        except Exception:  # pragma: no cover - nothing left to report to at exit
            pass


#: seconds the background writer sleeps once it has emptied its queue (see McapRunWriter._run)
BATCH_PAUSE = 0.005


class McapRunWriter:
    """Write one run to an MCAP file that rosbag2, rosbags, mcap_ros2 and Foxglove can open.

    ``metadata`` maps record names to str->str dicts; they are written immediately after the
    header (so they survive a hard kill). ``custom_data`` goes into the rosbag2 bag metadata.
    ``flush_interval`` (s of wall clock, None to disable) bounds how much a SIGKILL can lose:
    the open chunk is ended once it is that old, even if no further message arrives.

    All mcap encoding, compression and file I/O happen in one background thread fed by a
    ``queue.SimpleQueue``. The calling thread only validates and enqueues, one atomic ``put``,
    so an exception raised asynchronously in it (``KeyboardInterrupt`` from SIGINT, a signal
    handler that raises) can never leave the file half-updated, and :meth:`close` may be called
    from a signal handler. Thread-safe. Messages are written in the order :meth:`write` accepted
    them. :meth:`write` after close drops the message and returns False (``dropped`` counts
    them); :meth:`add_topic` / :meth:`add_metadata` after close raise ``ValueError``. An I/O
    error in the background thread is re-raised (as ``OSError`` naming the path) by the next
    call. A writer never closed is closed by an ``atexit`` hook at normal interpreter exit.
    """

    def __init__(self, path: str | os.PathLike, *,
                 metadata: Mapping[str, Mapping[str, str]] | None = None,
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: str = 'auto',
                 custom_data: Mapping[str, str] | None = None,
                 flush_interval: float | None = 1.0,
                 fsync: bool = True):
        self._path = Path(os.fspath(path))
        chunk_size = operator.index(chunk_size)
        if chunk_size <= 0:
            raise ValueError(f'chunk_size must be positive, got {chunk_size}')
        if flush_interval is not None and not flush_interval > 0:
            raise ValueError(f'flush_interval must be > 0 s or None, got {flush_interval!r}')
        ctype, self._compression = _pick_compression(compression)
        meta = {name: _check_str_dict(f'metadata[{name!r}]', d)
                for name, d in (metadata or {}).items()}
        if 'rosbag2' in meta:
            raise ValueError("metadata name 'rosbag2' is reserved (written on close)")
        self._custom_data = _check_str_dict('custom_data', custom_data or {})
        self._flush_interval = flush_interval
        self._fsync = fsync

        # open the output; fail here, naming the path
        try:
            self._path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OSError(exc.errno, f'cannot create the directory for MCAP output {self._path}: '
                          f'{exc.strerror or exc}', str(self._path.parent)) from exc
        try:
            fileio = open(self._path, 'wb', buffering=0)
        except OSError as exc:
            raise OSError(exc.errno, f'cannot open MCAP output {self._path} for writing: '
                          f'{exc.strerror or exc}', str(self._path)) from exc
        self._sink = _RawSink(fileio)
        try:
            self._writer = _mcap_writer.Writer(
                self._sink, chunk_size=chunk_size, compression=ctype,
                index_types=_mcap_writer.IndexType.ALL, repeat_channels=True,
                repeat_schemas=True, use_chunking=True, use_statistics=True,
                use_summary_offsets=True, enable_crcs=True)
            self._writer.start(profile='ros2', library=LIBRARY)
            # no wall-clock time here: the same run gives the same records
            info = {'version': __version__, 'mcap_python': _MCAP_VERSION,
                    'python': sys.version.split()[0]}
            info.update(meta.pop('rl_attack_control', {}))
            self._writer.add_metadata('rl_attack_control', info)
            for name, d in meta.items():
                self._writer.add_metadata(name, d)
        except OSError as exc:
            fileio.close()
            raise OSError(exc.errno, f'cannot write MCAP output {self._path}: '
                          f'{exc.strerror or exc}', str(self._path)) from exc

        # caller side (guarded by _lock)
        self._lock = threading.RLock()  # re-entrant: close() from a handler inside write()
        self._topics: dict[str, _Topic] = {}
        self._closing = False
        self._next_ticket = 1
        self._dropped = 0
        self._accepted: dict[str, int] = {}
        # background side (written only by the worker thread)
        self._written_upto = 0  # ticket of the last message handed to the mcap writer
        self._schemas: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self._counts: dict[str, int] = {}
        self._t_min: int | None = None
        self._t_max: int | None = None
        self._error: BaseException | None = None
        self._done = False
        self._closed = False

        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=f'mcap-writer:{self._path.name}',
                                        daemon=True)
        self._atexit = functools.partial(_close_at_exit, weakref.ref(self))
        atexit.register(self._atexit)
        self._thread.start()

    # ------------------------------------------------------------------ properties
    @property
    def path(self) -> Path:
        return self._path

    @property
    def closed(self) -> bool:
        """True once the summary is written and the file closed."""
        return self._closed

    @property
    def counts(self) -> dict[str, int]:
        """Messages per topic: accepted by :meth:`write` while open; once closed, exactly the
        messages in the file (a copy)."""
        return dict(self._counts if self._done else self._accepted)

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    @property
    def dropped(self) -> int:
        """Messages passed to :meth:`write` after the writer was closed."""
        return self._dropped

    @property
    def topics(self) -> dict[str, str]:
        """Registered topic -> type name."""
        return {t: info.type_name for t, info in self._topics.items()}

    def has_topic(self, topic: str) -> bool:
        """Whether ``topic`` is registered (without building :attr:`topics`: per message)."""
        return topic in self._topics

    @property
    def error(self) -> BaseException | None:
        """The exception that stopped the background writer, if any."""
        return self._error

    def _raise_if_failed(self) -> None:
        exc = self._error
        if exc is not None:
            errno_ = getattr(exc, 'errno', None)
            raise OSError(errno_, f'writing MCAP output {self._path} failed: {exc}',
                          str(self._path)) from exc

    # ------------------------------------------------------------------ API (caller thread)
    def add_topic(self, topic: str, type_name: str,
                  offered_qos_profiles: str | None = None) -> int:
        """Register ``topic`` (schema once per type, one channel per topic); returns channel id.

        ``offered_qos_profiles`` is rosbag2 QoS YAML (see :func:`qos_profile_yaml`; integer
        enums are normalized to Jazzy names); None means reliable/volatile/keep_last 10.
        Registering the same topic again with the same type returns the existing channel.
        """
        if not isinstance(topic, str) or not topic:
            raise ValueError(f'topic must be a non-empty str, got {topic!r}')
        full_type = normalize_type_name(type_name)
        with self._lock:
            self._raise_if_failed()
            if self._closing:
                raise ValueError(f'add_topic({topic!r}): MCAP writer for {self._path} is closed')
            existing = self._topics.get(topic)
            if existing is not None:
                if existing.type_name != full_type:
                    raise ValueError(f'topic {topic!r} already registered with type '
                                     f'{existing.type_name}, not {full_type}')
                return existing.channel_id
            if offered_qos_profiles is None:
                offered_qos_profiles = qos_profile_yaml()
            qos_text, qos_list = normalize_qos_yaml(offered_qos_profiles)
            schema_text = message_definition(full_type).encode('utf-8')
            thash = type_hash(full_type)
            # the worker registers channels in this order, so mcap gives this id
            cid = len(self._topics) + 1
            info = _Topic(cid, full_type, qos_text, qos_list, thash)
            self._q.put((_TOPIC, topic, info, schema_text))
            self._topics[topic] = info
            self._accepted[topic] = 0
            return cid

    def write(self, topic: str, cdr_bytes: bytes | bytearray | memoryview, log_time_ns: int,
              publish_time_ns: int | None = None) -> bool:
        """Queue the raw CDR bytes of one message; False if the writer is already closed.

        ``publish_time_ns`` defaults to ``log_time_ns``. Sequence numbers count from 1 per
        channel. True means the message will be in the file once :meth:`close` returns.
        """
        log_time = _as_time('log_time_ns', log_time_ns)
        pub_time = log_time if publish_time_ns is None else _as_time('publish_time_ns',
                                                                     publish_time_ns)
        data = cdr_bytes if isinstance(cdr_bytes, bytes) else bytes(cdr_bytes)
        with self._lock:
            if self._closing:
                self._dropped += 1
                return False
            self._raise_if_failed()
            info = self._topics.get(topic)
            if info is None:
                raise ValueError(f'write: topic {topic!r} is not registered '
                                 '(call add_topic first)')
            ticket = self._next_ticket
            self._next_ticket = ticket + 1
            self._q.put((_MSG, ticket, topic, info.channel_id, log_time, pub_time, data))
            # A signal handler may have closed the writer between the check above and the put:
            # then the worker is gone and this message came after its end.
            if self._done and ticket > self._written_upto:
                self._dropped += 1
                return False
            self._accepted[topic] += 1
            return True

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write a metadata record (name 'rosbag2' is reserved)."""
        if name == 'rosbag2':
            raise ValueError("metadata name 'rosbag2' is reserved (written on close)")
        clean = _check_str_dict(f'metadata[{name!r}]', data)
        with self._lock:
            self._raise_if_failed()
            if self._closing:
                raise ValueError(f'add_metadata({name!r}): MCAP writer for {self._path} is '
                                 'closed')
            self._q.put((_META, name, clean))

    def flush(self, timeout: float | None = None) -> bool:
        """End the open chunk and hand everything queued so far to the OS; wait for it.

        Returns False if the writer is closed or ``timeout`` expired.
        """
        ev = threading.Event()
        with self._lock:
            self._raise_if_failed()
            if self._closing:
                return False
            self._q.put((_FLUSH, ev))
        deadline = None if timeout is None else time.monotonic() + timeout
        while not ev.is_set() and not self._done:  # the worker may stop (error) meanwhile
            step = 0.1 if deadline is None else min(0.1, deadline - time.monotonic())
            if step <= 0:
                break
            ev.wait(step)
        self._raise_if_failed()
        return ev.is_set() and not self._done

    def close(self) -> bool:
        """Write everything queued, the rosbag2 metadata record and the summary; close the file.

        Idempotent, thread-safe and safe to call from a signal handler: it enqueues the end and
        waits for the background thread, which never needs anything the interrupted code could
        hold. Returns True when the file is closed (always, unless the writer failed, in which
        case the error is raised once as ``OSError``).
        """
        if threading.current_thread() is self._thread:
            raise RuntimeError('McapRunWriter.close() called from its own writer thread')
        with self._lock:
            if not self._closing:
                self._closing = True
                self._q.put((_CLOSE,))
        self._thread.join()
        try:
            atexit.unregister(self._atexit)
        except Exception:  # pragma: no cover
            pass
        if self._error is not None and not getattr(self, '_error_reported', False):
            self._error_reported = True
            self._raise_if_failed()
        return self._closed

    # ------------------------------------------------------------------ background thread
    def _run(self) -> None:
        w = self._writer
        interval = self._flush_interval
        pending = False  # messages in the open chunk not yet flushed by time
        last_flush = time.monotonic()
        worked = False   # items handled since the queue was last found empty
        try:
            while True:
                if worked and self._q.empty():
                    # Let messages pile up for a moment, then take them in one go: waking on
                    # every put costs both threads a context switch and a GIL hand-over per
                    # message, which on a 1 kHz run is more CPU than writing them.
                    worked = False
                    time.sleep(BATCH_PAUSE)
                    continue
                worked = True
                if interval is not None and pending:
                    wait = interval - (time.monotonic() - last_flush)
                    try:
                        item = self._q.get(timeout=max(wait, 0.0)) if wait > 0 else None
                    except queue.Empty:
                        item = None
                    if item is None:
                        w.flush()
                        pending = False
                        last_flush = time.monotonic()
                        continue
                else:
                    item = self._q.get()
                kind = item[0]
                if kind == _MSG:
                    _, ticket, topic, cid, log_time, pub_time, data = item
                    seq = self._seq[cid] + 1
                    w.add_message(channel_id=cid, log_time=log_time, data=data,
                                  publish_time=pub_time, sequence=seq)
                    self._seq[cid] = seq
                    self._counts[topic] += 1
                    if self._t_min is None or log_time < self._t_min:
                        self._t_min = log_time
                    if self._t_max is None or log_time > self._t_max:
                        self._t_max = log_time
                    self._written_upto = ticket
                    if not pending:
                        pending = True
                        last_flush = time.monotonic()
                elif kind == _TOPIC:
                    _, topic, info, schema_text = item
                    sid = self._schemas.get(info.type_name)
                    if sid is None:
                        sid = w.register_schema(name=info.type_name, encoding='ros2msg',
                                                data=schema_text)
                        self._schemas[info.type_name] = sid
                    cid = w.register_channel(
                        topic=topic, message_encoding='cdr', schema_id=sid,
                        metadata={'offered_qos_profiles': info.qos_yaml,
                                  'topic_type_hash': info.type_hash})
                    if cid != info.channel_id:  # pragma: no cover - guards the id prediction
                        raise RuntimeError(f'channel id mismatch for {topic}: {cid} != '
                                           f'{info.channel_id}')
                    self._seq[cid] = 0
                    self._counts[topic] = 0
                elif kind == _META:
                    w.add_metadata(item[1], item[2])
                elif kind == _FLUSH:
                    w.flush()
                    pending = False
                    last_flush = time.monotonic()
                    item[1].set()
                elif kind == _CLOSE:
                    break
            w.add_metadata('rosbag2', {'serialized_metadata': self._bag_metadata_yaml()})
            w.finish()
            if self._fsync:
                try:
                    os.fsync(self._sink.fileno())
                except OSError:
                    pass
            self._sink.close()
            self._closed = True
        except BaseException as exc:  # noqa: B036 - recorded and re-raised in the caller
            self._error = exc
            try:
                self._sink.close()
            except Exception:
                pass
        finally:
            self._done = True
            # wake anyone waiting on a flush that will not happen
            while True:
                try:
                    item = self._q.get_nowait()
                except queue.Empty:
                    break
                if item[0] == _FLUSH:
                    item[1].set()

    def bag_metadata(self) -> dict[str, Any]:
        """rosbag2 ``BagMetadata`` (version 9) of what has been written so far."""
        start = self._t_min if self._t_min is not None else 0
        duration = (self._t_max - self._t_min) if self._t_min is not None else 0
        counts = dict(self._counts)
        total = sum(counts.values())
        topics = []
        for name, info in list(self._topics.items()):
            topics.append({
                'topic_metadata': {
                    'name': name,
                    'type': info.type_name,
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': _profiles_for_metadata(info.qos_profiles),
                    'type_description_hash': info.type_hash,
                },
                'message_count': counts.get(name, 0),
            })
        return {
            'version': BAG_METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': total,
            'topics_with_message_count': topics,
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self._path.name],
            'files': [{
                'path': self._path.name,
                'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': duration},
                'message_count': total,
            }],
            'custom_data': dict(self._custom_data) or None,
            'ros_distro': ROS_DISTRO,
        }

    def _bag_metadata_yaml(self) -> str:
        return yaml.safe_dump(self.bag_metadata(), sort_keys=False, default_flow_style=False,
                              width=1 << 30, allow_unicode=True)

    # ------------------------------------------------------------------ context manager
    def __enter__(self) -> McapRunWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = 'closed' if self._closed else 'open'
        return f'McapRunWriter({str(self._path)!r}, {state}, {self.message_count} messages)'


# --------------------------------------------------------------------------- reader

class RawMessage(NamedTuple):
    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


class DecodedMessage(NamedTuple):
    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    msg: Any


_RECORD_READERS = {
    Opcode.SCHEMA: Schema.read,
    Opcode.CHANNEL: Channel.read,
    Opcode.CHUNK: Chunk.read,
    Opcode.METADATA: Metadata.read,
    Opcode.FOOTER: Footer.read,
}


class McapReadError(McapError):
    """A log that cannot be read where its summary says its data are (a corrupted file): the
    underlying error (KeyError, zstandard's ZstdError, MemoryError, a CRC mismatch ...) as
    one McapError, so a caller can fall back to the linear scan (``McapRunReader(path,
    use_summary=False)``) or report it."""


class CorruptedRecord(NamedTuple):
    """What :func:`_scan_stream` yields for a record it skips as broken (its body does not
    parse, a chunk fails to decompress or its CRC): where it is and how long."""

    offset: int
    length: int


def _scan_records(path: Path) -> Iterator[Any]:
    """Complete top-level records (chunks broken up) of an MCAP file, in file order.

    Stops silently at the end of data and at the first incomplete record (a file cut by a
    crash, or a length field larger than the rest of the file). Skips a record whose body does
    not parse and a chunk that fails to decompress or fails its CRC (a corrupted file): the
    record's length still frames it, so what follows is read; a :class:`CorruptedRecord` is
    yielded in its place, for the reader to count. Uses its own file handle.
    """
    with open(path, 'rb') as f:
        yield from _scan_stream(f)


def _stream_size(f) -> int:
    try:
        return os.fstat(f.fileno()).st_size
    except (AttributeError, OSError, ValueError):   # not a real file (BytesIO)
        here = f.tell()
        size = f.seek(0, os.SEEK_END)
        f.seek(here)
        return size


def _scan_stream(f) -> Iterator[Any]:
    if f.read(MAGIC_SIZE) != MCAP_MAGIC:
        raise McapError('not an MCAP file (bad magic)')
    size = _stream_size(f)
    while True:
        head = f.read(9)
        if len(head) < 9:
            return
        opcode = head[0]
        length = int.from_bytes(head[1:], 'little')
        if length > size - f.tell():
            # truncated record (the writer died while writing it) or a corrupted length: never
            # ask read() for more than the file holds (a corrupted one is up to 2**64 bytes)
            return
        offset = f.tell() - 9
        body = f.read(length)
        if len(body) < length:
            return
        reader = Message.read if opcode == Opcode.MESSAGE else _RECORD_READERS.get(opcode)
        if reader is None:
            continue
        try:
            if opcode == Opcode.MESSAGE:
                record = reader(ReadDataStream(BytesIO(body)), length)
            else:
                record = reader(ReadDataStream(BytesIO(body)))
            inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else None
        except Exception:  # a corrupted body (any error of the parsers or of zstd/lz4): skip it
            yield CorruptedRecord(offset, 9 + length)
            continue
        if inner is not None:
            yield from inner
        else:
            yield record
            if isinstance(record, Footer):
                return


class McapRunReader:
    """Read an MCAP run log, via its summary if valid (and ``use_summary``), else by a tolerant
    linear scan. Via the summary, chunk CRCs are checked and a file that cannot be read where
    the summary points raises :class:`McapReadError`."""

    def __init__(self, path: str | os.PathLike, *, use_summary: bool = True):
        self._path = Path(os.fspath(path))
        try:
            self._f = open(self._path, 'rb')
        except OSError as exc:
            raise OSError(exc.errno, f'cannot open MCAP file {self._path}: '
                          f'{exc.strerror or exc}', str(self._path)) from exc
        self._summary = None
        self._scan_cache: dict[str, Any] | None = None
        self._corrupted: dict[int, int] = {}     # offset -> length of each skipped record
        self._stored, self._stored_read = None, False     # _stored_summary, read once
        try:
            if self._f.read(MAGIC_SIZE) != MCAP_MAGIC:
                raise McapError(f'{self._path} is not an MCAP file (bad magic)')
            self._f.seek(0)
            self._reader = SeekingReader(self._f, validate_crcs=True)
            try:
                self._summary = self._reader.get_summary() if use_summary else None
            except Exception:
                self._summary = None
            if self._summary is not None and self._summary.statistics is None:
                self._summary = None
        except BaseException:
            self._f.close()
            raise

    # ------------------------------------------------------------------ basics
    @property
    def path(self) -> Path:
        return self._path

    @property
    def has_summary(self) -> bool:
        """True for a cleanly closed file; False after a crash (data read by linear scan)."""
        return self._summary is not None

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> McapRunReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def header(self):
        """The MCAP Header record (profile, library)."""
        return self._reader.get_header()

    def _scan(self) -> dict[str, Any]:
        if self._scan_cache is None:
            schemas, channels, metadata, counts = {}, {}, [], {}
            for rec in _scan_records(self._path):
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Metadata):
                    metadata.append(rec)
                elif isinstance(rec, Message):
                    counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                elif isinstance(rec, CorruptedRecord):
                    self._corrupted[rec.offset] = rec.length
            self._scan_cache = {'schemas': schemas, 'channels': channels,
                                'metadata': metadata, 'counts': counts}
        return self._scan_cache

    def _schemas_channels(self):
        if self._summary is not None:
            return self._summary.schemas, self._summary.channels
        s = self._scan()
        return s['schemas'], s['channels']

    @staticmethod
    def _type_of(schemas, channel) -> str:
        schema = schemas.get(channel.schema_id)
        return schema.name if schema is not None else ''

    def topics(self) -> dict[str, str]:
        """topic -> type name."""
        schemas, channels = self._schemas_channels()
        return {c.topic: self._type_of(schemas, c) for c in channels.values()}

    def channel_types(self) -> dict[str, list[tuple[str, str]]]:
        """topic -> ``(type name, message encoding)`` of each of its channels (a file may hold
        several channels of one topic; a channel without schema has type name '')."""
        schemas, channels = self._schemas_channels()
        out: dict[str, list[tuple[str, str]]] = {}
        for c in channels.values():
            out.setdefault(c.topic, []).append((self._type_of(schemas, c), c.message_encoding))
        return out

    def _read_error(self, exc: BaseException) -> McapReadError:
        return McapReadError(f'{self._path}: {type(exc).__name__}: {exc}')

    def channel_metadata(self) -> dict[str, dict[str, str]]:
        """topic -> channel metadata (``offered_qos_profiles``, ``topic_type_hash``)."""
        _, channels = self._schemas_channels()
        return {c.topic: dict(c.metadata) for c in channels.values()}

    def message_counts(self) -> dict[str, int]:
        """topic -> number of messages (from the summary statistics, or counted by scan)."""
        schemas, channels = self._schemas_channels()
        if self._summary is not None:
            per = self._summary.statistics.channel_message_counts
        else:
            per = self._scan()['counts']
        out: dict[str, int] = {}
        for cid, ch in channels.items():
            out[ch.topic] = out.get(ch.topic, 0) + int(per.get(cid, 0))
        return out

    def _stored_summary(self):
        """The file's summary with its statistics, read once, whether or not the file is read
        through it (a file read by scan because a chunk is corrupted may still have one); None
        when there is none (a killed writer) or it cannot be read."""
        if self._summary is not None:
            return self._summary
        if not self._stored_read:
            self._stored_read = True
            try:
                summary = self._reader.get_summary()
            except Exception:
                summary = None
            if summary is not None and summary.statistics is not None:
                self._stored = summary
        return self._stored

    def closed_cleanly(self) -> bool:
        """Whether the file ends with a readable summary (its writer closed it), however it is
        being read."""
        return self._stored_summary() is not None

    def corrupted(self) -> dict[str, Any] | None:
        """What a scan of the file skipped as broken so far: ``{"records", "bytes",
        "messages_read", "messages_in_summary"}`` (the messages the scan found, and those the
        file's summary statistics count if they can still be read, else None: the difference is
        what was lost), or None if the file was read through its summary or nothing was
        skipped."""
        if not self._corrupted:
            return None
        summary = self._stored_summary()
        total = int(summary.statistics.message_count) if summary is not None else None
        return {'records': len(self._corrupted), 'bytes': sum(self._corrupted.values()),
                'messages_read': sum(self._scan()['counts'].values()),
                'messages_in_summary': total}

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records, name -> dict (a later record of the same name wins)."""
        if self._summary is not None and self._summary.metadata_indexes:
            try:
                records = list(self._reader.iter_metadata())
            except Exception as exc:
                raise self._read_error(exc) from exc
        else:
            records = self._scan()['metadata']
        return {m.name: dict(m.metadata) for m in records}

    def bag_metadata(self) -> dict[str, Any] | None:
        """The parsed rosbag2 ``serialized_metadata`` (None if the file was never closed)."""
        text = self.metadata().get('rosbag2', {}).get('serialized_metadata')
        return yaml.safe_load(text) if text else None

    # ------------------------------------------------------------------ messages
    def iter_raw(self, topics: Iterable[str] | str | None = None, *,
                 log_time_order: bool = True) -> Iterator[RawMessage]:
        """Raw CDR messages; in log-time order (ties in file order) or in file order."""
        if isinstance(topics, str):
            topics = [topics]
        wanted = None if topics is None else set(topics)
        if self._summary is not None:
            schemas = self._summary.schemas
            messages = self._reader.iter_messages(
                topics=None if wanted is None else list(wanted), log_time_order=log_time_order)
            while True:
                # a corrupted file fails here in many ways (a KeyError for a channel id, a
                # ZstdError, a CRC mismatch, a MemoryError for a corrupted size): one error type
                try:
                    schema, channel, message = next(messages)
                except StopIteration:
                    return
                except Exception as exc:
                    raise self._read_error(exc) from exc
                yield RawMessage(channel.topic, schema.name if schema is not None else
                                 self._type_of(schemas, channel), message.log_time,
                                 message.publish_time, bytes(message.data))
        gen = self._iter_scan(wanted)
        if log_time_order:
            yield from sorted(gen, key=lambda m: m.log_time_ns)  # sorted() is stable
        else:
            yield from gen

    def _iter_scan(self, wanted: set[str] | None) -> Iterator[RawMessage]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for rec in _scan_records(self._path):
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, CorruptedRecord):
                self._corrupted[rec.offset] = rec.length
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None:
                    continue
                if wanted is not None and ch.topic not in wanted:
                    continue
                yield RawMessage(ch.topic, self._type_of(schemas, ch), rec.log_time,
                                 rec.publish_time, bytes(rec.data))

    def iter_messages(self, topics: Iterable[str] | str | None = None, *,
                      log_time_order: bool = True) -> Iterator[DecodedMessage]:
        """Messages decoded with rclpy into the real message classes."""
        for raw in self.iter_raw(topics, log_time_order=log_time_order):
            yield DecodedMessage(raw.topic, raw.type_name, raw.log_time_ns,
                                 raw.publish_time_ns, deserialize(raw.data, raw.type_name))


def read_raw(path: str | os.PathLike, topics: Iterable[str] | str | None = None, *,
             log_time_order: bool = True) -> Iterator[RawMessage]:
    """Yield (topic, type_name, log_time_ns, publish_time_ns, cdr_bytes) of a run log."""
    with McapRunReader(path) as r:
        yield from r.iter_raw(topics, log_time_order=log_time_order)


def read_tolerantly(read):
    """``read(use_summary)``: first through the file's summary, and when that meets a
    corrupted file (:class:`McapReadError`) once more by the linear scan, which skips the
    broken records and chunks (``McapRunReader(path, use_summary=False)``)."""
    try:
        return read(True)
    except McapReadError:
        return read(False)


def replay_records(path: str | os.PathLike, topics=None):
    """``(channel types, channel metadata, [(log_time_ns, topic, cdr_bytes)], corrupted,
    closed)`` of a log, for replaying it (``topics``: only these), read as
    :func:`read_tolerantly` does; the channel types as :meth:`McapRunReader.channel_types`
    gives them (type and encoding per channel), ``corrupted`` and ``closed`` as
    :meth:`McapRunReader.corrupted` and :meth:`McapRunReader.closed_cleanly`."""
    def read(use_summary):
        with McapRunReader(path, use_summary=use_summary) as reader:
            records = [(m.log_time_ns, m.topic, m.data) for m in reader.iter_raw(topics)]
            return (reader.channel_types(), reader.channel_metadata(), records,
                    reader.corrupted(), reader.closed_cleanly())
    return read_tolerantly(read)


def read_messages(path: str | os.PathLike, topics: Iterable[str] | str | None = None, *,
                  log_time_order: bool = True) -> Iterator[DecodedMessage]:
    """Yield (topic, type_name, log_time_ns, publish_time_ns, ros_msg) of a run log."""
    with McapRunReader(path) as r:
        yield from r.iter_messages(topics, log_time_order=log_time_order)


def read_metadata(path: str | os.PathLike) -> dict[str, dict[str, str]]:
    """All metadata records of a run log, name -> dict."""
    with McapRunReader(path) as r:
        return r.metadata()
