"""
The QoS of every topic of the suite.

The QoS of every topic of the suite: data and control links, their subscriptions, and the
latched bookkeeping topics (SPEC §2). ``simulate --out`` writes the same profiles into its log.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


#: control links and data topics: reliable, volatile, keep_last 1000. The writer's history is the
#: window in which a reader that stalled (a recorder starved of CPU on a loaded machine, its
#: datagrams dropped) can still get the samples resent: at 1000 steps/s, keep_last 100 lost
#: blocks of 40-400 consecutive steps from the recorder in about one 1 kHz run in three; 1000
#: (one second) lost none (benchmarks/loop_rate.py)
CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)


#: subscriptions of the control links: reliable, keep_all. A reader's keep_last history is shared
#: by every writer on the topic, so a flood from elsewhere could push the real message of a step
#: out of it before the node takes it (and stall a lockstep run); with keep_all a full history
#: refuses new samples instead, and reliable writers resend theirs. Matches any reliable writer.
INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)


#: subscriptions of the control links in realtime: only the newest sample is kept, as
#: ros2_control's realtime buffer keeps only the latest command. A node that fell behind (a
#: scheduling hiccup) then acts on the freshest state or command instead of working through a
#: backlog of old ones, each answered too late to be of use (measured: with keep_all, one 20 ms
#: stall at 1 kHz made every following command miss its period).
LATEST_INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)


#: bookkeeping topics (~/rejected, ~/sent_counts, /plant/timing): latest value latched
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
