"""
Reading MCAP run logs, by their summary or by a tolerant linear scan.

Reading MCAP run logs: the summary when the file has a valid one, else a linear scan that
stops cleanly at the first incomplete record and counts what it skipped as corrupted.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from io import BytesIO
import os
from pathlib import Path
from typing import Any, NamedTuple

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk, MAGIC_SIZE
import yaml

from .writer import MCAP_MAGIC
from ...protocol.serialization import deserialize

__all__ = [
    'DecodedMessage',
    'McapReadError',
    'McapRunReader',
    'RawMessage',
    'read_messages',
    'read_metadata',
    'read_raw',
    'read_tolerantly',
    'replay_records',
]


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
    """
    A log that cannot be read where its summary says its data are (a corrupted file).

    A log that cannot be read where its summary says its data are (a corrupted file): the
    underlying error (KeyError, zstandard's ZstdError, MemoryError, a CRC mismatch ...) as
    one McapError, so a caller can fall back to the linear scan (``McapRunReader(path,
    use_summary=False)``) or report it.
    """


class CorruptedRecord(NamedTuple):
    """
    A record that :func:`_scan_stream` skips as broken.

    What :func:`_scan_stream` yields for a record it skips as broken (its body does not
    parse, a chunk fails to decompress or its CRC): where it is and how long.
    """

    offset: int
    length: int


def _scan_records(path: Path) -> Iterator[Any]:
    """
    Complete top-level records (chunks broken up) of an MCAP file, in file order.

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
    """
    Read an MCAP run log, via its summary if valid, else by a tolerant linear scan.

    Read an MCAP run log, via its summary if valid (and ``use_summary``), else by a tolerant
    linear scan. Via the summary, chunk CRCs are checked and a file that cannot be read where
    the summary points raises :class:`McapReadError`. ``remap`` {name: recorded topic} reads a
    topic recorded under another name (a robot's ``/arm/joint_states``) as ``name``, everywhere
    this reader gives topics.
    """

    def __init__(self, path: str | os.PathLike, *, use_summary: bool = True,
                 remap: dict[str, str] | None = None):
        self._path = Path(os.fspath(path))
        # remap: name -> the topic it was recorded as; the log's own topic of that name is hidden
        self._as_recorded = dict(remap or {})
        self._as_named = {recorded: name for name, recorded in self._as_recorded.items()}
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
        """
        Return True for a cleanly closed file.

        False after a crash (data read by linear scan).
        """
        return self._summary is not None

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> McapRunReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def header(self):
        """Return the MCAP Header record (profile, library)."""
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

    def _name(self, topic: str) -> str | None:
        """Return the name a recorded topic is read under (None: hidden by a remap)."""
        if topic in self._as_named:
            return self._as_named[topic]
        return None if topic in self._as_recorded else topic

    def _channels(self):
        """Yield ``(name, schemas, channel)`` of every channel the remap does not hide."""
        schemas, channels = self._schemas_channels()
        for cid, channel in channels.items():
            name = self._name(channel.topic)
            if name is not None:
                yield cid, name, schemas, channel

    @staticmethod
    def _type_of(schemas, channel) -> str:
        schema = schemas.get(channel.schema_id)
        return schema.name if schema is not None else ''

    def topics(self) -> dict[str, str]:
        """Return topic -> type name."""
        return {name: self._type_of(schemas, c) for _, name, schemas, c in self._channels()}

    def channel_types(self) -> dict[str, list[tuple[str, str]]]:
        """
        Return the ``(type name, message encoding)`` of each channel of each topic.

        topic -> ``(type name, message encoding)`` of each of its channels (a file may hold
        several channels of one topic; a channel without schema has type name '').
        """
        out: dict[str, list[tuple[str, str]]] = {}
        for _, name, schemas, c in self._channels():
            out.setdefault(name, []).append((self._type_of(schemas, c), c.message_encoding))
        return out

    def _read_error(self, exc: BaseException) -> McapReadError:
        return McapReadError(f'{self._path}: {type(exc).__name__}: {exc}')

    def channel_metadata(self) -> dict[str, dict[str, str]]:
        """Return topic -> channel metadata (``offered_qos_profiles``, ``topic_type_hash``)."""
        return {name: dict(c.metadata) for _, name, _, c in self._channels()}

    def message_counts(self) -> dict[str, int]:
        """Return topic -> number of messages (from the summary statistics, or counted by scan)."""
        if self._summary is not None:
            per = self._summary.statistics.channel_message_counts
        else:
            per = self._scan()['counts']
        out: dict[str, int] = {}
        for cid, name, _, _ in self._channels():
            out[name] = out.get(name, 0) + int(per.get(cid, 0))
        return out

    def _stored_summary(self):
        """
        Return the file's summary with its statistics, read once.

        The file's summary with its statistics, read once, whether or not the file is read
        through it (a file read by scan because a chunk is corrupted may still have one); None
        when there is none (a killed writer) or it cannot be read.
        """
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
        """
        Tell whether the file ends with a readable summary (its writer closed it).

        Whether the file ends with a readable summary (its writer closed it), however it is
        being read.
        """
        return self._stored_summary() is not None

    def corrupted(self) -> dict[str, Any] | None:
        """
        Return what a scan of the file skipped as broken so far.

        What a scan of the file skipped as broken so far: ``{"records", "bytes",
        "messages_read", "messages_in_summary"}`` (the messages the scan found, and those the
        file's summary statistics count if they can still be read, else None: the difference is
        what was lost), or None if the file was read through its summary or nothing was
        skipped.
        """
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
        """
        Return the parsed rosbag2 ``serialized_metadata``.

        None if the file was never closed.
        """
        text = self.metadata().get('rosbag2', {}).get('serialized_metadata')
        return yaml.safe_load(text) if text else None

    # ------------------------------------------------------------------ messages
    def iter_raw(self, topics: Iterable[str] | str | None = None, *,
                 log_time_order: bool = True) -> Iterator[RawMessage]:
        """Raw CDR messages; in log-time order (ties in file order) or in file order."""
        if isinstance(topics, str):
            topics = [topics]
        if topics is None:
            wanted = {c.topic for _, _, _, c in self._channels()} if self._as_recorded else None
        else:
            wanted = {self._as_recorded.get(name, name) for name in topics}
            wanted = {topic for topic in wanted if self._name(topic) is not None}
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
                yield RawMessage(self._name(channel.topic), schema.name if schema is not None else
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
                yield RawMessage(self._name(ch.topic), self._type_of(schemas, ch), rec.log_time,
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
    """
    Call ``read(use_summary)`` through the summary, then by the linear scan if corrupted.

    ``read(use_summary)``: first through the file's summary, and when that meets a
    corrupted file (:class:`McapReadError`) once more by the linear scan, which skips the
    broken records and chunks (``McapRunReader(path, use_summary=False)``).
    """
    try:
        return read(True)
    except McapReadError:
        return read(False)


def replay_records(path: str | os.PathLike, topics=None):
    """
    Return the channels and the raw records of a log, for replaying it.

    ``(channel types, channel metadata, [(log_time_ns, topic, cdr_bytes)], corrupted,
    closed)`` of a log, for replaying it (``topics``: only these), read as
    :func:`read_tolerantly` does; the channel types as :meth:`McapRunReader.channel_types`
    gives them (type and encoding per channel), ``corrupted`` and ``closed`` as
    :meth:`McapRunReader.corrupted` and :meth:`McapRunReader.closed_cleanly`.
    """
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


def corrupted_text(path, corrupted) -> str:
    """One line on what a scan of ``path`` skipped as broken (:meth:`McapRunReader.corrupted`)."""
    return f'{path}: {corrupted_detail(corrupted)}'


def corrupted_detail(corrupted) -> str:
    """:func:`corrupted_text` without the path."""
    lost = ''
    if corrupted.get('messages_in_summary') is not None:
        missing = corrupted['messages_in_summary'] - corrupted['messages_read']
        lost = (f": {missing} of the {corrupted['messages_in_summary']} messages its summary "
                f'counts are lost')
    return f"{corrupted['records']} corrupted record(s) ({corrupted['bytes']} bytes) skipped{lost}"
