"""
A node's process: exit codes, executor, Fast DDS profile, scheduling and ``main``.

Exit codes, the executor that spins it, the Fast DDS profile, thread scheduling, and a
``main`` that shuts down cleanly on SIGINT/SIGTERM (teardown with a deadline).
"""
from __future__ import annotations

import faulthandler
import gc
import os
from pathlib import Path
import signal
import sys
import tempfile
import threading
import traceback

import rclpy
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from .exit_timer import exit_later
from .parameters import ConfigError, DEFAULT_EXECUTOR
from ..core.scenario import ScenarioError

EXIT_OK, EXIT_ERROR, EXIT_CONFIG, EXIT_DISCOVERY, EXIT_STALL = 0, 1, 2, 3, 4
EXIT_UNSAFE = 5


#: s a node's shutdown (executor, node, rclpy) may take before the process exits anyway
TEARDOWN_TIMEOUT = 10.0


#: Fast DDS writer profile: a 50 ms heartbeat period instead of the default 3 s, so that the
#: acknowledgements a node waits for before exiting (``finish``) arrive at once. Used only when
#: the environment names no profile file of its own.
FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="rl_attack_control_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def ensure_fastdds_profile(env=os.environ) -> str | None:
    """
    Point ``FASTRTPS_DEFAULT_PROFILES_FILE`` at :data:`FASTDDS_PROFILE`; return the file used.

    Unless the caller set a profile file (or another RMW is selected). Returns the file used,
    or None.
    """
    if any(env.get(v) for v in PROFILE_VARIABLES):
        return None
    rmw = env.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    if not rmw.startswith('rmw_fastrtps'):
        return None
    path = Path(tempfile.gettempdir()) / f'rl_attack_control_fastdds_{os.getuid()}.xml'
    try:
        if not path.is_file() or path.read_text() != FASTDDS_PROFILE:
            tmp = path.with_name(f'{path.name}.{os.getpid()}')
            tmp.write_text(FASTDDS_PROFILE)
            os.replace(tmp, path)
    except OSError:
        return None
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(path)
    return str(path)


def for_each_thread(apply):
    """
    Call ``apply(tid)`` for every thread of this process.

    Linux schedules threads one by one: a policy or nice value set on one thread does not
    reach those already started. Threads that ended meanwhile are skipped. Returns (tids
    done, the first other error or None), stopping at that error.
    """
    try:
        tasks = [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        tasks = [0]
    done = []
    for task in tasks:
        try:
            apply(task)
        except ProcessLookupError:
            continue
        except (OSError, AttributeError) as exc:
            return done, exc
        done.append(task)
    return done, None


def make_executor(kind, node=None):
    """
    Make the executor: ``events`` or ``single_threaded``.

    ``events``: rclpy.experimental.EventsExecutor (callbacks dispatched from rmw events in
    C++, no wait set rebuilt per spin: a lockstep step costs markedly less, see
    benchmarks/loop_rate.py); ``single_threaded``: rclpy.executors.SingleThreadedExecutor.
    Falls back to the latter (with a warning) when this rclpy has no EventsExecutor.
    """
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            if node is not None:
                node.get_logger().warning('this rclpy has no rclpy.experimental.EventsExecutor; '
                                          'using the SingleThreadedExecutor')
        else:
            return EventsExecutor()
    return SingleThreadedExecutor()


def run_node(factory, args=None) -> int:
    """Rclpy.init, build the node, spin until it is done or a signal arrives, shut down."""
    held = {'node': None, 'executor': None, 'handlers': {}}
    code = EXIT_ERROR
    try:
        code = _run_node(factory, args, held)
        return code
    finally:
        _teardown(held, code)


def _run_node(factory, args, held) -> int:
    stop = {'sig': None}
    ensure_fastdds_profile()

    def handler(signum, _frame):
        stop['sig'] = signum

    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:       # rcl's RCLError: a command line it cannot parse (-p, -r, ...)
        print(f"[ERROR] [{getattr(factory, 'node_name', factory.__name__)}]: bad command line "
              f'arguments: {exc}', file=sys.stderr)
        return EXIT_CONFIG
    held['handlers'] = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        node = held['node'] = factory()
    # NameValidationException: a topic parameter (recorder_progress_topic, a remap target)
    # that is no valid ROS name
    except (ConfigError, ScenarioError, ParameterException, NameValidationException,
            OSError) as exc:
        print(f"[ERROR] [{getattr(factory, 'node_name', factory.__name__)}]: {exc}",
              file=sys.stderr)
        return EXIT_CONFIG
    except Exception:
        print(f"[ERROR] [{getattr(factory, 'node_name', factory.__name__)}]: cannot start:\n"
              + traceback.format_exc(), file=sys.stderr)
        return EXIT_ERROR
    try:
        node.check_unknown_parameters()
    except ConfigError as exc:
        print(f'[ERROR] [{node.get_name()}]: {exc}', file=sys.stderr)
        return EXIT_CONFIG
    executor = held['executor'] = make_executor(
        getattr(node, 'executor_kind', DEFAULT_EXECUTOR), node)
    executor.add_node(node)
    node.apply_realtime_priority()
    # Everything built so far (modules, the scenario, rclpy) lives as long as the node: keep
    # it out of the cyclic collector, whose full collections would otherwise scan it all, a
    # pause of tens of milliseconds in the middle of a control loop.
    gc.collect()
    gc.freeze()
    try:
        while not node.done and stop['sig'] is None:
            node.spin_once(executor, 0.1)
    except (ConfigError, ScenarioError) as exc:
        node.get_logger().error(str(exc))
        return EXIT_CONFIG
    except Exception:
        node.get_logger().error('unhandled error:\n' + traceback.format_exc())
        return EXIT_ERROR
    if node.done:
        return node.exit_code
    return node.on_signal(stop['sig'])


def _teardown(held, code):
    """
    Tear down the node's outputs (the recorder's MCAP) first, then the executor, node, rclpy.

    The EventsExecutor marks the node's entities in use: a node destroyed under it was seen
    spinning at 100 % CPU in destroy_node for minutes after SIGTERM, an orphan holding its run's
    domain. Whatever rclpy does, the process ends within TEARDOWN_TIMEOUT s of the outputs being
    closed (TEARDOWN_TIMEOUT + 2 s if the hang holds the GIL), with the node's exit code.
    """
    node = held['node']
    name = 'node'
    if node is not None:
        name = node.get_name()          # not once destruction has begun: it raises then
        try:
            node.close_outputs()        # files first, outside the time limit
        except Exception as exc:
            print(f'[ERROR] [{name}]: while closing its outputs: {exc}', file=sys.stderr)

    def give_up():
        try:
            print(f'[ERROR] [{name}]: shutting down took more than {TEARDOWN_TIMEOUT:g} s: '
                  f'exiting', file=sys.stderr)
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)

    sys.stdout.flush()
    sys.stderr.flush()
    watchdog = threading.Timer(TEARDOWN_TIMEOUT, give_up)
    watchdog.daemon = True
    watchdog.start()
    # Should a hang hold the GIL (the watchdog thread needs it), faulthandler's own C thread
    # dumps the stacks, and a libc timer ends the process with the node's code; where there
    # is no such timer, faulthandler exits itself (code 1).
    disarm = exit_later(TEARDOWN_TIMEOUT + 2.0, code)
    faulthandler.dump_traceback_later(TEARDOWN_TIMEOUT + 1.0, exit=disarm is None)
    try:
        if held['executor'] is not None:
            try:
                held['executor'].shutdown()
            except Exception:
                pass
        if node is not None:
            try:
                node.destroy_node()
            except Exception:
                pass
        rclpy.try_shutdown()
        for s, h in held['handlers'].items():
            signal.signal(s, h)
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        watchdog.cancel()
        faulthandler.cancel_dump_traceback_later()
        if disarm is not None:
            disarm()


def console_main(factory, args=None):
    """For ``if __name__ == '__main__'``: exit with the node's code."""
    os.environ.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    sys.exit(run_node(factory, args))
