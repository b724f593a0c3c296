"""
nodes/parameter_spec.py against the params files and docs/nodes.md.

nodes/parameter_spec.py: every parameter written once; the params files and docs/nodes.md
agree with it.
"""
from pathlib import Path

import pytest
from rl_attack_control.nodes import parameter_spec
from rl_attack_control.nodes.parameter_spec import (check_values, markdown_table, SPECS,
                                                    SUITE_PARAMETERS, update_markdown)
import yaml

REPO = Path(__file__).resolve().parents[2]
PARAMS = sorted((REPO / 'config' / 'params').glob('*.yaml'))
NODES_MD = REPO / 'docs' / 'nodes.md'


@pytest.mark.parametrize('path', PARAMS, ids=[p.name for p in PARAMS])
def test_a_shipped_params_file_sets_only_parameters_of_its_node(path):
    data = yaml.safe_load(path.read_text())
    assert data, f'{path}: empty'
    problems = []
    for node, section in data.items():
        name = node.strip('/').split('/')[-1]
        assert name in SPECS, f'{path}: {node} is none of the nodes {sorted(SPECS)}'
        problems += check_values(name, section['ros__parameters'])
    assert problems == [], '\n'.join(problems)


def test_the_check_finds_a_misspelt_name_a_wrong_type_and_a_value_out_of_range():
    problems = check_values('plant', {'comand_timeout': 1.0, 'step_timeout': 'soon',
                                      'recorder_window': 5000, 'mode': 'fast',
                                      'qos_overrides./clock.publisher.depth': 5})
    assert problems == ['plant: comand_timeout: not a parameter of plant',
                        "plant: step_timeout: expected double, got 'soon'",
                        'plant: recorder_window: 5000 is outside [0, 900]',
                        "plant: mode: 'fast' is not one of lockstep | realtime | empty"]


def test_suite_parameters_are_the_names_of_the_specs():
    assert SUITE_PARAMETERS == {s.name for specs in SPECS.values() for s in specs}
    for node, specs in SPECS.items():
        names = [s.name for s in specs]
        assert len(names) == len(set(names)), f'{node}: a parameter is written twice'


def test_a_table_has_a_row_per_parameter():
    table = markdown_table('controller')
    assert table.count('\n') == 2 + len(SPECS['controller'])
    assert "| `on_stale` | string | 'zero' | zero \\| hold |" in table


def test_the_markers_are_filled_and_an_unknown_node_is_an_error():
    text = 'a\n<!-- parameters:replay:begin -->\nold\n<!-- parameters:replay:end -->\nb\n'
    new = update_markdown(text)
    assert new.startswith('a\n<!-- parameters:replay:begin -->\n| parameter |')
    assert '`rate`' in new and 'old' not in new and new.endswith(
        '<!-- parameters:replay:end -->\nb\n')
    assert update_markdown(new) == new
    with pytest.raises(ValueError, match='parameters:robot: no such node'):
        update_markdown('<!-- parameters:robot:begin -->\n<!-- parameters:robot:end -->')


@pytest.mark.skipif(not NODES_MD.exists(), reason='no docs/nodes.md')
def test_the_parameter_tables_of_docs_nodes_md_are_current():
    text = NODES_MD.read_text(encoding='utf-8')
    assert update_markdown(text) == text, (
        'docs/nodes.md: run `python -m rl_attack_control.nodes.parameter_spec --write '
        'docs/nodes.md`')


def test_the_command_line_prints_a_table(capsys):
    assert parameter_spec.main(['--markdown', 'attacker']) == 0
    assert '`use_diagnostics`' in capsys.readouterr().out
    assert parameter_spec.main(['--markdown', 'robot']) == 2
