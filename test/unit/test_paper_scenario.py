"""The paper's scenario (SPEC §1.5), recommended settings versus the literal law (issue 2)."""
import pytest

from rl_attack_control.io.scenarios import scenario_dir
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate

PAPER = scenario_dir() / "paper_manipulator.yaml"


@pytest.mark.parametrize("period, bound", [(0.1, 0.15), (0.01, 0.02)])
def test_paper_manipulator_tracks(period, bound):
    metrics, _, _ = simulate(load_scenario(PAPER, [f"timing.period={period}"]))
    assert metrics["finite"]
    assert metrics["rms_error_late"][0] <= bound
    assert metrics["weights_converged_at"] is not None and metrics["weights_converged_at"] <= 5.0
    assert metrics["steps"] == round(20.0 / period)


def test_without_feedback_learning_the_recommended_scenario_still_needs_its_feedforward():
    """Dropping the model feedforward visibly degrades tracking: the test would notice a
    feedforward that did nothing."""
    base, _, _ = simulate(load_scenario(PAPER))
    worse, _, _ = simulate(load_scenario(PAPER, ["controller.feedforward=none"]))
    assert worse["rms_error_late"][0] > 3 * base["rms_error_late"][0]


def test_paper_literal_law_fails_to_track_position():
    """SPEC §1.4: g' eta = eta_2, the literal law has no position feedback. We assert the failure
    we report in the README, so that a change that silently "fixes" it is noticed."""
    metrics, _, _ = simulate(load_scenario(scenario_dir() / "paper_literal.yaml"))
    assert metrics["finite"]
    assert metrics["rms_error_late"][0] > 1.0


def test_every_shipped_scenario_loads_and_runs_finite():
    for path in sorted(scenario_dir().glob("*.yaml")):
        metrics, _, _ = simulate(load_scenario(path, ["timing.duration=2.0"]))
        assert metrics["finite"], path.name
        assert metrics["scenario"] == path.stem
