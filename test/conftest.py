"""Test-session environment shared by every test file.

Runs at import, before any test module imports rclpy, so that:
- each pytest process talks on a DDS domain of its own (ROS_DOMAIN_ID, 1..100 picked from the
  pid unless already set, e.g. by `make test`), with discovery limited to this machine;
- ament_index_python finds the message packages installed in this interpreter's prefix
  (the venv is an ament prefix: share/ament_index).
"""
import os
import random
import sys

if not os.environ.get('ROS_DOMAIN_ID'):
    os.environ['ROS_DOMAIN_ID'] = str(random.Random(os.getpid()).randint(1, 100))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

_prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
if sys.prefix not in _prefixes:
    os.environ['AMENT_PREFIX_PATH'] = os.pathsep.join([sys.prefix, *_prefixes])


import pytest  # noqa: E402  (after the environment is set, before any test imports rclpy)


@pytest.fixture
def ros(tmp_path, request):
    """(node, executor, processes): a test node in an rclpy context of its own, and a process
    group that is stopped afterwards. The node is named by the module's TEST_NODE_NAME."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from suite_helpers import Processes

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(getattr(request.module, 'TEST_NODE_NAME', 'test_node'), context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    procs = Processes(tmp_path)
    try:
        yield node, executor, procs
    finally:
        procs.stop_all()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
