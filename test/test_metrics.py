"""SPEC §4 metrics on hand-made arrays, and the CLI's metrics file."""
import json
import subprocess
import sys

import numpy as np
import pytest

from rl_attack_control.api.common import scenario_dir
from rl_attack_control.core.metrics import compute_metrics, weights_converged_at

KEYS = {"scenario", "steps", "duration", "rms_error", "rms_error_late", "max_abs_error_late", "cost",
        "weights_final", "weights_converged_at", "finite"}


def test_converged_at_is_the_first_time_after_which_weights_stay_in_the_band():
    times = np.arange(6) * 0.5
    weights = np.array([[0.0], [2.0], [0.96], [1.04], [0.99], [1.0]])
    assert weights_converged_at(times, weights) == 1.0
    weights[3] = [1.2]
    assert weights_converged_at(times, weights) == 2.0
    assert weights_converged_at(times, np.array([[1.0], [1.0], [1.0]])) == 0.0
    assert weights_converged_at(times[:3], np.array([[0.0], [5.0], [1.0]])) is None


def test_rms_cost_and_late_window():
    T = 0.1
    err = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 2.0], [0.0, -2.0]])
    effort = np.array([[1.0], [0.0], [0.0], [3.0]])
    Q = np.repeat(np.eye(2)[None], 4, axis=0)
    m = compute_metrics(scenario_name="x", period=T, state_error=err, effort=effort,
                        weight_times=np.arange(5) * T, weights=np.ones((5, 3)), cost_weights=Q,
                        critic=[1.0], actor=[1.0], adversary=[1.0])
    assert set(m) == KEYS
    assert m["rms_error"] == pytest.approx([np.sqrt(0.5), np.sqrt(2.0)])
    assert m["rms_error_late"] == pytest.approx([0.0, 2.0])
    assert m["max_abs_error_late"] == pytest.approx([0.0, 2.0])
    assert m["cost"] == pytest.approx((1 + 1 + 1 + 0 + 4 + 0 + 4 + 9) * T)
    assert m["finite"] and m["steps"] == 4 and m["duration"] == pytest.approx(0.4)


def test_simulate_cli_writes_every_metrics_key(tmp_path):
    out = tmp_path / "m.json"
    proc = subprocess.run([sys.executable, "-m", "rl_attack_control.cli", "simulate",
                           str(scenario_dir() / "actuator_bias.yaml"), "--set", "timing.duration=6",
                           "--set", "attack.0.amplitude=0.5", "--metrics", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads(out.read_text())
    assert KEYS <= set(metrics)
    assert metrics["scenario"] == "actuator_bias" and metrics["steps"] == 60
    assert set(metrics["weights_final"]) == {"critic", "actor", "adversary"}
    assert len(metrics["rms_error"]) == 2 and len(metrics["weights_final"]["critic"]) == 12


def test_simulate_cli_names_a_bad_key_and_exits_2(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "rl_attack_control.cli", "simulate",
                           str(scenario_dir() / "paper_manipulator.yaml"), "--set", "controller.gains.critc=1"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "controller.gains.critc" in proc.stderr and "Traceback" not in proc.stderr
