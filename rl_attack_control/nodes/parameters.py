"""Parameters of the suite's nodes: declaring them (with a descriptor and range checks), the
ones every node shares, and the check of values given for parameters no node declares."""
from __future__ import annotations

import difflib
from pathlib import Path

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterValueException, ParameterUninitializedException
from rclpy.parameter import Parameter

from ..io.scenarios import find_scenario, scenario_places

#: values of the ``executor`` parameter; see :func:`.process.make_executor`
EXECUTORS = ("events", "single_threaded")
DEFAULT_EXECUTOR = "events"


#: every parameter some node of the suite declares (test_graph keeps this in step with
#: the ``self.param`` calls): a name of another node, in a params file shared by nodes, is not a
#: misspelling of one of this node's
SUITE_PARAMETERS = frozenset({
    "ack_timeout", "command_timeout", "discovery_period", "discovery_timeout", "effort_limit",
    "exclude", "executor", "expect_adversarial_input", "expect_nodes", "finish_timeout",
    "input", "joints", "loop", "metadata", "mode", "niceness", "on_stale", "output",
    "overrides", "rate", "realtime_priority", "recorder_progress_topic", "recorder_window",
    "scenario", "scenario_file", "stale_timeout", "state_bound", "status_period",
    "step_timeout", "time_source", "topics", "use_diagnostics", "wait_for_peers",
    "wait_for_subscribers"})


#: parameters rclpy or ROS tools handle themselves (quality-of-service overrides and the like)
OTHER_PARAMETER_PREFIXES = ("qos_overrides.", "use_sim_time", "start_type_description_service")


#: why use_sim_time true is refused (at start: exit 2; at runtime: the set fails)
SIM_TIME_REFUSED = ("not supported: the suite's timers (status, watchdogs, realtime periods) run "
                    "on the wall clock, and lockstep time is the step each message carries "
                    "(SPEC §2); /clock is published for other nodes. On /clock they would wait "
                    "for a clock the plant only starts once they are up")


class ConfigError(ValueError):
    """A parameter is wrong; the node exits with code 2."""


def resolve_scenario_path(path: str) -> Path:
    """A scenario path as given, else relative to CWD, the package share dir, the source tree
    (:func:`..io.scenarios.find_scenario`); ConfigError naming where it looked."""
    found = find_scenario(path)
    if found.is_file():
        return found
    places = ", ".join(str(p) for p in scenario_places())
    raise ConfigError(f"scenario_file {path!r} not found (looked in: {places})")


def descriptor(description, *, read_only=True, floating=None, integer=None, constraints=""):
    d = ParameterDescriptor(description=description, read_only=read_only,
                            additional_constraints=constraints)
    if floating is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(floating[0]),
                                                     to_value=float(floating[1]), step=0.0)]
    if integer is not None:
        d.integer_range = [IntegerRange(from_value=int(integer[0]), to_value=int(integer[1]), step=1)]
    return d


def parse_counts(entries, what="wait_for_subscribers"):
    out = {}
    for entry in entries or []:
        name, sep, count = str(entry).rpartition("=")
        if not sep or not name:
            raise ConfigError(f"{what}: expected 'topic=count', got {entry!r}")
        try:
            out[name.strip()] = int(count)
        except ValueError:
            raise ConfigError(f"{what}: count of {name!r} is not an integer: {count!r}") from None
    return out



class DeclaresParameters:
    """The parameter side of :class:`.base.SuiteNode` (a mixin over rclpy's Node)."""

    def param(self, name, default, description, **kw):
        """Declare a parameter; list defaults may be empty (typed by ``type_``)."""
        type_ = kw.pop("type_", None)
        desc = descriptor(description, **kw)
        if type_ is not None:
            self.declare_parameter(name, type_, desc)
            try:
                value = self.get_parameter(name).value
            except ParameterUninitializedException:
                value = None
            return list(default) if value is None else value
        if isinstance(default, float):
            # a double that also takes an integer (-p rate:=2): rclpy checks the range of a
            # double only, so it is checked here too; the descriptor keeps it for `param describe`
            desc.dynamic_typing = True
            low, high = kw.get("floating") or (-float("inf"), float("inf"))
            try:
                value = self.declare_parameter(name, default, desc).value
            except InvalidParameterValueException:
                given = self._parameter_overrides.get(name)
                value = given.value if given is not None else default
                raise ConfigError(f"{name}: must be in [{low}, {high}], got {value}") from None
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{name}: expected a number, got {value!r}")
            value = float(value)
            if not low <= value <= high:
                raise ConfigError(f"{name}: must be in [{low}, {high}], got {value}")
            return value
        return self.declare_parameter(name, default, desc).value

    def _declare_common(self):
        self.scenario_text = self.param(
            "scenario", "", "resolved scenario as a YAML string (yaml.safe_dump of load_scenario); "
            "takes precedence over scenario_file")
        self.scenario_file = self.param(
            "scenario_file", "", "scenario YAML file; relative paths are looked up in the CWD, "
            "the package share directory, then the source tree")
        self.overrides = self.param("overrides", [], "'key=value' overrides applied to "
                                    "scenario_file, as --set", type_=Parameter.Type.STRING_ARRAY)
        self.joints_param = self.param("joints", [], "joint names, in state order "
                                       "(default: the scenario's plant.joints)",
                                       type_=Parameter.Type.STRING_ARRAY)
        self.mode_param = self.param("mode", "", "'lockstep' or 'realtime' (default: the scenario's "
                                     "timing.mode)", constraints="lockstep | realtime | empty")
        self.wait_for = parse_counts(self.param(
            "wait_for_subscribers", self.default_wait_for(),
            "'topic=count': wait until each of these publishers has matched count subscriptions "
            "before the first message", type_=Parameter.Type.STRING_ARRAY))
        self.discovery_timeout = self.param("discovery_timeout", 0.0, "seconds to wait for "
                                            "wait_for_subscribers (0 = forever)",
                                            floating=(0.0, 3600.0))
        self.status_period = self.param("status_period", 1.0, "seconds between ~/sent_counts and "
                                        "~/rejected publications", floating=(0.01, 60.0))
        self.wait_for_peers = self.param(
            "wait_for_peers", True, "lockstep: before the first message on a reply link, wait until "
            "every reader the graph knows of is matched and one of them is the node that answers")
        self.ack_timeout = self.param("ack_timeout", 5.0, "seconds to wait, at the end, for "
                                      "reliable subscribers to acknowledge", floating=(0.0, 60.0))
        self.executor_kind = self.param(
            "executor", self.default_executor, "executor that spins this node: 'events' "
            "(rclpy.experimental.EventsExecutor) or 'single_threaded' (SingleThreadedExecutor)",
            constraints=" | ".join(EXECUTORS))
        if self.executor_kind not in EXECUTORS:
            raise ConfigError(f"executor: expected one of {', '.join(EXECUTORS)}, "
                              f"got {self.executor_kind!r}")
        self.realtime_priority = self.param(
            "realtime_priority", 0, "realtime mode: SCHED_FIFO priority of every thread of this "
            "node's process (0 = normal scheduling)", integer=(0, 99))

    def check_unknown_parameters(self):
        """A value given (params file, ``-p``) for a parameter the node does not declare is a
        ConfigError when it looks like a misspelt one (``comand_timeout``), else a warning: a
        params file shared by several nodes (``/**``) may carry another node's parameters."""
        if self._parameters_checked:
            return
        self._parameters_checked = True
        if self.get_parameter("use_sim_time").value is True:
            raise ConfigError(f"use_sim_time: {SIM_TIME_REFUSED}")
        declared = set(self._parameters)
        for name in sorted(set(self._parameter_overrides) - declared):
            if name.startswith(OTHER_PARAMETER_PREFIXES):
                continue
            close = difflib.get_close_matches(name, declared, n=1, cutoff=0.8)
            if close and name not in SUITE_PARAMETERS:
                raise ConfigError(f"{name}: not a parameter of {self.get_name()}; did you mean "
                                  f"{close[0]!r}? (`ros2 param list` names them all)")
            self.get_logger().warning(f"ignoring parameter {name!r}: not a parameter of "
                                      f"{self.get_name()} (another node's, in a shared file?)")

    def _refuse_sim_time(self, parameters):
        """rclpy's own ``use_sim_time`` is not read-only like the suite's parameters: set true
        at runtime it switched the node's timers to /clock and froze it without a word."""
        for parameter in parameters:
            if parameter.name == "use_sim_time" and parameter.value is not False:
                return SetParametersResult(successful=False, reason=SIM_TIME_REFUSED)
        return SetParametersResult(successful=True)
