"""``rl-attack-control run``: the node suite as separate processes over DDS, recorded to MCAP.

What it does:

1. load and validate the scenario (with ``--set`` overrides), exactly as ``simulate`` does;
2. write one ROS params file per node into a temporary directory, each holding the resolved
   scenario as the ``scenario`` string parameter, plus the discovery expectations of the graph
   (``wait_for_subscribers``: how many subscriptions each publisher must have matched before the
   run starts, see :mod:`rl_attack_control.nodes.common`);
3. start, as separate processes (``<venv>/bin/<node>`` when installed as console scripts, else
   ``python -m rl_attack_control.nodes.<node>``)::

       recorder   --ros-args --params-file DIR/recorder.yaml
       controller --ros-args --params-file DIR/controller.yaml
                  [-r joint_states:=/attacker/joint_states
                   -r effort_controller/commands:=/controller/commands]     (with attacks)
       attacker   --ros-args --params-file DIR/attacker.yaml                (with attacks)
       plant      --ros-args --params-file DIR/plant.yaml

   on a private ``ROS_DOMAIN_ID`` (``--domain-id``, else ``$ROS_DOMAIN_ID``, else a free one of
   1..101 in a random order; one ``run`` a domain on a machine, see :func:`claim_domain`) with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and, unless the caller set one, a
   Fast DDS profile file (``FASTRTPS_DEFAULT_PROFILES_FILE``) whose only setting is a 50 ms
   heartbeat period for reliable writers, so the final acknowledgements come at once instead
   of after Fast DDS's default 3 s; the environment variable ``RL_ATTACK_CONTROL_EXECUTOR``
   (``events`` | ``single_threaded``), when set, becomes the ``executor`` parameter of the
   loop's nodes (plant, controller, attacker; the recorder keeps its own default,
   ``single_threaded``, for the DDS source timestamps);
4. wait: the plant starts stepping once every node is matched, every node exits 0 when the
   run is done (plant: after the final state; controller/attacker: on the final state;
   recorder: when every node's final ``~/sent_counts`` has been matched by what it received);
5. read the MCAP back and compute the SPEC §4 metrics from it with ``report``'s
   :func:`~rl_attack_control.api.report.metrics_from_mcap` (true state from /joint_states, x_d
   from /controller/reference, the applied effort from /effort_controller/commands, the weights
   from /controller/weights; of several messages for one step, the earliest published one the
   nodes' parsers accept), plus the ``timing`` block measured by the plant (/plant/timing) and
   the ``recorder`` block {``complete``, ``received``, ``lost``} (messages sent by the nodes
   that the recorder did not write); a log that misses steps is an error. The nodes' refusal
   and safety counts are :func:`suite_counters` (printed, not in the metrics).

If a node exits with an error (or the run exceeds ``--timeout``, or SIGINT/SIGTERM arrives),
the other nodes are stopped with SIGINT (the recorder last, so it finishes the MCAP), the failing
node's exit code and last log lines are printed, and the command exits non-zero. Node logs are
kept in the temporary directory (printed) when something failed or when the environment variable
``RL_ATTACK_CONTROL_KEEP_LOGS`` is set, removed otherwise.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from ..core import wire
from .common import Interrupted, check_writable, load_scenario_saying, signals_interrupt
from ..nodes.common import EXECUTORS, FASTDDS_PROFILE, PROFILE_VARIABLES

NODES = ("recorder", "controller", "attacker", "plant")
START_ORDER = ("recorder", "controller", "attacker", "plant")
CONTROLLER_REMAPS = {"joint_states": wire.TAMPERED_JOINT_STATES,
                     "effort_controller/commands": wire.CONTROLLER_COMMANDS}
EXECUTOR_VARIABLE = "RL_ATTACK_CONTROL_EXECUTOR"   # 'events' | 'single_threaded' for every node
LINGER = 20.0          # s: once one node has exited 0, the others must follow within this
STOP_GRACE = 5.0       # s: SIGINT to exit, before SIGKILL


# ---------------------------------------------------------------------------- graph

def run_topics(attacked: bool, detection: bool = False):
    """Every topic a run records (``detection``: the scenario has a detection block)."""
    topics = [wire.CLOCK, wire.JOINT_STATES, wire.COMMANDS, wire.REFERENCE, wire.WEIGHTS,
              wire.DIAGNOSTICS, wire.DETECTION if detection else None,
              wire.ADVERSARIAL_INPUT if attacked else None,
              wire.TAMPERED_JOINT_STATES if attacked else None,
              wire.CONTROLLER_COMMANDS if attacked else None, wire.INJECTED if attacked else None,
              "/plant/timing", "/diagnostics"]
    nodes = ["/plant", "/controller"] + (["/attacker"] if attacked else [])
    for node in nodes:
        topics += [f"{node}/sent_counts", f"{node}/rejected"]
    topics += ["/plant/safety", "/controller/safety"]
    return [t for t in topics if t], nodes


def node_parameters(scenario: dict, attacked: bool, mcap_path: Path, metadata: dict,
                    executor: str | None = None, observers: int = 0,
                    realtime_priority: int = 0):
    """ROS parameters of each node of a run (the contents of the generated params files).
    ``executor`` sets the loop nodes' ``executor`` parameter (None: the nodes' default; the
    recorder always keeps its own, see nodes/recorder.py).
    ``observers``: subscribers outside the suite (a detector, rqt, ``ros2 topic echo``) that every
    control link (plant/controller/attacker state and command publishers) must have matched, on
    top of the suite's, before the first step (``run --observers``). ``realtime_priority``: the
    loop nodes' (plant, controller, attacker) ``realtime_priority`` parameter (``run
    --realtime-priority``; SCHED_FIFO in realtime mode, see nodes/common.py); the recorder then
    keeps its normal priority (niceness 0) so that it still gets the CPU the loop leaves."""
    text = yaml.safe_dump(scenario, sort_keys=False)
    mode = scenario["timing"]["mode"]
    common = {"scenario": text, "mode": mode, "discovery_timeout": 60.0}
    loop = dict(common)                  # plant, controller, attacker
    if executor is not None:
        loop["executor"] = executor
    if realtime_priority:
        loop["realtime_priority"] = int(realtime_priority)
        common = dict(common, niceness=0)   # the recorder
    detection = scenario.get("detection") is not None
    topics, nodes = run_topics(attacked, detection)
    link = 2 + int(observers)            # a control link's readers: its consumer, the recorder, ...
    # how many subscriptions each publisher must have matched before the run starts
    # (the recorder subscribes to everything; see nodes/common.py for the causal chain)
    if attacked:
        plant_wait = [f"joint_states={link}", "/clock=1", "/diagnostics=1"]   # attacker, recorder
        worst = any(a["type"] == "worst_case" for a in scenario["attack"])
        controller_wait = [f"effort_controller/commands={link}",  # -> /controller/commands: attacker, recorder
                           f"~/diagnostics={2 if worst else 1}",  # the attacker reads it for worst_case
                           "~/weights=1", "~/reference=1", "/diagnostics=1"]
        attacker_wait = [f"~/joint_states={link}", f"effort_controller/commands={link}",
                         f"plant/adversarial_input={link}", "~/injected=1"]
    else:
        plant_wait = [f"joint_states={link}", "/clock=1", "/diagnostics=1"]   # controller, recorder
        controller_wait = [f"effort_controller/commands={link}", "~/diagnostics=1", "~/weights=1",
                           "~/reference=1", "/diagnostics=1"]
        attacker_wait = []
    if detection:
        controller_wait.append("~/detection=1")                  # the recorder
    params = {
        "plant": dict(loop, wait_for_subscribers=plant_wait, expect_adversarial_input=attacked,
                      step_timeout=60.0),
        "controller": dict(loop, wait_for_subscribers=controller_wait),
        "recorder": dict(common, output=str(mcap_path), topics=topics, expect_nodes=nodes,
                         finish_timeout=10.0, metadata=yaml.safe_dump(metadata)),
    }
    if attacked:
        params["attacker"] = dict(loop, wait_for_subscribers=attacker_wait)
    return params


def executable(name: str):
    """The node's executable: ``lib/rl_attack_control/<name>`` of the package's ament prefix
    (what ``ros2 run`` starts), else the console script next to this Python (a venv) if it is
    ours, else ``python -m``. A system Python's ``/usr/bin/controller`` is somebody else's."""
    from .common import PACKAGE, package_prefix
    prefix = package_prefix()
    here = Path(__file__).resolve()
    # a sourced colcon install's executables only when this code is that install's (a venv
    # beside a sourced workspace runs its own nodes, not the workspace's older ones)
    candidates = [] if prefix is None or not here.is_relative_to(prefix.resolve()) else \
        [prefix / "lib" / PACKAGE / name]
    candidates.append(Path(sys.executable).parent / name)
    for script in candidates:
        if script.is_file() and os.access(script, os.X_OK) and _is_ours(script, name):
            return [str(script)]
    return [sys.executable, "-m", f"rl_attack_control.nodes.{name}"]


def _is_ours(script: Path, name: str) -> bool:
    """Whether an executable is this package's entry point for node ``name``: a console
    script names its module (pip) or its distribution (setuptools' entry-point scripts, as
    colcon installs them) in its first lines."""
    try:
        with open(script, "rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    return f"rl_attack_control.nodes.{name}".encode() in head or (
        (b"rl-attack-control" in head or b"rl_attack_control" in head) and name.encode() in head)


def command_line(name: str, params_file: Path, attacked: bool):
    cmd = executable(name) + ["--ros-args", "--params-file", str(params_file)]
    if name == "controller" and attacked:
        for src, dst in CONTROLLER_REMAPS.items():
            cmd += ["-r", f"{src}:={dst}"]
    return cmd


def node_environment(domain_id: int, workdir: Path):
    env = dict(os.environ)
    if not any(env.get(v) for v in PROFILE_VARIABLES):
        profile = workdir / "fastdds.xml"
        profile.write_text(FASTDDS_PROFILE)
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        env["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, *prefixes])
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    env.setdefault("RCUTILS_CONSOLE_OUTPUT_FORMAT", "[{severity}] [{name}]: {message}")
    return env


LOCK_DIR_VARIABLE = "RL_ATTACK_CONTROL_LOCK_DIR"
#: the private domains ``run`` picks from when none is given
PRIVATE_DOMAINS = range(1, 102)
MAX_DOMAIN_ID = 232


def domain_lock_path(domain_id: int) -> Path:
    """One file per domain in ``/tmp`` whatever ``$TMPDIR`` says, shared by every user and job of
    the machine (DDS domains are too); ``$RL_ATTACK_CONTROL_LOCK_DIR`` moves it (tests)."""
    folder = os.environ.get(LOCK_DIR_VARIABLE) or ("/tmp" if os.path.isdir("/tmp")
                                                   else tempfile.gettempdir())
    return Path(folder) / f"rl_attack_control_domain_{int(domain_id)}.lock"


class _Unusable(Exception):
    """A domain's lock file this process cannot use (another user's, private; not a file)."""


def _try_lock(domain_id: int):
    """An open, flock-ed descriptor of the domain's lock file, or None while another ``run``
    (or a node it started) holds it; _Unusable when the file cannot be used. The lock lasts as
    long as a descriptor: ``run`` passes it to its nodes, so it is free once the last ends."""
    import fcntl
    import stat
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
        raise _Unusable(f"{path}: {exc.strerror or exc}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode) or info.st_nlink != 1:
            raise _Unusable(f"{path}: not a plain file")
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
            raise _Unusable(f"{path}: {exc.strerror or exc}") from None
        raise
    if mine:
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
        except OSError:
            pass
    return fd


def _holder(domain_id: int) -> str:
    """' (pid N: command)' of a process holding the domain's lock file open (``run`` or a node
    of its), found through ``/proc/*/fd``; '' when none can be seen (another user's)."""
    try:
        target = os.stat(domain_lock_path(domain_id))
    except OSError:
        return ""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            for fd in (entry / "fd").iterdir():
                try:
                    info = os.stat(fd)
                except OSError:
                    continue
                if (info.st_dev, info.st_ino) == (target.st_dev, target.st_ino):
                    command = (entry / "cmdline").read_bytes().split(b"\0")
                    shown = " ".join(os.path.basename(c.decode(errors="replace"))
                                     for c in command[:3] if c)
                    return f" (pid {entry.name}: {shown})"
        except OSError:
            continue
    return ""


def claim_domain(requested):
    """``(domain_id, lock fd)`` for this run, so that two runs on one machine never share a
    domain (their nodes would take each other's messages: a plant stepping on another run's
    commands). A domain given by ``--domain-id`` or ``$ROS_DOMAIN_ID`` that another ``run``
    holds is a ValueError naming it; without one, the first free private domain in a random
    order (the lock file is :func:`domain_lock_path`; nodes started by hand take no lock)."""
    source = "--domain-id"
    if requested is None and os.environ.get("ROS_DOMAIN_ID"):
        source, requested = "$ROS_DOMAIN_ID", os.environ["ROS_DOMAIN_ID"]
    if requested is not None:
        try:
            domain_id = int(requested)
        except ValueError:
            raise ValueError(f"{source}: expected an integer 0..{MAX_DOMAIN_ID}, got "
                             f"{requested!r}") from None
        if not 0 <= domain_id <= MAX_DOMAIN_ID:
            raise ValueError(f"{source}: expected 0..{MAX_DOMAIN_ID} (the domains Fast DDS can "
                             f"map to ports), got {domain_id}")
        try:
            fd = _try_lock(domain_id)
        except _Unusable as exc:
            raise ValueError(f"{source}: cannot take ROS_DOMAIN_ID={domain_id}'s lock: {exc}; "
                             f"give another --domain-id") from None
        if fd is None:
            raise ValueError(f"{source}: ROS_DOMAIN_ID={domain_id} is in use by another "
                             f"rl-attack-control run{_holder(domain_id)}; two runs on one domain "
                             f"would take each other's messages: give another --domain-id, or "
                             f"unset ROS_DOMAIN_ID to get a free private one")
        return domain_id, fd
    order = list(PRIVATE_DOMAINS)
    random.Random(os.getpid() ^ time.time_ns()).shuffle(order)
    for domain_id in order:
        try:
            fd = _try_lock(domain_id)
        except _Unusable:
            continue                  # someone else's private file: not ours to take
        if fd is not None:
            return domain_id, fd
    raise ValueError(f"every private ROS_DOMAIN_ID ({PRIVATE_DOMAINS.start}.."
                     f"{PRIVATE_DOMAINS.stop - 1}) is in use by another rl-attack-control run: "
                     f"give one with --domain-id")


# ---------------------------------------------------------------------------- processes

def _die_with_parent():
    """In the child before exec (Linux): SIGTERM it when ``run`` dies, even by SIGKILL, so no node
    outlives the command (the nodes shut down cleanly on SIGTERM; the recorder closes its file)."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)        # PR_SET_PDEATHSIG
    except Exception:
        pass


def describe_exit(code) -> str:
    """'exit code 3', or 'killed by SIGKILL (exit code -9)' for a signal."""
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"killed by {name} (exit code {code})"
    if code is not None and code > 128:
        try:
            return f"exit code {code} (stopped by {signal.Signals(code - 128).name})"
        except ValueError:
            pass
    return f"exit code {code}"


class Suite:
    """The node processes of one run."""

    def __init__(self, workdir: Path, env, commands, keep_fds=()):
        self.workdir, self.env, self.commands = workdir, env, commands
        self.keep_fds = tuple(keep_fds)      # inherited by every node (the domain's lock)
        self.procs, self.logs, self.exit = {}, {}, {}

    def start(self):
        for name in START_ORDER:
            if name not in self.commands:
                continue
            log = open(self.workdir / f"{name}.log", "wb")
            self.logs[name] = log
            self.procs[name] = subprocess.Popen(self.commands[name], env=self.env, stdout=log,
                                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                                start_new_session=True, pass_fds=self.keep_fds,
                                                preexec_fn=_die_with_parent)

    def poll(self):
        for name, proc in self.procs.items():
            if name not in self.exit:
                code = proc.poll()
                if code is not None:
                    self.exit[name] = code
        return dict(self.exit)

    def running(self):
        self.poll()
        return [n for n in self.procs if n not in self.exit]

    def stop(self, grace=STOP_GRACE):
        """SIGINT the nodes (recorder last), SIGKILL whatever is left after ``grace``."""
        first = [n for n in self.running() if n != "recorder"]
        for name in first:
            self._signal(name, signal.SIGINT)
        self._wait(first, grace)
        if "recorder" in self.running():
            self._signal("recorder", signal.SIGINT)
            self._wait(["recorder"], grace * 2)
        for name in self.running():
            self._signal(name, signal.SIGKILL)
        self._wait(list(self.procs), grace)

    def _signal(self, name, sig):
        try:
            self.procs[name].send_signal(sig)
        except ProcessLookupError:
            pass

    def _wait(self, names, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and any(n in self.running() for n in names):
            time.sleep(0.05)

    def close(self):
        for log in self.logs.values():
            log.close()

    def tail(self, name, lines=15):
        path = self.workdir / f"{name}.log"
        try:
            text = path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join("    " + line for line in text[-lines:])


# ---------------------------------------------------------------------------- metrics

def suite_counters(path) -> dict:
    """What the nodes refused and their safety events, from a run's MCAP: ``rejected``
    {node: {reason: count}} and ``safety`` {node: {kind: count}} (each node's latest
    ``~/rejected`` / ``~/safety``: counts only grow, so the one with the highest step and total),
    and ``foreign`` {topic: messages the recorder wrote that no suite node sent}."""
    from .. import messages
    from ..io.mcap_log import McapRunReader

    best = {"rejected": {}, "safety": {}}
    topics = [f"/{n}/{kind}" for n in ("plant", "controller", "attacker") for kind in best]
    with McapRunReader(path) as reader:
        record = reader.metadata().get("recorder", {})
        for rec in reader.iter_messages(topics):
            node, kind = rec.topic.rsplit("/", 1)
            try:
                step, counts = messages.parse_counters(rec.msg)
            except messages.Rejected:
                continue
            rank = (step, sum(counts.values()))
            if node not in best[kind] or rank >= best[kind][node][0]:
                best[kind][node] = (rank, {k: int(v) for k, v in counts.items()})
    out = {kind: {node: c for node, (_, c) in sorted(table.items())} for kind, table in best.items()}
    out["foreign"] = {k[len("foreign:"):]: int(v) for k, v in sorted(record.items())
                      if k.startswith("foreign:")}
    return out


def summary_lines(counters: dict) -> list:
    """Human-readable lines for the non-zero counts of :func:`suite_counters`."""
    lines = []
    for kind, title in (("rejected", "refused messages"), ("safety", "safety events")):
        for node, counts in counters[kind].items():
            nonzero = {k: v for k, v in counts.items() if v}
            if nonzero:
                lines.append(f"{node} {title}: " + ", ".join(f"{k} {v}" for k, v in nonzero.items()))
    if counters["foreign"]:
        lines.append("in the log but sent by none of the nodes: " + ", ".join(
            f"{t} {c}" for t, c in counters["foreign"].items()))
    return lines


# ---------------------------------------------------------------------------- the verb

def default_output(scenario):
    stamp = _dt.datetime.now().strftime("%Y%m%d_%H%M%S")
    return Path("runs") / f"{scenario['name']}_{stamp}.mcap"


def cmd_run(args) -> int:
    scenario = load_scenario_saying(args.scenario, args.overrides)
    attacked = bool(scenario["attack"])
    out = (Path(args.out) if args.out else default_output(scenario)).resolve()
    check_writable(out, "--out", regular=True)
    executor = os.environ.get(EXECUTOR_VARIABLE) or None
    if executor is not None and executor not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_VARIABLE}={executor!r}: expected one of {', '.join(EXECUTORS)}")
    priority = getattr(args, "realtime_priority", 0) or 0
    if not 0 <= priority <= 99:
        raise ValueError(f"--realtime-priority: expected 0 (off) or a SCHED_FIFO priority 1..99, "
                         f"got {priority}")
    domain_id, domain_lock = claim_domain(getattr(args, "domain_id", None))
    try:
        return _run_on_domain(args, scenario, attacked, out, executor, priority, domain_id,
                              domain_lock)
    finally:
        os.close(domain_lock)


def _run_on_domain(args, scenario, attacked, out, executor, priority, domain_id,
                   domain_lock) -> int:
    timeout = getattr(args, "timeout", None)
    workdir = Path(tempfile.mkdtemp(prefix="rl_attack_control_run_"))
    metadata = {"run": {"command": "run", "scenario_source": str(args.scenario),
                        "overrides": json.dumps(list(args.overrides)),
                        "command_line": json.dumps(sys.argv), "domain_id": str(domain_id)}}
    params = node_parameters(scenario, attacked, out, metadata, executor,
                             getattr(args, "observers", 0) or 0,
                             priority)
    commands = {}
    for name, values in params.items():
        path = workdir / f"{name}.yaml"
        path.write_text(yaml.safe_dump({name: {"ros__parameters": values}}, sort_keys=False))
        commands[name] = command_line(name, path, attacked)
    suite = Suite(workdir, node_environment(domain_id, workdir), commands, keep_fds=[domain_lock])

    stop = {"sig": None}

    def handler(signum, _frame):
        stop["sig"] = signum

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    failure = None
    failed = {}            # nodes that exited with an error on their own (before any stop)
    started = time.monotonic()
    steps = int(round(scenario["timing"]["duration"] / scenario["timing"]["period"]))
    print(f"run {scenario['name']}: {', '.join(n for n in START_ORDER if n in commands)} on "
          f"ROS_DOMAIN_ID={domain_id} ({scenario['timing']['mode']}, {steps} steps)", file=sys.stderr)
    try:
        suite.start()
        first_exit = None
        while True:
            exits = suite.poll()
            failed = {n: c for n, c in exits.items() if c != 0}
            if failed:
                failure = "; ".join(f"{n} {describe_exit(c)}" for n, c in failed.items())
                break
            if len(exits) == len(suite.procs):
                break
            if exits and first_exit is None:
                first_exit = time.monotonic()
            if first_exit is not None and time.monotonic() - first_exit > LINGER:
                failure = (f"{', '.join(suite.running())} still running {LINGER:.0f} s after "
                           f"{', '.join(exits)} finished")
                break
            if stop["sig"] is not None:
                failure = f"stopped by {signal.Signals(stop['sig']).name}"
                break
            if timeout is not None and time.monotonic() - started > timeout:
                failure = f"timeout: the run did not finish within {timeout} s"
                break
            time.sleep(0.05)
    finally:
        if suite.running():
            time.sleep(0.2)            # let the others notice a failure on their own first
            suite.poll()
            suite.stop()
        suite.close()
    try:
        # from here on a signal interrupts what is left (the metrics, the report of a failure);
        # one that came once the nodes were all done is in stop
        with signals_interrupt():
            if failure is None and stop["sig"] is not None:
                raise Interrupted(stop["sig"])
            return _after_run(args, scenario, out, workdir, started, failure, failed, suite, stop)
    except Interrupted as exc:
        if failure is None:
            shutil.rmtree(workdir, ignore_errors=True)
            print(f"rl-attack-control run: interrupted by {signal.Signals(exc.signum).name} "
                  f"while computing the metrics; the run is complete in {out} "
                  f"(rl-attack-control report {out})", file=sys.stderr)
        else:
            print(f"rl-attack-control run: interrupted by {signal.Signals(exc.signum).name}; "
                  f"node logs: {workdir}", file=sys.stderr)
        return 128 + exc.signum
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _after_run(args, scenario, out, workdir, started, failure, failed, suite, stop) -> int:
    """What ``run`` says and writes once its nodes have stopped: the failure and the node logs,
    or the metrics of the complete log (:func:`_finish_run`)."""
    wall = time.monotonic() - started
    if failure is not None:
        print(f"rl-attack-control run: {failure}", file=sys.stderr)
        for name, code in failed.items():
            print(f"  {name}: {describe_exit(code)}; last log lines:\n{suite.tail(name)}",
                  file=sys.stderr)
        stopped = [n for n in suite.procs if n not in failed]
        if stopped:
            print(f"  stopped: {', '.join(f'{n} ({describe_exit(suite.exit.get(n))})' for n in stopped)}",
                  file=sys.stderr)
        print(f"  node logs: {workdir}", file=sys.stderr)
        if out.exists():
            try:
                from ..io.mcap_log import McapRunReader
                with McapRunReader(out) as reader:
                    closed = "with its summary" if reader.has_summary else "without a summary"
            except Exception as exc:          # a damaged file: say so, keep the exit code
                closed = f"unreadable: {exc}"
            print(f"wrote {out} (incomplete run; {closed})")
            try:
                for line in summary_lines(suite_counters(out)):
                    print(f"  {line}", file=sys.stderr)
            except Exception:
                pass
        if stop["sig"] is not None:
            return 128 + stop["sig"]
        return 1

    return _finish_run(args, scenario, out, workdir, wall)


def _finish_run(args, scenario, out, workdir, wall) -> int:
    """The metrics of a finished run, from its log (SPEC §4), its counters, and the output."""
    from .common import emit_metrics, say_wrote
    from .report import metrics_from_mcap

    try:
        metrics = metrics_from_mcap(out, scenario)
        if "incomplete" in metrics:
            raise ValueError(f"it holds {metrics['incomplete']['steps_logged']} of the "
                             f"{metrics['incomplete']['steps_expected']} steps")
    except (ValueError, OSError, LookupError) as exc:
        print(f"rl-attack-control run: cannot compute metrics from {out}: {exc}", file=sys.stderr)
        print(f"  node logs: {workdir}", file=sys.stderr)
        return 1
    # what the log holds that no parser accepts is what the nodes refused: suite_counters, below
    metrics.pop("unreadable_messages", None)
    metrics.setdefault("timing", {})["wall_seconds"] = wall
    from mcap.exceptions import McapError
    try:
        for line in summary_lines(suite_counters(out)):
            print(f"  {line}", file=sys.stderr)
    except (ValueError, OSError, LookupError, McapError):   # the counters are a courtesy
        pass
    if os.environ.get("RL_ATTACK_CONTROL_KEEP_LOGS"):
        print(f"node logs: {workdir}", file=sys.stderr)
    else:
        shutil.rmtree(workdir, ignore_errors=True)
    say_wrote(out, args.metrics)
    emit_metrics(metrics, args.metrics)
    return 0 if metrics["finite"] else 1
