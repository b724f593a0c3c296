"""
A process exit that needs no GIL: a POSIX timer whose own thread calls ``_exit(code)``.

A shutdown hung inside C code that holds the GIL stops every Python thread, a watchdog's
too. glibc runs a ``SIGEV_THREAD`` timer's function in a thread of its own, outside Python,
and passes it the timer's ``sigval``: with ``_exit`` as the function and the exit code as the
value, the process ends with the node's own code. Linux and glibc only; elsewhere
:func:`exit_later` returns None and the caller keeps its other backstop.
"""
from __future__ import annotations

import ctypes
import ctypes.util

CLOCK_MONOTONIC = 1
SIGEV_THREAD = 2


class _Timespec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [('it_interval', _Timespec), ('it_value', _Timespec)]


class _SigevThread(ctypes.Structure):
    _fields_ = [('function', ctypes.c_void_p), ('attribute', ctypes.c_void_p)]


class _SigevUnion(ctypes.Union):
    _fields_ = [('pad', ctypes.c_int * 12), ('thread', _SigevThread)]


class _Sigevent(ctypes.Structure):
    # glibc's struct sigevent on 64-bit Linux: 64 bytes
    _fields_ = [('value', ctypes.c_void_p), ('signo', ctypes.c_int), ('notify', ctypes.c_int),
                ('un', _SigevUnion)]


def _libc():
    for name in (None, ctypes.util.find_library('c'), 'librt.so.1'):
        try:
            lib = ctypes.CDLL(name, use_errno=True)
            lib.timer_create, lib.timer_settime, lib.timer_delete, lib._exit
        except (OSError, AttributeError):
            continue
        return lib
    return None


def exit_later(seconds: float, code: int):
    """
    Arm a timer that ends the process with ``code`` after ``seconds``; return its disarm.

    The returned callable deletes the timer. None where no such timer can be made (not
    Linux/glibc, or 32-bit).
    """
    if ctypes.sizeof(_Sigevent) != 64 or ctypes.sizeof(ctypes.c_void_p) != 8:
        return None
    libc = _libc()
    if libc is None:
        return None
    event = _Sigevent()
    event.value = int(code) & 0xFF
    event.notify = SIGEV_THREAD
    event.un.thread.function = ctypes.cast(libc._exit, ctypes.c_void_p).value
    timer = ctypes.c_void_p()
    if libc.timer_create(CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)) != 0:
        return None
    whole = int(seconds)
    when = _Itimerspec(_Timespec(0, 0), _Timespec(whole, int((seconds - whole) * 1e9)))
    if libc.timer_settime(timer, 0, ctypes.byref(when), None) != 0:
        libc.timer_delete(timer)
        return None

    def disarm():
        libc.timer_delete(timer)

    return disarm
