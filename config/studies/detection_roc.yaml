# ROC and detection delay of the residual detectors (SPEC §7, §8; docs/detection.md):
# every shipped attack type and a clean run on detection_paper, over 20 seeds, at four
# thresholds of each detector, advanced together (zip). A point's clean rows give the
# false-alarm rate (metrics detection.NAME.false_alarms per monitored step), its attacked rows
# the detection probability (detection.NAME.detected) and the delay (detection.NAME.delay).
name: detection_roc
scenario: detection_paper
grid:
  attack:
    - []
    - [{type: bias, link: actuator, start: 5.0, amplitude: 2.0}]
    - [{type: ramp, link: sensor, start: 5.0, slope: [0.05, 0.0]}]
    - [{type: sinusoid, link: actuator, start: 5.0, stop: 15.0, amplitude: 2.0, frequency: 1.0}]
    - [{type: noise, link: sensor, start: 5.0, amplitude: [0.05, 0.2]}]
    - [{type: scaling, link: actuator, start: 5.0, factor: 0.5}]
    - [{type: replay, link: sensor, record_start: 4.0, record_stop: 8.0, start: 10.0, stop: 16.0}]
    - [{type: dos, link: actuator, start: 5.0, stop: 15.0, probability: 0.3}]
    - [{type: dos, link: sensor, start: 5.0, stop: 15.0, probability: 0.3}]
    - [{type: delay, link: sensor, start: 5.0, stop: 15.0, delay: 0.3}]
    - [{type: worst_case, link: beta, start: 5.0, gain: 1.0}]
zip:
  detection.detectors.0.false_alarm_rate: [1.0e-5, 1.0e-4, 1.0e-3, 1.0e-2]   # chi2
  detection.detectors.1.false_alarm_rate: [1.0e-5, 1.0e-4, 1.0e-3, 1.0e-2]   # chi2_w10
  detection.detectors.2.threshold: [80.0, 40.0, 20.0, 10.0]                 # cusum
seeds: 20
