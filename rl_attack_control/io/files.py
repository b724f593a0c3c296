"""Files a verb writes: checked before anything runs, metrics as JSON (SPEC §4)."""
from __future__ import annotations

import errno
import json
import math
import os
from pathlib import Path
import stat
import sys
import tempfile


def _clean(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def check_writable(path, option, *, regular=False) -> None:
    """
    Check that ``path`` (given as ``option``) can be written before anything runs.

    ``path`` (given as ``option``) can be written before anything runs: its directory is
    made, and it is no directory; an existing file must be writable, and (``regular``) a
    regular file, not a device or FIFO (``--out /dev/null`` ran the whole suite, then failed);
    a new one must be creatable there, which is asked of the file system with a temporary file
    beside it (``os.access`` says yes in /proc). An existing target itself is never opened
    (a FIFO would block or see an end of file), and nothing is left behind.
    Raises OSError naming the option and the path (exit 2).
    """
    path = Path(path).expanduser()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OSError(exc.errno, f'{option} {path}: cannot create the directory {path.parent}: '
                                 f'{exc.strerror or exc}') from None
    if path.is_dir():
        raise OSError(errno.EISDIR, f'{option} {path}: is a directory')
    if path.exists():
        if not stat.S_ISREG(path.stat().st_mode):
            if regular:
                raise OSError(errno.EINVAL, f'{option} {path}: not a regular file')
            return                                # /dev/stdout, a FIFO: written as it is
        if not os.access(path, os.W_OK):
            raise OSError(errno.EACCES, f'{option} {path}: not writable (permission denied)')
        return
    where = path.resolve().parent if os.path.lexists(path) else path.parent   # a dangling link
    try:
        with tempfile.TemporaryFile(dir=where):
            pass
    except OSError as exc:
        raise OSError(exc.errno, f'{option} {path}: cannot be written: '
                                 f'{exc.strerror or exc}') from None


def write_metrics(metrics: dict, path) -> Path:
    """Write SPEC §4 metrics as JSON (non-finite numbers become null, JSON has no NaN)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_clean(metrics), indent=2) + '\n')
    return path


def same_file(a, b) -> bool:
    """
    Tell whether two paths name one file.

    Whether two paths name one file (so that writing one would destroy the other): links
    and other spellings included; False when either is unset.
    """
    if not a or not b:
        return False
    a, b = Path(a).expanduser(), Path(b).expanduser()
    try:
        return a.samefile(b)
    except OSError:
        return a.resolve() == b.resolve()     # one of them does not exist (yet)


def say_wrote(what: str, metrics_path=None) -> None:
    """
    Say ``wrote <what>`` for a file a verb wrote besides its metrics.

    ``wrote <what>`` for a file a verb wrote besides its metrics: on stdout when the metrics
    go to a file, else on stderr, so that stdout then holds nothing but their JSON.
    """
    print(f'wrote {what}', file=sys.stdout if metrics_path else sys.stderr)


def emit_metrics(metrics: dict, path=None) -> None:
    """
    Write the metrics to ``path`` or print them as JSON on stdout.

    What every verb does with its metrics: write them to ``path`` (and say so), or print them
    as JSON on stdout, non-finite numbers as null in both cases. A learner that has not
    converged is said on stderr (the ``convergence`` block's warnings).
    """
    for warning in metrics.get('convergence', {}).get('warnings', ()):
        print(f'rl-attack-control: warning: {warning}', file=sys.stderr)
    if path:
        write_metrics(metrics, path)
        print(f'wrote {path}')
    else:
        print(json.dumps(_clean(metrics), indent=2))
