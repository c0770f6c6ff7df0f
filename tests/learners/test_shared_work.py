"""The update computes shared quantities once and hands them on (docs/design-notes.md, "The LaDiPS
update: work done twice"): what it hands on must equal, bit for bit, what the receiver would have
computed itself (the seeded results of every run stay the same)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_triangular

from ladips import GaussianMixturePolicy, LaDiPS
from ladips._math import EINSUM_CHUNK, weighted_outer_sums
from ladips.learners import gating, reuse, subpolicy
from ladips.learners.base import core_metrics
from ladips.policy import quadratic_features
from ladips.policy.mixture import cholesky_inverse, log_probs_of

from ._helpers import random_policy, random_spd


def _batch(policy, rng, n=120, groups=False):
    x = rng.uniform(-1, 1, (n, policy.dim_context))
    thetas, comp = policy.sample(x, rng)
    rewards = -np.sum(thetas**2, axis=1)
    return reuse.Batch(x, thetas, rewards, np.ones(n), comp if groups else None)


@pytest.mark.parametrize("groups", [None, np.array([0, 1, 0, 1, 1])])
def test_stacked_log_probs_equal_each_policys_log_prob(groups):
    rng = np.random.default_rng(0)
    policies = [
        GaussianMixturePolicy(p.A, p.cov, p.rho, groups)
        for p in (random_policy(rng, K=5, d=4, dx=2) for _ in range(7))
    ]
    x, thetas = rng.standard_normal((60, 2)), 3.0 * rng.standard_normal((60, 4))
    comp = None if groups is None else rng.integers(0, 5, 60)
    expected = np.stack([p.log_prob(x, thetas, comp) for p in policies], axis=1)
    np.testing.assert_array_equal(log_probs_of(policies, x, thetas, comp), expected)


@pytest.mark.parametrize("fortran", [False, True])
def test_returned_policy_factors_equal_a_fresh_factorisation(fortran):
    rng = np.random.default_rng(1)
    start = random_policy(rng, K=3, d=3, dx=1)
    cov = np.asfortranarray(start.cov) if fortran else start.cov
    learner = LaDiPS(GaussianMixturePolicy(start.A, cov, start.rho), xi=0.5, epsilon=0.3, h=1.0)
    for _ in range(3):
        x = rng.uniform(-1, 1, (150, 1))
        thetas = learner.ask(x, rng)
        assert learner.tell(x, thetas, -np.sum(thetas**2, axis=1))["updated"].all()
    new = learner.policy
    fresh = GaussianMixturePolicy(new.A, new.cov, new.rho)
    np.testing.assert_array_equal(new.cholesky, fresh.cholesky)
    np.testing.assert_array_equal(new.inverse_cholesky, fresh.inverse_cholesky)
    np.testing.assert_array_equal(new.logdet_cov, fresh.logdet_cov)


@pytest.mark.parametrize(("groups", "shared"), [(False, False), (True, False), (False, True)])
def test_subpolicy_loop_densities_equal_the_new_policys(groups, shared):
    """The gating step's input: equal to mid.component_log_probs (masked), also for components
    left as they were, and for an old policy built by from_means with one shared covariance (a
    task's initial policy: its factors are not C-ordered, and its log|Σ| rounds in another order
    than the returned policy's, which once moved a table tennis trial)."""
    rng = np.random.default_rng(1)
    labels = np.array([0, 0, 1, 1]) if groups else None
    d = 9  # d ≥ 8: numpy sums the log diag(L) of a C-ordered factor pairwise
    if shared:
        cov = random_spd(rng, d)
        old = GaussianMixturePolicy.from_means(
            rng.standard_normal((4, d)), cov, dim_context=1, groups=labels
        )
        c_copy = GaussianMixturePolicy(old.A, np.ascontiguousarray(old.cov), old.rho, labels)
        assert not np.array_equal(c_copy.logdet_cov, old.logdet_cov)  # the case this guards
    else:
        p = random_policy(rng, K=4, d=d, dx=1)
        old = GaussianMixturePolicy(p.A, p.cov, p.rho, labels)
    batch = _batch(old, rng, n=400, groups=groups)
    log_gating = old.gating_log_probs(batch.contexts)

    def update(min_ess):
        return subpolicy.update_subpolicies(
            old,
            batch,
            log_gating,
            np.ones((4, 2)),
            xi=0.5,
            h=1.0,
            ridge=1e-6,
            tol=1e-3,
            min_ess=min_ess,
        )

    ess = np.sort(update(0.0)[2]["ess"])
    mid, log_density, info = update(0.5 * (ess[1] + ess[2]))
    assert 0 < info["starved"].sum() < 4  # some components left as they were
    expected = mid.component_log_probs(batch.contexts, batch.thetas)
    mask = old.group_mask(batch.components, batch.n)
    if mask is not None:
        expected = np.where(mask, expected, -np.inf)
    np.testing.assert_array_equal(log_density, expected)


def test_reuse_batch_holds_the_current_policys_densities():
    rng = np.random.default_rng(2)
    policy = random_policy(rng, K=3, d=2, dx=1)
    buffer = reuse.ReuseBuffer(200)
    for _ in range(3):
        x = rng.uniform(-1, 1, (50, 1))
        thetas, comp = policy.sample(x, rng)
        batch, _, remember = buffer.batch(policy, x, thetas, np.zeros(50), comp)
        remember()
    np.testing.assert_array_equal(batch.log_gating, policy.gating_log_probs(batch.contexts))
    np.testing.assert_array_equal(
        batch.log_components, policy.component_log_probs(batch.contexts, batch.thetas)
    )
    assert batch.gating_log_probs(policy) is batch.log_gating
    assert batch.component_log_probs(policy) is batch.log_components


def test_gating_kl_and_entropy_from_features_equal_the_policys():
    rng = np.random.default_rng(4)
    old = random_policy(rng, K=4, d=2, dx=2)
    new = old.replace(rho=old.rho + 0.3 * rng.standard_normal(old.rho.shape))
    x = rng.uniform(-1, 1, (80, 2))
    kl, entropy = gating._kl_and_entropy(quadratic_features(x), new.rho, old.gating_log_probs(x))
    assert kl == new.gating_kl(old, x)
    assert entropy == new.gating_entropy(x)


def test_core_metrics_with_the_old_gating_passed_in_are_the_same():
    rng = np.random.default_rng(5)
    old = random_policy(rng, K=3, d=2, dx=1)
    new = old.replace(rho=old.rho + 0.2)
    batch = _batch(old, rng)
    args = {"starved": np.zeros(3, bool), "failed": np.zeros(3, bool), "ess": np.ones(3)}
    plain = core_metrics(old, new, batch, **args)
    passed = core_metrics(old, new, batch, **args, log_gating=old.gating_log_probs(batch.contexts))
    assert plain.keys() == passed.keys()
    for key, value in plain.items():
        np.testing.assert_array_equal(passed[key], value)


@pytest.mark.parametrize("n", [1, 50, 1000, EINSUM_CHUNK, EINSUM_CHUNK + 10])
@pytest.mark.parametrize("fortran", [False, True])
def test_weighted_outer_sums_equal_einsum(n, fortran):
    rng = np.random.default_rng(n)
    w = rng.random((n, 8))
    w[rng.random((n, 8)) < 0.2] = 0.0
    a = rng.standard_normal((n, 10))
    if fortran:
        w, a = np.asfortranarray(w), np.asfortranarray(a)
    expected = np.einsum("nk,nf,ng->kfg", w, a, a)
    np.testing.assert_array_equal(weighted_outer_sums(w, a, a), expected)


@pytest.mark.parametrize("order", ["C", "F"])
def test_cholesky_inverse_equals_solve_triangular(order):
    rng = np.random.default_rng(6)
    for d in (1, 2, 9, 15):
        chol = np.array(np.linalg.cholesky(random_spd(rng, d)), order=order)
        expected = solve_triangular(chol, np.eye(d), lower=True)
        np.testing.assert_array_equal(cholesky_inverse(chol), expected)


def test_kept_factor_is_the_problems_own():
    """SubpolicyProblem.factor keeps its last result; a problem built from another's fields with a
    different Q_θθ computes its own."""
    rng = np.random.default_rng(7)
    p = random_policy(rng, K=1, d=3, dx=1)
    model = subpolicy.QuadraticModel(-np.eye(4), np.zeros(4), 0.0)
    pb = subpolicy.SubpolicyProblem.build(p.A[0], p.cholesky[0], model, np.eye(2), 0.5, -5.0)
    first = pb.factor(2.0)
    assert first is not None
    assert pb.factor(2.0) is first
    other = subpolicy.SubpolicyProblem(**{**pb.__dict__, "Qtt": -2.0 * np.eye(3)})
    second = other.factor(2.0)
    assert second is not None and not np.array_equal(second[0], first[0])
    fresh = subpolicy.SubpolicyProblem(**pb.__dict__).factor(2.0)
    assert fresh is not None
    np.testing.assert_array_equal(fresh[0], first[0])


def test_in_place_factorisation_of_a_fortran_gram_matrix_gives_the_same_numbers():
    from scipy.linalg.lapack import dpotrf, dpotrs

    from ladips.learners._regression import ridge_solve
    from ladips.policy.features import weighted_quadratic_gram

    rng = np.random.default_rng(9)
    z, w = rng.standard_normal((500, 16)), rng.random(500)
    gram, rhs = weighted_quadratic_gram(z, w / w.sum(), rng.standard_normal(500))
    assert gram.flags.f_contiguous
    reg = np.array(gram, order="C")  # the plain path: a C copy, factorised in a Fortran copy
    reg[np.arange(1, 153), np.arange(1, 153)] += 1e-6
    expected = dpotrs(dpotrf(reg, lower=1, clean=0)[0], rhs, lower=1)[0]
    np.testing.assert_array_equal(ridge_solve(gram, rhs, 1e-6), expected)
    # a singular system: least squares on the matrix as it was before the failed factorisation
    singular, rhs = weighted_quadratic_gram(np.repeat(z[:, :1], 2, axis=1), w, z[:, 0])
    full = np.tril(singular) + np.tril(singular, -1).T
    np.testing.assert_array_equal(
        ridge_solve(singular, rhs, 0.0), np.linalg.lstsq(full, rhs, rcond=None)[0]
    )


def test_leading_block_of_the_ridge_factor_factorises_the_leading_block():
    from scipy.linalg.lapack import dpotrs

    from ladips.learners._regression import ridge_cholesky, ridge_solve
    from ladips.policy.features import weighted_quadratic_gram

    rng = np.random.default_rng(10)
    z, w = rng.standard_normal((400, 6)), rng.random(400)
    gram, rhs = weighted_quadratic_gram(z, w / w.sum(), rng.standard_normal(400))
    chol = ridge_cholesky(gram, 1e-6)
    assert chol is not None
    lead = slice(0, 7)
    small = ridge_solve(np.array(gram[lead, lead]), rhs[lead], 1e-6)
    np.testing.assert_allclose(dpotrs(chol[lead, lead], rhs[lead], lower=1)[0], small, rtol=1e-12)
    assert ridge_cholesky(-gram, 1e-6) is None  # not positive definite


def test_reward_model_equals_a_straightforward_fit_with_an_indefinite_quadratic():
    """Against the textbook steps: the standardised monomials, weighted ridge by lstsq, the positive
    eigenvalues clipped, the linear part refitted on the residuals sample by sample (the fit takes
    that refit's right-hand side from the Gram matrix's moments and reuses its factor)."""
    rng = np.random.default_rng(11)
    dz, n, ridge = 4, 300, 1e-6
    z = 2.0 * rng.standard_normal((n, dz)) + 1.0
    B = rng.standard_normal((dz, dz))
    r = np.sum((z @ (B + B.T)) * z, axis=1) + z @ rng.standard_normal(dz)  # indefinite
    w = rng.random(n)
    w /= w.sum()
    model = subpolicy.fit_quadratic_model(z, r, w, ridge)
    m, mr = w @ z, w @ r
    s, sr = np.sqrt(w @ (z - m) ** 2), np.sqrt(w @ (r - mr) ** 2)
    zs, rs = (z - m) / s, (r - mr) / sr
    phi = quadratic_features(zs)
    pen = np.sqrt(ridge) * np.eye(phi.shape[1])[1:]
    sw = np.sqrt(w)[:, None]
    beta = np.linalg.lstsq(np.r_[sw * phi, pen], np.r_[sw[:, 0] * rs, np.zeros(len(pen))])[0]
    a, b = np.triu_indices(dz)
    Q = np.zeros((dz, dz))
    Q[a, b] = beta[1 + dz :]
    lam, V = np.linalg.eigh(0.5 * (Q + Q.T))
    Q = (V * np.minimum(lam, 0.0)) @ V.T
    assert lam.max() > 0.1  # the clipping matters
    resid = rs - np.sum((zs @ Q) * zs, axis=1)
    X = np.c_[np.ones(n), zs]
    lin = np.linalg.lstsq(np.r_[sw * X, pen[:dz, : 1 + dz]], np.r_[sw[:, 0] * resid, np.zeros(dz)])[
        0
    ]
    expected = np.sum((zs @ Q) * zs, axis=1) + X @ lin
    np.testing.assert_allclose(model(z), expected, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(model.Q, Q / np.outer(s, s), rtol=1e-9, atol=1e-12)


def test_factor_from_the_spectrum_equals_the_inverse_of_lambda():
    rng = np.random.default_rng(12)
    d = 6
    L = np.linalg.cholesky(random_spd(rng, d))
    Qtt = -random_spd(rng, d) + 0.3 * np.eye(d)  # indefinite: Λ is PD only above η_min
    pb = subpolicy.SubpolicyProblem(
        A=rng.standard_normal((d, 2)),
        chol=L,
        P=np.linalg.inv(L @ L.T),
        logdet_cov=float(np.linalg.slogdet(L @ L.T)[1]),
        Qtt=Qtt,
        G=rng.standard_normal((d, 2)),
        C=np.eye(2),
        xi=1.0,
        beta=-5.0,
    )
    eta_min = pb.eta_min()
    for eta in (1.5 * eta_min, 10.0 * eta_min):
        F, logdet = pb.factor(eta)
        Lam = eta * pb.P - 2.0 * Qtt
        np.testing.assert_allclose(F, np.linalg.inv(Lam), rtol=1e-10, atol=1e-12 * np.abs(F).max())
        np.testing.assert_array_equal(F, F.T)
        assert logdet == pytest.approx(-np.linalg.slogdet(Lam)[1], rel=1e-12)
    assert pb.factor(0.5 * eta_min) is None


def test_weighted_moments_against_numpy_with_floor_and_constant_columns():
    from ladips.learners._regression import weighted_moments

    rng = np.random.default_rng(13)
    x = rng.standard_normal((200, 3)) * [1.0, 5.0, 1e-9]
    x[:, 2] += 2.0  # nearly constant: the floor decides its scale
    w = rng.random(200)
    w /= w.sum()
    mean, scale = weighted_moments(x, w, reference=np.array([1.0, 1.0, 1.0]))
    np.testing.assert_allclose(mean, w @ x, rtol=1e-13)
    expected = np.sqrt(w @ (x - w @ x) ** 2)
    np.testing.assert_allclose(scale[:2], expected[:2], rtol=1e-12)
    assert scale[2] == 1e-6  # the floor: 1e-6 × the reference
    # a constant column: scale 1 without a reference (its weighted mean rounds off 3.0 here), the
    # floor with one (a subset of one value)
    m0, s0 = weighted_moments(np.full(50, 3.0), np.full(50, 0.02))
    assert m0.shape == () and s0 == 1.0
    assert weighted_moments(np.full(50, 3.0), np.full(50, 0.02), reference=2.0)[1] == 2e-6
    with pytest.raises(ValueError, match="reference must be a scalar or one scale per column"):
        weighted_moments(x, w, reference=np.ones(2))
