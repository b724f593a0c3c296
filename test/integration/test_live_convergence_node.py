"""
Test the controller node's live convergence diagnostics through a real ``run``.

The controller node's live convergence diagnostics (issue 16): the trailing sections of
``/controller/diagnostics`` and the one-off WARN on ``/diagnostics``, through a real ``run``.
"""
import json
import os
import subprocess

from rl_attack_control.io.mcap.reader import read_messages
from rl_attack_control.protocol import messages, wire
from suite_helpers import cli, environment, SCENARIOS


def test_run_warns_once_when_the_error_leaves_the_basis_domain(tmp_path):
    out, metrics_path = tmp_path / 'run.mcap', tmp_path / 'metrics.json'
    cmd = cli() + ['run', str(SCENARIOS / 'paper_manipulator.yaml'), '--out', str(out),
                   '--metrics', str(metrics_path), '--domain-id', os.environ['ROS_DOMAIN_ID'],
                   '--timeout', '90', '--set', 'timing.duration=2.0']
    proc = subprocess.run(cmd, cwd=tmp_path, env=environment(), capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, f'{proc.stdout}\n{proc.stderr}'
    metrics = json.loads(metrics_path.read_text())
    statuses, last = [], None
    for rec in read_messages(out, ['/diagnostics', wire.DIAGNOSTICS]):
        if rec.topic == wire.DIAGNOSTICS:
            sections = messages.parse_diagnostics(rec.msg)
            if last is None or messages.section_step(sections) > messages.section_step(last):
                last = sections
        else:
            statuses += [s for s in rec.msg.status if s.name == 'controller: convergence']
    assert len(statuses) == 1, [s.message for s in statuses]
    level = statuses[0].level
    assert (level if isinstance(level, int) else ord(level)) == 1     # WARN
    assert "left the basis' domain [-4, 4]" in statuses[0].message
    assert list(last)[-len(wire.CONVERGENCE_SECTIONS):] == list(wire.CONVERGENCE_SECTIONS)
    seconds = metrics['convergence']['outside_basis_domain_s']
    assert seconds > 0 and last['outside_basis_domain_s'][0] == seconds
