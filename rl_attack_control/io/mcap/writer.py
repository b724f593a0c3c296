"""
Writing MCAP run logs in the rosbag2 (Jazzy) layout without rosbag2.

One concern, the threaded crash-safe writer (:class:`McapRunWriter`), hence its length.

Writing (:class:`McapRunWriter`): profile ``ros2``; one ``ros2msg`` schema per message type
holding the full definition text of :func:`rl_attack_control.io.mcap.msgdefs.message_definition`;
one ``cdr`` channel per topic whose metadata carries ``offered_qos_profiles`` (rosbag2 Jazzy
YAML, see :func:`qos_profile_yaml`) and ``topic_type_hash``; the raw CDR bytes as received;
caller metadata records (written at once, so they survive a crash); and on close a ``rosbag2``
metadata record (``serialized_metadata``: rosbag2 ``BagMetadata`` version 9) and the summary.

Crash behaviour: every completed chunk (``chunk_size`` bytes, or older than ``flush_interval``
seconds of wall clock, or on :meth:`McapRunWriter.flush`) goes straight to the OS with one
``write`` call (no user-space buffering), so a SIGKILL loses at most the open chunk (and what
was still queued). Such a file has no summary; :class:`.reader.McapRunReader` then scans it
linearly and returns every complete record. All mcap work runs in a background thread, so SIGINT's
``KeyboardInterrupt`` or a raising signal handler cannot corrupt the file, and
:meth:`McapRunWriter.close` is safe to call from a signal handler.

Reading: :mod:`.reader`; the QoS YAML: :mod:`.qos_yaml`.

Only rclpy's serialization functions and the ament index are used from ROS (no ``rclpy.init``).
"""

from __future__ import annotations

import atexit
from collections.abc import Mapping
import functools
import operator
import os
from pathlib import Path
import queue
import sys
import threading
import time
from typing import Any, NamedTuple
import weakref

from mcap import writer as _mcap_writer
import yaml

from .msgdefs import message_definition, type_hash
from .qos_yaml import _profiles_for_metadata, normalize_qos_yaml, qos_profile_yaml
from ... import __version__
from ...protocol.serialization import normalize_type_name

__all__ = [
    'DEFAULT_CHUNK_SIZE',
    'McapRunWriter',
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
    """
    Write one run to an MCAP file that rosbag2, rosbags, mcap_ros2 and Foxglove can open.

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
        """Return True once the summary is written and the file closed."""
        return self._closed

    @property
    def counts(self) -> dict[str, int]:
        """
        Return the message count per topic.

        Messages accepted by :meth:`write` while open; once closed, exactly the messages in
        the file (a copy).
        """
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
        """Return the registered topics: topic -> type name."""
        return {t: info.type_name for t, info in self._topics.items()}

    def has_topic(self, topic: str) -> bool:
        """Whether ``topic`` is registered (without building :attr:`topics`: per message)."""
        return topic in self._topics

    @property
    def error(self) -> BaseException | None:
        """Return the exception that stopped the background writer, if any."""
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
        """
        Register ``topic`` (schema once per type, one channel per topic); return channel id.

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
        """
        Queue the raw CDR bytes of one message; False if the writer is already closed.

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
        """
        End the open chunk and hand everything queued so far to the OS; wait for it.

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
        """
        Write everything queued, the rosbag2 metadata record and the summary; close the file.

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
        """Rosbag2 ``BagMetadata`` (version 9) of what has been written so far."""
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
