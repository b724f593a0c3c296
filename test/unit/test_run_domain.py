"""
`rl-attack-control run` takes a DDS domain of its own.

`rl-attack-control run` takes a DDS domain of its own (api/run.py ``claim_domain``): two runs on
one machine never share a domain, whose nodes would take each other's messages.

ROS-free: the lock files live in a temporary directory of the test's own.
"""
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile

import pytest
from rl_attack_control.orchestration import domains
from suite_helpers import cli, SCENARIOS


@pytest.fixture
def lock_dir(tmp_path, monkeypatch):
    monkeypatch.setenv(domains.LOCK_DIR_VARIABLE, str(tmp_path))
    monkeypatch.delenv('ROS_DOMAIN_ID', raising=False)
    return tmp_path


def test_the_lock_files_are_machine_wide_whatever_tmpdir_says(monkeypatch, tmp_path):
    """Check that runs with different $TMPDIR (a CI job's, pam_tmpdir) share the DDS domains."""
    monkeypatch.delenv(domains.LOCK_DIR_VARIABLE, raising=False)
    monkeypatch.setenv('TMPDIR', str(tmp_path))
    monkeypatch.setattr(tempfile, 'tempdir', None)
    assert domains.domain_lock_path(5) == Path('/tmp/rl_attack_control_domain_5.lock')


def test_a_given_domain_is_held_until_the_run_lets_it_go(lock_dir):
    domain, fd = domains.claim_domain(7)
    assert domain == 7
    assert (lock_dir / 'rl_attack_control_domain_7.lock').read_text().strip() == str(os.getpid())
    with pytest.raises(ValueError) as err:
        domains.claim_domain(7)
    message = str(err.value)
    assert message.startswith('--domain-id: ROS_DOMAIN_ID=7 is in use by another '
                              f'rl-attack-control run (pid {os.getpid()}: ')     # this process
    os.close(fd)
    domain, fd = domains.claim_domain(7)
    os.close(fd)


def test_ros_domain_id_from_the_environment_is_named_as_the_source(lock_dir, monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', '9')
    domain, fd = domains.claim_domain(None)
    assert domain == 9
    with pytest.raises(ValueError, match=r'^\$ROS_DOMAIN_ID: ROS_DOMAIN_ID=9 is in use'):
        domains.claim_domain(None)
    os.close(fd)
    for bad, text in (('x1', "expected an integer 0..232, got 'x1'"), ('300', 'got 300')):
        monkeypatch.setenv('ROS_DOMAIN_ID', bad)
        with pytest.raises(ValueError, match=r'^\$ROS_DOMAIN_ID: expected') as err:
            domains.claim_domain(None)
        assert text in str(err.value)
    with pytest.raises(ValueError, match=r'^--domain-id: expected 0..232'):
        domains.claim_domain(-1)


def test_without_a_domain_each_run_gets_a_free_private_one(lock_dir, monkeypatch):
    monkeypatch.setattr(domains, 'PRIVATE_DOMAINS', range(1, 4))
    claims = [domains.claim_domain(None) for _ in range(3)]
    assert sorted(d for d, _ in claims) == [1, 2, 3]
    with pytest.raises(ValueError, match=r'^every private ROS_DOMAIN_ID \(1..3\) is in use'):
        domains.claim_domain(None)
    os.close(claims[1][1])
    domain, fd = domains.claim_domain(None)
    assert domain == claims[1][0]
    for d, f in [claims[0], claims[2], (domain, fd)]:
        os.close(f)


def test_a_killed_run_frees_its_domain(lock_dir):
    """
    The lock is the open descriptor: SIGKILL, with no chance to clean up, still frees it.

    The holder named is a process that has the file open (found in /proc/*/fd), never merely the
    pid the file names.
    """
    holder = subprocess.Popen(
        [sys.executable, '-c',
         'import time\n'
         'from rl_attack_control.orchestration.domains import claim_domain\n'
         'claim_domain(11); print("held", flush=True); time.sleep(60)'],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == 'held'
        with pytest.raises(ValueError, match=rf'in use by another rl-attack-control run '
                                             rf'\(pid {holder.pid}: '):
            domains.claim_domain(11)
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    domain, fd = domains.claim_domain(11)
    os.close(fd)
    # the file still names a pid, but nobody holds it open: no holder is named
    assert domains._holder(11) == ''


def test_run_refuses_a_domain_another_run_holds_before_starting_anything(lock_dir, tmp_path):
    domain, fd = domains.claim_domain(13)
    try:
        env = dict(os.environ)
        proc = subprocess.run(cli() + ['run', str(SCENARIOS / 'paper_manipulator.yaml'),
                                       '--out', str(tmp_path / 'r.mcap'), '--domain-id', '13'],
                              env=env, capture_output=True, text=True, timeout=60)
    finally:
        os.close(fd)
    assert proc.returncode == 2, proc.stderr
    assert 'ROS_DOMAIN_ID=13 is in use by another rl-attack-control run' in proc.stderr
    assert 'run paper_manipulator:' not in proc.stderr          # no node was started
    assert not (tmp_path / 'r.mcap').exists()


def test_a_planted_lock_file_is_refused_not_followed(lock_dir, monkeypatch):
    """
    Check that a planted lock file is refused, not followed.

    A symlink or a FIFO where a lock file should be (another user may plant them in /tmp)
    is neither written through nor opened for ever: a requested domain is refused naming the
    file, and a private domain is looked for elsewhere.
    """
    victim = lock_dir / 'victim'
    victim.write_text('precious')
    os.symlink(victim, lock_dir / 'rl_attack_control_domain_3.lock')
    os.mkfifo(lock_dir / 'rl_attack_control_domain_4.lock')
    for domain in (3, 4):
        with pytest.raises(ValueError,
                           match=rf"^--domain-id: cannot take ROS_DOMAIN_ID={domain}'s "
                                 rf'lock: .*rl_attack_control_domain_{domain}.lock'):
            domains.claim_domain(domain)
    assert victim.read_text() == 'precious'
    monkeypatch.setattr(domains, 'PRIVATE_DOMAINS', range(3, 6))
    domain, fd = domains.claim_domain(None)
    assert domain == 5
    os.close(fd)


def bound_ports(domain_ids):
    """Bind a UDP port in each domain's RTPS block, as a participant does; return the sockets."""
    import socket
    sockets = []
    for domain_id in domain_ids:
        first = domains.PORT_BASE + domains.DOMAIN_GAIN * domain_id
        for port in range(first + 10, first + domains.DOMAIN_GAIN):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind(('127.0.0.1', port))
            except OSError:
                sock.close()            # bound already: the domain has its port anyway
                continue
            sockets.append(sock)
            break
    return sockets


def test_a_domain_with_participants_is_never_picked(lock_dir, monkeypatch):
    """A domain some other program's DDS participant uses (it takes no lock) is not private."""
    monkeypatch.setattr(domains, 'PRIVATE_DOMAINS', range(1, 4))
    free = [d for d in domains.PRIVATE_DOMAINS if not domains.domain_has_participants(d)]
    if len(free) < 2:
        pytest.skip(f'domains 1..3 have participants on this machine already: {free} free')
    sockets = bound_ports(free[:-1])
    try:
        assert all(domains.domain_has_participants(d) for d in free[:-1])
        for _ in range(10):                         # the order is random
            domain, fd = domains.claim_domain(None)
            os.close(fd)
            assert domain == free[-1]
        assert domains.free_domain() == free[-1]
        sockets += bound_ports([free[-1]])
        with pytest.raises(ValueError, match='in use by another rl-attack-control run or has '
                                             'DDS participants'):
            domains.claim_domain(None)
    finally:
        for sock in sockets:
            sock.close()
    # a domain asked for is the caller's to share (with a robot, say): participants or not
    sockets = bound_ports([free[0]])
    try:
        domain, fd = domains.claim_domain(free[0])
        os.close(fd)
    finally:
        for sock in sockets:
            sock.close()


def test_make_picks_a_domain_without_participants(tmp_path):
    """The Makefile's script (stdlib only, run as a file) prints a domain nobody uses."""
    script = Path(domains.__file__)
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    env[domains.LOCK_DIR_VARIABLE] = str(tmp_path)
    out = subprocess.run([sys.executable, '-I', str(script)], env=env, capture_output=True,
                         text=True, timeout=30, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    domain = int(out.stdout)
    assert domain in domains.PRIVATE_DOMAINS and not domains.domain_has_participants(domain)
