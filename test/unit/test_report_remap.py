"""
`report --remap`: a log whose topics were recorded under a robot's own names.

A robot's joint_state_broadcaster and effort controller often live under a namespace
(``/arm/joint_states``); the recorder writes what it sees. ``report --remap
/joint_states:=/arm/joint_states`` reads such a log as the suite's: the metrics equal those of
the log with the suite's names, a topic of the remapped name that the log also holds is not
read, and a remap that names no topic of the log or of the suite is exit 2 naming it.
"""
import json

import pytest
from rl_attack_control.cli import main as cli
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.io.mcap.reader import McapRunReader, read_metadata, read_raw
from rl_attack_control.io.mcap.writer import McapRunWriter
from rl_attack_control.io.simulated_run import simulate_to_mcap
from rl_attack_control.protocol import messages, wire
from suite_helpers import SCENARIOS

RENAMED = {wire.JOINT_STATES: '/arm/joint_states',
           wire.COMMANDS: '/arm/effort_controller/commands'}
#: another robot's state on the suite's name, first in the file: read, it would win
DECOY = messages.joint_state_cdr(['joint1'], [1.5, -0.5], 0, 0.1)
REMAPS = [f'--remap={name}:={recorded}' for name, recorded in RENAMED.items()]


def renamed_copy(source, path, decoy=True):
    """Copy ``source`` with the RENAMED topics under their new names (and a decoy state)."""
    meta = {k: v for k, v in read_metadata(source).items() if k != 'rosbag2'}
    with McapRunWriter(path, metadata=meta) as writer:
        if decoy:
            writer.add_topic(wire.JOINT_STATES, 'sensor_msgs/msg/JointState')
            writer.write(wire.JOINT_STATES, DECOY, 0, 0)
        for rec in read_raw(source, log_time_order=False):
            topic = RENAMED.get(rec.topic, rec.topic)
            writer.add_topic(topic, rec.type_name)
            writer.write(topic, rec.data, rec.log_time_ns, rec.publish_time_ns)


def report(tmp_path, log, *extra):
    out = tmp_path / f'{log.stem}-{len(extra)}.json'
    code = cli.main(['report', str(log), '--metrics', str(out), *extra])
    return code, (json.loads(out.read_text()) if out.exists() else None)


@pytest.fixture(scope='module')
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp('remap')
    scenario = load_scenario(SCENARIOS / 'actuator_bias.yaml',
                             ['timing.duration=6', 'attack.0.start=3'])
    clean, robot = folder / 'clean.mcap', folder / 'robot.mcap'
    simulate_to_mcap(scenario, clean)
    assert list(scenario['plant']['joints']) == ['joint1']      # DECOY's
    renamed_copy(clean, robot)
    return clean, robot


def test_remapped_log_gives_the_metrics_of_the_suites_names(logs, tmp_path):
    clean, robot = logs
    code, expected = report(tmp_path, clean)
    assert code == 0
    code, got = report(tmp_path, robot, *REMAPS)
    assert code == 0
    assert got == expected


def test_without_the_remap_the_commands_are_missing(logs, tmp_path, capsys):
    _, robot = logs
    code, _ = report(tmp_path, robot)
    assert code == 2
    assert wire.COMMANDS in capsys.readouterr().err


@pytest.mark.parametrize('remap, named', [
    ('/joint_states:=/nowhere/joint_states', '/nowhere/joint_states'),
    ('/not_a_suite_topic:=/arm/joint_states', '/not_a_suite_topic'),
    ('/joint_states=/arm/joint_states', 'TOPIC:=RECORDED'),
])
def test_a_bad_remap_is_exit_2_naming_it(logs, tmp_path, capsys, remap, named):
    _, robot = logs
    code, got = report(tmp_path, robot, f'--remap={remap}')
    assert code == 2 and got is None
    assert named in capsys.readouterr().err


def test_the_reader_hides_the_logs_own_topic_of_a_remapped_name(logs):
    clean, robot = logs
    with McapRunReader(clean) as reader:
        expected = reader.message_counts()
    with McapRunReader(robot, remap=RENAMED) as reader:
        assert reader.message_counts() == expected          # the decoy is not counted
        assert set(reader.topics()) == set(expected)
        states = [rec for rec in reader.iter_raw() if rec.topic == wire.JOINT_STATES]
    assert len(states) == expected[wire.JOINT_STATES] and states[0].data != DECOY
