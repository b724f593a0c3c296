"""
The package's layers depend one way, and no import hides inside a function.

The package's layers depend one way: core <- protocol <- io <- nodes / analysis <- report <-
orchestration <- cli, nothing imports cli, and no import hides inside a function (except the
few listed here, each for a reason: a heavy or optional dependency loaded on first use).
"""
import ast
from pathlib import Path
import sys

import pytest

PACKAGE = 'rl_attack_control'
ROOT = Path(__file__).resolve().parents[2] / PACKAGE

#: a layer may import the layers of a lower rank only (and itself); equal ranks are siblings
RANK = {'core': 0, 'examples': 1, 'protocol': 1, 'io': 2, 'nodes': 3, 'analysis': 3,
        'report': 4, 'orchestration': 5, 'cli': 6}

#: what core may import besides the standard library (it is numpy only, no ROS)
CORE_THIRD_PARTY = {'numpy', 'yaml'}

#: (module, imported module) pairs allowed inside a function, and why
LAZY_IMPORTS = {
    ('protocol.serialization', 'rclpy.serialization'): 'rclpy on first use: simulate, report',
    ('protocol.serialization', 'rosidl_runtime_py.utilities'): 'optional: a fallback exists',
    ('protocol.serialization', 'rosidl_parser.definition'): 'rosidl on first use',
    ('report.figures', 'matplotlib'): 'heavy, only report --plots needs it',
    ('report.figures', 'matplotlib.pyplot'): 'heavy, only report --plots needs it',
    ('nodes.process', 'rclpy.experimental'): 'optional: not in every rclpy',
    ('nodes.recorder', 'io.mcap.writer'): 'mcap is not installed by colcon',
    ('nodes.recorder', 'protocol.serialization'): 'imported with the writer, same guard',
    ('io.scenarios', 'ament_index_python.packages'): 'only in an ament install',
    ('orchestration.study.engines', 'distributed'): 'heavy, only a study on a Dask cluster',
    ('orchestration.study.engines', 'distributed.client'): 'imported with distributed',
}


def modules():
    for path in sorted(ROOT.rglob('*.py')):
        rel = path.relative_to(ROOT).with_suffix('')
        parts = list(rel.parts)
        is_package = parts[-1] == '__init__'
        if is_package:
            parts = parts[:-1]
        yield path, parts, is_package


def imports(path, parts, is_package):
    """Return (imported module as a dotted name, line, inside a function) for each import."""
    tree = ast.parse(path.read_text(encoding='utf-8'))
    package = [PACKAGE, *(parts if is_package else parts[:-1])]
    found = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                      ast.Lambda))
            if isinstance(child, ast.Import):
                for alias in child.names:
                    found.append((alias.name, child.lineno, inner))
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package[:len(package) - (child.level - 1)]
                    module = '.'.join(base + ([child.module] if child.module else []))
                else:
                    module = child.module
                if child.level and not child.module:
                    for alias in child.names:        # from . import x: x may be a module
                        found.append((f'{module}.{alias.name}', child.lineno, inner))
                else:
                    found.append((module, child.lineno, inner))
            visit(child, inner)

    visit(tree, False)
    return found


def layer(dotted):
    """Return the layer of a module of the package ('' for its own __init__), else None."""
    names = dotted.split('.')
    if names[0] != PACKAGE:
        return None
    return names[1] if len(names) > 1 and names[1] in RANK else ''


def local(dotted):
    return dotted[len(PACKAGE) + 1:] if dotted.startswith(PACKAGE + '.') else dotted


ALL = list(modules())


def test_every_module_is_in_a_layer():
    stray = ['/'.join(parts) for _, parts, _ in ALL if parts and parts[0] not in RANK]
    assert stray == [], f'modules outside the layers {sorted(RANK)}: {stray}'


def layer_violations(own, found):
    """
    Return what is wrong with the imports ``found`` of a module of ``own``.

    ``found`` as :func:`imports` gives them.
    """
    wrong = []
    for module, line, _ in found:
        target = layer(module)
        if target is None:
            top = module.split('.')[0]
            if own == 'core' and top not in CORE_THIRD_PARTY and not _stdlib(top):
                wrong.append(f'line {line}: core imports {module} (core is numpy only)')
            continue
        if target in ('', own):
            continue
        if target == 'cli':
            wrong.append(f'line {line}: imports {module} (nothing imports a cli module)')
        elif RANK[target] >= RANK[own]:
            wrong.append(f'line {line}: {own} imports {module} ({target} is not below {own})')
    return wrong


def hidden_imports(name, found):
    """Return the imports inside a function of module ``name`` that LAZY_IMPORTS does not list."""
    return [f'line {line}: {module}' for module, line, in_function in found
            if in_function and (name, local(module)) not in LAZY_IMPORTS]


@pytest.mark.parametrize('path, parts, is_package', ALL,
                         ids=['.'.join(p) or PACKAGE for _, p, _ in ALL])
def test_imports_point_down_the_layers(path, parts, is_package):
    if not parts:
        return
    wrong = layer_violations(parts[0], imports(path, parts, is_package))
    assert wrong == [], f'{path.relative_to(ROOT.parent)}:\n' + '\n'.join(wrong)


@pytest.mark.parametrize('path, parts, is_package', ALL,
                         ids=['.'.join(p) or PACKAGE for _, p, _ in ALL])
def test_no_import_inside_a_function_without_a_reason(path, parts, is_package):
    hidden = hidden_imports('.'.join(parts), imports(path, parts, is_package))
    assert hidden == [], (f'{path.relative_to(ROOT.parent)}: imports inside a function (move '
                          'them to the top, or list them in LAZY_IMPORTS with the reason):\n'
                          + '\n'.join(hidden))


def test_the_layering_check_sees_a_wrong_import(tmp_path):
    """
    Check that the layering check sees a wrong import.

    The checks above can fail: io importing nodes or cli, core importing rclpy, and an import
    hidden in a function are each found.
    """
    bad = tmp_path / 'bad.py'
    bad.write_text('from ..nodes import base\nfrom ..cli import main\n\n\ndef f():\n'
                   '    import json\n')
    found = imports(bad, ['io', 'bad'], False)
    assert len(layer_violations('io', found)) == 2
    assert hidden_imports('io.bad', found) == ['line 6: json']
    assert layer_violations('core', [('rclpy.node', 1, False)]) != []
    assert layer_violations('core', [('numpy', 1, False), ('math', 2, False)]) == []


def _stdlib(top):
    return top in sys.stdlib_module_names
