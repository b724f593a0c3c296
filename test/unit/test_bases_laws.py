"""
Bases, policies and learning laws against finite differences and closed forms.

SPEC §1.2-1.3.
"""
import numpy as np
import pytest
from rl_attack_control.core.bases import GaussianBasis, QuadraticBasis
from rl_attack_control.core.formulations import ErrorTerms, TrackingFormulation
from rl_attack_control.core.laws import PaperLaw, policies, ProbingNoise, SynchronousLaw
from rl_attack_control.core.plants import Manipulator
from rl_attack_control.core.references import PaperReference

rng = np.random.default_rng(3)


def numeric_jacobian(fun, e, h=1e-6):
    cols = []
    for j in range(e.size):
        d = np.zeros(e.size)
        d[j] = h
        cols.append((fun(e + d) - fun(e - d)) / (2 * h))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize('basis', [GaussianBasis(np.linspace(-4, 4, 12), 1.3), QuadraticBasis(3)])
def test_basis_jacobian_matches_finite_differences(basis):
    dim = 3 if isinstance(basis, QuadraticBasis) else 2
    for _ in range(5):
        e = rng.normal(size=dim)
        assert np.allclose(basis.jacobian(e), numeric_jacobian(basis.value, e), atol=1e-7)


def test_quadratic_basis_order_and_matrix_weights():
    basis = QuadraticBasis(3)
    e = np.array([2.0, 3.0, 5.0])
    assert basis.value(e).tolist() == [4, 6, 10, 9, 15, 25]
    P = np.array([[2.0, 0.5, 0.1], [0.5, 3.0, -0.2], [0.1, -0.2, 1.0]])
    assert basis.weights_from_matrix(P) @ basis.value(e) == pytest.approx(e @ P @ e)


def test_gaussian_basis_is_the_papers():
    basis = GaussianBasis(np.linspace(-4, 4, 12))
    e = np.array([0.7, -0.2])
    expected = [np.exp(-np.sum((e - c) ** 2)) for c in np.linspace(-4, 4, 12)]
    assert np.allclose(basis.value(e), expected)


def random_terms(ne=2, m=1, p=1):
    return ErrorTerms(rng.normal(size=ne), rng.normal(size=ne), rng.normal(size=ne),
                      rng.normal(size=(ne, m)), rng.normal(size=(ne, p)), np.zeros(m),
                      np.zeros(ne))


def test_policies_are_the_stationary_points_of_the_hamiltonian():
    """
    Check that the policies are the stationary points of the Hamiltonian.

    U_hat, v_hat with Wa = Wv = Wc make dH/du = 0 and dH/dv = 0 (SPEC §1.2 corrected eqs. 7-8).
    """
    terms = random_terms()
    basis = GaussianBasis(np.linspace(-4, 4, 12))
    dS = basis.jacobian(terms.error)
    W = rng.normal(size=12)
    delta, gamma = 0.7, 2.5
    pol = policies(terms, dS, (W, W, W), delta, gamma, np.eye(2))
    J = pol.value_gradient
    assert np.allclose(2 * pol.u_hat + terms.input_gain.T @ J, 0)          # dH/du
    assert np.allclose(-2 * gamma ** 2 * pol.v_hat + terms.adversary_gain.T @ J, 0)  # dH/dv


def test_paper_law_is_gradient_descent_on_the_squared_residual():
    terms = random_terms()
    basis = GaussianBasis(np.linspace(-4, 4, 12))
    dS = basis.jacobian(terms.error)
    weights = [rng.normal(size=12) for _ in range(3)]
    delta, gamma, Q = 0.5, 3.0, np.diag([2.0, 1.0])
    law = PaperLaw(critic=1.0, actor=1.0, adversary=1.0)
    pol = policies(terms, dS, weights, delta, gamma, Q)
    rates = law.rates(pol, terms, weights, gamma)
    for which in range(3):
        def phi(w):
            ws = list(weights)
            ws[which] = w
            return np.array([policies(terms, dS, ws, delta, gamma, Q).residual])
        grad = numeric_jacobian(phi, weights[which])[0]
        assert np.allclose(rates[which], -pol.residual * grad, atol=1e-6)


def test_synchronous_law_at_the_hji_solution():
    """
    Check the synchronous law at the game's solution from scipy's Riccati solver.

    At the game's solution from scipy's Riccati solver (Wa = Wv = Wc = P) the Bellman
    residual vanishes and the critic is at rest (the actor and adversary rates: the finite
    difference and hand-computed tests below).
    """
    plant = Manipulator()
    form = TrackingFormulation(plant, PaperReference(), 'state', 'model')
    basis = QuadraticBasis(2)
    gamma = 5.0
    import scipy.linalg
    A, B, K = np.array([[0, 1], [0, 0.0]]), np.array([[0], [1.0]]), np.array([[1], [1.0]])
    P = scipy.linalg.solve_continuous_are(A, np.hstack([B, K]), np.eye(2),
                                          np.diag([1, -gamma ** 2]))
    W = basis.weights_from_matrix(P)
    terms = form.evaluate(np.array([0.4, -1.0]), 1.3)
    pol = policies(terms, basis.jacobian(terms.error), (W, W, W), 0.0, gamma, np.eye(2))
    assert abs(pol.residual) < 1e-9
    law = SynchronousLaw(critic=10.0, actor=2.0, adversary=3.0, coupling=1.0)
    critic_dot, actor_dot, adversary_dot = law.rates(pol, terms, (W, W, W), gamma)
    assert np.allclose(critic_dot, 0, atol=1e-9)


def test_synchronous_law_against_finite_differences_of_the_policies():
    """
    Check the synchronous law against finite differences of the policies.

    VL 2010's tuning written with what the policies give, differentiated numerically (not
    the law's own matrices): sigma = dphi/dWc, D1 = 4 (du/dWa)'(du/dWa), E1 = 4 gamma^2
    (dv/dWv)'(dv/dWv); m = sigma / (sigma'sigma + 1)^2 and
    Wc_dot = -a1 m phi, Wa_dot = -a2 {F2 (Wa - Wc) - D1 Wa m'Wc / 4},
    Wv_dot = -a3 {F2 (Wv - Wc) + E1 Wv m'Wc / 4}; at three different weight vectors, so that the
    coupling terms act.
    """
    terms = random_terms(ne=2, m=2, p=1)
    basis = GaussianBasis(np.linspace(-4, 4, 12), 1.3)
    dS = basis.jacobian(terms.error)
    weights = [rng.normal(size=12) for _ in range(3)]
    delta, gamma, Q = 0.6, 2.5, np.diag([2.0, 1.0])
    a1, a2, a3, f2 = 10.0, 2.0, 3.0, 0.7
    law = SynchronousLaw(critic=a1, actor=a2, adversary=a3, coupling=f2)
    pol = policies(terms, dS, weights, delta, gamma, Q)
    critic_dot, actor_dot, adversary_dot = law.rates(pol, terms, weights, gamma)

    def of(which, field):
        def fun(w):
            ws = list(weights)
            ws[which] = w
            return np.atleast_1d(getattr(policies(terms, dS, ws, delta, gamma, Q), field))
        return numeric_jacobian(fun, weights[which])

    sigma = of(0, 'residual')[0]
    du, dv = of(1, 'u_hat'), of(2, 'v_hat')
    D1, E1 = 4 * du.T @ du, 4 * gamma ** 2 * dv.T @ dv
    Wc, Wa, Wv = weights
    m = sigma / (sigma @ sigma + 1) ** 2
    assert np.allclose(critic_dot, -a1 * m * pol.residual, atol=1e-7)
    assert np.allclose(actor_dot, -a2 * (f2 * (Wa - Wc) - 0.25 * D1 @ Wa * (m @ Wc)), atol=1e-7)
    assert np.allclose(adversary_dot, -a3 * (f2 * (Wv - Wc) + 0.25 * E1 @ Wv * (m @ Wc)),
                       atol=1e-7)


def test_synchronous_law_by_hand_on_a_scalar_game():
    """
    Check the synchronous law against a scalar game worked by hand.

    S(e) = e^2 at e = 0.5 (dS = 1), F = 0.2, G = 2, K = 1, delta = 0, gamma = 2, Q = 1,
    Wc = 1, Wa = 0.5, Wv = 2, gains 10 / 2 / 3, coupling 1, worked on paper:
    u = -G dS Wa / 2 = -0.5, v = K dS Wv / (2 gamma^2) = 0.25, J_e = dS Wc = 1,
    F + G u + K v = -0.55, phi = 0.25 + 0.25 - 4 * 0.0625 - 0.55 = -0.3, sigma = -0.55,
    m = -0.55 / 1.3025^2; D1 Wa = 4 * 0.5 = 2, E1 Wv = 0.25 * 2 = 0.5.
    """
    terms = ErrorTerms(np.array([0.5]), np.array([0.5]), np.array([0.2]), np.array([[2.0]]),
                       np.array([[1.0]]), np.zeros(1), np.zeros(1))
    basis = QuadraticBasis(1)
    dS = basis.jacobian(terms.error)
    assert dS.tolist() == [[1.0]]
    weights = (np.array([1.0]), np.array([0.5]), np.array([2.0]))
    pol = policies(terms, dS, weights, 0.0, 2.0, np.eye(1))
    assert pol.u_hat.tolist() == [-0.5] and pol.v_hat.tolist() == [0.25]
    assert pol.residual == pytest.approx(-0.3, abs=1e-15)
    law = SynchronousLaw(critic=10.0, actor=2.0, adversary=3.0, coupling=1.0)
    critic_dot, actor_dot, adversary_dot = law.rates(pol, terms, weights, 2.0)
    m = -0.55 / 1.3025 ** 2
    assert critic_dot == pytest.approx([-10 * m * -0.3], rel=1e-12)        # -0.9726
    assert actor_dot == pytest.approx([-2 * ((0.5 - 1) - 0.25 * 2 * m)], rel=1e-12)      # 0.6758
    assert adversary_dot == pytest.approx([-3 * ((2 - 1) + 0.25 * 0.5 * m)], rel=1e-12)  # -2.8784


def test_model_feedforward_leaves_the_double_integrator():
    plant = Manipulator()
    form = TrackingFormulation(plant, PaperReference(), 'state', 'model')
    x, t = np.array([1.2, -0.3]), 2.0
    terms = form.evaluate(x, t)
    assert np.allclose(terms.drift, [terms.error[1], 0.0])
    # applying u_ff makes the true error derivative equal F
    e_dot = plant.f(x) + plant.g(x) @ terms.feedforward - PaperReference().rate(t)
    assert np.allclose(e_dot, terms.drift)


def test_filtered_error_is_lambda_e_plus_e_dot():
    plant = Manipulator()
    form = TrackingFormulation(plant, PaperReference(), 'filtered', 'model', filter_gain=2.0)
    x, t = np.array([1.2, -0.3]), 2.0
    eta = x - PaperReference().state(t)
    terms = form.evaluate(x, t)
    assert terms.error == pytest.approx([2.0 * eta[0] + eta[1]])
    assert terms.input_gain == pytest.approx(np.array([[1.0]]))
    assert terms.adversary_gain == pytest.approx(np.array([[3.0]]))
    assert np.allclose(terms.drift, 0.0)


def test_probing_noise_switches_off():
    noise = ProbingNoise(2, amplitude=0.3, until=1.0)
    assert np.any(noise(0.5) != 0)
    assert np.all(noise(1.0) == 0) and np.all(noise(7.0) == 0)
    assert not np.allclose(noise(0.5)[0], noise(0.5)[1])
