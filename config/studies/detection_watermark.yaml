# The watermark's trade-off (Mo & Sinopoli 2009; docs/detection.md): on detection_replay, the
# replay and a clean run against the watermark's std, over 20 seeds. The replay rows give the
# watermark detector's detection rate and delay (detection.watermark.detected, .delay), the
# clean rows what the watermark costs (rms_error_late, cost).
name: detection_watermark
scenario: detection_replay
grid:
  detection.watermark.std: [[0.1], [0.2], [0.3], [0.5]]
  attack:
    - []
    - [{type: replay, link: sensor, record_start: 4.0, record_stop: 8.0, start: 10.0, stop: 16.0}]
seeds: 20
