"""
Reading a scenario: its YAML file, the ``--set`` overrides (SPEC §4), then validation.

Also the notes on settings the resolved scenario does not use (:func:`ineffective_settings`).
"""
from __future__ import annotations

import copy
from pathlib import Path

import yaml

from .checks import _as_number, ScenarioError
from .controller_section import ALL_GAIN_KEYS, DEFAULT_GAINS
from .validation import validate
from ..baselines import BASELINE_LAWS


def apply_override(raw: dict, assignment: str) -> dict:
    """``--set a.b.0.c=VALUE`` (SPEC §4): VALUE is parsed as YAML; list indices are integers."""
    if '=' not in assignment:
        raise ScenarioError(assignment, 'an override must look like key=value')
    path, text = assignment.split('=', 1)
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(path, f'value {text!r} is not valid YAML: {exc}') from None
    return set_key(raw, path, value)


def set_key(raw: dict, path: str, value) -> dict:
    """
    Set the dotted key ``path`` of ``raw`` to ``value``, as ``--set`` does.

    Set the dotted key ``path`` of ``raw`` to ``value`` (a copy of it), as ``--set`` does:
    list indices are integers, the index one past the end appends, missing mappings are made.
    """
    value = copy.deepcopy(value)
    parts = path.strip().split('.')
    if not all(parts):
        raise ScenarioError(path, 'empty key segment')
    node = raw
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        here = '.'.join(parts[:depth + 1])
        if isinstance(node, list):
            if not part.isdigit():
                raise ScenarioError(here, 'is a list: use an integer index')
            index = int(part)
            if index > len(node) or (index == len(node) and not last):
                raise ScenarioError(here, f'index out of range (the list has {len(node)} items; '
                                          f"{'.'.join(parts[:depth])}.{len(node)}=VALUE appends "
                                          'one)')
            if last:
                if index == len(node):
                    node.append(value)
                else:
                    node[index] = value
            else:
                node = node[index]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                if node.get(part) is None:
                    node[part] = [] if parts[depth + 1].isdigit() else {}
                node = node[part]
        else:
            raise ScenarioError(here, f'cannot set inside a {type(node).__name__}')
    return raw


def _check_unique_keys(node, key='', seen_nodes=None):
    """
    Refuse a key given twice in one mapping of a YAML node tree.

    A key given twice in one mapping of a YAML node tree is an error naming its dotted key
    and both lines (PyYAML keeps the last one without a word: ``delta: 3`` then ``delta: 0``
    ran with 0). Each node is visited once: an alias is the node it names (a self-referencing
    one would recurse for ever, nested ones multiply the walk).
    """
    seen_nodes = set() if seen_nodes is None else seen_nodes
    if id(node) in seen_nodes:
        return
    seen_nodes.add(id(node))
    if isinstance(node, yaml.MappingNode):
        seen = {}
        for key_node, value_node in node.value:
            name = str(key_node.value) if isinstance(key_node, yaml.ScalarNode) else '?'
            full = f'{key}.{name}' if key else name
            line = key_node.start_mark.line + 1
            if name in seen:
                raise ScenarioError(full, f'is given twice (lines {seen[name]} and {line})')
            seen[name] = line
            _check_unique_keys(value_node, full, seen_nodes)
    elif isinstance(node, yaml.SequenceNode):
        for index, item in enumerate(node.value):
            _check_unique_keys(item, f'{key}.{index}' if key else str(index), seen_nodes)


def ineffective_settings(raw, resolved) -> list:
    """
    List the settings the user gave that the resolved scenario does not use.

    ``["key: why", ...]``.

    Not errors (a scenario may keep a key for when it switches law or error), but a run that
    ignored them should say so; a value equal to the default is not reported, so a resolved
    scenario (which writes every default out) fed back in reports nothing.
    """
    notes = []
    detection = raw.get('detection') if isinstance(raw, dict) else None
    calibration = detection.get('calibration') if isinstance(detection, dict) else None
    if isinstance(calibration, dict) and 'until' in calibration and resolved.get('detection'):
        used = resolved['detection']['calibration']['until']
        if _as_number(calibration['until']) != used:
            notes.append(f"detection.calibration.until: {calibration['until']} s is not before "
                         f"the end of the run ({resolved['timing']['duration']:g} s): the "
                         f'covariance is calibrated on the first {used:g} s')
    given = raw.get('controller') if isinstance(raw, dict) else None
    if not isinstance(given, dict):
        return notes
    c = resolved['controller']
    gains = given.get('gains')
    if c['law'] == 'paper' and isinstance(gains, dict) and 'coupling' in gains \
            and c['gains']['coupling'] != DEFAULT_GAINS['paper']['coupling']:
        notes.append(f"controller.gains.coupling: {c['gains']['coupling']:g} has no effect with "
                     f"law 'paper' (its updates have no coupling terms)")
    if isinstance(gains, dict):
        unused = [name for name in gains if name in ALL_GAIN_KEYS and name not in c['gains']]
        if unused:
            notes.append(f"controller.gains: {', '.join(unused)} have no effect with law "
                         f"'{c['law']}' (its gains: {', '.join(c['gains']) or 'none'})")
    probing = given.get('probing')
    if c['law'] in BASELINE_LAWS and isinstance(probing, dict) \
            and _as_number(probing.get('amplitude', 0.0)) != 0.0:
        notes.append(f"controller.probing: has no effect with law '{c['law']}' (a fixed "
                     f'policy adds no probing noise)')
    if c['error'] != 'filtered' and 'filter_gain' in given and c['filter_gain'] != 1.0:
        notes.append(f"controller.filter_gain: has no effect with error '{c['error']}' (it is "
                     f"the Lambda of error 'filtered')")
    return notes


def load_scenario(source, overrides=(), notes=None) -> dict:
    """
    Read a scenario (a path, or an already parsed dict), apply ``--set`` overrides, validate.

    ``notes``, if a list, receives :func:`ineffective_settings`.
    """
    if isinstance(source, dict):
        raw = copy.deepcopy(source)
    elif not isinstance(source, (str, Path)):
        raise ScenarioError('', f'a scenario must be a mapping at the top level, '
                                f'got {type(source).__name__}')
    else:
        raw = read_scenario_file(source)
    if raw is None:
        raise ScenarioError('', 'the scenario is empty')
    for assignment in overrides:
        if not isinstance(raw, dict):
            break
        apply_override(raw, assignment)
    resolved = validate(raw)
    if notes is not None:
        notes.extend(ineffective_settings(raw, resolved))
    return resolved


#: libyaml's safe loader where PyYAML has it: the same documents, a tenth of the parse time
SAFE_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def read_scenario_file(source):
    """
    Read the raw (unvalidated) scenario of a YAML file.

    The raw (unvalidated) scenario of a YAML file, named after the file unless it names
    itself; a key given twice, a file that cannot be read or is no YAML: ScenarioError.
    """
    path = Path(source)
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as exc:
        raise ScenarioError('', f'cannot read scenario {path}: {exc.strerror}') from None
    except UnicodeDecodeError as exc:
        raise ScenarioError('', f'{path} is not a YAML text file (not UTF-8 at byte '
                                f'{exc.start})') from None
    try:
        _check_unique_keys(yaml.compose(text, Loader=SAFE_LOADER))
        raw = yaml.load(text, Loader=SAFE_LOADER)
    except yaml.YAMLError as exc:
        raise ScenarioError('', f'{path} is not valid YAML: {exc}') from None
    if isinstance(raw, dict) and not raw.get('name'):
        raw['name'] = path.stem
    return raw
