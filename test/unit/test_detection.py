"""
Detection and response (SPEC §8): noise, residual detectors, watermark, on_alarm.

Each test runs the shipped scenarios ``detection_paper`` (tracking, noise, the residual
detectors) and ``detection_replay`` (regulation, the watermark) over a few seeds; the figures
they print are those of docs/detection.md.
"""
import json

import numpy as np
import pytest
from rl_attack_control.cli import main as cli_module
from rl_attack_control.core.detection import chi2_quantile, InitialPolicy, roc
from rl_attack_control.core.scenario import build, load_scenario, ScenarioError
from rl_attack_control.core.simulation import simulate
from rl_attack_control.io.scenarios import scenario_dir
from rl_attack_control.report.roc import roc_figures, roc_table
from scipy.stats import binom
import yaml

SCENARIOS = scenario_dir()
PAPER = SCENARIOS / 'detection_paper.yaml'
REPLAY = SCENARIOS / 'detection_replay.yaml'
SEEDS = (0, 1, 2)

#: one attack of each shipped type (SPEC §2), at the magnitudes of the shipped scenarios
#: (worst_case at gain 3: at the shipped gain 1 it moves the late error by a fifth and is
#: seen in 2 of 5 seeds, docs/detection.md)
ATTACKS = {
    'bias': '{type: bias, link: actuator, start: 5.0, amplitude: 2.0}',
    'ramp': '{type: ramp, link: sensor, start: 5.0, slope: [0.05, 0.0]}',
    'sinusoid': '{type: sinusoid, link: actuator, start: 5.0, stop: 15.0, amplitude: 2.0, '
                'frequency: 1.0}',
    'noise': '{type: noise, link: sensor, start: 5.0, amplitude: [0.05, 0.2]}',
    'scaling': '{type: scaling, link: actuator, start: 5.0, factor: 0.5}',
    'replay': '{type: replay, link: sensor, record_start: 4.0, record_stop: 8.0, start: 10.0, '
              'stop: 16.0}',
    'dos_actuator': '{type: dos, link: actuator, start: 5.0, stop: 15.0, probability: 0.3}',
    'dos_sensor': '{type: dos, link: sensor, start: 5.0, stop: 15.0, probability: 0.3}',
    'delay': '{type: delay, link: sensor, start: 5.0, stop: 15.0, delay: 0.3}',
    'worst_case': '{type: worst_case, link: beta, start: 5.0, gain: 3.0}',
}
REPLAY_ATTACK = ATTACKS['replay']
BIAS_ATTACK = ATTACKS['bias']


def metrics(path, *overrides):
    return simulate(load_scenario(path, list(overrides)))[0]


def run(path, *overrides):
    return simulate(load_scenario(path, list(overrides)))


# ---------------------------------------------------------------- settings

@pytest.mark.parametrize('override, key', [
    ('detection.detectors.0.false_alarm_rate=0', 'detection.detectors.0.false_alarm_rate'),
    ('detection.detectors.0.false_alarm_rate=1', 'detection.detectors.0.false_alarm_rate'),
    ('detection.detectors.0.false_alarm_rate=1.5', 'detection.detectors.0.false_alarm_rate'),
    ('detection.detectors.1.window=0', 'detection.detectors.1.window'),
    ('detection.detectors.1.window=2.5', 'detection.detectors.1.window'),
    ('detection.detectors.2.threshold=0', 'detection.detectors.2.threshold'),
    ('detection.detectors.0.type=magic', 'detection.detectors.0.type'),
    ('detection.detectors.0.drift=1', 'detection.detectors.0.drift'),
    ('detection.detectors.1.name=chi2', 'detection.detectors.1.name'),
    ('detection.covariance=[[1.0, 0.0], [0.0, -1.0]]', 'detection.covariance'),
    ('detection.covariance=[[1.0, 2.0], [2.0, 1.0]]', 'detection.covariance'),
    ('detection.covariance=[[1.0, 0.5], [0.0, 1.0]]', 'detection.covariance'),
    ('detection.covariance=[[1.0]]', 'detection.covariance'),
    ('detection.watermark.std=[0.1, 0.1]', 'detection.watermark.std'),
    ('detection.watermark.std=[-0.1]', 'detection.watermark.std'),
    ('detection.detectors.4={type: watermark}', 'detection.watermark.std'),
    ('detection.calibration.until=0.2', 'detection.calibration.until'),
    ('detection.on_alarm=panic', 'detection.on_alarm'),
    ('detection.fallback.law=prayer', 'detection.fallback.law'),
    ('detection.fallback.state=guessed', 'detection.fallback.state'),
    ('detection.fallback.hold=-1', 'detection.fallback.hold'),
    ('detection.alarm=loud', 'detection.alarm'),
    ('plant.noise.process=[0.1, 0.1, 0.1]', 'plant.noise.process'),
    ('plant.noise.measurement=[-0.1, 0.0]', 'plant.noise.measurement'),
    ('plant.noise.sensor=[0.1, 0.1]', 'plant.noise.sensor'),
])
def test_bad_detection_settings_name_the_key(override, key):
    with pytest.raises(ScenarioError) as info:
        load_scenario(PAPER, [override])
    assert info.value.key == key
    assert str(info.value).startswith(key)


def test_a_fallback_law_that_does_not_apply_is_named():
    # the paper's literal formulation has no Riccati solution for hinf
    with pytest.raises(ScenarioError) as info:
        load_scenario(PAPER, ['controller.error=state', 'controller.feedforward=none',
                              'controller.Q=identity', 'detection.on_alarm=fallback',
                              'detection.fallback.law=hinf'])
    assert info.value.key == 'detection.fallback.law'


def test_the_initial_policy_fallback_needs_a_learner():
    with pytest.raises(ScenarioError) as info:
        load_scenario(PAPER, ['controller.law=computed_torque', 'detection.on_alarm=fallback'])
    assert info.value.key == 'detection.fallback.law'
    # a baseline under a detector that falls back on another baseline runs
    m = metrics(PAPER, 'controller.law=hinf', 'detection.on_alarm=fallback',
                'detection.fallback.law=computed_torque', f'attack=[{BIAS_ATTACK}]')
    assert m['detection']['chi2']['detected']


def test_a_bad_setting_is_exit_2_naming_the_key(capsys):
    rc = cli_module.main(['simulate', str(PAPER),
                          '--set', 'detection.detectors.0.false_alarm_rate=2'])
    assert rc == 2
    assert 'detection.detectors.0.false_alarm_rate' in capsys.readouterr().err


def test_a_run_shorter_than_its_calibration_calibrates_on_its_first_half():
    notes = []
    resolved = load_scenario(PAPER, ['timing.duration=3.0'], notes)
    assert resolved['detection']['calibration']['until'] == 1.5
    assert any(n.startswith('detection.calibration.until') for n in notes), notes


def test_resolved_detection_round_trips():
    resolved = load_scenario(PAPER, ['detection.covariance=[[1.0e-4, 0.0], [0.0, 1.0e-3]]',
                                     'detection.calibration=null'])
    assert load_scenario(resolved) == resolved


def test_the_thresholds_are_the_distributions_quantiles():
    from scipy.stats import chi2, norm
    for dof in (1, 2, 3, 4, 7, 20, 21, 101, 400):
        for alpha in (1e-9, 1e-5, 1e-3, 0.05, 0.5, 0.99):
            assert chi2_quantile(alpha, dof) == pytest.approx(chi2.isf(alpha, dof), rel=1e-11)
    monitor = build(load_scenario(REPLAY)).controller.monitor
    assert monitor.detectors[1].threshold == pytest.approx(norm.ppf(1e-3), rel=1e-14)


# ---------------------------------------------------------------- noise

def test_no_noise_and_no_detection_leave_a_run_as_it_was():
    scenario = load_scenario(SCENARIOS / 'sensor_noise.yaml')
    assert 'noise' not in scenario['plant'] and 'detection' not in scenario
    m, trace, _ = simulate(scenario)
    assert m['detection'] == {}
    # plant noise draws from streams of its own: the attack's draws are the same with it
    noisy, noisy_trace, _ = run(SCENARIOS / 'sensor_noise.yaml',
                                'plant.noise={process: [0.0, 0.02], measurement: [0.002, 0.02]}')
    injected = np.asarray(trace.measured) - np.asarray(trace.state)
    noisy_injected = np.asarray(noisy_trace.measured) - np.asarray(noisy_trace.state)
    assert np.allclose(injected, noisy_injected, rtol=0, atol=1e-12)
    assert np.any(injected != 0.0)
    assert noisy['rms_error_late'] != m['rms_error_late']


def test_noise_is_seeded_and_the_noise_free_residual_is_rounding():
    a = metrics(PAPER, 'seed=4')
    assert a == metrics(PAPER, 'seed=4')
    assert a['rms_error_late'] != metrics(PAPER, 'seed=5')['rms_error_late']
    _, _, comp = run(PAPER, 'plant.noise=null', 'detection.covariance=[[1.0, 0.0], [0.0, 1.0]]',
                     'detection.calibration=null')
    residuals = np.asarray(comp.controller.monitor.record.residuals)
    assert np.max(np.abs(residuals)) < 1e-12


# ---------------------------------------------------------------- detection

@pytest.mark.parametrize('attack', sorted(ATTACKS))
def test_each_attack_type_is_detected(attack):
    delays = []
    for seed in SEEDS:
        m = metrics(PAPER, f'attack=[{ATTACKS[attack]}]', f'seed={seed}')
        found = {name: d['delay'] for name, d in m['detection'].items()
                 if d['detected'] and d['delay'] is not None}
        assert found, f'{attack}, seed {seed}: no detector saw it ({m["detection"]})'
        delays.append(min(found.values()))
    print(f'{attack}: first detection delay per seed {delays} s')
    assert max(delays) <= 3.0


def test_clean_false_alarms_within_the_binomial_bound_exact_covariance():
    # process noise only: the residual is the noise itself, whose covariance is known
    std = (0.01, 0.02)
    alpha, window = 0.01, 5
    overrides = ['plant.noise={process: [0.01, 0.02], measurement: null}',
                 f'detection.covariance=[[{std[0] ** 2}, 0.0], [0.0, {std[1] ** 2}]]',
                 'detection.calibration=null',
                 f'detection.detectors=[{{type: chi2, false_alarm_rate: {alpha}}}, '
                 f'{{type: chi2, window: {window}, false_alarm_rate: {alpha}, name: w}}]']
    per_step = per_window = steps = windows = 0
    for seed in range(10):
        _, _, comp = run(PAPER, *overrides, f'seed={seed}')
        alarms = np.asarray(comp.controller.monitor.record.alarms)
        per_step += int(alarms[1:, 0].sum())
        steps += alarms.shape[0] - 1
        # windows that share no residual are independent trials
        disjoint = alarms[window::window, 1]
        per_window += int(disjoint.sum())
        windows += disjoint.size
    for count, trials in ((per_step, steps), (per_window, windows)):
        low, high = binom.interval(0.999, trials, alpha)
        print(f'false alarms {count} of {trials} at {alpha}: bound [{low:g}, {high:g}]')
        assert low <= count <= high


def test_clean_false_alarms_of_the_shipped_chi2_within_the_binomial_bound():
    # the documented configuration: covariance calibrated on the first 4 s of each run
    alarms = trials = 0
    for seed in range(20):
        m, _, comp = run(PAPER, f'seed={seed}')
        alarms += m['detection']['chi2']['false_alarms']
        trials += m['steps'] - comp.controller.monitor.calibration_end
    low, high = binom.interval(0.999, trials, 1.0e-3)
    print(f'chi2 false alarms: {alarms} of {trials} steps at 1e-3, bound [{low:g}, {high:g}]')
    assert low <= alarms <= high


def test_replay_is_caught_by_the_watermark_and_its_cost_is_measured():
    caught, delays, attacked_alarms, clean_alarms = 0, [], 0, 0
    clean, unmarked = [], []
    for seed in SEEDS + (3,):
        m = metrics(REPLAY, f'seed={seed}')
        mark = m['detection']['watermark']
        caught += mark['detected']
        delays.append(mark['delay'])
        attacked_alarms += mark['alarm_steps'] - mark['false_alarms']
        clean_m = metrics(REPLAY, 'attack=[]', f'seed={seed}')
        clean_alarms += clean_m['detection']['watermark']['alarm_steps']
        clean.append(clean_m)
        unmarked.append(metrics(REPLAY, 'attack=[]', 'detection.watermark=null',
                                'detection.detectors=[{type: chi2}]', f'seed={seed}'))
    assert caught == 4, delays
    # alarm steps in the 6 s of replay against those of the whole clean runs
    assert attacked_alarms > 5 * clean_alarms, (attacked_alarms, clean_alarms)
    rms = np.mean([m['rms_error_late'] for m in clean], axis=0)
    rms0 = np.mean([m['rms_error_late'] for m in unmarked], axis=0)
    cost = np.mean([m['cost'] for m in clean])
    cost0 = np.mean([m['cost'] for m in unmarked])
    print(f'watermark delays {delays}; clean late RMS {rms} vs {rms0} unmarked, '
          f'cost {cost:.3f} vs {cost0:.3f}')
    assert cost > cost0 and rms[1] > rms0[1]


def test_the_log_gives_the_same_detection_as_simulate(tmp_path, capsys):
    out, first, second = tmp_path / 'r.mcap', tmp_path / 'a.json', tmp_path / 'b.json'
    assert cli_module.main(['simulate', str(REPLAY), '--set', 'detection.on_alarm=fallback',
                            '--out', str(out), '--metrics', str(first)]) == 0
    assert cli_module.main(['report', str(out), '--metrics', str(second)]) == 0
    a, b = json.loads(first.read_text()), json.loads(second.read_text())
    assert a['detection'] == b['detection'] and a['detection']['watermark']['detected']
    assert a['rms_error_late'] == b['rms_error_late']


# ---------------------------------------------------------------- response

def outcome(attack, *response):
    ms = [metrics(PAPER, f'attack=[{attack}]', *response, f'seed={seed}') for seed in SEEDS]
    return (np.mean([m['rms_error_late'] for m in ms], axis=0),
            np.mean([m['cost'] for m in ms]))


def test_freeze_learning_holds_the_weights_in_alarm():
    _, trace, comp = run(PAPER, f'attack=[{BIAS_ATTACK}]', 'detection.on_alarm=freeze_learning')
    rec = comp.controller.monitor.record
    alarm = np.asarray(rec.alarms).any(axis=1)
    critic = np.asarray(trace.critic)
    moved = np.any(critic[1:] != critic[:-1], axis=1)       # the update of step k
    assert alarm.sum() > 50
    assert not np.any(moved[alarm]) and np.any(moved[~alarm])


def test_fallback_commands_the_fallback_law_and_holds():
    scenario = load_scenario(PAPER, [f'attack=[{BIAS_ATTACK}]', 'detection.on_alarm=fallback',
                                     'detection.fallback.hold=1.0'])
    _, trace, comp = simulate(scenario)
    rec = comp.controller.monitor.record
    responses = np.asarray(rec.responses)
    alarm = np.asarray(rec.alarms).any(axis=1)
    # fallback from an alarm until 1 s (10 steps) after the last one
    expected = np.zeros(len(alarm), dtype=bool)
    for j in np.nonzero(alarm)[0]:
        expected[j:j + 11] = True
    assert alarm.sum() > 50
    assert np.array_equal(responses == 2, expected)
    assert np.all(responses[~expected] == 0)
    policy = InitialPolicy(build(scenario).controller.inner)
    for k in np.nonzero(expected)[0][:20]:
        assert np.array_equal(trace.command[k], policy(k * 0.1, trace.measured[k]))


def test_the_responses_change_the_outcome_of_bias_and_replay():
    figures = {}
    for name, attack in (('bias', BIAS_ATTACK), ('replay', REPLAY_ATTACK)):
        base = outcome(attack)
        for response in (['detection.on_alarm=freeze_learning'],
                         ['detection.on_alarm=fallback'],
                         ['detection.on_alarm=fallback', 'detection.fallback.law=computed_torque'],
                         ['detection.on_alarm=fallback', 'detection.fallback.state=model']):
            got = outcome(attack, *response)
            figures[(name, ' '.join(response))] = (got, base)
            assert got[1] != base[1], (name, response)
            assert not np.allclose(got[0], base[0], rtol=1e-3, atol=0), (name, response)
    for key, (got, base) in figures.items():
        print(key, 'late RMS', got[0], 'cost', got[1], 'vs continue', base[0], base[1])
    # against the bias, the stiffer computed-torque law; against replay only a fallback that
    # does not believe the sensor
    bias_ct = figures[('bias',
                       'detection.on_alarm=fallback detection.fallback.law=computed_torque')]
    assert bias_ct[0][0][0] < 0.5 * bias_ct[1][0][0]
    replay_model = figures[('replay',
                            'detection.on_alarm=fallback detection.fallback.state=model')]
    assert replay_model[0][0][0] < 0.5 * replay_model[1][0][0]


def test_every_point_of_the_watermark_study_is_a_valid_scenario():
    study = yaml.safe_load((scenario_dir().parent / 'studies' /
                            'detection_watermark.yaml').read_text())
    base = scenario_dir() / f"{study['scenario']}.yaml"
    for std in study['grid']['detection.watermark.std']:
        for attack in study['grid']['attack']:
            flow = yaml.safe_dump(attack, default_flow_style=True).strip()
            scenario = load_scenario(base, [f'detection.watermark.std={std}', f'attack={flow}'])
            assert scenario['detection']['watermark']['std'] == std


def test_every_point_of_the_roc_study_is_a_valid_scenario():
    study = yaml.safe_load((scenario_dir().parent / 'studies' / 'detection_roc.yaml').read_text())
    base = scenario_dir() / f"{study['scenario']}.yaml"
    zipped = list(zip(*study['zip'].values()))
    assert len(zipped) >= 3
    for attack in study['grid']['attack']:
        for row in zipped:
            overrides = [f'attack={yaml.safe_dump(attack, default_flow_style=True).strip()}']
            overrides += [f'{key}={value}' for key, value in zip(study['zip'], row)]
            scenario = load_scenario(base, overrides)
            assert scenario['attack'] == [] or scenario['attack'][0]['type'] == attack[0]['type']
    types = {a[0]['type'] for a in study['grid']['attack'] if a}
    assert types == {'bias', 'ramp', 'sinusoid', 'noise', 'scaling', 'replay', 'dos', 'delay',
                     'worst_case'}


def test_the_watermark_statistic_is_standard_normal_on_live_data():
    # process noise only, its covariance known: the residual is the noise, independent of the
    # watermark, so the statistic of disjoint windows is N(0, 1)
    window = 20
    overrides = ['plant.noise={process: [0.01, 0.02], measurement: null}',
                 'detection.covariance=[[1.0e-4, 0.0], [0.0, 4.0e-4]]',
                 'detection.calibration=null', 'detection.watermark={std: [0.3]}',
                 f'detection.detectors=[{{type: watermark, window: {window}}}]']
    samples = []
    for seed in range(10):
        _, _, comp = run(PAPER, *overrides, f'seed={seed}')
        statistic = np.asarray(comp.controller.monitor.record.statistics)[:, 0]
        samples += statistic[window::window].tolist()
    samples = np.asarray(samples)
    print(f'watermark statistic on live data: mean {samples.mean():.3f}, '
          f'std {samples.std():.3f} over {samples.size} windows')
    assert abs(samples.mean()) < 0.4 and 0.7 < samples.std() < 1.35


def test_roc_tables_from_rows():
    def row(detected, delay, false_alarms):
        return {'detection': {'chi2': {'detected': detected, 'delay': delay,
                                       'false_alarms': false_alarms}}}
    rows = [('clean', 0, row(False, None, 2), 100), ('clean', 0, row(False, None, 0), 100),
            ('bias', 0, row(True, 0.3, 0), 100), ('bias', 0, row(True, 0.1, 0), 100),
            ('bias', 0, row(False, None, 0), 100), ('clean', 1, row(True, None, 5), 50),
            ('bias', 1, row(True, 0.2, 1), 50)]
    table = roc(rows, ['chi2'])
    assert table['levels'] == [0, 1] and table['attacks'] == ['bias']
    assert table['false_alarm_rate'] == {('chi2', 0): 0.01, ('chi2', 1): 0.1}
    assert table['detection'][('bias', 'chi2', 0)] == pytest.approx(2 / 3)
    assert table['delay'][('bias', 'chi2', 0)] == pytest.approx(0.2)
    assert table['delay'][('bias', 'chi2', 1)] == pytest.approx(0.2)


def test_roc_figures_of_runs(tmp_path):
    runs = []
    for rate in (1e-3, 1e-2):
        for attack in ('[]', f'[{BIAS_ATTACK}]'):
            for seed in (0, 1):
                scenario = load_scenario(PAPER, [f'attack={attack}', f'seed={seed}',
                                                 f'detection.detectors.0.false_alarm_rate={rate}',
                                                 'timing.duration=8.0'])
                runs.append((scenario, simulate(scenario)[0]))
    names, table = roc_table(runs)
    assert names == ['chi2', 'chi2_w10', 'cusum', 'repeat'] and table['levels'] == [0, 1]
    assert table['attacks'] == ['bias (actuator)']
    assert table['detection'][('bias (actuator)', 'chi2', 0)] == 1.0
    written = roc_figures(runs, tmp_path)
    assert [name for name, _ in written] == ['roc.png', 'delay.png']
    assert all((tmp_path / name).stat().st_size > 1000 for name, _ in written)
    assert roc_figures([(s, m) for s, m in runs if s['attack']], tmp_path) == []
