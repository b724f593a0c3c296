"""
Parameters of the suite's nodes.

Declaring them (with a descriptor and range checks), the ones every node shares, and the check
of values given for parameters no node declares.
"""
from __future__ import annotations

import difflib
from pathlib import Path

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterValueException, ParameterUninitializedException
from rclpy.parameter import Parameter

from .parameter_spec import node_specs, OTHER_PARAMETER_PREFIXES, SUITE_PARAMETERS
from ..io.scenarios import find_scenario, scenario_places

#: values of the ``executor`` parameter; see :func:`.process.make_executor`
EXECUTORS = ('events', 'single_threaded')
DEFAULT_EXECUTOR = 'events'


#: why changing use_sim_time at runtime is refused (the set fails; at start it is honoured)
SIM_TIME_FIXED = ('use_sim_time is read at start (SPEC §6): set it with -p use_sim_time:=true or '
                  "in the params file; changed at runtime it would move the loop's timers and "
                  'watchdogs to another clock mid-run')


class ConfigError(ValueError):
    """A parameter is wrong; the node exits with code 2."""


def resolve_scenario_path(path: str) -> Path:
    """
    Resolve a scenario path; ConfigError naming where it looked.

    A scenario path as given, else relative to CWD, the package share dir, the source tree
    (:func:`..io.scenarios.find_scenario`).
    """
    found = find_scenario(path)
    if found.is_file():
        return found
    places = ', '.join(str(p) for p in scenario_places())
    raise ConfigError(f'scenario_file {path!r} not found (looked in: {places})')


def descriptor(description, *, read_only=True, floating=None, integer=None, constraints=''):
    d = ParameterDescriptor(description=description, read_only=read_only,
                            additional_constraints=constraints)
    if floating is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(floating[0]),
                                                     to_value=float(floating[1]), step=0.0)]
    if integer is not None:
        d.integer_range = [IntegerRange(from_value=int(integer[0]), to_value=int(integer[1]),
                                        step=1)]
    return d


def parse_counts(entries, what='wait_for_subscribers'):
    out = {}
    for entry in entries or []:
        name, sep, count = str(entry).rpartition('=')
        if not sep or not name:
            raise ConfigError(f"{what}: expected 'topic=count', got {entry!r}")
        try:
            out[name.strip()] = int(count)
        except ValueError:
            raise ConfigError(f'{what}: count of {name!r} is not an integer: {count!r}') from None
    return out


class DeclaresParameters:
    """
    The parameter side of :class:`.base.SuiteNode` (a mixin over rclpy's Node).

    Each parameter is declared from its spec (:mod:`.parameter_spec`, by the node's code name).
    """

    def declare(self, name, default=None):
        """
        Declare parameter ``name`` of this node's spec.

        ``default``: the value computed at start for a spec without a fixed default (read it
        from the spec otherwise).
        """
        spec = node_specs(self.spec_node)[name]
        kw = {}
        if spec.range is not None:
            kw['floating' if spec.type == 'double' else 'integer'] = spec.range
        if spec.constraints:
            kw['constraints'] = spec.constraints
        if spec.type == 'string[]':
            kw['type_'] = Parameter.Type.STRING_ARRAY
        value = spec.default if default is None else default
        if value is None:
            raise TypeError(f'parameter {name}: its spec has no default, the node must give one')
        return self.param(name, value, spec.description, **kw)

    def param(self, name, default, description, **kw):
        """Declare a parameter; list defaults may be empty (typed by ``type_``)."""
        type_ = kw.pop('type_', None)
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
            low, high = kw.get('floating') or (-float('inf'), float('inf'))
            try:
                value = self.declare_parameter(name, default, desc).value
            except InvalidParameterValueException:
                given = self._parameter_overrides.get(name)
                value = given.value if given is not None else default
                raise ConfigError(f'{name}: must be in [{low}, {high}], got {value}') from None
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f'{name}: expected a number, got {value!r}')
            value = float(value)
            if not low <= value <= high:
                raise ConfigError(f'{name}: must be in [{low}, {high}], got {value}')
            return value
        return self.declare_parameter(name, default, desc).value

    def _declare_common(self):
        self.scenario_text = self.declare('scenario')
        self.scenario_file = self.declare('scenario_file')
        self.overrides = self.declare('overrides')
        self.joints_param = self.declare('joints')
        self.mode_param = self.declare('mode')
        self.wait_for = parse_counts(self.declare('wait_for_subscribers', self.default_wait_for()))
        self.discovery_timeout = self.declare('discovery_timeout')
        self.status_period = self.declare('status_period')
        self.wait_for_peers = self.declare('wait_for_peers')
        self.ack_timeout = self.declare('ack_timeout')
        self.executor_kind = self.declare('executor', self.default_executor)
        if self.executor_kind not in EXECUTORS:
            raise ConfigError(f"executor: expected one of {', '.join(EXECUTORS)}, "
                              f'got {self.executor_kind!r}')
        self.realtime_priority = self.declare('realtime_priority')

    def check_unknown_parameters(self):
        """
        Refuse or warn of values given for parameters the node does not declare.

        A value given (params file, ``-p``) for a parameter the node does not declare is a
        ConfigError when it looks like a misspelt one (``comand_timeout``), else a warning: a
        params file shared by several nodes (``/**``) may carry another node's parameters.
        """
        if self._parameters_checked:
            return
        self._parameters_checked = True
        declared = set(self._parameters)
        for name in sorted(set(self._parameter_overrides) - declared):
            if name.startswith(OTHER_PARAMETER_PREFIXES):
                continue
            close = difflib.get_close_matches(name, declared, n=1, cutoff=0.8)
            if close and name not in SUITE_PARAMETERS:
                raise ConfigError(f'{name}: not a parameter of {self.get_name()}; did you mean '
                                  f'{close[0]!r}? (`ros2 param list` names them all)')
            self.get_logger().warning(f'ignoring parameter {name!r}: not a parameter of '
                                      f"{self.get_name()} (another node's, in a shared file?)")

    def _refuse_sim_time(self, parameters):
        """
        Refuse changes to rclpy's own ``use_sim_time``.

        It is not read-only like the suite's parameters: changed at runtime it switched the
        node's loop timers to another clock without a word.
        """
        start = getattr(self, '_sim_time_at_start', None)
        for parameter in parameters:
            if parameter.name == 'use_sim_time' and start is not None \
                    and parameter.value != start:
                return SetParametersResult(successful=False, reason=SIM_TIME_FIXED)
        return SetParametersResult(successful=True)
