"""
Progress bars with an ETA (tqdm) on a terminal only.

Quiet when stderr is not a TTY (a log file, CI, a pipe), so that nothing but the verbs' own
lines lands there.
"""
from __future__ import annotations

import sys

from tqdm import tqdm


class Progress:
    """``with Progress(total, 'runs') as bar: bar.update_to(done)``; a no-op off a terminal."""

    def __init__(self, total, unit, description='', initial=0, stream=None):
        stream = sys.stderr if stream is None else stream
        self.bar = None
        if getattr(stream, 'isatty', lambda: False)():
            self.bar = tqdm(total=total, unit=unit, desc=description, initial=initial,
                            file=stream, smoothing=0.1, leave=False)

    def update_to(self, done):
        if self.bar is not None and done > self.bar.n:
            self.bar.update(done - self.bar.n)

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
