"""Safety counts (``~/safety``) and ``/diagnostics`` of a node (see :mod:`.base`)."""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Float64MultiArray

from ..protocol import messages
from ..protocol.qos import LATCHED_QOS


class ReportsSafety:
    """The safety and diagnostics side of :class:`.base.SuiteNode` (a mixin over rclpy's Node)."""

    def declare_safety(self, kinds):
        """
        Publish ``~/safety`` (one count per kind) and ``/diagnostics``.

        See the module docstring.
        """
        self._safety = dict.fromkeys(kinds, 0)
        self._safety_dirty = True
        self._safety_pub = self.create_publisher(Float64MultiArray, '~/safety', LATCHED_QOS)
        self._final_pubs.append(self._safety_pub)
        self._diagnostics_pub = self.data_publisher(DiagnosticArray, '/diagnostics')

    def count_safety(self, kind, n=1, *, total=None):
        """Add ``n`` to a safety count (or set it to ``total``)."""
        value = self._safety[kind] + n if total is None else total
        if value != self._safety[kind]:
            self._safety[kind] = value
            self._safety_dirty = True

    @property
    def safety(self):
        return dict(self._safety)

    def report_status(self, level, message, values=None, topic='safety'):
        """
        Publish one ``DiagnosticStatus`` on ``/diagnostics``, named ``<node>: <topic>``.

        Level 'OK' | 'WARN' | 'ERROR'; ``values`` become its key/value pairs (after the safety
        counts). Stamped with the step time when the node has a scenario, else the wall clock.
        """
        if self._diagnostics_pub is None:
            return
        status = DiagnosticStatus()
        status.level = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN,
                        'ERROR': DiagnosticStatus.ERROR}[level]
        status.name = f'{self.get_name()}: {topic}'
        status.message = str(message)
        status.hardware_id = self.get_fully_qualified_name()
        pairs = {'step': self._status_step, **self._safety, **(values or {})}
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in pairs.items()]
        array = DiagnosticArray()
        if self.period is not None:
            array.header.stamp = messages.step_stamp(self._status_step, self.period)
        else:
            array.header.stamp = messages.time_msg(time.time_ns())
        array.status = [status]
        self.send(self._diagnostics_pub, array)
