"""The scenario of a run log: its ``scenario`` metadata record, refused if it names Python code."""
from __future__ import annotations

import yaml

from ..core.scenario import load_scenario, ScenarioError


TRUST_OPTION = '--trust-log'


def python_parts(raw, key='') -> list:
    """
    Return the dotted keys of the parts of a raw scenario that name Python code.

    Dotted keys (``plant.factory``, ``reference.factory``, ``controller.basis.factory``...)
    of the parts of a raw scenario that name Python code (``type: python`` or a ``factory``),
    anywhere in it: a schema that grows more of them is still covered.

    Each container is visited once: YAML aliases can make a 500-byte record a graph that a
    plain recursive walk would take for ever on, or a cycle it would never leave.
    """
    found, seen, todo = [], set(), [(key, raw)]
    while todo:
        where, node = todo.pop()
        if not isinstance(node, (dict, list)) or id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, dict):
            if 'factory' in node or node.get('type') == 'python':
                found.append(f'{where}.factory' if where else 'factory')
            items = node.items()
        else:
            items = enumerate(node)
        # reversed onto the stack: the parts come out in the record's order
        todo.extend(reversed([(f'{where}.{name}' if where else str(name), value)
                              for name, value in items]))
    return found


def scenario_from_metadata(metadata: dict, path='', trust: bool = False) -> dict:
    """
    Return the resolved scenario of a log's ``scenario`` metadata record.

    The resolved scenario of a log's ``scenario`` metadata record (SPEC §3: the run's full
    configuration is in the MCAP's metadata).

    A log is data, perhaps from someone else: a scenario part that names Python code
    (``type: python``, whose ``factory`` would be imported and called) is refused unless
    ``trust`` (``report --trust-log``). Errors say they come from that record, not from a
    scenario file of the user's.
    """
    record = f"{path}: the log's 'scenario' metadata record"
    text = metadata.get('scenario', {}).get('yaml')
    if not text:
        raise ValueError(f"{path}: no 'scenario' metadata record with the resolved scenario "
                         '(was it written by simulate --out or run?)')
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f'{record} is not valid YAML: {exc}') from None
    if not isinstance(raw, dict):
        # load_scenario would take a string for a file name to read: never from a log
        raise ValueError(f'{record} is not a mapping (got {type(raw).__name__})')
    if not trust:
        code = python_parts(raw)
        if code:
            raise ValueError(
                f"{record} names Python code to import and call ({', '.join(code)}); report does "
                f'not run code a log names: pass {TRUST_OPTION} if you trust where the log came '
                'from')
    try:
        return load_scenario(raw)
    except ScenarioError as exc:
        raise ValueError(f'{record}: {exc}') from None
