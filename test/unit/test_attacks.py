"""The mathematics of every attack of SPEC §2, one test each, on plain arrays."""
import numpy as np
import pytest
from rl_attack_control.core.attacks import AttackChain, build_attacks

T = 0.1


def chain(spec, seed=7):
    spec = {'start': 0.0, 'stop': None, 'components': None, **spec}
    return build_attacks([spec], T, seed)[spec['link']]


def run(ch, signals, context=None):
    return np.array([ch.apply(k, np.asarray(s, float), context) for k, s in enumerate(signals)])


def test_bias_only_inside_its_window():
    ch = chain({'type': 'bias', 'link': 'actuator', 'start': 0.2, 'stop': 0.4, 'amplitude': 1.5})
    out = run(ch, [[1.0]] * 6)
    assert out[:, 0].tolist() == [1.0, 1.0, 2.5, 2.5, 1.0, 1.0]


def test_a_window_holds_the_steps_inside_it():
    """
    Check that an attack window [start, stop) holds the steps inside it.

    [start, stop) between two steps: from the first step at or after start (0.25 s -> 0.3 s,
    not 0.2 s, before the attack began) to the last one before stop; replay records the same way.
    """
    ch = chain({'type': 'bias', 'link': 'actuator', 'start': 0.25, 'stop': 0.55, 'amplitude': 1.0})
    assert run(ch, [[0.0]] * 8)[:, 0].tolist() == [0, 0, 0, 1, 1, 1, 0, 0]
    ch = chain({'type': 'replay', 'link': 'sensor', 'record_start': 0.05, 'record_stop': 0.15,
                'start': 0.4})
    out = run(ch, [[float(k), 0.0] for k in range(7)])
    assert out[:, 0].tolist() == [0, 1, 2, 3, 1, 1, 1]          # the sample of 0.1 s alone


def test_ramp_grows_from_start():
    ch = chain({'type': 'ramp', 'link': 'sensor', 'start': 0.1, 'slope': 2.0})
    out = run(ch, [[0.0, 0.0]] * 4)
    assert np.allclose(out[:, 0], [0.0, 0.0, 0.2, 0.4])


def test_sinusoid_phase_and_frequency():
    ch = chain({'type': 'sinusoid', 'link': 'beta', 'amplitude': 2.0, 'frequency': 2.5,
                'phase': 0.0})
    out = run(ch, [[0.0]] * 5)
    assert np.allclose(out[:, 0], 2.0 * np.sin(2 * np.pi * 2.5 * T * np.arange(5)))


def test_noise_is_seeded_gaussian_with_the_given_deviation():
    a = run(chain({'type': 'noise', 'link': 'sensor', 'amplitude': [0.5, 2.0]}),
            [[0.0, 0.0]] * 4000)
    b = run(chain({'type': 'noise', 'link': 'sensor', 'amplitude': [0.5, 2.0]}),
            [[0.0, 0.0]] * 4000)
    c = run(chain({'type': 'noise', 'link': 'sensor', 'amplitude': [0.5, 2.0]}, seed=8),
            [[0.0, 0.0]] * 4000)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.std(a, axis=0) == pytest.approx([0.5, 2.0], rel=0.05)
    assert abs(np.mean(a[:, 0])) < 0.05


def test_scaling_and_components():
    ch = chain({'type': 'scaling', 'link': 'sensor', 'factor': 0.0, 'components': [1]})
    out = run(ch, [[3.0, 4.0]])
    assert out[0].tolist() == [3.0, 0.0]


def test_replay_plays_back_the_recorded_window_cyclically():
    ch = chain({'type': 'replay', 'link': 'sensor', 'record_start': 0.1, 'record_stop': 0.3,
                'start': 0.5, 'stop': 1.0})
    signals = [[float(k), 0.0] for k in range(10)]
    out = run(ch, signals)
    assert out[:, 0].tolist() == [0, 1, 2, 3, 4, 1, 2, 1, 2, 1]


def test_delay_delivers_old_samples_and_holds_before_history():
    ch = chain({'type': 'delay', 'link': 'sensor', 'start': 0.0, 'delay': 0.3})
    out = run(ch, [[float(k), 0.0] for k in range(6)])
    assert out[:, 0].tolist() == [0, 0, 0, 0, 1, 2]


def test_dos_holds_last_delivered_value_and_counts_drops():
    ch = chain({'type': 'dos', 'link': 'actuator', 'start': 0.2, 'stop': 0.6, 'burst_on': 0.2,
                'burst_off': 0.1})
    out = run(ch, [[float(k)] for k in range(8)])
    # steps 2,3 dropped (hold 1), 4 delivered, 5 dropped (hold 4), 6-7 after the window
    assert out[:, 0].tolist() == [0, 1, 1, 1, 4, 4, 6, 7]
    assert ch.dropped == 3


def test_dos_probability_drops_about_that_fraction():
    ch = chain({'type': 'dos', 'link': 'actuator', 'probability': 0.3})
    run(ch, [[float(k)] for k in range(5000)])
    assert ch.dropped / 5000 == pytest.approx(0.3, abs=0.03)


def test_worst_case_injects_the_controllers_v_hat():
    ch = chain({'type': 'worst_case', 'link': 'beta', 'gain': 2.0})
    out = ch.apply(0, np.zeros(1), {'v_hat': np.array([0.25])})
    assert out.tolist() == [0.5]


def test_chain_applies_in_scenario_order_with_independent_streams():
    specs = [{'type': 'scaling', 'link': 'actuator', 'factor': 2.0},
             {'type': 'bias', 'link': 'actuator', 'amplitude': 1.0}]
    chains = build_attacks(
        [{**s, 'start': 0.0, 'stop': None, 'components': None} for s in specs], T, 0)
    assert chains['actuator'].apply(0, np.array([3.0])).tolist() == [7.0]
    assert isinstance(chains['sensor'], AttackChain) and not chains['sensor'].attacks
