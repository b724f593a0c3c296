"""
Detection output for a node that runs a :class:`core.detection.Monitor`.

``~/detection`` and ``/diagnostics`` for a node that runs a :class:`core.detection.Monitor`
(the controller, and the ``detector`` observer): after each observed step the monitor's
sections (:func:`core.detection.detection_sections`: step, residual, response, then each
detector's statistic, threshold and alarm) go out on ``~/detection``; a step that starts an
alarm is an ERROR status ``<node>: detection`` on ``/diagnostics`` naming the detectors and
their statistics (and a throttled error log), the first step without one after it an OK.
"""
from __future__ import annotations

from std_msgs.msg import Float64MultiArray

from ..core.detection import alarm_text, detection_sections
from ..protocol import messages


class DetectionReporter:
    def __init__(self, node, monitor):
        self.node, self.monitor = node, monitor
        monitor.keep = False             # a node needs the latest step only
        self.pub = node.data_publisher(Float64MultiArray, '~/detection')
        self.in_alarm = False

    def publish(self):
        """Publish the latest step; returns whether it starts an alarm."""
        monitor, node = self.monitor, self.node
        node.send(self.pub, messages.sectioned_cdr(detection_sections(monitor)))
        alarm = any(monitor.record.alarms[-1])
        step = monitor.record.steps[-1]
        if alarm and not self.in_alarm:
            text = f'attack alarm at step {step}: {alarm_text(monitor)}'
            node.warn_throttled('detection', text)
            node.report_status('ERROR', text, {'alarm': 1}, topic='detection')
        elif self.in_alarm and not alarm:
            node.report_status('OK', f'no alarm at step {step}', {'alarm': 0}, topic='detection')
        onset = alarm and not self.in_alarm
        self.in_alarm = alarm
        return onset
