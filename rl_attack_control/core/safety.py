"""
Safety helpers of the node suite and the scenario checks, ROS-free (numpy only).

- :func:`saturate`: effort saturation (``effort_limit``), as an actuator's torque limit;
- :class:`StateBound`: the plant's ``state_bound`` (a state that leaves ``|x_i| <= bound`` or goes
  non-finite ends the run instead of integrating infinities);
- :class:`Watchdog`: "nothing new for ``timeout`` seconds" with one event per silence (the plant's
  ``command_timeout``, the controller's stale-state detection);
- :func:`game_riccati`, :func:`attenuation_bound`, :func:`error_game`: the H-infinity check of a
  scenario's ``controller.gamma`` (SPEC §1.6). For the linear error dynamics
  ``e_dot = A e + B u + K v`` with cost ``e'Q e + u'u - gamma^2 v'v`` the game has a value iff the
  game Riccati equation ``A'P + PA + Q - P (B B' - K K'/gamma^2) P = 0`` has a stabilising solution
  ``P >= 0``. It is computed from the Hamiltonian matrix
  ``H = [[A, -(B B' - K K'/gamma^2)], [-Q, -A']]``: no eigenvalue on the imaginary axis, and the
  stable invariant subspace ``[X1; X2]`` (from the matrix sign function, which needs no ordered
  Schur form) with X1 invertible, ``P = X2 X1^-1``. ``gamma* = attenuation_bound(...)`` is the
  smallest gamma for which that holds (bisection; the set of admissible gamma is a half-line).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np


# ---------------------------------------------------------------------------- run-time guards

def saturate(values, limit):
    """
    ``(clip(values, -limit, limit), saturated)``; ``limit`` None = no limit.

    (np.clip keeps a NaN, which then counts as saturated; the nodes reject non-finite efforts
    before this.)
    """
    values = np.asarray(values, dtype=float)
    if limit is None:
        return values, False
    clipped = np.clip(values, -limit, limit)
    return clipped, bool(np.any(clipped != values))


@dataclass
class StateBound:
    """``|x_i| <= bound`` for every component (bound None or inf: only finiteness)."""

    bound: float | None = None

    def violation(self, x) -> str | None:
        """None while the state is acceptable, else a sentence saying what is wrong."""
        x = np.asarray(x, dtype=float)
        bad = ~np.isfinite(x)
        if np.any(bad):
            return (f'the state is non-finite (components {np.flatnonzero(bad).tolist()}): '
                    f'{x.tolist()}')
        if self.bound is not None and math.isfinite(self.bound):
            over = np.abs(x) > self.bound
            if np.any(over):
                return (f'the state left the bound |x_i| <= {self.bound:g} (components '
                        f'{np.flatnonzero(over).tolist()}): {x.tolist()}')
        return None


@dataclass
class Watchdog:
    """
    Silence detector: :meth:`feed` on every new input, :meth:`check` periodically.

    :meth:`check` says whether the last input (before the first one: :meth:`arm`'s time) is older
    than ``timeout``, and whether that silence has just begun. ``events`` counts silences (one
    however long it lasts). ``timeout`` None or <= 0 disables it.
    """

    timeout: float | None
    last: float | None = None
    events: int = 0
    silent: bool = False

    @property
    def enabled(self) -> bool:
        return self.timeout is not None and self.timeout > 0

    def arm(self, now):
        """Start watching (before the first input) at ``now``."""
        if self.last is None:
            self.last = now

    def feed(self, now) -> bool:
        """Take a new input at ``now``; return True if it ends a silence."""
        self.last = now
        ended, self.silent = self.silent, False
        return ended

    def check(self, now) -> tuple[bool, bool]:
        """``(silent, started)``: silent now; and this check is the one that found it."""
        if not self.enabled or self.last is None:
            return False, False
        if now - self.last <= self.timeout:
            return self.silent, False
        started = not self.silent
        if started:
            self.events += 1
        self.silent = True
        return True, started


# ---------------------------------------------------------------------------- H-infinity

@dataclass
class GameSolution:
    """Result of :func:`game_riccati`. ``ok``: a stabilising solution P >= 0 exists."""

    ok: bool
    reason: str
    P: np.ndarray | None = None
    hamiltonian_eigenvalues: np.ndarray | None = None
    closed_loop_eigenvalues: np.ndarray | None = None


def _as_matrices(A, B, K, Q):
    A = np.atleast_2d(np.asarray(A, dtype=float))
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    K = np.asarray(K, dtype=float).reshape(n, -1)
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    if A.shape != (n, n) or Q.shape != (n, n):
        raise ValueError(f'A and Q must be square of the same size, got {A.shape} and {Q.shape}')
    return A, B, K, Q


def matrix_sign(H, tol=1e-13, max_iter=100):
    """
    Sign(H) by the scaled Newton iteration Z <- (c Z + (c Z)^-1) / 2, c = |det Z|^(-1/N).

    Raises ``np.linalg.LinAlgError`` when H is (numerically) singular or it does not converge.
    """
    Z = np.array(H, dtype=float)
    size = Z.shape[0]
    for _ in range(max_iter):
        Zi = np.linalg.inv(Z)
        sign, logdet = np.linalg.slogdet(Z)
        c = math.exp(-logdet / size) if sign != 0 and math.isfinite(logdet) else 1.0
        Zn = 0.5 * (c * Z + Zi / c)
        if not np.all(np.isfinite(Zn)):
            raise np.linalg.LinAlgError('matrix sign iteration diverged')
        if np.linalg.norm(Zn - Z, 1) <= tol * max(1.0, np.linalg.norm(Zn, 1)):
            return Zn
        Z = Zn
    raise np.linalg.LinAlgError('matrix sign iteration did not converge')


def game_riccati(A, B, K, Q, gamma, *, tol=1e-9) -> GameSolution:
    """
    Stabilising solution of ``A'P + PA + Q - P (B B' - K K'/gamma^2) P = 0`` (module doc).

    ``gamma`` may be ``math.inf`` (the LQ problem, no adversary).
    """
    A, B, K, Q = _as_matrices(A, B, K, Q)
    n = A.shape[0]
    inv_g2 = 0.0 if math.isinf(gamma) else 1.0 / (gamma * gamma)
    S = B @ B.T - inv_g2 * (K @ K.T)
    H = np.block([[A, -S], [-Q, -A.T]])
    scale = max(1.0, np.linalg.norm(H, 2))
    eig = np.linalg.eigvals(H)
    on_axis = np.abs(eig.real) <= 1e-8 * scale
    if np.any(on_axis):
        return GameSolution(False, f'the Hamiltonian has eigenvalue(s) on the imaginary axis '
                                   f"({', '.join(f'{z:.4g}' for z in eig[on_axis])})", None, eig)
    if np.count_nonzero(eig.real < 0) != n:
        return GameSolution(False, 'the Hamiltonian has no n-dimensional stable subspace', None,
                            eig)
    try:
        W = matrix_sign(H)
    except np.linalg.LinAlgError as exc:
        return GameSolution(False, f'no stable subspace ({exc})', None, eig)
    # (W + I) [I; P] = 0 on the stable subspace: [W12; W22 + I] P = -[W11 + I; W21]
    I = np.eye(n)  # noqa: E741 (the identity matrix, named as in the comment above)
    lhs = np.vstack([W[:n, n:], W[n:, n:] + I])
    rhs = -np.vstack([W[:n, :n] + I, W[n:, :n]])
    if np.linalg.matrix_rank(lhs, tol=1e-10 * max(1.0, np.linalg.norm(lhs, 2))) < n:
        return GameSolution(False, 'the stable subspace is not a graph [I; P] (X1 is singular)',
                            None, eig)
    P = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    P = 0.5 * (P + P.T)
    residual = A.T @ P + P @ A + Q - P @ S @ P
    size = max(1.0, np.linalg.norm(P, 2), np.linalg.norm(Q, 2))
    if not np.all(np.isfinite(P)) or np.abs(residual).max() > 1e-6 * size * size:
        return GameSolution(False, 'the stable subspace gives no solution (ill-conditioned)', P,
                            eig)
    closed = np.linalg.eigvals(A - S @ P)
    if not np.all(closed.real < 0):
        return GameSolution(False, 'the solution is not stabilising', P, eig, closed)
    low = float(np.min(np.linalg.eigvalsh(P)))
    if low < -tol * max(1.0, np.linalg.norm(P, 2)):
        return GameSolution(False, f'the stabilising solution is not positive semi-definite '
                                   f'(eigenvalue {low:.4g})', P, eig, closed)
    return GameSolution(True, 'stabilising solution P >= 0', P, eig, closed)


def attenuation_bound(A, B, K, Q, *, rtol=1e-6) -> float | None:
    """
    Return the H-infinity attenuation bound gamma* = inf {gamma : game_riccati(...).ok}.

    None when even the LQ problem (gamma = inf) has no stabilising solution (then the trouble is
    not gamma: (A, B) not stabilisable or (Q, A) not detectable); 0.0 when K = 0.
    """
    A, B, K, Q = _as_matrices(A, B, K, Q)
    if not game_riccati(A, B, K, Q, math.inf).ok:
        return None
    if not np.any(K):
        return 0.0
    hi = 1.0
    for _ in range(200):
        if game_riccati(A, B, K, Q, hi).ok:
            break
        hi *= 2.0
    else:
        return math.inf
    lo = hi / 2.0
    for _ in range(200):
        if not game_riccati(A, B, K, Q, lo).ok:
            break
        hi, lo = lo, lo / 2.0
        if lo < 1e-12:
            return 0.0
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if game_riccati(A, B, K, Q, mid).ok:
            hi = mid
        else:
            lo = mid
    return hi


@dataclass
class ErrorGame:
    """The linear zero-sum game of a scenario's error dynamics ``e_dot = A e + B u + K v``."""

    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    Q: np.ndarray
    description: str


def _drift_jacobian(plant):
    """(Jacobian of f, mask of its rows that are linear in x), or None when not known."""
    if hasattr(plant, 'A') and hasattr(plant, 'B') and hasattr(plant, 'K'):     # LinearPlant
        A = np.asarray(plant.A, dtype=float)
        return A, np.ones(A.shape[0], dtype=bool)
    # Manipulator
    if all(hasattr(plant, a) for a in ('inertia', 'damping', 'mgl')) and plant.n == 2:
        # f = [qd, (-B qd - Mgl sin q) / J]: the first row is linear, the second is not
        J = np.array([[0.0, 1.0], [np.nan, np.nan]])
        return J, np.array([True, False])
    return None


def error_game(plant, formulation, Q) -> ErrorGame | None:
    """
    Return the linear game of a formulation's error dynamics (SPEC §1.4), when it is one.

    - ``feedforward: model`` cancels ``G G^+ C (f - xd_dot)``; what stays,
      ``(I - G G^+) C (f - xd_dot)``, is linear in e when the rows of f it keeps are linear —
      a linear plant with ``error: state``, the manipulator with ``error: state`` (the double
      integrator ``e_dot = [e2; u_e] + beta v``) and any ``error: filtered`` with a square,
      invertible ``G = C g`` (then nothing stays: ``z_dot = G u + K v``);
    - ``feedforward: none`` with ``error: state`` on a linear plant: ``e_dot = A e + B u + K v``.

    Both assume a reference consistent with the plant (x_d a trajectory of the part of f the input
    cannot reach; true of the zero and the paper reference). None otherwise (nonlinear error
    dynamics, python plants): no check. ``Q``: the scenario's controller.Q ('identity' | 'ggT' |
    matrix) in error coordinates. Requires g and beta constant (``constant_gains``).
    """
    if not getattr(plant, 'constant_gains', False):
        return None
    n = plant.n
    C = np.asarray(formulation.error_map, dtype=float)
    ne = C.shape[0]
    x0 = np.zeros(n)
    G = C @ np.asarray(plant.g(x0), dtype=float)
    K = C @ np.asarray(plant.beta(x0), dtype=float)
    identity = formulation.error_kind == 'state'
    if formulation.feedforward_kind == 'model':
        G_plus = np.linalg.pinv(G)
        M = (np.eye(ne) - G @ G_plus) @ C
    else:
        M = C
    tol = 1e-12 * max(1.0, np.abs(C).max())
    if np.all(np.abs(M) <= tol):
        A = np.zeros((ne, ne))
    else:
        if not identity:
            return None
        jac = _drift_jacobian(plant)
        if jac is None:
            return None
        Jf, linear = jac
        if np.any(np.abs(M[:, ~linear]) > tol):
            return None
        A = M[:, linear] @ Jf[linear]
    if isinstance(Q, str):
        Qm = G @ G.T if Q == 'ggT' else np.eye(ne)
    else:
        Qm = np.asarray(Q, dtype=float)
    kind = f'error: {formulation.error_kind}, feedforward: {formulation.feedforward_kind}'
    return ErrorGame(A, G, K, Qm, kind)


def check_gamma(plant, formulation, Q, gamma) -> str | None:
    """
    Check ``gamma`` against the attenuation bound gamma* of the error game.

    None if ``gamma`` is admissible (or the check does not apply), else the reason, naming the
    attenuation bound gamma* of the error game.
    """
    try:
        game = error_game(plant, formulation, Q)
        if game is None:
            return None
        sol = game_riccati(game.A, game.B, game.K, game.Q, gamma)
        if sol.ok:
            return None
        bound = attenuation_bound(game.A, game.B, game.K, game.Q)
    except (np.linalg.LinAlgError, ValueError, FloatingPointError):
        return None
    if bound is None:
        return None                 # even the LQ problem has no solution: not gamma's fault
    return (f'{gamma:g} is at or below the H-infinity attenuation bound gamma* = {bound:.6g} of '
            f'the error dynamics ({game.description}: e_dot = A e + B u + K v with A = '
            f'{np.round(game.A, 6).tolist()}, B = {np.round(game.B, 6).tolist()}, K = '
            f'{np.round(game.K, 6).tolist()}): the game Riccati equation '
            f"A'P + PA + Q - P (BB' - KK'/gamma^2) P = 0 has no stabilising solution P >= 0 "
            f'({sol.reason}); choose gamma > {bound:.6g}')
