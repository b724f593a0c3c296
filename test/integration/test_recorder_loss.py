"""
Issue 14: what the recorder loses in realtime is counted per topic.

Issue 14: what the recorder loses in realtime is counted per topic, and only a loss on a
control link (a state or a command) fails the log.

A recorder process records a realtime scenario's command topic (a control link) and the
controller's diagnostics (an observer topic); the test is the controller: its ~/sent_counts say
what it sent. The loss is made deterministic, not a timing race: the first steps of a topic are
published before the recorder exists (volatile topics: nothing is kept for a reader that joins
later), so the recorder cannot have them, whatever the machine's load. Then:

- only the observer topic lost messages: the recorder exits 0 as soon as the controller has
  left the graph (well inside its finish_timeout), its log is valid and closed, its ``recorder``
  record counts ``lost:/controller/diagnostics`` and says ``control_links_complete`` true and
  ``complete`` false, and its warning names the topic;
- the command topic lost messages: exit 1 after ``finish_timeout``, ``control_links_complete``
  false.

Plus ``run``'s side (:func:`rl_attack_control.orchestration.suite._finish_run`) on a log whose
recorder record says only observer topics lost: the metrics are computed, the exit code is 0
and the warning names the observer topics.
"""
import argparse
import json

from rl_attack_control.analysis.metrics import metrics_from_mcap
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.io.mcap.reader import McapRunReader
from rl_attack_control.orchestration import suite as run_api
from rl_attack_control.protocol import messages, wire
from rl_attack_control.protocol.qos import CONTROL_QOS, LATCHED_QOS
from suite_helpers import node_command, Processes, SCENARIOS, spin_until
from test_realtime_log import copy_log, realtime_stand_in

OVERRIDES = ['timing.mode=realtime', 'timing.period=0.01', 'timing.duration=0.2']
STEPS = 20
EARLY = 5                      # steps published before the recorder exists
FINISH_TIMEOUT = 20.0
#: a finish_timeout the test never waits for: an exit within the test's own timeout (60 s) is
#: the recorder's, not the timeout's
NEVER = 3600.0


def record_with_early_steps(tmp_path, early_topics, finish_timeout=FINISH_TIMEOUT):
    """
    Start a recorder after publishing the early steps of ``early_topics``.

    Start a recorder after publishing steps 0..EARLY-1 of ``early_topics``, then publish the
    rest of both topics and the final ~/sent_counts as /controller, and leave. -> (exit code,
    recorder log, metadata record ``recorder``, whether the log has its summary).
    """
    import rclpy
    from std_msgs.msg import Float64MultiArray

    out = tmp_path / 'run.mcap'
    procs = Processes(tmp_path)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('controller', context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        pubs = {wire.COMMANDS: node.create_publisher(Float64MultiArray, wire.COMMANDS,
                                                     CONTROL_QOS),
                wire.DIAGNOSTICS: node.create_publisher(Float64MultiArray, wire.DIAGNOSTICS,
                                                        CONTROL_QOS)}
        counts_pub = node.create_publisher(Float64MultiArray, '~/sent_counts', LATCHED_QOS)

        def publish(topic, step):
            if topic == wire.COMMANDS:
                pubs[topic].publish(messages.effort_cdr([0.1 * step], step))
            else:
                pubs[topic].publish(messages.sectioned_cdr([('step', step), ('v_hat', 0.0)]))

        for step in range(EARLY):
            for topic in early_topics:
                publish(topic, step)
        recorder = procs.start('recorder', node_command(
            'recorder', '-p', f'scenario_file:={SCENARIOS / "paper_manipulator.yaml"}',
            '-p', f'overrides:=[{",".join(OVERRIDES)}]', '-p', f'output:={out}',
            '-p', f'topics:=[{wire.COMMANDS},{wire.DIAGNOSTICS}]',
            '-p', 'expect_nodes:=[/controller]', '-p', f'finish_timeout:={finish_timeout}'))
        matched = spin_until(executor, lambda: all(
            p.get_subscription_count() >= 1 for p in (*pubs.values(), counts_pub)), 60)
        assert matched, procs.log('recorder')
        for step in range(STEPS):
            for topic in pubs:
                if step >= EARLY or topic not in early_topics:
                    publish(topic, step)
        counts_pub.publish(messages.counters(STEPS, {'done': 1.0, wire.COMMANDS: STEPS,
                                                     wire.DIAGNOSTICS: STEPS}))
        for pub in (*pubs.values(), counts_pub):
            assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10.0))
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    try:
        code = recorder.wait(timeout=min(finish_timeout, FINISH_TIMEOUT) + 40)
    finally:
        procs.stop_all()
    with McapRunReader(out) as reader:
        record = reader.metadata().get('recorder', {})
        closed = reader.has_summary
    return code, procs.log('recorder'), record, closed


def test_an_observer_loss_is_counted_and_the_log_kept(tmp_path):
    # it does not sit out finish_timeout: once the controller has left nothing more can come
    code, log, record, closed = record_with_early_steps(tmp_path, [wire.DIAGNOSTICS],
                                                        finish_timeout=NEVER)
    assert code == 0, log
    assert closed
    assert record[f'lost:{wire.DIAGNOSTICS}'] == str(EARLY), record
    assert f'lost:{wire.COMMANDS}' not in record
    assert record[f'accepted:{wire.COMMANDS}'] == str(STEPS)
    assert record['control_links_complete'] == 'true' and record['complete'] == 'false'
    assert 'observer topics lost messages' in log and wire.DIAGNOSTICS in log, log


def test_a_control_link_loss_fails_the_log(tmp_path):
    code, log, record, closed = record_with_early_steps(tmp_path, [wire.COMMANDS])
    assert code == 1, log
    assert closed
    assert record[f'lost:{wire.COMMANDS}'] == str(EARLY), record
    assert record['control_links_complete'] == 'false' and record['complete'] == 'false'
    assert 'messages missing after every node was done' in log


def test_run_computes_the_metrics_when_only_observers_lost(tmp_path, capsys):
    """
    Check that ``run`` computes the metrics when only observers lost messages.

    A realtime log whose controller published its diagnostics every step and whose recorder
    lost some of them (its record says so): ``run`` finishes with the metrics, exit 0, and a
    warning naming the topic; the metrics equal those of the log that lost nothing.
    """
    scenario = load_scenario(SCENARIOS / 'paper_manipulator.yaml',
                             ['timing.mode=realtime', 'timing.duration=2'])
    full, lossy = tmp_path / 'full.mcap', tmp_path / 'lossy.mcap'
    realtime_stand_in(scenario, full)
    dropped = (3, 4, 11)
    sent = str(20)
    record = {'complete': 'false', 'control_links_complete': 'true',
              f'sent:/controller:{wire.DIAGNOSTICS}': sent, f'accepted:{wire.DIAGNOSTICS}': '17',
              f'received:{wire.DIAGNOSTICS}': '17', f'lost:{wire.DIAGNOSTICS}': '3',
              f'sent:/controller:{wire.COMMANDS}': sent, f'accepted:{wire.COMMANDS}': sent,
              f'received:{wire.COMMANDS}': sent}
    copy_log(full, lossy, scenario['timing']['period'], skip=dropped, topics=(wire.DIAGNOSTICS,),
             metadata={'recorder': record})
    metrics_path = tmp_path / 'metrics.json'
    args = argparse.Namespace(metrics=str(metrics_path))
    workdir = tmp_path / 'logs'
    workdir.mkdir()
    code = run_api._finish_run(args, scenario, lossy, workdir, 1.0)
    err = capsys.readouterr().err
    assert code == 0, err
    got = json.loads(metrics_path.read_text())
    assert got['recorder']['lost'] == {wire.DIAGNOSTICS: 3}
    assert got['recorder']['control_links_complete'] is True
    assert 'observer topics' in err and f'{wire.DIAGNOSTICS} 3' in err, err
    expected = metrics_from_mcap(full)
    for key in ('rms_error', 'rms_error_late', 'max_abs_error_late', 'cost', 'weights_final',
                'weights_converged_at', 'steps', 'finite', 'weight_guard_events'):
        assert got[key] == expected[key], key
    assert got['realtime']['observer_steps'] == 20 - len(dropped)
