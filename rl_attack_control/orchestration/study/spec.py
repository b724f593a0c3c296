"""
Study files, SPEC §7: read, resolve into points and runs, validate every point first.

A study names a base scenario, the overrides of every run (``set``, then the command line's
``--set``), a cartesian ``grid`` and a ``zip`` of dotted scenario keys, and the ``seeds``. Point
p is one combination of grid and zip values (the grid's last key varies fastest, the zip after
the grid); run r = p * len(seeds) + i is point p with seed ``seeds[i]``. Each point is resolved
(``load_scenario`` of base + set + --set + its values) before anything runs, so a bad point is
a :class:`StudyError` naming the point and the key, and each run's scenario is its point's with
``seed`` set: the resolved scenario ``simulate`` reproduces it from.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
import hashlib
import itertools
import json
from pathlib import Path

import yaml

from ...core.scenario import apply_override, read_scenario_file, ScenarioError, set_key, validate
from ...io.scenarios import find_scenario, scenario_dir

STUDY_KEYS = ('name', 'description', 'scenario', 'set', 'grid', 'zip', 'seeds')
#: ``--set`` keys that set the study's own entries; every other key is a scenario key
STUDY_OVERRIDES = ('name', 'scenario', 'seeds')


class StudyError(ValueError):
    """A study is wrong; ``key`` is the dotted key of the study file (or the point) at fault."""

    def __init__(self, key, message):
        self.key = key
        super().__init__(f'{key}: {message}' if key else message)


@dataclass
class Point:
    index: int
    values: dict            # dotted key -> value, grid keys then zip keys
    scenario: dict          # resolved (seed: the base's)

    def label(self) -> str:
        return ', '.join(f'{key}={compact(value)}' for key, value in self.values.items()) \
            or 'the base scenario'


@dataclass
class Run:
    run: int
    point: int
    seed: int
    scenario: dict          # resolved, with this run's seed
    scenario_hash: str


@dataclass
class Study:
    name: str
    description: str
    source: Path | None     # the study file
    scenario_path: Path
    set: dict  # noqa: A003 public field: the study's own --set keys
    overrides: list         # the command line's --set of scenario keys
    grid: dict
    zip: dict  # noqa: A003 public field: the study file's zip key
    seeds: list
    points: list

    @property
    def keys(self) -> list:
        return list(self.grid) + list(self.zip)

    @property
    def run_count(self) -> int:
        return len(self.points) * len(self.seeds)

    def runs(self):
        """Every run, in run order."""
        count = len(self.seeds)
        for point in self.points:
            for i, seed in enumerate(self.seeds):
                scenario = dict(point.scenario, seed=seed)
                yield Run(point.index * count + i, point.index, seed, scenario,
                          scenario_hash(scenario))

    def resolved(self) -> dict:
        """Return the study as it runs (``study.yaml``): every list written out."""
        return {'name': self.name, 'description': self.description,
                'scenario': str(self.scenario_path), 'set': self.set,
                'overrides': list(self.overrides), 'grid': self.grid, 'zip': self.zip,
                'seeds': list(self.seeds), 'points': len(self.points), 'runs': self.run_count}


def compact(value) -> str:
    """Return a value as a results column holds a list or a mapping: one line of flow YAML."""
    if isinstance(value, (list, dict)):
        return yaml.safe_dump(value, default_flow_style=True, width=10 ** 9,
                              sort_keys=False).strip()
    return str(value)


def scenario_hash(scenario: dict) -> str:
    """Return a resolved scenario's identity: sha256 of its canonical JSON, 16 hex digits."""
    text = json.dumps(scenario, sort_keys=True, separators=(',', ':'))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _read_study(path: Path) -> dict:
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as exc:
        raise StudyError('', f'cannot read study {path}: {exc.strerror}') from None
    except UnicodeDecodeError:
        raise StudyError('', f'{path} is not a YAML text file') from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise StudyError('', f'{path} is not valid YAML: {exc}') from None
    if not isinstance(raw, dict):
        raise StudyError('', f'{path}: a study must be a mapping at the top level')
    return raw


def _base_scenario(value, study_dir: Path) -> Path:
    """``scenario``: a path relative to the study file, else a shipped scenario's name."""
    if not isinstance(value, str) or not value.strip():
        raise StudyError('scenario', f'expected a scenario file or name, got {value!r}')
    candidates = [study_dir / value]
    if not value.endswith(('.yaml', '.yml')):
        candidates += [study_dir / f'{value}.yaml', scenario_dir() / f'{value}.yaml']
    for candidate in candidates:
        if candidate.is_file():
            return candidate.resolve()
    found = find_scenario(value)
    if found.is_file():
        return found.resolve()
    raise StudyError('scenario', f'{value!r} is neither a file next to the study nor a shipped '
                                 f'scenario (those in {scenario_dir()})')


def _key_values(mapping, name, *, same_length=False) -> dict:
    if mapping is None:
        return {}
    if not isinstance(mapping, dict):
        raise StudyError(name, f'expected a mapping of dotted scenario keys to lists, '
                               f'got {mapping!r}')
    length = None
    for key, values in mapping.items():
        if not isinstance(key, str) or not key or not all(key.split('.')):
            raise StudyError(f'{name}.{key}', 'expected a dotted scenario key')
        if not isinstance(values, list) or not values:
            raise StudyError(f'{name}.{key}', f'expected a non-empty list of values, '
                                              f'got {values!r}')
        if same_length:
            if length is not None and len(values) != length:
                raise StudyError(f'{name}.{key}', f"has {len(values)} values; the zip's "
                                                  f'first key has {length}: zip lists advance '
                                                  f'together')
            length = len(values)
    return dict(mapping)


def _seeds(value) -> list:
    if isinstance(value, bool):
        raise StudyError('seeds', f'expected a count or a list of seeds, got {value!r}')
    if isinstance(value, int):
        if value < 1:
            raise StudyError('seeds', f'expected a count >= 1, got {value}')
        return list(range(value))
    if isinstance(value, list) and value:
        for seed in value:
            if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
                raise StudyError('seeds', f'every seed must be an integer >= 0, got {seed!r}')
        if len(set(value)) != len(value):
            raise StudyError('seeds', 'a seed is listed twice (its runs would be the same)')
        return list(value)
    raise StudyError('seeds', f'expected a count >= 1 or a non-empty list of seeds, '
                              f'got {value!r}')


def _study_override(raw: dict, assignment: str) -> bool:
    """
    Apply ``--set`` of a study key (name, scenario, seeds) to ``raw``.

    False for a scenario key.
    """
    key, _, text = assignment.partition('=')
    if key.strip() not in STUDY_OVERRIDES:
        return False
    try:
        raw[key.strip()] = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise StudyError(key, f'value {text!r} is not valid YAML: {exc}') from None
    return True


def load_study(source, overrides=()) -> Study:
    """
    Read a study file, apply ``--set`` and resolve every point (module docstring).

    The study file may be an already parsed mapping, with ``source`` None's directory the
    working directory.
    """
    if isinstance(source, dict):
        raw, path, study_dir = copy.deepcopy(source), None, Path.cwd()
    else:
        path = Path(source)
        raw, study_dir = _read_study(path), path.resolve().parent
    scenario_overrides = []
    for assignment in overrides:
        if '=' not in assignment:
            raise StudyError(assignment, 'an override must look like key=value')
        if not _study_override(raw, assignment):
            scenario_overrides.append(assignment)
    for key in raw:
        if key not in STUDY_KEYS:
            raise StudyError(str(key), f"unknown key (known: {', '.join(STUDY_KEYS)})")
    if 'scenario' not in raw:
        raise StudyError('scenario', 'is required: the base scenario (a file or a shipped name)')
    name = raw.get('name') or (path.stem if path is not None else 'study')
    if not isinstance(name, str) or '/' in name:
        raise StudyError('name', f'expected a name without "/", got {name!r}')
    base_path = _base_scenario(raw['scenario'], study_dir)
    settings = raw.get('set') or {}
    if not isinstance(settings, dict):
        raise StudyError('set', f'expected a mapping of dotted scenario keys to values, '
                                f'got {settings!r}')
    grid = _key_values(raw.get('grid'), 'grid')
    zipped = _key_values(raw.get('zip'), 'zip', same_length=True)
    both = set(grid) & set(zipped)
    if both:
        raise StudyError(f'zip.{sorted(both)[0]}', 'is also a grid key')
    seeds = _seeds(raw.get('seeds', 1))
    try:
        base = read_scenario_file(base_path)
    except ScenarioError as exc:
        raise StudyError('scenario', str(exc)) from None
    if not isinstance(base, dict):
        raise StudyError('scenario', f'{base_path}: a scenario must be a mapping')
    for key, value in settings.items():
        try:
            set_key(base, str(key), value)
        except ScenarioError as exc:
            raise StudyError(f'set.{key}', str(exc)) from None
    for assignment in scenario_overrides:
        try:
            apply_override(base, assignment)
        except ScenarioError as exc:
            raise StudyError(f'--set {assignment}', str(exc)) from None
    points = [_resolve_point(index, values, base)
              for index, values in enumerate(_combinations(grid, zipped))]
    return Study(name, str(raw.get('description') or ''), path, base_path, settings,
                 scenario_overrides, grid, zipped, seeds, points)


def _combinations(grid: dict, zipped: dict):
    zip_rows = list(zip(*zipped.values())) if zipped else [()]
    for grid_row in itertools.product(*grid.values()):
        for zip_row in zip_rows:
            yield dict(zip(list(grid) + list(zipped), grid_row + zip_row))


def _resolve_point(index: int, values: dict, base: dict) -> Point:
    raw = copy.deepcopy(base)
    point = Point(index, values, {})
    try:
        for key, value in values.items():
            set_key(raw, key, value)
        point.scenario = validate(raw)
    except ScenarioError as exc:
        raise StudyError(f'point {index} ({point.label()})', str(exc)) from None
    return point
