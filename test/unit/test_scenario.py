"""Scenario loading (SPEC §5): overrides, defaults, and errors that name the key."""
from hypothesis import given, settings, strategies as st
import pytest
from rl_attack_control.core.scenario import apply_override, load_scenario, ScenarioError, validate
from rl_attack_control.io.scenarios import scenario_dir
import yaml

MINIMAL = {'plant': {'type': 'manipulator', 'x0': [4.0, 2.0]}, 'reference': {'type': 'paper'},
           'controller': {'basis': {'type': 'gaussian'}}}


def error_key(raw, overrides=()):
    with pytest.raises(ScenarioError) as info:
        load_scenario(raw, overrides)
    return info.value.key


@pytest.mark.parametrize('override, key', [
    ('controller.gains.critc=3', 'controller.gains.critc'),
    ('plant.x0=[1, 2, 3]', 'plant.x0'),
    ('plant.type=pendulum', 'plant.type'),
    ('controller.law=gradient', 'controller.law'),
    ('controller.basis.width=-1', 'controller.basis.width'),
    # an empty basis learns nothing
    ('controller.basis.centres=[]', 'controller.basis.centres'),
    ('controller.Q=[[1, 0], [0, 1]]', 'controller.Q'),
    ('controller.initial_weights=[1, 2]', 'controller.initial_weights'),
    ('controller.initial_weights=1e300', 'controller.initial_weights'),    # its norm overflows
    ('timing.period=0', 'timing.period'),
    ('timing.substeps=1.5', 'timing.substeps'),
    ('timing.mode=fast', 'timing.mode'),
    ('attack.0={type: bias, link: actuator, amplitude: [1, 2]}', 'attack.0.amplitude'),
    ('attack.0={type: bias, link: wire}', 'attack.0.link'),
    ('attack.0={type: laser, link: sensor}', 'attack.0.type'),
    ('attack.0={type: bias, link: sensor, start: 3, stop: 2}', 'attack.0.stop'),
    ('attack.0={type: dos, link: actuator, probability: 1.5}', 'attack.0.probability'),
    ('attack.0={type: worst_case, link: sensor}', 'attack.0.link'),
    ('attack.0={type: replay, link: sensor, start: 1, record_start: 0, record_stop: 2}',
     'attack.0.record_stop'),
    ('attack.0={type: bias, link: sensor, colour: red}', 'attack.0.colour'),
    # windows of no step at T = 0.01 s (the default): the attack would never act
    ('attack.0={type: bias, link: sensor, amplitude: 1, start: 1.001, stop: 1.009}',
     'attack.0.stop'),
    ('attack.0={type: replay, link: sensor, start: 1, record_start: 0.101, record_stop: 0.109}',
     'attack.0.record_start'),
    ('attack.0={type: dos, link: actuator, burst_on: 0.004}', 'attack.0.burst_on'),
    # half a period rounds to 0 (round half to even), as the attack rounds it: no burst
    ('attack.0={type: dos, link: actuator, burst_on: 0.005}', 'attack.0.burst_on'),
    ('attack.0={type: delay, link: sensor, delay: 0.005}', 'attack.0.delay'),
    ('attack.0={type: dos, link: sensor, burst_on: 0.1, components: [0]}', 'attack.0.components'),
    ('attack.0={type: bias, link: actuator}', 'attack.0.amplitude'),      # would do nothing
    ('attack.0={type: scaling, link: actuator}', 'attack.0.factor'),
    ('attack.0={type: ramp, link: sensor}', 'attack.0.slope'),
    ('seed=-1', 'seed'),
    ('surprise=1', 'surprise'),
    ('plant.joints=[a, b]', 'plant.joints'),
])
def test_errors_name_the_key(override, key):
    assert error_key(MINIMAL, [override]) == key
    assert key in str(pytest.raises(ScenarioError, load_scenario, MINIMAL, [override]).value)


def test_missing_sections_are_named():
    assert error_key({'controller': {'basis': {'type': 'quadratic'}}}) == 'plant'
    assert error_key({'plant': {'type': 'manipulator', 'x0': [0, 0]}}) == 'controller'
    assert error_key({'plant': {'type': 'linear', 'A': [[1]], 'B': [[1]], 'x0': [0]},
                      'controller': {'basis': {'type': 'quadratic'}}}) == 'plant.beta'
    assert error_key({'plant': {'type': 'linear', 'A': [[1, 0]], 'B': [[1]], 'beta': [[1]],
                                'x0': [0]},
                      'controller': {'basis': {'type': 'quadratic'}}}) == 'plant.A'


def test_python_factory_errors_are_named():
    bad = {**MINIMAL, 'plant': {'type': 'python', 'factory': 'no_such_module:make', 'x0': [0, 0]}}
    assert error_key(bad) == 'plant.factory'


def test_override_sets_nested_keys_and_list_items():
    with pytest.raises(ScenarioError,
                       match=r'attack.0: index out of range .*attack.0=VALUE appends one'):
        apply_override({'attack': []}, 'attack.0.start=2')
    raw = {'attack': [{'type': 'bias', 'amplitude': 1.0}]}
    apply_override(raw, 'attack.0.amplitude=0.5')
    apply_override(raw, 'timing.period=0.01')
    assert raw == {'attack': [{'type': 'bias', 'amplitude': 0.5}], 'timing': {'period': 0.01}}
    with pytest.raises(ScenarioError) as info:
        apply_override(raw, 'attack.5.amplitude=1')
    assert info.value.key == 'attack.5'


def test_resolved_scenario_round_trips_through_yaml():
    """What run hands the nodes (YAML of the resolved dict) validates to itself."""
    for path in scenario_dir().glob('*.yaml'):
        resolved = load_scenario(path)
        again = validate(yaml.safe_load(yaml.safe_dump(resolved)))
        assert again == resolved, path.name


def test_minimal_scenario_gets_working_defaults():
    resolved = load_scenario(MINIMAL)
    c = resolved['controller']
    assert (c['law'], c['error'], c['feedforward']) == ('synchronous', 'filtered', 'model')
    assert c['probing']['until'] < resolved['timing']['duration']
    from rl_attack_control.core.simulation import simulate
    metrics, _, _ = simulate(resolved)
    assert metrics['finite'] and metrics['rms_error_late'][0] < 0.05
    assert metrics['weights_converged_at'] is not None


values = st.recursive(st.none() | st.booleans() | st.integers(-5, 5) | st.floats(allow_nan=True)
                      | st.text(max_size=6), lambda inner: st.lists(inner, max_size=3)
                      | st.dictionaries(st.text(max_size=8), inner, max_size=3), max_leaves=8)
keys = st.sampled_from(['plant', 'plant.type', 'plant.x0', 'plant.A', 'reference',
                        'reference.type', 'controller', 'controller.basis',
                        'controller.basis.centres', 'controller.Q',
                        'controller.gains', 'controller.initial_weights', 'controller.probing',
                        'attack', 'attack.0', 'attack.0.type', 'attack.0.amplitude', 'timing',
                        'timing.period', 'seed', 'controller.delta', 'controller.filter_gain'])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(keys, values), max_size=3))
def test_fuzzed_scenarios_raise_only_scenario_errors(edits):
    raw = yaml.safe_load(yaml.safe_dump(MINIMAL))
    raw['attack'] = [{'type': 'bias', 'link': 'actuator', 'amplitude': 1.0}]
    try:
        for key, value in edits:
            apply_override(raw, f'{key}={yaml.safe_dump(value, default_flow_style=True).strip()}')
        validate(raw)
    except ScenarioError:
        pass


@pytest.mark.parametrize('override, key', [
    ('controller.probing=false', 'controller.probing'),
    ('controller.probing=off', 'controller.probing'),
    ('controller.gains=0', 'controller.gains'), ('controller.gains=[]', 'controller.gains'),
    ('timing=0', 'timing'), ('timing=false', 'timing')])
def test_a_section_that_is_not_a_mapping_is_an_error_not_the_defaults(override, key):
    """`probing: false` taken as the defaults would probe (0.5 until half the run), not stop."""
    with pytest.raises(ScenarioError) as err:
        load_scenario(scenario_dir() / 'paper_manipulator.yaml', [override])
    assert err.value.key == key and 'expected a mapping' in str(err.value)
    empty = load_scenario(scenario_dir() / 'paper_manipulator.yaml', ['controller.probing='])
    assert empty['controller']['probing']['amplitude'] == 0.5      # `probing:` = the defaults


def test_numbers_in_exponent_form_are_numbers(tmp_path):
    """YAML 1.1 reads 1e-3 (no dot) as a string; scenarios and --set take it as a float."""
    s = load_scenario(scenario_dir() / 'paper_manipulator.yaml',
                      ['timing.period=1e-2', 'controller.gamma=1E+1', 'timing.duration=2e0'])
    assert s['timing']['period'] == 0.01 and s['controller']['gamma'] == 10.0
    assert s['timing']['duration'] == 2.0
    text = (scenario_dir() / 'paper_manipulator.yaml').read_text()
    path = tmp_path / 'sci.yaml'
    path.write_text(text + '\n' if 'timing:' in text else text)
    raw = yaml.safe_load(text)
    raw['timing']['period'] = '1e-1'
    path.write_text(yaml.safe_dump(raw).replace("'1e-1'", '1e-1'))
    assert load_scenario(path)['timing']['period'] == 0.1
    s = load_scenario(scenario_dir() / 'paper_manipulator.yaml',
                      ['name=1e3', 'description=2e0', 'plant.joints=[1e1]',
                       'controller.Q=[[2e0]]'])
    assert s['name'] == '1e3' and s['description'] == '2e0'      # text where text is wanted
    assert s['plant']['joints'] == ['1e1'] and s['controller']['Q'] == [[2.0]]
    with pytest.raises(ScenarioError, match="timing.period: expected a number, got 'e-3'"):
        load_scenario(scenario_dir() / 'paper_manipulator.yaml', ['timing.period=e-3'])


def test_a_file_that_is_not_text_or_a_source_that_is_not_a_mapping_is_named(tmp_path):
    binary = tmp_path / 'run.mcap'
    binary.write_bytes(b'\x89MCAP0\r\n\x00\xff')
    with pytest.raises(ScenarioError, match=r'run\.mcap is not a YAML text file'):
        load_scenario(binary)
    with pytest.raises(ScenarioError, match='must be a mapping at the top level, got list'):
        load_scenario(['a'])


class _RaisingReference:
    def state(self, t):
        raise RuntimeError('reference boom')

    def rate(self, t):
        return [0.0, 0.0]


class _RaisingBasis:
    size = 3

    def value(self, e):
        return [0.0] * 3

    def jacobian(self, e):
        raise RuntimeError('basis boom')


def test_a_python_reference_or_basis_that_raises_at_validation_is_named():
    ref = {**MINIMAL, 'reference': {'type': 'python', 'factory': f'{__name__}:_RaisingReference'}}
    with pytest.raises(ScenarioError,
                       match=r'^reference.factory: state\(0\) failed: RuntimeError: '
                             r'reference boom'):
        load_scenario(ref)
    basis = {**MINIMAL, 'controller': {'basis': {'type': 'python',
                                                 'factory': f'{__name__}:_RaisingBasis'}}}
    with pytest.raises(ScenarioError, match=r'^controller.basis.factory: jacobian\(0\) failed'):
        load_scenario(basis)


def test_a_duration_that_is_not_whole_periods_is_named():
    """It was rounded without a word (period 0.3 s, duration 1 s: 3 steps, 0.9 s)."""
    with pytest.raises(ScenarioError,
                       match=r'^timing.duration: must be a whole number of periods '
                             r'of 0.3 s \(1 s is 3.333333333 periods; use 0.9 or 1.2\)'):
        load_scenario(MINIMAL, ['timing.period=0.3', 'timing.duration=1'])
    # the tolerance does not grow with the run: half a period over a million is refused
    with pytest.raises(ScenarioError, match=r'is 1000000.5 periods; use 10000 or 10000.01\)'):
        load_scenario(MINIMAL, ['timing.duration=10000.005'])
    assert load_scenario(MINIMAL, ['timing.duration=10000.01'])['timing']['duration'] == 10000.01
    assert load_scenario(
        MINIMAL, ['timing.period=0.1', 'timing.duration=0.3'])['timing']['duration'] == 0.3
    assert load_scenario(
        MINIMAL, ['timing.period=0.001', 'timing.duration=8'])['timing']['duration'] == 8.0


def test_settings_the_run_would_ignore_are_noted():
    """
    Check that settings the run would ignore are noted.

    `gains.coupling` under the paper's law and `filter_gain` without the filtered error
    changed nothing and said nothing; `simulate` and `run` now warn (a note, not an error).
    """
    notes = []
    load_scenario(scenario_dir() / 'paper_literal.yaml', ['controller.gains.coupling=50'], notes)
    assert notes == ["controller.gains.coupling: 50 has no effect with law 'paper' (its updates "
                     'have no coupling terms)']
    notes = []
    load_scenario(MINIMAL, ['controller.error=state', 'controller.feedforward=none',
                            'controller.filter_gain=3'], notes)
    assert [n.split(':')[0] for n in notes] == ['controller.filter_gain']
    # a resolved scenario writes every default out: fed back in, it notes nothing
    for path in scenario_dir().glob('*.yaml'):
        notes = []
        load_scenario(load_scenario(path), (), notes)
        load_scenario(path, (), notes)
        assert notes == [], path.name


def test_a_q_with_a_rounding_size_negative_eigenvalue_is_accepted():
    """The outer product of [1.3, 0.9] as floats has an eigenvalue of -1.1e-16: it is PSD."""
    Q = 'controller.Q=[[1.6900000000000002, 1.1700000000000002], [1.1700000000000002, 0.81]]'
    game = scenario_dir() / 'manipulator_game.yaml'
    assert load_scenario(game, [Q])['controller']['Q'][0][1] == 1.1700000000000002
    with pytest.raises(ScenarioError, match='controller.Q: must be symmetric positive semi'):
        load_scenario(game, ['controller.Q=[[1, 0], [0, -1e-6]]'])


def test_a_key_given_twice_is_an_error_naming_it_and_both_lines(tmp_path):
    path = tmp_path / 'twice.yaml'
    path.write_text('plant: {type: manipulator, x0: [1, 0]}\n'
                    'controller:\n  basis: {type: quadratic}\n'
                    '  delta: 3\n  delta: 0\n')
    with pytest.raises(ScenarioError,
                       match=r'^controller.delta: is given twice \(lines 4 and 5\)'):
        load_scenario(path)
    path.write_text('plant: {type: manipulator, x0: [1, 0]}\n'
                    'controller: {basis: {type: quadratic}}\n'
                    'attack:\n  - {type: bias, link: sensor, amplitude: 1, amplitude: 2}\n')
    with pytest.raises(ScenarioError, match=r'^attack.0.amplitude: is given twice'):
        load_scenario(path)


@pytest.mark.parametrize('text', ['extra: &a [*a]\n',
                                  'a: &a [x, x]\n' + ''.join(
                                      f'{chr(98 + i)}: &{chr(98 + i)} '
                                      f"[{', '.join(['*' + chr(97 + i)] * 10)}]\n"
                                      for i in range(9))])
def test_yaml_aliases_are_walked_once(tmp_path, text):
    """
    Check that the duplicate-key walk sees each YAML alias once.

    The duplicate-key walk followed every alias: a self-referencing one recursed until
    RecursionError, nine levels of ten aliases ran for minutes. Each node is seen once.
    """
    path = tmp_path / 'aliases.yaml'
    path.write_text('plant: {type: manipulator, x0: [1, 0]}\n'
                    'controller: {basis: {type: quadratic}}\n'
                    + text)
    with pytest.raises(ScenarioError, match='unknown key'):
        load_scenario(path)
