"""
Convergence diagnostics of the learner (issue 16): the metrics' ``convergence`` block.

The synchronous law converges under two conditions (Vamvoudakis & Lewis 2010, Thm. 2): the
critic's normalised regressor ``sigma_bar = sigma / (sigma'sigma + 1)`` is persistently exciting,
and the value it learns is a value function (positive definite, the value of an admissible
policy). A run can end with finite weights that satisfy neither. The block says, from what the
controller computed (its error, u_hat, v_hat and residual per step, and the weights):

- ``excitation_min``: the smallest eigenvalue of the windowed Gram matrix of sigma_bar,
  ``(1/T_w) sum_window sigma_bar sigma_bar' T``, minimised over the windows inside the probing
  window ([0, probing.until], or the whole run without probing). T_w is one period of the
  slowest probing frequency (every probing sine completes a cycle in a window), at most the
  probing window. A time average, so that it does not grow with T_w: VL2010's PE level beta_1
  over T_w.
- ``critic_definite``: the learned value ``V(e) = delta ||e||^2 + Wc'(S(e) - S(0))`` is positive
  definite. Quadratic basis: the eigenvalues of its matrix; other bases: V > 0 on a grid over
  the basis' domain (the box of the error seen when the basis has none).
- ``hji_residual_late``: the RMS of the Bellman residual phi over the second half of the run.
- ``outside_basis_domain_s``: the time the learner's error spent outside the basis' domain
  (null for a basis without one; 0 for the global quadratic basis).
- ``warnings``: one sentence per failed condition; the verbs print them on stderr.

Excitation is "lost before the weights settle" when probing stops before the end of the run
and the weights settle (``weights_converged_at``, SPEC §4) only after it, or never.
"""
from __future__ import annotations

import math

import numpy as np

from .bases import GaussianBasis, QuadraticBasis
from .formulations import TrackingFormulation
from .metrics import CONVERGENCE_TOLERANCE, weights_converged_at
from .scenario import build_basis, build_reference

#: grid points of the definiteness check for a non-quadratic basis (in all dimensions together)
GRID_POINTS = 4001


def basis_domain(basis):
    """
    ``(low, high)`` per error component of the region the basis covers, or None.

    Gaussian: the hull of the centres (each component, the centres being scalars times the ones
    vector, SPEC §1.5). Quadratic: the whole space, ``(-inf, inf)``. Other bases: their
    ``domain`` attribute (a pair of bounds) when they have one.
    """
    if isinstance(basis, GaussianBasis):
        return float(np.min(basis.centres)), float(np.max(basis.centres))
    if isinstance(basis, QuadraticBasis):
        return -math.inf, math.inf
    domain = getattr(getattr(basis, 'obj', basis), 'domain', None)
    if domain is None:
        return None
    low, high = (float(v) for v in domain)
    return low, high


def critic_matrix(basis, critic, delta):
    """P with ``V(e) = e'Pe`` for the quadratic basis: ``delta I`` plus the weights' matrix."""
    n = basis.dimension
    P = delta * np.eye(n)
    for (i, j), w in zip(basis.pairs, critic):
        if i == j:
            P[i, i] += w
        else:
            P[i, j] += 0.5 * w
            P[j, i] += 0.5 * w
    return P


def basis_values(basis, points):
    """
    Return the basis values ``S(e)`` at each row of ``points``.

    ``S(e)`` at each row of ``points`` (N, ne), as rows (N, L): at once for the Gaussian and
    quadratic bases (the same operations as their ``value``, so the same bits), point by point
    for any other basis.
    """
    points = np.asarray(points, dtype=float)
    if type(basis) is GaussianBasis:
        d = points[:, None, :] - basis.centres[None, :, None]
        return np.exp(-np.sum(d * d, axis=2) * basis._inv_w2)
    if type(basis) is QuadraticBasis:
        # C order: indexing the columns gives a Fortran-ordered array (see row_dots)
        return np.ascontiguousarray(points[:, basis._rows] * points[:, basis._cols])
    return np.array([basis.value(e) for e in points], dtype=float).reshape(len(points), -1)


def basis_jacobians(basis, points):
    """``dS(e)`` at each row of ``points`` (N, ne), as (N, L, ne); see :func:`basis_values`."""
    points = np.asarray(points, dtype=float)
    count, dimension = points.shape
    if type(basis) is GaussianBasis:
        d = points[:, None, :] - basis.centres[None, :, None]
        s = np.exp(-np.sum(d * d, axis=2) * basis._inv_w2)
        return (-2.0 * basis._inv_w2) * s[:, :, None] * d
    if type(basis) is QuadraticBasis:
        jac = np.zeros((count, basis.size, dimension))
        idx = np.arange(basis.size)
        jac[:, idx, basis._rows] += points[:, basis._cols]
        jac[:, idx, basis._cols] += points[:, basis._rows]
        return jac
    return np.array([basis.jacobian(e) for e in points], dtype=float).reshape(
        count, -1, dimension)


def row_dots(a, b):
    """
    Return ``a[i] @ b[i]`` for each row.

    ``a[i] @ b[i]`` for each row: a stack of 1 x n by n x 1 products, which numpy computes
    as it does the 1-D ``@`` of one contiguous pair (BLAS; strided rows take numpy's own loop,
    which rounds differently), so the same bits as a loop over the rows.
    """
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return (a[:, None, :] @ b[:, :, None])[:, 0, 0]


def learned_value(basis, critic, delta, points):
    """
    Return the learned value ``V(e)`` at each row of ``points``.

    ``V(e) = delta e'e + Wc'(S(e) - S(0))`` at each row of ``points`` (N, ne), each product
    as the 1-D ``@`` of a single point computes it (:func:`row_dots`).
    """
    if len(points) == 0:
        return np.empty(0)
    shifted = basis_values(basis, points) - basis.value(np.zeros(points.shape[1]))
    return delta * row_dots(points, points) \
        + row_dots(np.broadcast_to(critic, shifted.shape), shifted)


def is_critic_definite(basis, critic, delta, box):
    """``critic_definite`` of the module docstring; ``box`` = (low, high) for the grid."""
    critic = np.asarray(critic, dtype=float)
    if not np.all(np.isfinite(critic)):
        return False
    if isinstance(basis, QuadraticBasis):
        return bool(np.min(np.linalg.eigvalsh(critic_matrix(basis, critic, delta))) > 0.0)
    dimension = box[0].size
    per_axis = max(3, int(GRID_POINTS ** (1.0 / dimension)))
    axes = [np.linspace(lo, hi, per_axis) for lo, hi in zip(box[0], box[1])]
    grid = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, dimension)
    grid = grid[np.linalg.norm(grid, axis=1) > 1e-9 * max(1.0, float(np.max(np.abs(grid))))]
    values = learned_value(basis, critic, delta, grid)
    return bool(np.all(values > 0.0))


def excitation_window(probing, duration, period):
    """
    Return the probing window's end and the Gram window, in seconds.

    ``(end, T_w)``: the probing window's end (the run's without probing) and the Gram
    window of the module docstring, both in seconds.
    """
    on = probing['amplitude'] > 0.0 and probing['until'] > 0.0
    end = min(probing['until'], duration) if on else duration
    frequencies = [w for w in probing.get('frequencies', ()) if w > 0.0]
    slowest = 2.0 * math.pi / min(frequencies) if frequencies else end
    return end, max(period, min(slowest, end))


def normalised_regressors(formulation, basis, time, measured, u_hat, v_hat, scalar_terms=None):
    """
    Return the critic's normalised regressor sigma_bar per step.

    sigma_bar per step: ``sigma = dS(e) (F + G u_hat + K v_hat)`` at the state the
    controller received, as the law computes it (SPEC §1.3). The formulation is evaluated step
    by step (plants and references take one state); the rest at once, each product computed as
    numpy computes it for one step (stacked ``@``), so the rows are those of a per-step loop.

    ``scalar_terms``: ``(e, F)`` per step as the scalar kernel computed them (the same arithmetic
    as the formulation's, SPEC §1.4), with its constant G and K: no formulation evaluated.
    """
    steps = len(time)
    if steps == 0:
        return np.array([])
    if scalar_terms is not None:
        G, K, _ = formulation.scalar_gains()
        error = np.asarray(scalar_terms[0], dtype=float).reshape(steps, 1)
        drift = np.asarray(scalar_terms[1], dtype=float).reshape(steps, 1)
        input_gain, adversary_gain = np.full((steps, 1, 1), G), np.full((steps, 1, 1), K)
    else:
        error, drift, input_gain, adversary_gain = [], [], [], []
        for t, x in zip(time, measured):
            terms = formulation.evaluate(np.asarray(x, dtype=float), float(t))
            error.append(terms.error)
            drift.append(terms.drift)
            input_gain.append(terms.input_gain)
            adversary_gain.append(terms.adversary_gain)
    u = np.asarray(u_hat, dtype=float).reshape(steps, -1, 1)
    v = np.asarray(v_hat, dtype=float).reshape(steps, -1, 1)
    closed = np.array(drift) + (np.array(input_gain) @ u)[:, :, 0] \
        + (np.array(adversary_gain) @ v)[:, :, 0]
    sigma = (basis_jacobians(basis, np.array(error)) @ closed[:, :, None])[:, :, 0]
    return sigma / (row_dots(sigma, sigma) + 1.0)[:, None]


def normalised_regressor(formulation, basis, t, measured, u_hat, v_hat):
    """sigma_bar of one step (:func:`normalised_regressors`)."""
    terms = formulation.evaluate(np.asarray(measured, dtype=float), float(t))
    closed = terms.drift + terms.input_gain @ u_hat + terms.adversary_gain @ v_hat
    sigma = basis.jacobian(terms.error) @ closed
    return sigma / (sigma @ sigma + 1.0)


def minimum_excitation(regressors, window_steps):
    """
    Return ``excitation_min`` from sigma_bar rows.

    ``excitation_min`` from sigma_bar rows (the module docstring), windows a quarter of a
    window apart; None without a complete window or with a non-finite regressor.
    """
    count = regressors.shape[0]
    if count == 0 or window_steps < 1 or not np.all(np.isfinite(regressors)):
        return None
    window_steps = min(window_steps, count)
    hop = max(1, window_steps // 4)
    starts = list(range(0, count - window_steps + 1, hop))
    if starts[-1] != count - window_steps:
        starts.append(count - window_steps)
    smallest = math.inf
    for start in starts:
        block = regressors[start:start + window_steps]
        gram = block.T @ block / window_steps    # (1/T_w) sum sigma_bar sigma_bar' T
        smallest = min(smallest, float(np.linalg.eigvalsh(gram)[0]))
    return max(0.0, smallest)       # the Gram is positive semi-definite: below 0 is rounding


#: ``convergence_block(settled=...)`` not given: the block computes it from the weights
NOT_GIVEN = object()


def convergence_block(*, controller, formulation, basis, period, time, measured, error, u_hat,
                      v_hat, residual, weights, critic, duration, drift=None, settled=NOT_GIVEN):
    """
    Return the metrics' ``convergence`` block (module docstring) from per-step arrays.

    ``controller``: the resolved scenario's controller section. ``measured``, ``u_hat``,
    ``v_hat``, ``error`` and ``residual`` may be None (a log without them): the keys that need
    them are null; all are null for a law without weights (``critic`` empty, ``basis`` None).
    ``weights`` (N + 1, 3L) the concatenated weights; ``critic`` the final one. ``drift``: F per
    step from the scalar kernel, or None (the formulation is evaluated again). ``settled``: the
    metrics' ``weights_converged_at`` of these weights, when the caller has it already.
    """
    if np.size(critic) == 0:
        # a baseline law (SPEC §7) has no weights: no learner to diagnose
        return {'excitation_min': None, 'critic_definite': None, 'hji_residual_late': None,
                'outside_basis_domain_s': None, 'warnings': []}
    steps = len(time)
    end, window = excitation_window(controller['probing'], duration, period)
    window_steps = max(1, int(round(window / period)))
    end_step = min(steps, int(round(end / period)))
    block = {'excitation_min': None, 'critic_definite': None, 'hji_residual_late': None,
             'outside_basis_domain_s': None}
    warnings = []
    if measured is not None and u_hat is not None and v_hat is not None and end_step > 0:
        with np.errstate(over='ignore', invalid='ignore'):
            scalar_terms = None if drift is None or error is None else \
                (error[:end_step], drift[:end_step])
            regressors = normalised_regressors(formulation, basis, time[:end_step],
                                               measured[:end_step], u_hat[:end_step],
                                               v_hat[:end_step], scalar_terms)
        block['excitation_min'] = minimum_excitation(regressors, window_steps)
    domain = basis_domain(basis)
    error = None if error is None else np.asarray(error, dtype=float)
    if error is not None and domain is not None:
        low, high = domain
        outside = np.any((error < low) | (error > high) | ~np.isfinite(error), axis=1)
        block['outside_basis_domain_s'] = float(np.count_nonzero(outside) * period)
    delta = controller['delta']
    if isinstance(basis, QuadraticBasis):
        block['critic_definite'] = is_critic_definite(basis, critic, delta, None)
    else:
        box = None
        if domain is not None and all(math.isfinite(b) for b in domain):
            dimension = formulation.dimension
            box = (np.full(dimension, domain[0]), np.full(dimension, domain[1]))
        elif error is not None and error.size and np.all(np.isfinite(error)):
            box = (np.min(error, axis=0), np.max(error, axis=0))
        if box is not None:
            block['critic_definite'] = is_critic_definite(basis, critic, delta, box)
    if residual is not None and steps:
        late = np.asarray(residual, dtype=float).reshape(steps, -1)[steps // 2:]
        with np.errstate(over='ignore', invalid='ignore'):
            block['hji_residual_late'] = float(np.sqrt(np.mean(late * late)))
    if block['critic_definite'] is False:
        warnings.append('the critic is not definite: the learned value is not a value function '
                        '(the learner has not converged; its policy may not stabilise)')
    probing = controller['probing']
    if probing['amplitude'] > 0.0 and 0.0 < probing['until'] < duration and end_step < steps:
        if settled is NOT_GIVEN:
            settled = weights_converged_at(np.arange(steps + 1) * period, weights)
        if settled is None or settled > probing['until']:
            warnings.append(
                f'excitation was lost before the weights settled: probing stopped at '
                f"{probing['until']:g} s (controller.probing.until) and the weights "
                + ('never stayed' if settled is None else f'only stayed from {settled:g} s')
                + f' within {CONVERGENCE_TOLERANCE:.0%} of their final value')
    if block['outside_basis_domain_s']:
        warnings.append(f"the learner's error spent {block['outside_basis_domain_s']:g} s "
                        f"outside the basis' domain [{domain[0]:g}, {domain[1]:g}] "
                        f'(controller.basis): the critic there is an extrapolation')
    block['warnings'] = warnings
    return block


def learner_parts(scenario, plant):
    """
    Return the formulation and basis of a resolved scenario's learner.

    ``(formulation, basis)`` of a resolved scenario's learner, for a plant already built
    (``report`` builds one from a log's scenario).
    """
    c = scenario['controller']
    formulation = TrackingFormulation(plant, build_reference(scenario['reference'], plant),
                                      c['error'], c['feedforward'], c['filter_gain'])
    return formulation, build_basis(c['basis'], formulation.dimension)
