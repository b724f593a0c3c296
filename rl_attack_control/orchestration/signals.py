"""SIGINT and SIGTERM turned into an exception a verb can clean up after."""
from __future__ import annotations

import contextlib
import signal


class Interrupted(BaseException):
    """
    SIGINT or SIGTERM as :func:`signals_interrupt` raises it.

    A BaseException, as KeyboardInterrupt is, so that no ``except Exception`` on the way takes
    it for an error.
    """

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def signals_interrupt():
    """
    Raise :class:`Interrupted` in the main thread on SIGINT and SIGTERM while the block runs.

    A SIGTERM would end the process where it stood: an MCAP without its summary, a traceback
    for SIGINT. Once: after the first, both are ignored, so that a second cannot interrupt
    the cleanup the first began (a log's writer closing its file). The handlers before the
    block are restored after it.
    """
    old = {signal.SIGINT: signal.getsignal(signal.SIGINT),
           signal.SIGTERM: signal.getsignal(signal.SIGTERM)}

    def interrupt(signum, _frame):
        for s in old:
            signal.signal(s, signal.SIG_IGN)
        raise Interrupted(signum)

    for s in old:
        signal.signal(s, interrupt)
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
