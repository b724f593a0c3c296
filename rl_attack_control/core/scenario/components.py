"""The core objects of one run, built from a resolved scenario (:func:`build`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .basis_section import gaussian_basis
from .detection_section import _fallback_policy
from .python_objects import _factory, PythonBasis, PythonPlant, PythonReference
from .. import attacks as attacks_mod
from ..baselines import BASELINE_LAWS, BaselineController, make_baseline_policy
from ..bases import QuadraticBasis
from ..controller import Controller, WeightGuard
from ..detection.supervision import build_supervision, InitialPolicy
from ..formulations import TrackingFormulation
from ..laws import LAWS, ProbingNoise
from ..noise import PlantNoise
from ..plants import LinearPlant, Manipulator
from ..references import PaperReference, ZeroReference


@dataclass
class Components:
    """The objects of one run, built from a resolved scenario."""

    scenario: dict
    plant: object
    reference: object
    formulation: TrackingFormulation
    controller: Controller
    attacks: dict          # link -> AttackChain
    x0: np.ndarray
    period: float
    steps: int
    substeps: int
    noise: PlantNoise | None = None     # plant.noise (SPEC §8); None: no noise


def build_plant(spec):
    if spec['type'] == 'manipulator':
        plant = Manipulator(spec['inertia'], spec['damping'], spec['mgl'], tuple(spec['beta']))
    elif spec['type'] == 'linear':
        plant = LinearPlant(spec['A'], spec['B'], spec['beta'])
    else:
        plant = PythonPlant(_factory(spec, 'plant'), np.asarray(spec['x0'], float), 'plant')
    plant.joints = tuple(spec['joints'])
    return plant


def build_reference(spec, plant):
    if spec['type'] == 'paper':
        return PaperReference()
    if spec['type'] == 'zero':
        return ZeroReference(plant.n)
    return PythonReference(_factory(spec, 'reference'), plant.n)


def build_basis(spec, dimension):
    if spec['type'] == 'gaussian':
        return gaussian_basis(spec)
    if spec['type'] == 'quadratic':
        return QuadraticBasis(dimension)
    return PythonBasis(_factory(spec, 'controller.basis'))


def build(scenario: dict) -> Components:
    """Core objects from a resolved scenario (the output of :func:`~.loading.load_scenario`)."""
    plant = build_plant(scenario['plant'])
    reference = build_reference(scenario['reference'], plant)
    c = scenario['controller']
    formulation = TrackingFormulation(plant, reference, c['error'], c['feedforward'],
                                      c['filter_gain'])
    basis = build_basis(c['basis'], formulation.dimension)
    timing = scenario['timing']
    period = timing['period']
    Q = c['Q'] if isinstance(c['Q'], str) else np.asarray(c['Q'], dtype=float)
    w = c['initial_weights']
    if c['law'] in BASELINE_LAWS:
        policy = make_baseline_policy(c['law'], plant, formulation, gains=c['gains'], Q=Q,
                                      gamma=c['gamma'])
        controller = BaselineController(policy, period, plant.m, c['effort_limit'],
                                        WeightGuard(c['max_weight_norm']))
    else:
        controller = Controller(
            formulation=formulation, basis=basis, law=LAWS[c['law']](**c['gains']),
            delta=c['delta'], gamma=c['gamma'], Q=Q, period=period,
            critic=np.array(w['critic'], float), actor=np.array(w['actor'], float),
            adversary=np.array(w['adversary'], float),
            probing=ProbingNoise(plant.m, **c['probing']),
            guard=WeightGuard(c['max_weight_norm']), effort_limit=c['effort_limit'])
    attacks = attacks_mod.build_attacks(scenario['attack'], period, scenario['seed'])
    steps = int(round(timing['duration'] / period))
    detection = scenario.get('detection')
    fallback = None
    if detection is not None and detection['on_alarm'] == 'fallback':
        law = detection['fallback']['law']
        fallback = InitialPolicy(controller) if law == 'initial_policy' else \
            _fallback_policy(law, plant, formulation, c)
    controller = build_supervision(detection, controller, plant, period, timing['substeps'],
                                   scenario['seed'], fallback)
    noise = PlantNoise(scenario['plant']['noise'], scenario['seed']) \
        if scenario['plant'].get('noise') else None
    return Components(scenario, plant, reference, formulation, controller, attacks,
                      np.asarray(scenario['plant']['x0'], dtype=float), period, steps,
                      timing['substeps'], noise)
