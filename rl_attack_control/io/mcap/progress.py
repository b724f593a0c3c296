"""
How far a run log that is still being written has got, read from its chunks' headers.

The recorder's writer (:mod:`.mcap_log`) hands every completed chunk to the OS at once, at
least once a second. Each MCAP record is an opcode byte, a little-endian u64 length and the
body; a Chunk record's body starts with its messages' earliest and latest log times (u64 ns).
:class:`GrowingLog` reads only those headers, from where it stopped the last time, and skips
the chunk bodies: polling a file of any size costs the few records written since. A record
still being written (fewer bytes than its length says) is read again at the next poll.
"""
from __future__ import annotations

import struct

MAGIC = b'\x89MCAP0\r\n'
CHUNK = 0x06
FOOTER = 0x02
_HEADER = struct.Struct('<BQ')
_TIMES = struct.Struct('<QQ')


class GrowingLog:
    """
    Follow the chunks of an MCAP file that is still being written.

    ``poll()`` -> ``(earliest, latest)`` log time in ns of the chunks written so far, or
    None before the first chunk (or while the file does not exist yet).
    """

    def __init__(self, path):
        self.path = path
        self.offset = len(MAGIC)
        self.earliest = self.latest = None
        self.ended = False

    def poll(self):
        if self.ended:
            return self.span()
        try:
            handle = open(self.path, 'rb')
        except OSError:
            return self.span()
        with handle:
            if handle.read(len(MAGIC)) != MAGIC:
                return self.span()
            size = handle.seek(0, 2)
            while self.offset + _HEADER.size <= size:
                handle.seek(self.offset)
                opcode, length = _HEADER.unpack(handle.read(_HEADER.size))
                end = self.offset + _HEADER.size + length
                if end > size:
                    break                   # still being written
                if opcode == FOOTER:
                    self.ended = True
                    break
                if opcode == CHUNK and length >= _TIMES.size:
                    start, stop = _TIMES.unpack(handle.read(_TIMES.size))
                    self.earliest = start if self.earliest is None else min(self.earliest, start)
                    self.latest = stop if self.latest is None else max(self.latest, stop)
                self.offset = end
        return self.span()

    def span(self):
        return None if self.latest is None else (self.earliest, self.latest)
