"""MCAP io layer: schema text, writer/reader, third-party readers, crash and signal behaviour."""

import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import textwrap
import time

REPO = Path(__file__).resolve().parents[2]
VENV = REPO / '.venv'
if not os.environ.get('AMENT_PREFIX_PATH') and (VENV / 'share' / 'ament_index').is_dir():
    os.environ['AMENT_PREFIX_PATH'] = str(VENV)

from builtin_interfaces.msg import Time  # noqa: E402
import pytest  # noqa: E402
from rl_attack_control import __version__  # noqa: E402
from rl_attack_control.io.mcap import msgdefs  # noqa: E402
from rl_attack_control.io.mcap.qos_yaml import (  # noqa: E402
    normalize_qos_yaml, qos_profile_yaml, qos_profiles_yaml)
from rl_attack_control.io.mcap.reader import (  # noqa: E402
    McapRunReader, read_messages, read_metadata, read_raw)
from rl_attack_control.io.mcap.writer import McapRunWriter  # noqa: E402
from rl_attack_control.protocol.serialization import serialize  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension  # noqa: E402

JS, ARR, CLK = 'sensor_msgs/msg/JointState', 'std_msgs/msg/Float64MultiArray', \
    'rosgraph_msgs/msg/Clock'
T = 100_000_000  # 0.1 s control period in ns
N_STEPS = 40


def _env():
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(REPO)] + ([env['PYTHONPATH']]
                                                       if env.get('PYTHONPATH') else []))
    env.setdefault('AMENT_PREFIX_PATH', str(VENV))
    return env


def _stamp(ns):
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _joint_state(k):
    m = JointState()
    m.header.stamp = _stamp(k * T)
    m.header.frame_id = 'base'
    m.name = ['joint1']
    m.position = [4.0 - 0.1 * k]
    m.velocity = [2.0 + 1e-3 * k]
    m.effort = [0.5 * k]
    return m


def _command(k):
    m = Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label='joints', size=1, stride=1)]
    m.data = [-(k + 0.25)]
    return m


def _clock(k):
    return Clock(clock=_stamp(k * T))


@pytest.fixture(scope='module')
def run_file(tmp_path_factory):
    path = tmp_path_factory.mktemp('mcap') / 'sub' / 'run.mcap'
    meta = {'config': {'scenario': 'paper_manipulator', 'yaml': 'seed: 3\n'},
            'software': {'rl_attack_control': __version__}}
    with McapRunWriter(path, metadata=meta, custom_data={'scenario': 'paper'}) as w:
        w.add_topic('/joint_states', JS, qos_profile_yaml('reliable', 'volatile', 10))
        w.add_topic('/effort_controller/commands', ARR, qos_profile_yaml(depth=1))
        w.add_topic('/clock', CLK, qos_profile_yaml('best_effort', 'volatile', 1))
        for k in range(N_STEPS):
            t = k * T
            w.write('/clock', serialize(_clock(k)), t)
            w.write('/joint_states', serialize(_joint_state(k)), t, publish_time_ns=t)
            w.write('/effort_controller/commands', serialize(_command(k)), t + 1000,
                    publish_time_ns=t + 500)
        w.add_metadata('result', {'rms_error': '0.1'})
        assert w.counts == {'/joint_states': N_STEPS, '/effort_controller/commands': N_STEPS,
                            '/clock': N_STEPS}
    assert w.closed
    return path


# --------------------------------------------------------------------------- schema text

def _msg_text(pkg, name):
    return (VENV / 'share' / pkg / 'msg' / f'{name}.msg').read_text()


def test_joint_state_schema_text_matches_rosbag2_layout():
    text = msgdefs.message_definition(JS)
    root = _msg_text('sensor_msgs', 'JointState')
    assert text.startswith(root)
    rest = text[len(root):]
    assert rest.startswith('\n' + '=' * 80 + '\nMSG: std_msgs/Header\n' +
                           _msg_text('std_msgs', 'Header'))
    assert '\n' + '=' * 80 + '\nMSG: builtin_interfaces/Time\n' in text
    assert text.endswith(_msg_text('builtin_interfaces', 'Time'))
    assert text.count('MSG: ') == 2
    sep_lines = [ln for ln in text.splitlines() if set(ln) == {'='}]
    assert all(len(ln) == 80 for ln in sep_lines) and len(sep_lines) == 2
    # comments are kept
    assert '# This is a message that holds data to describe the state' in text
    assert msgdefs.message_definition('sensor_msgs/JointState') == text


def test_schema_dependencies_resolution_and_order():
    arr = msgdefs.message_definition(ARR)
    names = [ln[5:] for ln in arr.splitlines() if ln.startswith('MSG: ')]
    assert names == ['std_msgs/MultiArrayLayout', 'std_msgs/MultiArrayDimension']
    # several deps in one file: visited in sorted order, each once, depth first
    pose = msgdefs.message_definition('geometry_msgs/msg/PoseStamped')
    names = [ln[5:] for ln in pose.splitlines() if ln.startswith('MSG: ')]
    assert names == ['geometry_msgs/Pose', 'geometry_msgs/Point', 'geometry_msgs/Quaternion',
                     'std_msgs/Header', 'builtin_interfaces/Time']
    assert msgdefs.msg_dependencies(CLK) == ('builtin_interfaces/Time',)


def test_field_type_parsing_primitives_bounds_arrays(tmp_path, monkeypatch):
    pkg = tmp_path / 'share' / 'demo_msgs'
    (pkg / 'msg').mkdir(parents=True)
    (tmp_path / 'share' / 'ament_index' / 'resource_index' / 'packages').mkdir(parents=True)
    (tmp_path / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'demo_msgs').touch()
    (pkg / 'msg' / 'Demo.msg').write_text(textwrap.dedent("""\
        # comment with std_msgs/Bogus inside
        Header header            # ROS 1 style -> std_msgs/Header
        string<=5 short_name
        wstring wide
        float64[3] fixed
        int32[<=4] bounded
        Inner[] inners
        int32 CONST=3
        string GREETING="a # not a comment start"
        """))
    (pkg / 'msg' / 'Inner.msg').write_text('uint8 x\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH',
                       os.pathsep.join([str(tmp_path), os.environ['AMENT_PREFIX_PATH']]))
    assert msgdefs.msg_dependencies('demo_msgs/msg/Demo') == ('demo_msgs/Inner',
                                                              'std_msgs/Header')
    text = msgdefs.message_definition('demo_msgs/msg/Demo')
    assert 'MSG: demo_msgs/Inner\nuint8 x\n' in text
    assert 'MSG: builtin_interfaces/Time' in text


def test_unknown_types_raise_clear_errors():
    with pytest.raises(msgdefs.MessageDefinitionError, match='no_such_pkg'):
        msgdefs.message_definition('no_such_pkg/msg/Thing')
    with pytest.raises(msgdefs.MessageDefinitionError, match='NoSuchType'):
        msgdefs.message_definition('std_msgs/msg/NoSuchType')
    with pytest.raises(msgdefs.MessageDefinitionError, match='not of the form'):
        msgdefs.message_definition('JointState')


# --------------------------------------------------------------------------- QoS YAML

def test_qos_yaml_format():
    text = qos_profile_yaml('reliable', 'transient_local', 7)
    assert text == textwrap.dedent("""\
        - history: keep_last
          depth: 7
          reliability: reliable
          durability: transient_local
          deadline:
            sec: 9223372036
            nsec: 854775807
          lifespan:
            sec: 9223372036
            nsec: 854775807
          liveliness: automatic
          liveliness_lease_duration:
            sec: 9223372036
            nsec: 854775807
          avoid_ros_namespace_conventions: false""")
    # rosbag2 <= Iron wrote integer enums: normalized to Jazzy names
    old = text.replace('keep_last', '1').replace('reliability: reliable', 'reliability: 1') \
        .replace('transient_local', '1').replace('liveliness: automatic', 'liveliness: 1')
    assert normalize_qos_yaml(old)[0] == text
    two = qos_profiles_yaml([{'reliability': 'best_effort', 'depth': 1, 'deadline': 0},
                             {'durability': 'volatile', 'lifespan': (1, 5)}])
    assert two.count('- history: keep_last') == 2 and 'sec: 0\n    nsec: 0' in two
    with pytest.raises(ValueError, match='reliability'):
        qos_profile_yaml('sometimes')
    with pytest.raises(ValueError, match='unknown QoS key'):
        qos_profiles_yaml([{'reliabilty': 'reliable'}])


def test_qos_from_rclpy_profile():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    prof = QoSProfile(depth=3, reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
    _, (d,) = normalize_qos_yaml(qos_profiles_yaml([prof]))
    assert (d['reliability'], d['durability'], d['depth'], d['history']) == \
        ('best_effort', 'transient_local', 3, 'keep_last')


# --------------------------------------------------------------------------- readers

def test_rosbags_anyreader(run_file):
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability, QosHistory, QosReliability
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([run_file], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert reader.message_count == 3 * N_STEPS
        topics = reader.topics
        assert {t: i.msgtype for t, i in topics.items()} == {
            '/joint_states': JS, '/effort_controller/commands': ARR, '/clock': CLK}
        assert all(i.msgcount == N_STEPS for i in topics.values())
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
        (js_qos,) = qos['/joint_states']
        assert js_qos.reliability == QosReliability.RELIABLE
        assert js_qos.durability == QosDurability.VOLATILE
        assert js_qos.history == QosHistory.KEEP_LAST and js_qos.depth == 10
        assert js_qos.deadline.sec == 9223372036 and js_qos.deadline.nsec == 854775807
        assert qos['/clock'][0].reliability == QosReliability.BEST_EFFORT
        assert all(c.ext.serialization_format == 'cdr' for c in reader.connections)

        seen = {'/joint_states': [], '/effort_controller/commands': [], '/clock': []}
        for conn, timestamp, raw in reader.messages():
            seen[conn.topic].append((timestamp, reader.deserialize(raw, conn.msgtype)))
    for k, (ts, m) in enumerate(seen['/joint_states']):
        assert ts == k * T
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == divmod(k * T, 1_000_000_000)
        assert m.header.frame_id == 'base' and list(m.name) == ['joint1']
        assert list(m.position) == [4.0 - 0.1 * k] and list(m.effort) == [0.5 * k]
    for k, (ts, m) in enumerate(seen['/effort_controller/commands']):
        assert ts == k * T + 1000 and list(m.data) == [-(k + 0.25)]
        assert m.layout.dim[0].label == 'joints'
    for k, (ts, m) in enumerate(seen['/clock']):
        assert m.clock.sec * 1_000_000_000 + m.clock.nanosec == k * T


def test_mcap_ros2_decoder(run_file):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    got = {'/joint_states': [], '/effort_controller/commands': [], '/clock': []}
    with open(run_file, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            got[channel.topic].append((message, decoded))
    assert all(len(v) == N_STEPS for v in got.values())
    for k, (message, m) in enumerate(got['/joint_states']):
        assert message.log_time == k * T and message.sequence == k + 1
        assert list(m.position) == [4.0 - 0.1 * k] and list(m.velocity) == [2.0 + 1e-3 * k]
        assert m.header.stamp.sec == (k * T) // 1_000_000_000
    for k, (message, m) in enumerate(got['/effort_controller/commands']):
        assert message.publish_time == k * T + 500
        assert list(m.data) == [-(k + 0.25)] and m.layout.dim[0].size == 1
    for k, (message, m) in enumerate(got['/clock']):
        assert m.clock.nanosec == (k * T) % 1_000_000_000


def test_mcap_structure(run_file):
    from mcap.reader import make_reader

    with open(run_file, 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        assert header.profile == 'ros2'
        assert 'rl_attack_control' in header.library and __version__ in header.library
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == 3 * N_STEPS
        assert summary.chunk_indexes
        assert {s.name for s in summary.schemas.values()} == {JS, ARR, CLK}
        assert all(s.encoding == 'ros2msg' for s in summary.schemas.values())
        js_schema = next(s for s in summary.schemas.values() if s.name == JS)
        assert js_schema.data.decode() == msgdefs.message_definition(JS)
        for ch in summary.channels.values():
            assert ch.message_encoding == 'cdr'
            assert 'offered_qos_profiles' in ch.metadata
            assert ch.metadata['topic_type_hash'].startswith('RIHS01_')
        metas = {m.name: m.metadata for m in reader.iter_metadata()}
    assert {'rosbag2', 'config', 'software', 'result', 'rl_attack_control'} <= set(metas)
    assert metas['config']['yaml'] == 'seed: 3\n'
    assert metas['rl_attack_control']['version'] == __version__
    import yaml
    bag = yaml.safe_load(metas['rosbag2']['serialized_metadata'])
    assert bag['version'] == 9 and bag['storage_identifier'] == 'mcap'
    assert bag['ros_distro'] == 'jazzy' and bag['message_count'] == 3 * N_STEPS
    assert bag['starting_time'] == {'nanoseconds_since_epoch': 0}
    assert bag['duration'] == {'nanoseconds': (N_STEPS - 1) * T + 1000}
    assert bag['compression_format'] == '' and bag['compression_mode'] == ''
    assert bag['relative_file_paths'] == ['run.mcap'] and bag['files'][0]['path'] == 'run.mcap'
    assert bag['custom_data'] == {'scenario': 'paper'}
    tm = {t['topic_metadata']['name']: t for t in bag['topics_with_message_count']}
    js = tm['/joint_states']
    assert js['message_count'] == N_STEPS
    assert js['topic_metadata']['type'] == JS
    assert js['topic_metadata']['serialization_format'] == 'cdr'
    assert js['topic_metadata']['offered_qos_profiles'][0]['reliability'] == 'reliable'
    assert js['topic_metadata']['type_description_hash'] == msgdefs.type_hash(JS)


def test_own_reader(run_file):
    with McapRunReader(run_file) as r:
        assert r.has_summary
        assert r.topics() == {'/joint_states': JS, '/effort_controller/commands': ARR,
                              '/clock': CLK}
        assert r.message_counts() == {t: N_STEPS for t in r.topics()}
        assert r.bag_metadata()['message_count'] == 3 * N_STEPS
    msgs = list(read_messages(run_file, topics=['/joint_states']))
    assert [m.log_time_ns for m in msgs] == [k * T for k in range(N_STEPS)]
    assert all(isinstance(m.msg, JointState) for m in msgs)
    assert msgs[7].msg.position[0] == 4.0 - 0.7
    raw = list(read_raw(run_file))
    assert len(raw) == 3 * N_STEPS
    assert raw[0].topic == '/clock' and raw[0].type_name == CLK
    assert raw[0].data == serialize(_clock(0))  # bytes round-trip exactly
    cmd = [x for x in raw if x.topic == '/effort_controller/commands']
    assert cmd[3].publish_time_ns == 3 * T + 500 and cmd[3].log_time_ns == 3 * T + 1000
    assert read_metadata(run_file)['result'] == {'rms_error': '0.1'}


def test_writer_misuse_and_close_twice(tmp_path):
    path = tmp_path / 'x.mcap'
    w = McapRunWriter(path)
    w.add_topic('/clock', CLK)
    assert w.add_topic('/clock', 'rosgraph_msgs/Clock') == w.add_topic('/clock', CLK)
    with pytest.raises(ValueError, match='already registered'):
        w.add_topic('/clock', JS)
    with pytest.raises(ValueError, match='not registered'):
        w.write('/nope', b'\x00', 0)
    with pytest.raises(TypeError, match='str'):
        w.add_metadata('bad', {'k': 1})
    with pytest.raises(ValueError, match='reserved'):
        w.add_metadata('rosbag2', {})
    assert w.write('/clock', serialize(_clock(1)), T)
    assert w.close() is True
    assert w.close() is True  # harmless
    assert w.write('/clock', serialize(_clock(2)), 2 * T) is False and w.dropped == 1
    with pytest.raises(ValueError, match='closed'):
        w.add_topic('/other', JS)
    assert [m.log_time_ns for m in read_raw(path)] == [T]


# --------------------------------------------------------------------------- crash tests

def _truncated_copies(src, dst_dir, cuts):
    data = Path(src).read_bytes()
    for cut in cuts:
        p = Path(dst_dir) / f'cut_{cut}.mcap'
        p.write_bytes(data[:cut])
        yield cut, p


def test_truncated_file_yields_complete_prefix(tmp_path):
    path = tmp_path / 'full.mcap'
    with McapRunWriter(path, chunk_size=2048, metadata={'config': {'a': 'b'}}) as w:
        w.add_topic('/joint_states', JS)
        for k in range(300):
            w.write('/joint_states', serialize(_joint_state(k)), k * T)
    size = path.stat().st_size
    last = -1
    for cut, p in _truncated_copies(path, tmp_path, range(8, size, max(1, size // 97))):
        with McapRunReader(p) as r:
            assert not r.has_summary and not r.closed_cleanly()
            ks = [round(m.log_time_ns / T) for m in r.iter_raw()]
        assert ks == list(range(len(ks)))  # a prefix, in order, no gaps
        assert len(ks) >= last  # more bytes never give fewer messages
        last = len(ks)
        if ks:  # metadata records precede the first chunk
            assert read_metadata(p)['config'] == {'a': 'b'}
    assert last > 250


def _chunked_log(path, steps=300):
    with McapRunWriter(path, chunk_size=2048, metadata={'config': {'a': 'b'}}) as w:
        w.add_topic('/joint_states', JS)
        for k in range(steps):
            w.write('/joint_states', serialize(_joint_state(k)), k * T)
    with open(path, 'rb') as f:
        from mcap.reader import make_reader
        chunks = sorted(make_reader(f).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    return chunks


def _log_with_a_corrupted_chunk(tmp_path):
    """
    Write a 300-step log with a corrupted middle chunk.

    A 300-step log with 8 bytes in the middle of its middle chunk flipped: (path, that
    chunk's index record).
    """
    path = tmp_path / 'log.mcap'
    chunks = _chunked_log(path)
    bad = chunks[len(chunks) // 2]
    data = bytearray(path.read_bytes())
    middle = bad.chunk_start_offset + bad.chunk_length // 2
    data[middle:middle + 8] = bytes(b ^ 0x5A for b in data[middle:middle + 8])
    corrupted = tmp_path / 'corrupted.mcap'
    corrupted.write_bytes(bytes(data))
    return corrupted, bad


def test_a_corrupted_chunk_is_reported_or_skipped(tmp_path):
    """
    Check that a corrupted chunk is reported via the summary or skipped by the scan.

    D5: a chunk whose bytes were altered (not cut): via the summary, one McapReadError
    (not a KeyError or ZstdError); the linear scan skips that chunk and reads the others.
    """
    from rl_attack_control.io.mcap.reader import McapReadError

    corrupted, bad = _log_with_a_corrupted_chunk(tmp_path)
    with McapRunReader(corrupted) as r:
        assert r.has_summary
        with pytest.raises(McapReadError, match='corrupted.mcap'):
            list(r.iter_raw())
    with McapRunReader(corrupted, use_summary=False) as r:
        ks = [round(m.log_time_ns / T) for m in r.iter_raw()]
        skipped = r.corrupted()
    first, last = round(bad.message_start_time / T), round(bad.message_end_time / T)
    assert ks == [k for k in range(300) if not first <= k <= last]      # that chunk's, no more
    # and the reader says so: what it skipped, and (the summary still counts them) how much
    assert skipped == {'records': 1, 'bytes': bad.chunk_length, 'messages_read': len(ks),
                       'messages_in_summary': 300}
    for use_summary in (True, False):                 # the intact log: nothing to say
        with McapRunReader(tmp_path / 'log.mcap', use_summary=use_summary) as r:
            assert len(list(r.iter_raw())) == 300 and r.corrupted() is None


def test_replay_reads_a_corrupted_log_record_by_record(tmp_path):
    """
    Check that replay reads a log with a corrupted chunk record by record.

    replay (the verb and the node share replay_records) plays what is intact of a log whose
    chunk CRC fails, as report does, instead of refusing the whole file.
    """
    from rl_attack_control.nodes.player import load_recording

    corrupted, bad = _log_with_a_corrupted_chunk(tmp_path)
    from rl_attack_control.nodes.player import recording_warnings

    recording = load_recording(corrupted)
    first, last = round(bad.message_start_time / T), round(bad.message_end_time / T)
    assert [round(t / T) for t, _, _ in recording.records] == \
        [k for k in range(300) if not first <= k <= last]
    # it played them without a word: the warning says what is missing
    assert recording_warnings(recording) == [
        f'{corrupted}: 1 corrupted record(s) ({bad.chunk_length} bytes) skipped: '
        f'{last - first + 1} of the 300 messages its summary counts are lost']
    assert recording.closed                       # read by scan, but its summary is there
    # a file its writer never closed (cut) replays what it holds, and says so
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes((tmp_path / 'log.mcap').read_bytes()[:6000])
    truncated = load_recording(cut)
    assert not truncated.closed and recording_warnings(truncated) == [
        f'{cut} has no summary (its writer did not close it: killed?): replaying the '
        f'{len(truncated.records)} messages it holds']


def test_the_scan_never_reads_more_than_the_file(tmp_path):
    """D5: a corrupted record length (up to 2**64) must not become a read of that size."""
    import io

    from rl_attack_control.io.mcap.reader import _scan_records, _scan_stream

    path = tmp_path / 'log.mcap'
    _chunked_log(path, steps=20)
    good = path.read_bytes()
    first = 8                                    # after the magic: walk to the first chunk
    while good[first] != 0x06:
        first += 9 + int.from_bytes(good[first + 1:first + 9], 'little')
    data = good[:first + 1] + (2 ** 62).to_bytes(8, 'little') + good[first + 9:]
    (tmp_path / 'huge.mcap').write_bytes(data)
    assert [r for r in _scan_records(tmp_path / 'huge.mcap')
            if type(r).__name__ == 'Message'] == []

    sizes = []

    class Recording(io.BytesIO):
        def read(self, size=-1):
            sizes.append(size)
            return super().read(size)
    list(_scan_stream(Recording(data)))
    assert max(sizes) <= len(data)


SIGKILL_SCRIPT = r"""
import os, signal, sys
from sensor_msgs.msg import JointState
from rl_attack_control.io.mcap.writer import McapRunWriter
from rl_attack_control.protocol.serialization import serialize
w = McapRunWriter(sys.argv[1], chunk_size=8192, flush_interval=None,
                  metadata={'config': {'run': 'sigkill'}})
w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
def msg(k):
    m = JointState(); m.name = ['joint1']; m.position = [float(k)]
    m.header.stamp.sec = k
    return serialize(m)
n_flushed = 600
for k in range(n_flushed):
    w.write('/joint_states', msg(k), k * 1000)
w.flush()
for k in range(n_flushed, n_flushed + 20):   # stays in the open chunk: lost on SIGKILL
    w.write('/joint_states', msg(k), k * 1000)
print(n_flushed, flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_sigkill_leaves_readable_chunks(tmp_path):
    path = tmp_path / 'killed.mcap'
    script = tmp_path / 'killer.py'
    script.write_text(SIGKILL_SCRIPT)
    proc = subprocess.run([sys.executable, str(script), str(path)], env=_env(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    n_flushed = int(proc.stdout.split()[0])

    with McapRunReader(path) as r:
        assert not r.has_summary
        msgs = list(r.iter_messages())
        assert r.metadata()['config'] == {'run': 'sigkill'}
        assert r.topics() == {'/joint_states': JS}
    ks = [int(m.msg.position[0]) for m in msgs]
    assert len(ks) >= n_flushed
    assert ks == list(range(len(ks)))
    assert [m.log_time_ns for m in msgs] == [k * 1000 for k in ks]

    # mcap's own reader, non-summary (linear) path: every complete chunk, then end of data
    from mcap.exceptions import EndOfFile
    from mcap.reader import NonSeekingReader
    from mcap_ros2.decoder import DecoderFactory
    seen = []
    with open(path, 'rb') as f:
        reader = NonSeekingReader(f, decoder_factories=[DecoderFactory()])
        try:
            for _schema, _channel, message, decoded in reader.iter_decoded_messages(
                    log_time_order=False):
                seen.append(int(decoded.position[0]))
        except EndOfFile:
            pass
    assert seen == ks


SIGTERM_SCRIPT = r"""
import os, signal, sys, json
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from rl_attack_control.io.mcap.writer import McapRunWriter
from rl_attack_control.protocol.serialization import serialize
mode = sys.argv[2]
w = McapRunWriter(sys.argv[1], chunk_size=4096, metadata={'config': {'run': 'sigterm'}})
w.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
w.add_topic('/effort_controller/commands', 'std_msgs/msg/Float64MultiArray')
stop = False
state = {}
def handler(signum, frame):
    global stop
    state['closed_in_handler'] = w.close()
    stop = True
    if mode == 'raise':
        raise SystemExit(0)
signal.signal(signal.SIGTERM, handler)
ok = 0
k = 0
try:
    while not stop:
        m = JointState(); m.name = ['joint1']; m.position = [float(k)]
        c = Float64MultiArray(); c.data = [float(k)]
        if w.write('/joint_states', serialize(m), k * 1000):
            ok += 1
        if w.write('/effort_controller/commands', serialize(c), k * 1000 + 1):
            ok += 1
        k += 1
        if k == 2000:
            print('ready', flush=True)
finally:
    print(json.dumps({'ok': ok, 'counts': w.counts, 'closed': w.closed,
                      'dropped': w.dropped, **state}), flush=True)
"""


@pytest.mark.parametrize('mode', ['flag', 'raise'])
def test_sigterm_closes_with_summary(tmp_path, mode):
    path = tmp_path / f'term_{mode}.mcap'
    script = tmp_path / 'term.py'
    script.write_text(SIGTERM_SCRIPT)
    proc = subprocess.Popen([sys.executable, str(script), str(path), mode], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.strip() == 'ready', proc.stderr.read()
        proc.send_signal(signal.SIGTERM)            # while it writes on (it printed mid-loop)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    info = json.loads(out.strip().splitlines()[-1])
    assert info['closed'] is True

    with McapRunReader(path) as r:
        assert r.has_summary
        counts = r.message_counts()
        bag = r.bag_metadata()
        raw = list(r.iter_raw(log_time_order=False))
    assert counts == info['counts']
    assert sum(counts.values()) == len(raw) == bag['message_count']
    if mode == 'flag':
        assert len(raw) == info['ok']  # every accepted message, nothing else
    else:
        # the handler raised inside write(): that one message may be in the file although
        # write() never returned True
        assert info['ok'] <= len(raw) <= info['ok'] + 1
    js = [m for m in raw if m.topic == '/joint_states']
    assert [m.log_time_ns for m in js] == [k * 1000 for k in range(len(js))]
    assert len(js) >= 2000
    # also valid for mcap's summary path
    from mcap.reader import make_reader
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == len(raw)


# --------------------------------------------------------------------------- bad paths

def test_unwritable_paths_raise_naming_the_path(tmp_path):
    afile = tmp_path / 'plain_file'
    afile.write_text('x')
    bad = afile / 'run.mcap'  # parent is a file
    with pytest.raises(OSError) as ei:
        McapRunWriter(bad)
    assert str(afile) in str(ei.value)

    with pytest.raises(OSError) as ei:
        McapRunWriter(tmp_path)  # a directory
    assert str(tmp_path) in str(ei.value)

    proc_path = Path('/proc/rl_attack_control_no_such_dir/run.mcap')
    with pytest.raises(OSError) as ei:
        McapRunWriter(proc_path)
    assert '/proc/rl_attack_control_no_such_dir' in str(ei.value)

    if os.geteuid() != 0:
        ro = tmp_path / 'ro'
        ro.mkdir()
        ro.chmod(0o500)
        try:
            with pytest.raises(OSError, match=str(ro)):
                McapRunWriter(ro / 'run.mcap')
        finally:
            ro.chmod(0o700)


def test_reader_errors_name_the_path(tmp_path):
    with pytest.raises(OSError, match='missing.mcap'):
        McapRunReader(tmp_path / 'missing.mcap')
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all')
    with pytest.raises(Exception, match='junk.mcap'):
        McapRunReader(junk)


def test_ros2_cli_if_available(run_file, tmp_path):
    """`ros2 bag info` on the file, when a ROS 2 installation with the CLI is on PATH."""
    ros2 = shutil.which('ros2')
    if ros2 is None:
        pytest.skip('ros2 CLI not installed')
    proc = subprocess.run([ros2, 'bag', 'info', str(run_file)], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert '/joint_states' in proc.stdout


class _HandlerInsidePut:
    """Stands in for the writer's queue; runs "a signal handler" (close()) inside a write()."""

    def __init__(self, writer, when):
        self.q, self.writer, self.when, self.fired = writer._q, writer, when, None

    def put(self, item):
        armed = item[0] == 0 and self.fired is None  # a message, first time
        if armed and self.when == 'before':
            self.fired = self.writer.close()
        self.q.put(item)
        if armed and self.when == 'after':
            self.fired = self.writer.close()

    def get(self, *args, **kwargs):
        return self.q.get(*args, **kwargs)

    def get_nowait(self):
        return self.q.get_nowait()

    def empty(self):
        return self.q.empty()


@pytest.mark.parametrize('when', ['before', 'after'])
def test_close_from_a_handler_inside_write(tmp_path, when):
    """Close() from a signal handler that interrupted write() just before / after its put."""
    path = tmp_path / f'handler_{when}.mcap'
    w = McapRunWriter(path, chunk_size=512)
    w.add_topic('/clock', CLK)
    for k in range(20):
        assert w.write('/clock', serialize(_clock(k)), k * T)
    w._q = _HandlerInsidePut(w, when)
    accepted = w.write('/clock', serialize(_clock(20)), 20 * T)
    assert w._q.fired is True and w.closed
    assert accepted is (when == 'after')  # True exactly when the message made it into the file
    assert w.write('/clock', serialize(_clock(21)), 21 * T) is False
    n = 21 if accepted else 20
    assert w.dropped == 2 - (n - 20)
    with McapRunReader(path) as r:
        assert r.has_summary
        assert r.message_counts() == {'/clock': n}
        assert r.bag_metadata()['message_count'] == n
        assert [m.log_time_ns for m in r.iter_raw()] == [k * T for k in range(n)]


def test_close_from_another_thread_while_writing(tmp_path):
    import threading
    path = tmp_path / 'threads.mcap'
    w = McapRunWriter(path, chunk_size=1024)
    w.add_topic('/clock', CLK)
    ok = []
    writing = threading.Event()

    def writer():
        k = 0
        while True:
            if not w.write('/clock', serialize(_clock(k)), k * T):
                break
            ok.append(k)
            k += 1
            if k == 1000:
                writing.set()                   # several chunks written, and it goes on

    th = threading.Thread(target=writer)
    th.start()
    assert writing.wait(60)
    assert w.close() is True
    th.join(timeout=10)
    assert not th.is_alive()
    with McapRunReader(path) as r:
        assert r.has_summary
        assert [round(m.log_time_ns / T) for m in r.iter_raw()] == ok


def test_unclosed_writer_is_closed_at_interpreter_exit(tmp_path):
    path = tmp_path / 'atexit.mcap'
    script = ('import sys\n'
              'from rosgraph_msgs.msg import Clock\n'
              'from rl_attack_control.io.mcap.writer import McapRunWriter\n'
              'from rl_attack_control.protocol.serialization import serialize\n'
              'w = McapRunWriter(sys.argv[1])\n'
              "w.add_topic('/clock', 'rosgraph_msgs/msg/Clock')\n"
              'for k in range(100):\n'
              "    w.write('/clock', serialize(Clock()), k)\n")
    proc = subprocess.run([sys.executable, '-c', script, str(path)], env=_env(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    with McapRunReader(path) as r:
        assert r.has_summary and r.message_counts() == {'/clock': 100}


def test_write_errors_surface_naming_the_path(tmp_path):
    if os.path.exists('/dev/full'):
        with pytest.raises(OSError, match='/dev/full'):
            McapRunWriter('/dev/full')  # every write fails with ENOSPC: caught at construction
    path = tmp_path / 'fails.mcap'
    w = McapRunWriter(path)
    w.add_topic('/clock', CLK)

    def broken(*args, **kwargs):
        raise OSError(28, 'No space left on device')

    w._writer.add_message = broken
    w.write('/clock', serialize(_clock(0)), 0)  # accepted; fails in the writer thread
    with pytest.raises(OSError, match=str(path)):
        w.flush()
    with pytest.raises(OSError, match='fails.mcap'):
        w.write('/clock', serialize(_clock(1)), T)
    with pytest.raises(OSError, match='fails.mcap'):
        w.close()
    assert w.close() is False  # reported once; the file is not valid


@pytest.mark.parametrize('signum', [signal.SIGTERM, signal.SIGINT])
def test_simulate_out_stopped_by_a_signal_closes_its_log(tmp_path, signum):
    """
    SPEC §3: a log survives SIGINT/SIGTERM with a valid summary.

    `simulate --out` ended on SIGTERM without one (rosbags and mcap_ros2 refused the file) and
    printed a traceback on SIGINT; it now closes the log, says so, and exits 128 + signal.
    """
    from mcap.reader import make_reader
    scenario = Path(__file__).resolve().parents[2] / 'config' / 'scenarios' / 'sensor_replay.yaml'
    out = tmp_path / 'stopped.mcap'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'rl_attack_control.cli', 'simulate', str(scenario),
         '--set', 'timing.duration=1000000', '--out', str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # the signal comes once the log holds some chunks (a file's content, polled)
        deadline = time.monotonic() + 120
        while not out.exists() or out.stat().st_size < 200_000:
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.05)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signum, err
    assert 'Traceback' not in err and f'simulate stopped by {signum.name}' in err
    with open(out, 'rb') as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 1000
    from rosbags.highlevel import AnyReader
    with AnyReader([out]) as reader:
        assert sum(1 for _ in reader.messages()) == summary.statistics.message_count
