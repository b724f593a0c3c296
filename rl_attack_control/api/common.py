"""Shared helpers of the verbs: metrics files and the packaged scenario directory."""
from __future__ import annotations

import contextlib
import json
import math
import signal
import sys
from pathlib import Path


def scenario_dir() -> Path:
    """config/scenarios of the source tree, or of the installed share/ directory."""
    here = Path(__file__).resolve().parents[2] / "config" / "scenarios"
    if here.is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory("rl_attack_control")) / "config" / "scenarios"
    except Exception:
        return here


PACKAGE = "rl_attack_control"


def package_prefix():
    """The ament prefix the package is installed in (a colcon install), or None."""
    try:
        from ament_index_python.packages import get_package_prefix
        return Path(get_package_prefix(PACKAGE))
    except Exception:           # not installed through an ament index, or no ament here
        return None


def scenario_places() -> list:
    """Where a relative scenario path is looked for, in order: the working directory, the
    package's share directory (a colcon install: ``config/scenarios/x.yaml`` from anywhere),
    the source tree."""
    places = [Path.cwd()]
    prefix = package_prefix()
    if prefix is not None:
        places.append(prefix / "share" / PACKAGE)
    places.append(Path(__file__).resolve().parents[2])
    return places


def find_scenario(path) -> Path:
    """A scenario path as given, else in the first of :func:`scenario_places` that holds it.
    A path found nowhere is returned as given (its reader then says it does not exist)."""
    candidate = Path(path).expanduser()
    if candidate.is_absolute() or candidate.exists():
        return candidate
    for place in scenario_places()[1:]:          # [0], the working directory: tried above
        if (place / candidate).is_file():
            return place / candidate
    return candidate


def load_scenario_saying(source, overrides=()) -> dict:
    """:func:`~..core.scenario.load_scenario` for a verb: a setting the scenario gives but the
    run will not use is said on stderr (``rl-attack-control: warning: <key>: ...``)."""
    from ..core.scenario import load_scenario
    notes = []
    if isinstance(source, (str, Path)):
        source = find_scenario(source)
    scenario = load_scenario(source, overrides, notes)
    for note in notes:
        print(f"rl-attack-control: warning: {note}", file=sys.stderr)
    return scenario


def corrupted_text(path, corrupted) -> str:
    """One line on what a scan of ``path`` skipped as broken (:meth:`McapRunReader.corrupted`)."""
    return f"{path}: {corrupted_detail(corrupted)}"


def corrupted_detail(corrupted) -> str:
    """:func:`corrupted_text` without the path."""
    lost = ""
    if corrupted.get("messages_in_summary") is not None:
        missing = corrupted["messages_in_summary"] - corrupted["messages_read"]
        lost = (f": {missing} of the {corrupted['messages_in_summary']} messages its summary "
                f"counts are lost")
    return f"{corrupted['records']} corrupted record(s) ({corrupted['bytes']} bytes) skipped{lost}"


class Interrupted(BaseException):
    """SIGINT or SIGTERM as :func:`signals_interrupt` raises it (a BaseException, as
    KeyboardInterrupt is, so that no ``except Exception`` on the way takes it for an error)."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def signals_interrupt():
    """While the block runs, SIGINT and SIGTERM raise :class:`Interrupted` in the main thread
    (a SIGTERM would end the process where it stood: an MCAP without its summary, a traceback
    for SIGINT). Once: after the first, both are ignored, so that a second cannot interrupt
    the cleanup the first began (a log's writer closing its file). The handlers before the
    block are restored after it."""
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


def _clean(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def check_writable(path, option, *, regular=False) -> None:
    """``path`` (given as ``option``) can be written before anything runs: its directory is
    made, and it is no directory; an existing file must be writable, and (``regular``) a
    regular file, not a device or FIFO (``--out /dev/null`` ran the whole suite, then failed);
    a new one must be creatable there, which is asked of the file system with a temporary file
    beside it (``os.access`` says yes in /proc). An existing target itself is never opened
    (a FIFO would block or see an end of file), and nothing is left behind.
    Raises OSError naming the option and the path (exit 2)."""
    import errno
    import os
    import stat
    import tempfile
    path = Path(path).expanduser()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OSError(exc.errno, f"{option} {path}: cannot create the directory {path.parent}: "
                                 f"{exc.strerror or exc}") from None
    if path.is_dir():
        raise OSError(errno.EISDIR, f"{option} {path}: is a directory")
    if path.exists():
        if not stat.S_ISREG(path.stat().st_mode):
            if regular:
                raise OSError(errno.EINVAL, f"{option} {path}: not a regular file")
            return                                # /dev/stdout, a FIFO: written as it is
        if not os.access(path, os.W_OK):
            raise OSError(errno.EACCES, f"{option} {path}: not writable (permission denied)")
        return
    where = path.resolve().parent if os.path.lexists(path) else path.parent   # a dangling link
    try:
        with tempfile.TemporaryFile(dir=where):
            pass
    except OSError as exc:
        raise OSError(exc.errno, f"{option} {path}: cannot be written: "
                                 f"{exc.strerror or exc}") from None


def write_metrics(metrics: dict, path) -> Path:
    """Write SPEC §4 metrics as JSON (non-finite numbers become null, JSON has no NaN)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_clean(metrics), indent=2) + "\n")
    return path


def same_file(a, b) -> bool:
    """Whether two paths name one file (so that writing one would destroy the other): links
    and other spellings included; False when either is unset."""
    if not a or not b:
        return False
    a, b = Path(a).expanduser(), Path(b).expanduser()
    try:
        return a.samefile(b)
    except OSError:
        return a.resolve() == b.resolve()     # one of them does not exist (yet)


def say_wrote(what: str, metrics_path=None) -> None:
    """``wrote <what>`` for a file a verb wrote besides its metrics: on stdout when the metrics
    go to a file, else on stderr, so that stdout then holds nothing but their JSON."""
    print(f"wrote {what}", file=sys.stdout if metrics_path else sys.stderr)


def emit_metrics(metrics: dict, path=None) -> None:
    """What every verb does with its metrics: write them to ``path`` (and say so), or print them
    as JSON on stdout, non-finite numbers as null in both cases. A learner that has not
    converged is said on stderr (the ``convergence`` block's warnings)."""
    for warning in metrics.get("convergence", {}).get("warnings", ()):
        print(f"rl-attack-control: warning: {warning}", file=sys.stderr)
    if path:
        write_metrics(metrics, path)
        print(f"wrote {path}")
    else:
        print(json.dumps(_clean(metrics), indent=2))
