"""
Test-session environment shared by every test file.

Runs at import, before any test module imports rclpy, so that:
- each pytest process talks on a DDS domain of its own (ROS_DOMAIN_ID, a private one no run
  holds and no participant uses, unless already set, e.g. by `make test`), with discovery
  limited to this machine;
- ament_index_python finds the message packages installed in this interpreter's prefix
  (the venv is an ament prefix: share/ament_index);
- the tests' own DDS writers have the suite's Fast DDS profile (a 50 ms heartbeat, as every
  node has; Fast DDS reads it once, at the first participant), so that a sample a stopped
  recorder missed is repaired within its signal drain (0.3 s without messages), not after it.
"""
import os
import sys
import time

from rl_attack_control.orchestration import domains

if not os.environ.get('ROS_DOMAIN_ID'):
    os.environ['ROS_DOMAIN_ID'] = str(domains.free_domain())
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

_prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
if sys.prefix not in _prefixes:
    os.environ['AMENT_PREFIX_PATH'] = os.pathsep.join([sys.prefix, *_prefixes])


from rl_attack_control.nodes.process import ensure_fastdds_profile  # noqa: E402, I100

ensure_fastdds_profile()

import pytest  # noqa: E402, I100  (after the environment is set, before any test imports rclpy)


@pytest.fixture
def ros(tmp_path, request):
    """
    Provide a test node, its executor, and a process group stopped afterwards.

    (node, executor, processes): a test node in an rclpy context of its own, and a process
    group that is stopped afterwards. The node is named by the module's TEST_NODE_NAME.
    """
    from suite_helpers import rclpy_test_node

    with rclpy_test_node(getattr(request.module, 'TEST_NODE_NAME', 'test_node'), tmp_path) as ros:
        yield ros


#: s a test waits after its end for the nodes of a run it started to let the domain go
DOMAIN_RELEASE_TIMEOUT = 30.0


@pytest.fixture(autouse=True)
def domain_released_after_each_test():
    """
    Wait after each test until no node of a run it started holds the test domain.

    A test that kills its ``run`` (a failure, a timeout) leaves the nodes to shut down
    on their own (SIGTERM from the kernel, a few seconds of acknowledgements): the next test's
    ``run`` on the same domain would be refused meanwhile. A poll with a long deadline; past it
    the next run names the holder.
    """
    yield
    domain = int(os.environ['ROS_DOMAIN_ID'])
    deadline = time.monotonic() + DOMAIN_RELEASE_TIMEOUT
    while domains.domain_held(domain) and time.monotonic() < deadline:
        time.sleep(0.1)


#: times an integration test that failed is run again: those start real DDS processes on a
#: machine they share, and a rerun is reported (with the failed attempt's traceback), not hidden
INTEGRATION_RERUNS = 1


def pytest_configure(config):
    if config.pluginmanager.hasplugin('rerunfailures'):
        config.option.rerun_show_tracebacks = True


def pytest_collection_modifyitems(config, items):
    if not config.pluginmanager.hasplugin('rerunfailures'):
        return
    for item in items:
        if 'integration' in item.path.parts and item.get_closest_marker('flaky') is None:
            item.add_marker(pytest.mark.flaky(reruns=INTEGRATION_RERUNS))
