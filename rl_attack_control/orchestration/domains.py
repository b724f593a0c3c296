"""ROS domains for ``run``: one run a domain on a machine, held by a lock file per domain."""
from __future__ import annotations

import fcntl
import os
from pathlib import Path
import random
import stat
import tempfile
import time


LOCK_DIR_VARIABLE = 'RL_ATTACK_CONTROL_LOCK_DIR'


#: the private domains ``run`` picks from when none is given
PRIVATE_DOMAINS = range(1, 102)


MAX_DOMAIN_ID = 232


#: RTPS's default port mapping (PB + DG * domain, every DDS vendor's default): a participant of
#: a domain binds UDP ports in the domain's block of DOMAIN_GAIN ports
PORT_BASE, DOMAIN_GAIN = 7400, 250


def bound_udp_ports() -> set:
    """Return the local UDP ports bound on this machine (``/proc/net/udp``, ``udp6``)."""
    ports = set()
    for table in ('/proc/net/udp', '/proc/net/udp6'):
        try:
            with open(table) as lines:
                next(lines, None)                       # the header
                for line in lines:
                    local = line.split()[1]             # address:port in hex
                    ports.add(int(local.rsplit(':', 1)[1], 16))
        except (OSError, IndexError, ValueError):
            continue
    return ports


def domain_has_participants(domain_id: int, ports=None) -> bool:
    """
    Tell whether a DDS participant of the domain is up on this machine.

    Any process's, rl-attack-control's or not (a robot's driver, another test suite started
    with the domain by hand, which takes no lock): one of the domain's ports is bound.
    """
    first = PORT_BASE + DOMAIN_GAIN * int(domain_id)
    ports = bound_udp_ports() if ports is None else ports
    return any(first <= port < first + DOMAIN_GAIN for port in ports)


def domain_lock_path(domain_id: int) -> Path:
    """
    Return the lock file of a domain: one file per domain in ``/tmp``.

    In ``/tmp`` whatever ``$TMPDIR`` says, shared by every user and job of the machine (DDS
    domains are too); ``$RL_ATTACK_CONTROL_LOCK_DIR`` moves it (tests).
    """
    folder = os.environ.get(LOCK_DIR_VARIABLE) or ('/tmp' if os.path.isdir('/tmp')
                                                   else tempfile.gettempdir())
    return Path(folder) / f'rl_attack_control_domain_{int(domain_id)}.lock'


class _Unusable(Exception):
    """A domain's lock file this process cannot use (another user's, private; not a file)."""


def _try_lock(domain_id: int):
    """
    Return an open, flock-ed descriptor of the domain's lock file, or None while held.

    None while another ``run`` (or a node it started) holds it; _Unusable when the file cannot
    be used. The lock lasts as long as a descriptor: ``run`` passes it to its nodes, so it is
    free once the last ends.
    """
    path = domain_lock_path(domain_id)
    # no symlinks (a planted one would have the pid written through it), no blocking open (a
    # planted FIFO would hang)
    flags = os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
    try:
        try:
            fd = os.open(path, flags | os.O_RDWR, 0o666)
        except PermissionError:       # another user's file: locking needs no write access
            fd = os.open(path, (flags & ~os.O_CREAT) | os.O_RDONLY)
    except OSError as exc:
        raise _Unusable(f'{path}: {exc.strerror or exc}') from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode) or info.st_nlink != 1:
            raise _Unusable(f'{path}: not a plain file')
        mine = info.st_uid == os.geteuid()
        if mine:
            os.fchmod(fd, 0o666)      # whatever the umask: other users' runs must open it too
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    except BaseException as exc:
        os.close(fd)
        if isinstance(exc, OSError):
            raise _Unusable(f'{path}: {exc.strerror or exc}') from None
        raise
    if mine:
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f'{os.getpid()}\n'.encode())
        except OSError:
            pass
    return fd


def domain_held(domain_id: int) -> bool:
    """Tell whether a ``run`` (or a node it started) holds the domain's lock now."""
    try:
        fd = _try_lock(domain_id)
    except _Unusable:
        return False
    if fd is None:
        return True
    os.close(fd)
    return False


def _holder(domain_id: int) -> str:
    """
    Return ' (pid N: command)' of a process holding the domain's lock file open.

    The process is ``run`` or a node of its, found through ``/proc/*/fd``; '' when none can
    be seen (another user's).
    """
    try:
        target = os.stat(domain_lock_path(domain_id))
    except OSError:
        return ''
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            for fd in (entry / 'fd').iterdir():
                try:
                    info = os.stat(fd)
                except OSError:
                    continue
                if (info.st_dev, info.st_ino) == (target.st_dev, target.st_ino):
                    command = (entry / 'cmdline').read_bytes().split(b'\0')
                    shown = ' '.join(os.path.basename(c.decode(errors='replace'))
                                     for c in command[:3] if c)
                    return f' (pid {entry.name}: {shown})'
        except OSError:
            continue
    return ''


def claim_domain(requested):
    """
    Claim ``(domain_id, lock fd)`` for this run, so that two runs never share a domain.

    Two runs on one machine never share a domain (their nodes would take each other's
    messages: a plant stepping on another run's commands). A domain given by ``--domain-id``
    or ``$ROS_DOMAIN_ID`` that another ``run`` holds is a ValueError naming it; without one,
    the first free private domain in a random order (the lock file is
    :func:`domain_lock_path`; nodes started by hand take no lock).
    """
    source = '--domain-id'
    if requested is None and os.environ.get('ROS_DOMAIN_ID'):
        source, requested = '$ROS_DOMAIN_ID', os.environ['ROS_DOMAIN_ID']
    if requested is not None:
        try:
            domain_id = int(requested)
        except ValueError:
            raise ValueError(f'{source}: expected an integer 0..{MAX_DOMAIN_ID}, got '
                             f'{requested!r}') from None
        if not 0 <= domain_id <= MAX_DOMAIN_ID:
            raise ValueError(f'{source}: expected 0..{MAX_DOMAIN_ID} (the domains Fast DDS can '
                             f'map to ports), got {domain_id}')
        try:
            fd = _try_lock(domain_id)
        except _Unusable as exc:
            raise ValueError(f"{source}: cannot take ROS_DOMAIN_ID={domain_id}'s lock: {exc}; "
                             f'give another --domain-id') from None
        if fd is None:
            raise ValueError(f'{source}: ROS_DOMAIN_ID={domain_id} is in use by another '
                             f'rl-attack-control run{_holder(domain_id)}; two runs on one domain '
                             f"would take each other's messages: give another --domain-id, or "
                             f'unset ROS_DOMAIN_ID to get a free private one')
        return domain_id, fd
    return _claim_private()


def _claim_private():
    """Claim the first free private domain in a random order: ``(domain_id, lock fd)``."""
    order = list(PRIVATE_DOMAINS)
    random.Random(os.getpid() ^ time.time_ns()).shuffle(order)
    ports = bound_udp_ports()
    for domain_id in order:
        if domain_has_participants(domain_id, ports):
            continue                  # another program's participants: not private
        try:
            fd = _try_lock(domain_id)
        except _Unusable:
            continue                  # someone else's private file: not ours to take
        if fd is not None:
            return domain_id, fd
    raise ValueError(f'every private ROS_DOMAIN_ID ({PRIVATE_DOMAINS.start}..'
                     f'{PRIVATE_DOMAINS.stop - 1}) is in use by another rl-attack-control run '
                     f'or has DDS participants: give one with --domain-id')


def free_domain() -> int:
    """
    Return a private domain no run holds and no participant uses now, without claiming it.

    For a caller that starts nodes itself on ``$ROS_DOMAIN_ID`` (``make test``).
    """
    domain_id, fd = _claim_private()
    os.close(fd)
    return domain_id


if __name__ == '__main__':
    # run as a file (stdlib only), before the package's requirements are installed
    print(free_domain())
