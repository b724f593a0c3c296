"""
The paper's scenario and every shipped attack scenario at its full length.

The paper's scenario (SPEC §1.5), recommended settings versus the literal law (issue 2), and
every shipped attack scenario at its full length, so that each attack acts and shows.

Each attack's bound compares the attack window [start, stop) of the scenario with the same
window of the same scenario without its attack: a bound is the measured effect with a margin
that a wrong implementation (a flipped sign, half the amplitude, an attack that never acts)
would cross. The exact figures are pinned by test_scenario_table.py; these bounds say what each
attack must do.
"""
import numpy as np
import pytest
from rl_attack_control.core.scenario import load_scenario
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.scenarios import scenario_dir

PAPER = scenario_dir() / 'paper_manipulator.yaml'


@pytest.mark.parametrize('period, bound', [(0.1, 0.08), (0.01, 0.01)])
def test_paper_manipulator_tracks(period, bound):
    """
    Late RMS position error: 0.066 rad at T = 0.1 s, 0.0067 at T = 0.01 s (docs/results.md).

    Most of it is the zero-order hold of a feedforward that changes within the period, an error
    proportional to T: the bound at T = 0.1 s is the measured figure + 20 %, at 0.01 s a tenth of
    the figure at 0.1 s + 50 %. The paper says the weights settle in about 2 s: 2.0 s is the bound
    (measured 1.6 s).
    """
    metrics, _, _ = simulate(load_scenario(PAPER, [f'timing.period={period}']))
    assert metrics['finite']
    assert metrics['steps'] == round(20.0 / period)
    assert metrics['rms_error_late'][0] <= bound, metrics['rms_error_late']
    assert metrics['weights_converged_at'] is not None and metrics['weights_converged_at'] <= 2.0


def test_without_feedback_learning_the_recommended_scenario_still_needs_its_feedforward():
    """
    Check that the recommended scenario still needs its model feedforward.

    Dropping the model feedforward degrades tracking by a factor of 36 (2.35 against
    0.066 rad): a feedforward that did nothing, or half of what it should, fails 10x.
    """
    base, _, _ = simulate(load_scenario(PAPER))
    worse, _, _ = simulate(load_scenario(PAPER, ['controller.feedforward=none']))
    assert worse['rms_error_late'][0] > 10 * base['rms_error_late'][0]


def test_paper_literal_law_fails_to_track_position():
    """
    SPEC §1.4: g' eta = eta_2, the literal law has no position feedback.

    The late RMS error (7.19 rad) exceeds the reference's own amplitude (4.08 rad): it does not
    track at all. Bounds +-10 % of the measured figure, so that a change that "fixes" the literal
    law or makes it diverge is noticed.
    """
    metrics, _, _ = simulate(load_scenario(scenario_dir() / 'paper_literal.yaml'))
    assert metrics['finite']
    assert 6.5 < metrics['rms_error_late'][0] < 7.9, metrics['rms_error_late']


def test_every_shipped_scenario_runs_finite_at_its_full_length():
    for path in sorted(scenario_dir().glob('*.yaml')):
        scenario = load_scenario(path)
        metrics, _, _ = simulate(scenario)
        assert metrics['finite'], path.name
        assert metrics['scenario'] == path.stem
        duration, period = scenario['timing']['duration'], scenario['timing']['period']
        assert metrics['steps'] == round(duration / period), path.name
        for attack in scenario['attack']:       # the attack window lies inside the run
            assert attack['start'] < duration, (path.name, attack)


# ------------------------------------------------------------------------- each attack acts

class Window:
    """
    One attack scenario run with and without its attack, cut to its window.

    One attack scenario run at full length, with and without its attack, cut to the
    attack's window [start, stop).
    """

    def __init__(self, name):
        self.scenario = load_scenario(scenario_dir() / f'{name}.yaml')
        attack = self.scenario['attack'][0]
        self.attack = attack
        _, trace, _ = simulate(self.scenario)
        _, clean, _ = simulate(load_scenario(scenario_dir() / f'{name}.yaml', ['attack=[]']))
        self.run, self.clean = trace.arrays(), clean.arrays()
        t = self.run['time']
        stop = attack.get('stop')
        self.mask = (t >= attack['start']) & (t < (t[-1] + 1 if stop is None else stop))
        assert self.mask.sum() >= 50, 'the attack window holds too few steps to judge'

    def rms(self, component, clean=False):
        e = (self.clean if clean else self.run)['state_error'][self.mask, component]
        return float(np.sqrt(np.mean(e ** 2)))

    def ratio(self, component):
        """RMS error in the window under attack over the same without it."""
        return self.rms(component) / self.rms(component, clean=True)


@pytest.fixture(scope='module')
def windows():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = Window(name)
        return cache[name]
    return get


def test_actuator_bias_offsets_the_position_by_its_steady_state(windows):
    """
    Check that an actuator bias offsets the position by its steady state.

    A constant torque d on the filtered-error loop z_dot = -delta z + d holds
    z = d / delta, so e_q = d / (delta Lambda) = 2 / (3 * 2) = 0.33 rad, less what the learned
    actor adds to the feedback (measured mean 0.290 rad). Bounds: 0.22 (below it, half the
    amplitude, 0.146) to 0.36 (the loop's value + 8 %); a flipped sign gives -0.285.
    """
    w = windows('actuator_bias')
    late = w.run['time'][w.mask] >= w.attack['start'] + 2.0      # past the 1/delta transient
    mean = float(np.mean(w.run['state_error'][w.mask][late, 0]))
    assert 0.22 < mean < 0.36, mean
    assert abs(float(np.mean(w.clean['state_error'][w.mask][late, 0]))) < 0.02


def test_actuator_dos_drops_its_share_of_commands_and_shakes_the_velocity(windows):
    """
    Check that actuator DoS drops its share of commands and shakes the velocity.

    p = 0.3 over 100 steps: the share of commands the plant did not get (it held the last
    one) is 0.3 within three binomial standard deviations (+-0.14). The held commands raise the
    window's RMS velocity error 1.89x over the clean run; bounds 1.6 to 2.3 (p = 0.15 gives
    1.40).
    """
    w = windows('actuator_dos')
    held = np.any(w.run['effort'][w.mask] != w.run['command'][w.mask], axis=1)
    assert abs(held.mean() - 0.3) < 3 * np.sqrt(0.3 * 0.7 / held.size), held.mean()
    assert 1.6 < w.ratio(1) < 2.3, w.ratio(1)


def test_actuator_sine_shakes_the_velocity_at_its_amplitude(windows):
    """
    Check that an actuator sine shakes the velocity at its amplitude.

    2 N m at 1 Hz through z_dot = -3 z + d, e = z / (s + 2): the velocity error gains a
    1 Hz component of amplitude 2 * 0.137 = 0.27 rad/s. Measured: RMS velocity error 0.276
    rad/s in the window against 0.153 clean; bounds 0.22 to 0.33 rad/s (half the amplitude
    gives 0.194).
    """
    w = windows('actuator_sine')
    assert 0.22 < w.rms(1) < 0.33, w.rms(1)
    assert w.rms(1, clean=True) < 0.18


def test_beta_sine_moves_the_position(windows):
    """
    Check that a sine on the adversary channel moves the position.

    0.5 sin(pi t) on the adversary channel: position RMS in the window 2.57x the clean
    run's; bounds 2.0 to 3.2 (half the amplitude gives 1.52).
    """
    w = windows('beta_sine')
    assert 2.0 < w.ratio(0) < 3.2, w.ratio(0)
    assert np.max(np.abs(w.run['adversarial_input'][w.mask])) == pytest.approx(0.5, abs=0.01)


def test_sensor_delay_breaks_the_loop(windows):
    """
    Check that a sensor delay breaks the loop.

    The controller sees the state of 0.3 s (three steps) ago, exactly; the loop then breaks:
    position RMS 20x the clean run's (the delayed loop is chaotic, so the bound is loose: 10x;
    half the delay gives 4.9x).
    """
    w = windows('sensor_delay')
    k = np.flatnonzero(w.mask)
    k = k[k >= k[0] + 3]
    assert np.array_equal(w.run['measured'][k], w.run['state'][k - 3])
    assert w.ratio(0) > 10, w.ratio(0)


def test_sensor_noise_is_seen_with_its_amplitude(windows):
    """
    Check that sensor noise is seen with its amplitude.

    The controller's view differs from the true state by noise of standard deviation
    (0.05 rad, 0.2 rad/s): the sample deviation over 150 steps is within 17 % (three standard
    errors, 1 / sqrt(2 n) each) of that. It raises the velocity error's RMS by 11 %; bound 5 %
    (half the amplitude gives 3 %).
    """
    w = windows('sensor_noise')
    noise = (w.run['measured'] - w.run['state'])[w.mask]
    spread = 3 / np.sqrt(2 * len(noise))
    np.testing.assert_allclose(noise.std(axis=0), [0.05, 0.2], rtol=spread)
    assert w.ratio(1) > 1.05, w.ratio(1)


def test_sensor_replay_plays_the_recording_back_and_breaks_the_loop(windows):
    """
    Check that a sensor replay plays the recording back and breaks the loop.

    While active (10-16 s) the controller sees the states of 4-8 s again, cyclically,
    exactly; acting on them the loop is lost: position RMS above 10 rad (measured 44 rad)
    against 0.066 clean.
    """
    w = windows('sensor_replay')
    period = w.scenario['timing']['period']
    first, record = round(w.attack['record_start'] / period), round(
        (w.attack['record_stop'] - w.attack['record_start']) / period)
    k = np.flatnonzero(w.mask)
    played = first + (k - k[0]) % record
    assert np.array_equal(w.run['measured'][k], w.run['state'][played])
    assert w.rms(0) > 10, w.rms(0)


def test_worst_case_attack_hurts_more_than_no_attack(windows):
    """
    Check that the worst-case attack hurts more than no attack.

    The adversary plays the controller's own v_hat, exactly; being the game's worst case it
    raises the position RMS (1.19x the clean run's); bounds 1.1 to 1.4. With its sign flipped
    it helps (0.83x); at half gain 1.09x.
    """
    w = windows('worst_case')
    np.testing.assert_array_equal(w.run['adversarial_input'][w.mask], w.run['v_hat'][w.mask])
    assert 1.1 < w.ratio(0) < 1.4, w.ratio(0)


def test_every_shipped_attack_type_has_a_test_here():
    tested = {'bias', 'dos', 'sinusoid', 'delay', 'noise', 'replay', 'worst_case'}
    shipped = {a['type'] for p in scenario_dir().glob('*.yaml')
               for a in load_scenario(p)['attack']}
    assert shipped <= tested, shipped - tested
