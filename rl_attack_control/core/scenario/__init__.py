"""
Scenario files, SPEC §5: load, override (``--set``), validate, fill defaults, build objects.

One schema feeds both the in-process simulation and the nodes: ``load_scenario`` returns a
plain, fully resolved dict (every default written out), which ``run`` hands to each node as
YAML, and ``build`` turns such a dict into the core objects. Every error is a
:class:`ScenarioError` whose message starts with the dotted key at fault.

:mod:`.loading` reads a file and applies the overrides, :mod:`.validation` checks it section
by section (:mod:`.plant_section`, :mod:`.reference_section`, :mod:`.controller_section` with
:mod:`.basis_section`, :mod:`.attack_section`, :mod:`.detection_section`, each on the value
checks of :mod:`.checks`; the ``type: python`` objects are :mod:`.python_objects`), and
:mod:`.components` builds the objects of a run. The names below are the package's interface.
"""
from .attack_section import ATTACK_COMMON, ATTACK_MAGNITUDE
from .basis_section import BASIS_KEYS, basis_scale_for, extended_centres, gaussian_basis
from .checks import ScenarioError
from .components import build, build_basis, build_plant, build_reference, Components
from .controller_section import (ALL_GAIN_KEYS, CONTROLLER_KEYS, DEFAULT_GAINS, default_gains,
                                 GAIN_KEYS, GAUSSIAN_CRITIC, LAW_NAMES, PROBING_KEYS,
                                 SYNCHRONOUS_CRITIC_STEP)
from .detection_section import check_detection, DETECTION_KEYS, DETECTOR_DEFAULTS, DETECTOR_KEYS
from .loading import (apply_override, ineffective_settings, load_scenario, read_scenario_file,
                      set_key)
from .plant_section import check_noise, NOISE_KEYS, PLANT_KEYS
from .python_objects import PythonBasis, PythonPlant, PythonReference
from .reference_section import REFERENCE_KEYS
from .validation import TIMING_KEYS, TOP_KEYS, validate

__all__ = [
    'ALL_GAIN_KEYS', 'apply_override', 'ATTACK_COMMON', 'ATTACK_MAGNITUDE', 'BASIS_KEYS',
    'basis_scale_for', 'build', 'build_basis', 'build_plant', 'build_reference',
    'check_detection', 'check_noise', 'Components', 'CONTROLLER_KEYS', 'DEFAULT_GAINS',
    'default_gains', 'DETECTION_KEYS', 'DETECTOR_DEFAULTS', 'DETECTOR_KEYS', 'extended_centres',
    'GAIN_KEYS', 'gaussian_basis', 'GAUSSIAN_CRITIC', 'ineffective_settings', 'LAW_NAMES',
    'load_scenario', 'NOISE_KEYS', 'PLANT_KEYS', 'PROBING_KEYS', 'PythonBasis', 'PythonPlant',
    'PythonReference', 'read_scenario_file', 'REFERENCE_KEYS', 'ScenarioError', 'set_key',
    'SYNCHRONOUS_CRITIC_STEP', 'TIMING_KEYS', 'TOP_KEYS', 'validate',
]
