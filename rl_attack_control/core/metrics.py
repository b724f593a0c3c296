"""
Run metrics, SPEC §4: the same keys from ``simulate``, ``run`` and ``report``.

``cost`` integrates ``eta' Q eta + u' u`` over the run (rectangle rule at the control period),
with eta = x - x_d the true state error and u the effort the plant applied. Q is the
controller's Q in state coordinates: ``identity`` -> I_n, ``ggT`` -> g(x) g(x)', a matrix when it
is n x n; when the learner works in other coordinates (``error: filtered``) the state-space
identity is used, so costs of different formulations are comparable.
"""
from __future__ import annotations

import numpy as np

CONVERGENCE_TOLERANCE = 0.05


def state_weight(Q, plant, x):
    if isinstance(Q, str):
        if Q == 'ggT':
            g = plant.g(x)
            return g @ g.T
        return np.eye(plant.n)
    Q = np.asarray(Q, dtype=float)
    return Q if Q.shape == (plant.n, plant.n) else np.eye(plant.n)


def weights_converged_at(times, weights):
    """
    First time after which the concatenated weights stay within 5 % of ||W(end)|| of W(end).

    ``weights`` has one row per entry of ``times``; the last row is W(end). None if the weights
    never settle before the end (only the final sample is within the band).
    """
    weights = np.asarray(weights, dtype=float)
    # a law without weights (the baselines of SPEC §7) has nothing that converges
    if weights.shape[0] < 2 or weights.ndim < 2 or weights.shape[1] == 0 \
            or not np.all(np.isfinite(weights)):
        return None
    final = weights[-1]
    band = CONVERGENCE_TOLERANCE * np.linalg.norm(final)
    outside = np.linalg.norm(weights - final, axis=1) > band
    if not outside.any():
        return float(times[0])
    last_out = int(np.nonzero(outside)[0][-1])
    if last_out >= weights.shape[0] - 2:
        return None
    return float(times[last_out + 1])


@np.errstate(over='ignore', invalid='ignore')   # a diverged run: finite says so, not a warning
def compute_metrics(*, scenario_name, period, state_error, effort, weight_times, weights,
                    cost_weights, critic, actor, adversary):
    """
    SPEC §4 metrics from step arrays.

    state_error (N, n) and effort (N, m) at steps 0..N-1; weights (N+1, 3L) with their times;
    cost_weights (N, n, n) the state-space Q at each step; critic/actor/adversary: final weights.
    ``finite`` is false when any of those, the rms error or the cost is not finite.
    """
    state_error = np.asarray(state_error, dtype=float)
    effort = np.asarray(effort, dtype=float)
    steps = state_error.shape[0]
    late = state_error[steps // 2:] if steps > 1 else state_error
    cost_rate = (np.einsum('ki,kij,kj->k', state_error, cost_weights, state_error)
                 + np.einsum('ki,ki->k', effort, effort))
    rms = np.sqrt(np.mean(state_error ** 2, axis=0))
    cost = float(np.sum(cost_rate) * period)
    # a state that stayed finite but grew past 1e154 overflows the squares: the run diverged all
    # the same, and its error and cost are not numbers a user can compare
    finite = bool(np.all(np.isfinite(state_error)) and np.all(np.isfinite(effort))
                  and np.all(np.isfinite(weights)) and np.all(np.isfinite(rms))
                  and np.isfinite(cost))

    def listed(values):
        return [float(v) for v in np.asarray(values, dtype=float).reshape(-1)]

    return {
        'scenario': scenario_name,
        'steps': int(steps),
        'duration': float(steps * period),
        'rms_error': listed(rms),
        'rms_error_late': listed(np.sqrt(np.mean(late ** 2, axis=0))),
        'max_abs_error_late': listed(np.max(np.abs(late), axis=0)),
        'cost': cost,
        'weights_final': {'critic': listed(critic), 'actor': listed(actor),
                          'adversary': listed(adversary)},
        'weights_converged_at': weights_converged_at(weight_times, weights),
        'finite': finite,
    }
