"""LaDiPS and contextual MORE: duals, reward model, guarantees of every update, learning, robustness."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import ladips
from ladips import ContextualMORE, GaussianMixturePolicy, LaDiPS
from ladips._math import log_softmax
from ladips.learners import subpolicy
from ladips.learners.gating import fit_gating_models, gating_dual, gating_dual_hessian
from ladips.learners.subpolicy import (
    QuadraticModel,
    SubpolicyProblem,
    fit_quadratic_model,
    solve_subpolicy,
    subpolicy_dual,
    subpolicy_dual_hessian,
)
from ladips.tasks import ContextualQuadratic, FourOptima

from ._helpers import random_policy, random_spd

TOL = 1e-3  # the learners' default bound tolerance


def random_problem(rng, d=3, dx=1, definite=True):
    p = dx + 1
    Q = -random_spd(rng, d + dx) if definite else rng.standard_normal((d + dx, d + dx))
    Q = 0.5 * (Q + Q.T)
    model = QuadraticModel(Q=Q, linear=rng.standard_normal(d + dx), const=0.0)
    psi = np.c_[rng.standard_normal((20, dx)), np.ones(20)]
    C = psi.T @ psi / 20
    return SubpolicyProblem.build(
        rng.standard_normal((d, p)),
        np.linalg.cholesky(random_spd(rng, d)),
        model,
        C,
        xi=0.7,
        beta=-1.0,
    )


def central_difference(f, x, h=1e-6):
    grad = np.zeros_like(x)
    for k in range(len(x)):
        e = np.zeros_like(x)
        e[k] = h * max(1.0, abs(x[k]))
        grad[k] = (f(x + e) - f(x - e)) / (2 * e[k])
    return grad


# ----------------------------------------------------------------------------- duals


@pytest.mark.parametrize("seed", range(5))
def test_subpolicy_dual_gradient_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    pb = random_problem(rng)
    for params in ([1.3, 0.4], [0.2, 2.0], [5.0, 0.0]):
        params = np.array(params)
        _, grad = subpolicy_dual(params, pb)
        fd = central_difference(lambda p: subpolicy_dual(p, pb)[0], params)
        np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_gating_dual_gradient_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    logits = rng.standard_normal((30, 4))
    log_q = logits - np.log(np.exp(logits).sum(axis=1, keepdims=True))
    R = rng.standard_normal((30, 4))
    for params in ([1.0, 0.5], [0.1, 3.0], [4.0, 0.0]):
        params = np.array(params)
        _, grad = gating_dual(params, log_q, R, 0.3, 1.0)
        fd = central_difference(lambda p: gating_dual(p, log_q, R, 0.3, 1.0)[0], params)
        np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_subpolicy_dual_hessian_matches_finite_differences_of_the_gradient(seed):
    rng = np.random.default_rng(seed)
    pb = random_problem(rng)
    for params in ([1.3, 0.4], [0.2, 2.0], [5.0, 0.1]):
        params = np.array(params)
        _, _, H = subpolicy_dual_hessian(params, pb)
        fd = np.stack(
            [central_difference(lambda p, k=k: subpolicy_dual(p, pb)[1][k], params) for k in (0, 1)]
        )
        np.testing.assert_allclose(H, fd, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(H, H.T)


@pytest.mark.parametrize("seed", range(20))
def test_reduced_slope_from_the_spectrum_equals_the_two_variable_duals(seed):
    """reduced_slope's O(d) sums over the eigenvalues of Lᵀ Q_θθ L give the slope and reduced
    curvature that subpolicy_dual_hessian computes from a factorisation of Λ (also with a bonus,
    whose ω is floored at b), from just above η_min to 10⁶ η_min."""
    from ladips.learners.bonus import BonusProblem

    rng = np.random.default_rng(seed)
    pb = random_problem(rng, d=int(rng.integers(1, 16)), dx=int(rng.integers(0, 3)))
    for problem in (pb, BonusProblem(**vars(pb), bonus=0.3)):
        lo = problem.eta_min()
        assert problem.reduced_slope(0.5 * lo)[0] == np.inf or lo <= 1e-8
        for eta in lo * np.array([1.001, 1.5, 10.0, 1e3, 1e6]):
            slope, curvature, omega = problem.reduced_slope(eta)
            _, grad, H = subpolicy_dual_hessian(
                np.array([eta, omega]), problem, problem.factor(eta)
            )
            free = omega > getattr(problem, "bonus", 0.0)
            expected = H[0, 0] - H[0, 1] ** 2 / H[1, 1] if free else H[0, 0]
            assert slope == pytest.approx(grad[0], rel=1e-10, abs=1e-12)
            assert curvature == pytest.approx(expected, rel=1e-8)


@pytest.mark.parametrize("seed", range(5))
def test_reduced_dual_finds_the_two_variable_minimum(seed):
    """ω*(η) in closed form and the root of the reduced slope give the minimum that L-BFGS-B finds
    on (η, ω), and the entropy bound holds with equality where ω* > 0."""
    from scipy.optimize import minimize

    from ladips.learners._dual import increasing_root

    rng = np.random.default_rng(seed)
    pb = random_problem(rng)
    for beta in (-5.0, pb.logdet_cov):  # an inactive and an active entropy bound
        pb2 = SubpolicyProblem(**{**pb.__dict__, "beta": beta})
        lo = pb2.eta_min()
        eta = increasing_root(lambda e, pb2=pb2: pb2.reduced_slope(e)[:2], 1.0, lo, 1e8)
        omega = pb2.reduced_slope(eta)[2]
        ref = minimize(
            lambda p, pb2=pb2: subpolicy_dual(p, pb2),
            (1.0, 1.0),
            jac=True,
            method="L-BFGS-B",
            bounds=[(lo, 1e8), (0.0, 1e8)],
            options={"ftol": 1e-15, "gtol": 1e-11},
        )
        value = subpolicy_dual(np.array([eta, omega]), pb2)[0]
        assert value <= ref.fun + 1e-9 * max(1.0, abs(ref.fun))
        grad = subpolicy_dual(np.array([eta, omega]), pb2)[1]
        assert abs(grad[0]) < 1e-8 or eta == lo
        if omega > 0:
            assert abs(grad[1]) < 1e-10  # H(π_j) = β


def test_increasing_root_brackets_and_converges():
    from ladips.learners._dual import increasing_root

    calls = []

    def slope(x):  # log-like slope with its root at 3e-4, and +inf (no domain) below 1e-6
        calls.append(x)
        return (np.log(x / 3e-4), 1.0 / x) if x >= 1e-6 else (np.inf, np.nan)

    assert increasing_root(slope, 1.0, 1e-8, 1e8) == pytest.approx(3e-4, rel=1e-9)
    assert len(calls) < 20
    assert increasing_root(lambda x: (x - 1e9, 1.0), 1.0, 1e-8, 1e8) == 1e8  # root above the box
    assert increasing_root(lambda x: (x + 1.0, 1.0), 1.0, 1e-8, 1e8) == 1e-8  # below


def test_increasing_root_jumps_to_the_bounds_end_instead_of_crawling():
    """A root below the box (a flat positive slope: an inactive KL bound) is found at ``low`` in
    two evaluations, and a search from ``low`` to a root in the middle of the box does not climb
    e^3 by e^3 (the warm start of a component whose KL bound was inactive in the last update)."""
    from ladips.learners._dual import increasing_root

    calls = []

    def flat(x):
        calls.append(x)
        return 0.4 + 1e-3 * x / (1.0 + x), 1e-3 / (1.0 + x) ** 2

    assert increasing_root(flat, 0.5, 1e-8, 1e8) == 1e-8
    assert len(calls) == 2  # 7 before
    calls.clear()

    def saturating(x):  # ξ − KL with KL → 20 ξ as x → 0 and the root at x = 2
        calls.append(x)
        return 1.0 - 20.0 / (1.0 + 19.0 * (x / 2.0) ** 2), 20.0 * 19.0 * x / 2.0 / (
            1.0 + 19.0 * (x / 2.0) ** 2
        ) ** 2

    assert increasing_root(saturating, 1e-8, 1e-8, 1e8, tol=1e-12) == pytest.approx(2.0, rel=1e-10)
    assert len(calls) <= 8  # 13 before (one e^3 step at a time from 1e-8)


@pytest.mark.parametrize("seed", range(10))
def test_the_sub_policy_root_meets_the_slope_tolerance(seed):
    """The root found on log ξ − log KL (subpolicy._log_kl_slope) meets |ξ − KL| ≤ root_tolerance(ξ)
    on the reduced slope itself, for bounds ξ from 10⁻⁸ to 3."""
    from ladips.learners._dual import root_tolerance

    rng = np.random.default_rng(seed)
    pb = random_problem(rng)
    for xi in (1e-8, 1e-3, 0.1, 3.0):
        pb2 = SubpolicyProblem(**{**pb.__dict__, "xi": xi})
        solution = subpolicy._solve_factored(pb2, (rng.uniform(0.01, 10.0), 1.0), TOL)
        assert solution is not None
        eta = solution[1][0]
        assert abs(pb2.reduced_slope(eta)[0]) <= root_tolerance(xi) or eta == pb2.eta_min()


@pytest.mark.parametrize("seed", range(5))
def test_gating_dual_hessian_matches_finite_differences_of_the_gradient(seed):
    rng = np.random.default_rng(seed)
    log_q = log_softmax(2.0 * rng.standard_normal((40, 5)), axis=1)
    R = rng.standard_normal((40, 5))
    for params in ([1.0, 0.5], [0.1, 3.0], [4.0, 0.0]):
        params = np.array(params)
        value, grad, H = gating_dual_hessian(params, log_q, R, 0.3, 1.0)
        assert (value, *grad) == (*gating_dual(params, log_q, R, 0.3, 1.0)[:1], *grad)
        fd = np.stack(
            [
                central_difference(lambda p, k=k: gating_dual(p, log_q, R, 0.3, 1.0)[1][k], params)
                for k in range(2)
            ]
        )
        np.testing.assert_allclose(H, fd, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(H, H.T)
        assert np.all(np.linalg.eigvalsh(H) >= -1e-15)  # convex


def _random_gating_dual(rng):
    """A random gating dual (log q, R, ε, α, bounds), from easy to degenerate: K = 2, one context,
    rewards of scale 1e-6 to 1e3, tiny and large ε, α = 0 (ω fixed at 0), α near and at ln K."""
    n, K = int(rng.choice([1, 3, 50, 400])), int(rng.integers(2, 11))
    log_q = log_softmax(rng.standard_normal((n, K)) * rng.uniform(0.1, 6.0), axis=1)
    R = rng.standard_normal((n, K)) * 10.0 ** rng.uniform(-6, 3)
    epsilon = 10.0 ** rng.uniform(-6, 0.5)
    alpha = float(rng.choice([0.0, rng.uniform(0, np.log(K)), 0.999 * np.log(K), np.log(K)]))
    return log_q, R, epsilon, alpha, [(1e-8, 1e8), (0.0, 0.0 if alpha == 0.0 else 1e8)]


@pytest.mark.parametrize("seed", range(200))
def test_gating_newton_reaches_the_optimum_of_l_bfgs_b(seed):
    """The gating dual's projected Newton method ends at a dual value no higher than L-BFGS-B's
    (scipy, the former solver, its strict options) and at the same point where the problem is
    well conditioned, its free derivatives at zero."""
    from scipy.optimize import minimize

    from ladips.learners._dual import (
        DUAL_STARTS,
        LBFGS_OPTIONS,
        NEWTON_GRADIENT_TOL,
        _limits,
        box_newton,
    )

    rng = np.random.default_rng(seed)
    log_q, R, epsilon, alpha, bounds = _random_gating_dual(rng)
    lower, upper = _limits(bounds)
    start = np.array(DUAL_STARTS[seed % len(DUAL_STARTS)])
    x = box_newton(lambda p: gating_dual_hessian(p, log_q, R, epsilon, alpha), start, lower, upper)
    ref = minimize(
        lambda p: gating_dual(p, log_q, R, epsilon, alpha),
        np.clip(start, lower, upper),
        jac=True,
        method="L-BFGS-B",
        bounds=bounds,
        options=LBFGS_OPTIONS,
    )
    value, grad, H = gating_dual_hessian(x, log_q, R, epsilon, alpha)
    assert np.all((lower <= x) & (x <= upper))
    held = (lower == upper) | ((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0))
    assert np.all(np.abs(grad[~held]) <= NEWTON_GRADIENT_TOL)  # optimal to Newton's tolerance
    # convexity: g(x) ≤ g(x_ref) + ∇g(x)ᵀ(x − x_ref) (where ω → ∞, both stop far apart)
    assert value <= ref.fun + grad @ (x - ref.x) + 1e-12 * max(1.0, abs(ref.fun))
    if np.all((x > lower) & (x < upper)) and np.linalg.cond(H) < 1e6 and np.all(ref.x > lower):
        np.testing.assert_allclose(x, ref.x, rtol=1e-4)


def test_box_newton_finds_a_constrained_quadratics_minimum():
    from ladips.learners._dual import box_newton

    H = np.array([[2.0, 0.9], [0.9, 1.0]])
    centre = np.array([3.0, -2.0])  # ω's optimum below its bound 0: ω held at 0, η = 3 − 0.9·2/2

    def quadratic(p):
        d = p - centre
        return 0.5 * d @ H @ d, H @ d, H

    x = box_newton(quadratic, np.array([1.0, 1.0]), np.array([1e-8, 0.0]), np.array([1e8, 1e8]))
    np.testing.assert_allclose(x, [3.0 - 0.9 * 2.0 / 2.0, 0.0], rtol=1e-12)
    fixed = box_newton(quadratic, np.array([1.0, 5.0]), np.array([-9.0, 5.0]), np.array([9.0, 5.0]))
    np.testing.assert_allclose(fixed, [3.0 - 0.9 * 7.0 / 2.0, 5.0], rtol=1e-12)
    assert box_newton(lambda p: (np.inf, p, H), np.ones(2), np.zeros(2), np.ones(2)) is None


def test_gating_falls_back_to_l_bfgs_b_where_newton_fails(monkeypatch):
    """Should Newton's points fail the gating's check, L-BFGS-B solves the dual instead, and the
    returned gating still meets its bounds."""
    from ladips.learners import _dual, gating

    rng = np.random.default_rng(4)
    policy = random_policy(rng, K=3, d=3, dx=1)
    x = rng.uniform(-1, 1, (200, 1))
    thetas, _ = policy.sample(x, rng)
    batch = ladips.learners.reuse.Batch(x, thetas, -np.sum(thetas**2, axis=1), np.ones(200), None)
    log_q = policy.gating_log_probs(x)
    log_density = policy.component_log_probs(x, thetas)
    kwargs = dict(epsilon=0.3, alpha=0.5, ridge=1e-6, tol=TOL, min_ess=2.0)
    expected, info, _ = gating.update_gating(
        policy, batch, log_q, log_density, np.ones(2), **kwargs
    )
    monkeypatch.setattr(_dual, "box_newton", lambda *a, **k: np.full(2, np.nan))
    rho, fallback_info, infeasible = gating.update_gating(
        policy, batch, log_q, log_density, np.ones(2), **kwargs
    )
    assert not fallback_info["gating_failed"] and not infeasible
    new = policy.replace(rho=rho)
    assert new.gating_kl(policy, x) <= 0.3 * (1 + TOL)
    assert new.gating_entropy(x) >= 0.5 - TOL
    np.testing.assert_allclose(rho, expected, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(fallback_info["gating_eta"], info["gating_eta"], rtol=1e-4)


def test_non_positive_definite_lambda_is_handled():
    """A model with positive curvature makes Λ = ηP − 2Q_θθ indefinite for small η."""
    rng = np.random.default_rng(3)
    pb = random_problem(rng, definite=False)
    pb = SubpolicyProblem(**{**pb.__dict__, "Qtt": random_spd(rng, 3, scale=5.0)})
    eta_lo = pb.eta_min()
    assert eta_lo > 1e-3
    assert subpolicy_dual(np.array([0.5 * eta_lo, 1.0]), pb)[0] == np.inf
    assert pb.solve(0.5 * eta_lo, 1.0) is None
    _, cov_new = pb.solve(1.01 * eta_lo, 1.0)
    assert np.all(np.linalg.eigvalsh(cov_new) > 0)
    solution = solve_subpolicy(pb, tol=TOL)
    assert solution is not None and solution[1][0] >= eta_lo


# ----------------------------------------------------------------------------- reward model


@pytest.mark.parametrize("seed", range(3))
def test_reward_model_recovers_a_noise_free_quadratic(seed):
    rng = np.random.default_rng(seed)
    dz = 5
    Q = -random_spd(rng, dz)
    lin, const = rng.standard_normal(dz), 0.7
    z = 3.0 * rng.standard_normal((400, dz)) + 10.0
    r = np.sum((z @ Q) * z, axis=1) + z @ lin + const
    w = rng.random(400)
    w /= w.sum()
    model = fit_quadratic_model(z, r, w, ridge=0.0)
    mean, sd = w @ r, np.sqrt(w @ (r - w @ r) ** 2)  # the model is in standardised reward units
    np.testing.assert_allclose(model.Q * sd, Q, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(model.linear * sd, lin, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(model(z) * sd + mean, r, rtol=1e-8, atol=1e-8)
    assert model.const * sd + mean == pytest.approx(const, abs=1e-6)


def test_reward_model_is_negative_semidefinite_and_halves_off_diagonals():
    rng = np.random.default_rng(0)
    z = rng.standard_normal((300, 3))
    r = z[:, 0] * z[:, 1] - z[:, 2] ** 2  # indefinite: cross term coefficient 1 → Q01 = 0.5
    w = np.full(300, 1 / 300)
    model = fit_quadratic_model(z, r, w)
    assert np.linalg.eigvalsh(model.Q).max() <= 1e-12
    rng2 = np.random.default_rng(1)
    r2 = -(z[:, 0] ** 2) - z[:, 1] ** 2 + 0.5 * z[:, 0] * z[:, 1] + 0 * rng2.random()
    model2 = fit_quadratic_model(z, r2, w, ridge=0.0)
    sd = np.sqrt(w @ (r2 - w @ r2) ** 2)
    assert model2.Q[0, 1] * sd == pytest.approx(0.25, rel=1e-8)


def test_reward_model_survives_concentrated_weights():
    rng = np.random.default_rng(0)
    z = rng.standard_normal((200, 4))
    r = -np.sum(z**2, axis=1)
    w = np.full(200, 1e-300)
    w[7] = 1.0
    w /= w.sum()
    model = fit_quadratic_model(z, r, w)
    assert np.all(np.isfinite(model.Q)) and np.all(np.isfinite(model.linear))


# ----------------------------------------------------------------------------- guarantees


def check_update(learner, old, metrics, contexts):
    """The bounds of docs/algorithms.md §8.1, computed from the returned policy itself."""
    new = learner.policy
    assert new is not old
    q_ctx = old.gating_probs(contexts)
    kl = new.component_kl(old, contexts, q_ctx)
    ent_new, ent_old = new.component_entropy(), old.component_entropy()
    updated = ~(metrics["failed"] | metrics["starved"])
    assert np.all(kl[updated] <= learner.xi * (1 + TOL) + 1e-12)
    assert np.all(ent_new[updated] >= ent_old[updated] - learner.h - TOL)
    frozen = ~updated
    np.testing.assert_array_equal(new.A[frozen], old.A[frozen])
    epsilon = getattr(learner.params, "epsilon", np.inf)  # ContextualMORE has no gating
    alpha = getattr(learner.params, "alpha", 0.0)
    assert new.gating_kl(old, contexts) <= epsilon * (1 + TOL) + 1e-12
    assert new.gating_entropy(contexts) >= min(alpha, old.gating_entropy(contexts)) - TOL
    for j in range(new.n_components):
        assert np.all(np.linalg.eigvalsh(new.cov[j]) > 0)
    probs = new.gating_probs(contexts)
    assert np.all(np.isfinite(probs)) and np.allclose(probs.sum(axis=1), 1.0)
    for arr in (new.A, new.cov, new.rho):
        assert np.all(np.isfinite(arr))
    np.testing.assert_allclose(metrics["kl"], kl)
    return kl, updated


def make_rewards(kind, thetas, contexts, scale, rng):
    base = {
        "quadratic": lambda: -np.sum((thetas - contexts.sum(axis=1, keepdims=True)) ** 2, axis=1),
        "multimodal": lambda: (
            -np.min([np.sum((thetas - c) ** 2, axis=1) for c in (-1.5, 0.0, 1.5)], axis=0)
        ),
        "constant": lambda: np.zeros(len(thetas)),
        "outlier": lambda: np.where(np.arange(len(thetas)) == 3, 1e6, -np.sum(thetas**2, axis=1)),
        "rastrigin": lambda: -np.sum(thetas**2 - np.cos(2 * np.pi * thetas), axis=1),
    }[kind]()
    return scale * base


@given(
    seed=st.integers(0, 2**31 - 1),
    kind=st.sampled_from(["quadratic", "multimodal", "constant", "outlier", "rastrigin"]),
    log_scale=st.sampled_from([-9, -3, 0, 3, 12]),
    K=st.integers(1, 4),
    dx=st.integers(0, 2),
    alpha_frac=st.sampled_from([0.0, 0.5, 0.99]),
)
def test_every_update_respects_its_bounds(seed, kind, log_scale, K, dx, alpha_frac):
    rng = np.random.default_rng(seed)
    d = 3
    policy = random_policy(rng, K=K, d=d, dx=dx)
    learner = LaDiPS(policy, xi=0.5, epsilon=0.3, h=1.0, alpha=alpha_frac * np.log(K))
    for _ in range(2):
        contexts = rng.uniform(-1, 1, (120, dx))
        old = learner.policy
        thetas = learner.ask(contexts, rng)
        rewards = make_rewards(kind, thetas, contexts, 10.0**log_scale, rng)
        metrics = learner.tell(contexts, thetas, rewards)
        kl, updated = check_update(learner, old, metrics, contexts)
        active = updated & (metrics["eta"] > 1e-6)  # KL multiplier positive: bound active
        assert np.all(kl[active] >= 0.9 * learner.xi)
        if K > 1 and metrics["gating_eta"] > 1e-6 and not metrics["gating_failed"]:
            assert metrics["gating_kl"] >= 0.9 * learner.epsilon


def test_affine_reward_transform_leaves_the_update_unchanged():
    rng = np.random.default_rng(7)
    policy = random_policy(rng, K=3, d=3, dx=1)
    contexts = rng.uniform(-1, 1, (200, 1))
    thetas, _ = policy.sample(contexts, rng)
    rewards = -np.sum((thetas - 0.5) ** 2, axis=1)
    results = []
    for a, b in ((1.0, 0.0), (1e-7, 3.0), (5e8, -1e9)):
        learner = LaDiPS(policy, xi=0.5, epsilon=0.3, h=1.0, alpha=0.5)
        learner.tell(contexts, thetas, a * rewards + b)
        results.append(learner.policy)
    for other in results[1:]:
        for name in ("A", "cov", "rho"):
            np.testing.assert_allclose(
                getattr(other, name), getattr(results[0], name), rtol=1e-6, atol=1e-6
            )


def test_starved_components_are_skipped_and_reported():
    rng = np.random.default_rng(0)
    policy = random_policy(rng, K=3, d=3, dx=1)
    rho, A = policy.rho.copy(), policy.A.copy()
    rho[2, 0] = -60.0  # gating probability ≈ e^-60: no sample is drawn from it ...
    A[2, :, -1] += 20.0  # ... and none lies near it, so its responsibilities pick out one sample
    policy = policy.replace(A=A, rho=rho)
    learner = LaDiPS(policy, xi=0.5, epsilon=0.3, h=1.0)
    contexts = rng.uniform(-1, 1, (200, 1))
    thetas = learner.ask(contexts, rng)
    metrics = learner.tell(contexts, thetas, -np.sum(thetas**2, axis=1))
    assert metrics["starved"].tolist() == [False, False, True]
    assert not metrics["failed"].any() and not metrics["gating_failed"]
    assert metrics["ess"][2] < learner.min_ess
    np.testing.assert_array_equal(learner.policy.A[2], policy.A[2])
    np.testing.assert_array_equal(learner.policy.cov[2], policy.cov[2])


def test_failed_dual_keeps_the_old_parameters(monkeypatch):
    rng = np.random.default_rng(0)
    policy = random_policy(rng, K=2, d=3, dx=1)
    learner = LaDiPS(policy, xi=0.5, epsilon=0.3, h=1.0)
    # the loop solves through _solve_factored (solve_subpolicy without L′ wraps it)
    monkeypatch.setattr(subpolicy, "_solve_factored", lambda pb, warm, tol: None)
    contexts = rng.uniform(-1, 1, (100, 1))
    thetas = learner.ask(contexts, rng)
    metrics = learner.tell(contexts, thetas, -np.sum(thetas**2, axis=1))
    assert metrics["failed"].all()
    np.testing.assert_array_equal(learner.policy.A, policy.A)
    np.testing.assert_array_equal(learner.policy.cov, policy.cov)


# ----------------------------------------------------------------------------- learning


def expected_reward(task, policy, rng, n=4000):
    x = task.sample_contexts(n, rng)
    t, _ = policy.sample(x, rng)
    return float(task.evaluate(x, t).mean())


@pytest.mark.parametrize("seed", range(10))
def test_contextual_more_solves_the_contextual_quadratic(seed):
    rng = np.random.default_rng(seed)
    task = ContextualQuadratic()
    learner = ContextualMORE(task.initial_policy(1, rng), xi=1.0, h=1.0)
    best = -np.inf
    for _ in range(100):
        ladips.optimize(learner, task, 1, 200, rng)
        best = max(best, expected_reward(task, learner.policy, rng, 1000))
        if best >= -1e-3:
            break
    assert best >= -1e-3


def four_optima_run(seed, alpha_frac, power=1.0, same_start=False, K=8, iterations=100):
    rng = np.random.default_rng(seed)
    task = FourOptima()
    if same_start:
        means = rng.normal(0.0, 0.1, (K, 2))
        policy = GaussianMixturePolicy.from_means(means, 4.0 * np.eye(2), dim_context=1)
    else:
        policy = task.initial_policy(K, rng)
    learner = LaDiPS(
        policy,
        xi=1.0,
        epsilon=0.5,
        h=0.5 if same_start else 1.0,
        alpha=alpha_frac * np.log(K),
        responsibility_power=power,
    )
    ladips.optimize(learner, task, iterations, 400, rng)
    return task.covered_optima(learner.policy, task.sample_contexts(200, rng))


def test_entropy_bound_keeps_optima_covered_short():
    diverse = [four_optima_run(s, 0.99) for s in range(2)]
    greedy = [four_optima_run(s, 0.0) for s in range(2)]
    assert min(diverse) >= 3 and sum(diverse) > sum(greedy)


@pytest.mark.slow
def test_entropy_bound_keeps_optima_covered():
    diverse = [four_optima_run(s, 0.99) for s in range(6)]
    greedy = [four_optima_run(s, 0.0) for s in range(6)]
    assert sum(c >= 3 for c in diverse) >= 5 and sum(diverse) > sum(greedy)


def test_responsibility_power_separates_identical_starts_short():
    assert four_optima_run(0, 0.99, power=3.0, same_start=True) == 4


@pytest.mark.slow
def test_responsibility_power_separates_identical_starts():
    sharp = [four_optima_run(s, 0.99, power=3.0, same_start=True) for s in range(5)]
    plain = [four_optima_run(s, 0.99, power=1.0, same_start=True) for s in range(5)]
    assert sum(c == 4 for c in sharp) >= 4 and sum(sharp) > sum(plain)


# ----------------------------------------------------------------------------- determinism & API


def test_same_seed_gives_bit_identical_policy():
    def run():
        rng = np.random.default_rng(42)
        task = FourOptima()
        learner = LaDiPS(task.initial_policy(4, rng), alpha=0.5 * np.log(4))
        ladips.optimize(learner, task, 20, 100, rng)
        return learner.policy

    assert run().equals(run())


def test_tell_does_not_modify_its_arguments_and_keeps_the_old_policy():
    rng = np.random.default_rng(0)
    policy = random_policy(rng)
    learner = LaDiPS(policy, xi=0.5, epsilon=0.3, h=1.0)
    contexts = rng.uniform(-1, 1, (100, 1))
    thetas = learner.ask(contexts, rng)
    rewards = -np.sum(thetas**2, axis=1)
    copies = [a.copy() for a in (contexts, thetas, rewards)]
    A_before = policy.A.copy()
    learner.tell(contexts, thetas, rewards)
    for a, b in zip((contexts, thetas, rewards), copies, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(policy.A, A_before)
    assert learner.policy is not policy


def test_ask_returns_components():
    rng = np.random.default_rng(0)
    learner = LaDiPS(random_policy(rng))
    thetas, comps = learner.ask(np.zeros((5, 1)), rng, return_components=True)
    assert thetas.shape == (5, 3) and comps.shape == (5,)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"xi": 0.0}, r"xi must be in \(0, inf\), got 0.0"),
        ({"epsilon": -1.0}, "epsilon"),
        ({"h": np.nan}, r"h must be in \(0, inf\), got nan"),
        ({"alpha": 2.0}, r"alpha must be in \[0, ln K\]"),
        ({"alpha": -0.1}, "alpha"),
        ({"responsibility_power": -1}, "responsibility_power"),
        ({"max_samples": 1.5}, "max_samples"),
    ],
)
def test_bad_hyper_parameters(kwargs, match):
    policy = random_policy(np.random.default_rng(0), K=3)
    with pytest.raises(ValueError, match=match):
        LaDiPS(policy, **kwargs)


def test_bad_tell_arguments():
    rng = np.random.default_rng(0)
    learner = LaDiPS(random_policy(rng))
    x, t, r = np.zeros((4, 1)), np.zeros((4, 3)), np.zeros(4)
    with pytest.raises(ValueError, match="contexts must have shape"):
        learner.tell(np.zeros((4, 2)), t, r)
    with pytest.raises(
        ValueError, match="thetas and contexts must have the same length: thetas has 3"
    ):
        learner.tell(x, np.zeros((3, 3)), r)
    with pytest.raises(ValueError, match=r"rewards contains NaN or inf at index \(2,\)"):
        learner.tell(x, t, np.array([0.0, 1.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="contexts contains NaN"):
        learner.tell(np.array([[np.inf]] * 4), t, r)
    with pytest.raises(ValueError, match="policy must be a GaussianMixturePolicy"):
        LaDiPS("policy")
    with pytest.raises(ValueError, match="K = 1"):
        ContextualMORE(random_policy(rng, K=2))


def test_tiny_ill_conditioned_covariance_still_uses_its_kl_budget():
    """After many entropy-bounded updates log|Σ| ≈ −345 with condition 1e8 is normal: the dual must
    still be solved to its optimum (its constant terms grow like 1/Σ), not stop after a timid step."""
    rng = np.random.default_rng(0)
    d = 15
    V = np.linalg.qr(rng.standard_normal((d, d)))[0]
    cov = (V * np.logspace(-14, -6, d)) @ V.T
    cov = 0.5 * (cov + cov.T)
    policy = GaussianMixturePolicy.from_means(np.ones((1, d)), cov[None], dim_context=1)
    learner = ContextualMORE(policy, xi=1.0, h=2.0)
    assert policy.logdet_cov[0] < -300
    target = 1.0 + 5.0 * np.sqrt(np.diag(cov))
    for _ in range(3):
        x = rng.uniform(-0.5, 0.5, (500, 1))
        t = learner.ask(x, rng)
        old = learner.policy
        m = learner.tell(x, t, -np.sum((t - target) ** 2, axis=1))
        check_update(learner, old, m, x)
        assert 0.9 <= m["kl"][0] <= 1.0 + TOL


def test_gating_models_survive_a_zero_importance_weight_on_the_dominant_sample():

    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (6, 1))
    log_density = np.full((6, 2), -900.0)
    log_density[0, 0] = 0.0  # sample 0 dominates component 0 by e^900 ...
    importance = np.array([0.0, 1.0, 1.0, 1.0, 1.0, 1.0])  # ... but its importance weight is 0
    rho_bar = fit_gating_models(x, rng.standard_normal(6), log_density, importance)[0]
    assert np.all(np.isfinite(rho_bar))


def test_options_passed_by_keyword():
    policy = random_policy(np.random.default_rng(0), K=2)
    assert LaDiPS(policy, min_ess=5).min_ess == 5
    assert ladips.HiREPS(policy, min_ess=5).min_ess == 5
    with pytest.raises(ValueError, match="'epsilon' is not a hyper-parameter of ContextualMORE"):
        ContextualMORE(random_policy(np.random.default_rng(0), K=1), epsilon=0.3)
    with pytest.raises(ValueError, match="ridge"):
        LaDiPS(policy, ridge=0.0)
    with pytest.raises(ValueError, match="max_samples"):
        LaDiPS(policy, max_samples="a")


@pytest.mark.parametrize("scale", [1e200, 1e-300])
def test_rewards_too_large_or_too_small_to_standardise_are_refused(scale):
    rng = np.random.default_rng(0)
    learner = LaDiPS(random_policy(rng))
    x = np.zeros((5, 1))
    t = learner.ask(x, rng)
    with pytest.raises(ValueError, match=r"rewards must have magnitudes below .* rescale them"):
        learner.tell(x, t, scale * rng.standard_normal(5))
    learner.tell(x, t, np.zeros(5))  # all zero is a constant reward, not a scale problem
    learner.tell(x, t, 1e-90 * rng.standard_normal(5))  # small, but it standardises


# ----------------------------------------------------------------------------- issue 17, item 6


def _low_entropy_start(b=3.0):
    """FourOptima's start for K = 3 with the gating (½, ½, ≈ 0): mean entropy 0.69 < 0.9 ln 3."""
    task = FourOptima()
    policy = task.initial_policy(3, np.random.default_rng(0))
    rho = np.zeros_like(policy.rho)
    rho[:, 0] = [b, b, -2.0 * b]
    return task, policy.replace(rho=rho - rho.mean(axis=0))


@pytest.mark.parametrize("epsilon", [0.5, 0.1])
def test_an_entropy_bound_out_of_reach_raises_the_entropy_within_the_kl_bound(epsilon):
    """docs/algorithms.md §3.3: with H(q) further below α than one step inside the KL ball can
    recover, the gating takes the highest-entropy gating inside the ball (and warns once)."""
    task, policy = _low_entropy_start()
    rng = np.random.default_rng(1)
    alpha = 0.9 * np.log(3)
    assert policy.gating_entropy(task.sample_contexts(1000, rng)) == pytest.approx(0.69, abs=0.01)
    learner = LaDiPS(policy, alpha=alpha, epsilon=epsilon)
    with pytest.warns(ladips.learners.InfeasibleGatingWarning) as caught:
        history = ladips.optimize(learner, task, 15, 200, rng)
    assert len(caught) == 1
    entropy = np.array([m["gating_entropy"] for m in history])
    assert not any(m["gating_failed"] for m in history)
    assert all(m["gating_kl"] <= epsilon * (1 + TOL) for m in history)
    reached = np.flatnonzero(entropy >= alpha - TOL)
    assert reached.size and np.all(entropy[reached[0] :] >= alpha - TOL)
    assert np.all(np.diff(entropy[: reached[0] + 1]) > 0), entropy  # rising until it gets there


def test_max_entropy_scale_is_the_edge_of_the_kl_ball():
    from ladips.learners.gating import max_entropy_scale

    rng = np.random.default_rng(0)
    log_q = log_softmax(3.0 * rng.standard_normal((50, 4)), axis=1)

    def kl_and_entropy(t):
        log_pi = log_softmax(t * log_q, axis=1)
        pi = np.exp(log_pi)
        return np.mean(np.sum(pi * (log_pi - log_q), axis=1)), np.mean(-np.sum(pi * log_pi, axis=1))

    t = max_entropy_scale(log_q, 0.2)
    assert kl_and_entropy(t)[0] <= 0.2 < kl_and_entropy(t - 1e-9)[0]
    # every other gating π ∝ q^s inside the ball has a lower entropy
    inside = [s for s in np.linspace(0, 1, 201) if kl_and_entropy(s)[0] <= 0.2]
    assert kl_and_entropy(t)[1] >= max(kl_and_entropy(s)[1] for s in inside)
    assert max_entropy_scale(log_q, 10.0) == 0.0  # the uniform gating is inside the ball


@pytest.mark.parametrize("seed", range(5))
def test_a_tiny_kl_bound_is_met_without_failures(seed):
    """The reduced dual's stopping tolerance is relative to ξ for small ξ (docs/algorithms.md §2.5)."""
    task = ContextualQuadratic()
    rng = np.random.default_rng(seed)
    learner = ContextualMORE(task.initial_policy(1, rng), xi=1e-10)
    history = ladips.optimize(learner, task, 5, 100, rng)
    assert not any(m["failed"].any() for m in history)
    assert all(m["kl"][0] <= 1e-10 * (1 + TOL) for m in history)
    assert any(m["kl"][0] > 0.5e-10 for m in history)  # the bound is used, not avoided
