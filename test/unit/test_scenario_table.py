"""
Docs/results.md's table of measured results is what the shipped scenarios measure now.

benchmarks/scenario_table.py runs every shipped scenario through `simulate`; the table between
the scenario-table markers of docs/results.md must equal a fresh run to the printed precision,
so that a change in any attack's effect, any law or any default shows up here.
"""
import importlib.util

from suite_helpers import REPO

SCRIPT = REPO / 'benchmarks' / 'scenario_table.py'


def load_script():
    spec = importlib.util.spec_from_file_location('scenario_table', SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def rows(body):
    """Scenario label -> the row's cells, from a markdown table (header and rule left out)."""
    out = {}
    for line in body.splitlines()[2:]:
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        out[cells[0]] = cells
    return out


def test_documented_table_equals_a_fresh_run():
    script = load_script()
    documented = script.section(script.RESULTS.read_text())
    assert documented is not None, \
        f'{script.RESULTS} has no {script.BEGIN} ... {script.END} section; ' \
        f'run: {script.REGENERATE}'
    fresh = script.table()
    want, have = rows(fresh), rows(documented)
    differ = [f'  {name}: documented {have.get(name)}\n  {" " * len(name)}  measured   {cells}'
              for name, cells in want.items() if have.get(name) != cells]
    stale = sorted(set(have) - set(want))
    assert not differ and not stale and documented.splitlines()[:2] == fresh.splitlines()[:2], (
        'docs/results.md is not what the scenarios measure now (a default, a law or an attack '
        'changed). If the change is intended, regenerate the table with\n'
        f'    {script.REGENERATE}\nand commit docs/results.md.\n' + '\n'.join(differ)
        + (f'\n  rows of no shipped scenario: {stale}' if stale else ''))


def test_readme_shows_the_documented_table():
    """Check that the README's results table is the one docs/results.md documents."""
    script = load_script()
    readme, results = script.README.read_text(), script.RESULTS.read_text()
    assert script.section(readme) == script.section(results), \
        f'README.md and docs/results.md show different tables; run: {script.REGENERATE}'


def test_write_replaces_only_the_marked_section(tmp_path):
    script = load_script()
    path = tmp_path / 'results.md'
    script.write('| a |\n|---|\n| 1 |', path)                  # a new file: just the section
    assert script.section(path.read_text()) == '| a |\n|---|\n| 1 |'
    path.write_text(f'# Results\n\nprose before\n\n{script.BEGIN}\nold\n{script.END}\n\nafter\n')
    script.write('| b |\n|---|\n| 2 |', path)
    text = path.read_text()
    assert text == (f'# Results\n\nprose before\n\n{script.BEGIN}\n| b |\n|---|\n| 2 |\n'
                    f'{script.END}\n\nafter\n')
