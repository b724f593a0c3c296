"""
Attack detection and the response to an alarm, SPEC §8 (ROS-free).

:mod:`.monitor` computes each step's residual (the state received minus the known model's
one-step prediction) and feeds it to the detectors of :mod:`.detectors`; :mod:`.supervision`
puts the monitor and the response to an alarm in front of a controller; :mod:`.evaluation`
turns the alarms into the metrics' ``detection`` block and a study's ROC tables. The names
below are the package's interface.
"""
from .detectors import (build_detector, chi2_quantile, chi2_survival, Chi2Detector,
                        CusumDetector, DETECTOR_TYPES, RepeatDetector, WatermarkDetector)
from .evaluation import attack_windows, detection_metrics, roc
from .monitor import (alarm_text, detection_sections, DetectionRecord, Monitor, OneStepModel,
                      RANK_TOLERANCE, replay_monitor, RESPONSE_CODES, Watermark, Whitener)
from .supervision import (build_supervision, FALLBACK_LAWS, InitialPolicy, RESPONSES,
                          SupervisedController)

__all__ = [
    'alarm_text', 'attack_windows', 'build_detector', 'build_supervision', 'Chi2Detector',
    'chi2_quantile', 'chi2_survival', 'CusumDetector', 'detection_metrics', 'detection_sections',
    'DETECTOR_TYPES', 'DetectionRecord', 'FALLBACK_LAWS', 'InitialPolicy', 'Monitor',
    'OneStepModel', 'RANK_TOLERANCE', 'RepeatDetector', 'replay_monitor', 'RESPONSE_CODES',
    'RESPONSES', 'roc', 'SupervisedController', 'Watermark', 'WatermarkDetector', 'Whitener',
]
