"""GaussianMixturePolicy: densities against scipy, sampling statistics, information measures, I/O."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from ladips import GaussianMixturePolicy, quadratic_features
from ladips.policy.mixture import gaussian_log_density


def random_policy(rng: np.random.Generator, K: int = 3, d: int = 4, dx: int = 2):
    A = rng.standard_normal((K, d, dx + 1))
    B = rng.standard_normal((K, d, d))
    cov = B @ np.swapaxes(B, 1, 2) + 0.5 * np.eye(d)
    rho = rng.standard_normal((K, quadratic_features(np.zeros((1, dx))).shape[1]))
    return GaussianMixturePolicy(A=A, cov=cov, rho=rho)


def scipy_component_logpdf(policy, contexts, thetas):
    """Independent computation of log N(θ_i | μ_j(x_i), Σ_j) with scipy, sample by sample."""
    n, K = contexts.shape[0], policy.n_components
    out = np.empty((n, K))
    for i in range(n):
        psi = np.append(contexts[i], 1.0)
        for j in range(K):
            out[i, j] = multivariate_normal(policy.A[j] @ psi, policy.cov[j]).logpdf(thetas[i])
    return out


def test_densities_match_scipy(rng):
    policy = random_policy(rng)
    x = rng.standard_normal((7, 2))
    t = rng.standard_normal((7, 4))
    ref = scipy_component_logpdf(policy, x, t)
    np.testing.assert_allclose(policy.component_log_probs(x, t), ref, rtol=1e-10, atol=1e-10)
    logits = quadratic_features(x) @ policy.rho.T
    gating = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    np.testing.assert_allclose(policy.gating_probs(x), gating, rtol=1e-12)
    mix = np.log(np.sum(gating * np.exp(ref), axis=1))
    np.testing.assert_allclose(policy.log_prob(x, t), mix, rtol=1e-10)
    resp = gating * np.exp(ref) / np.sum(gating * np.exp(ref), axis=1, keepdims=True)
    np.testing.assert_allclose(policy.responsibilities(x, t), resp, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(
        gaussian_log_density(t, np.c_[x, np.ones(7)], policy.A[1], policy.cov[1]), ref[:, 1]
    )


@pytest.mark.parametrize("dx", [0, 2])
def test_compiled_densities_over_several_blocks(rng, dx):
    """The compiled pass over blocks of 128 samples: 300 samples (two blocks and a part) against
    scipy; one component alone gives the stacked pass's numbers bit for bit; a NaN stays a NaN."""
    policy = random_policy(rng, K=3, d=5, dx=dx)
    x, t = rng.standard_normal((300, dx)), rng.standard_normal((300, 5))
    stacked = policy.component_log_probs(x, t)
    np.testing.assert_allclose(stacked, scipy_component_logpdf(policy, x, t), rtol=1e-11)
    psi = np.c_[x, np.ones(300)]
    for j in range(3):
        alone = gaussian_log_density(t, psi, policy.A[j], policy.cov[j])
        np.testing.assert_array_equal(alone, stacked[:, j])
    t[130, 2] = np.nan  # (the policy's own methods refuse it; the kernel passes it on)
    with_nan = gaussian_log_density(t, psi, policy.A[0], policy.cov[0])
    assert np.isnan(with_nan[130]) and np.isfinite(np.delete(with_nan, 130)).all()


def test_gating_kl_and_entropy_equal_numpys(rng):
    from ladips.policy.mixture import gating_kl_and_entropy

    p, q = random_policy(rng, K=4, dx=2), random_policy(rng, K=4, dx=2)
    x = rng.standard_normal((300, 2))
    log_p, log_q = p.gating_log_probs(x), q.gating_log_probs(x)
    kl, entropy = gating_kl_and_entropy(log_p, log_q)
    assert kl == pytest.approx(np.mean(np.sum(np.exp(log_p) * (log_p - log_q), axis=1)), rel=1e-13)
    assert entropy == pytest.approx(np.mean(-np.sum(np.exp(log_p) * log_p, axis=1)), rel=1e-13)
    assert kl == p.gating_kl(q, x) and entropy == p.gating_entropy(x)


def test_probabilities_sum_to_one_and_stay_finite_far_away(rng):
    policy = random_policy(rng)
    x = 1e3 * rng.standard_normal((50, 2))
    t = 1e3 * rng.standard_normal((50, 4))
    for probs in (policy.gating_probs(x), policy.responsibilities(x, t)):
        assert np.all(np.isfinite(probs))
        np.testing.assert_allclose(probs.sum(axis=1), 1.0, rtol=1e-12)
    assert np.all(np.isfinite(policy.log_prob(x, t)))


def test_sampling_statistics(rng):
    policy = random_policy(rng, K=2, d=3, dx=1)
    x = np.full((40000, 1), 0.3)
    thetas, comps = policy.sample(x, rng)
    gating = policy.gating_probs(x[:1])[0]
    freq = np.bincount(comps, minlength=2) / len(comps)
    np.testing.assert_allclose(freq, gating, atol=0.01)
    for j in range(2):
        sel = thetas[comps == j]
        np.testing.assert_allclose(sel.mean(axis=0), policy.A[j] @ [0.3, 1.0], atol=0.06)
        np.testing.assert_allclose(np.cov(sel.T), policy.cov[j], atol=0.15, rtol=0.05)


def test_sampling_given_components(rng):
    policy = random_policy(rng)
    comps = np.array([2, 0, 1, 2])
    _, out = policy.sample(np.zeros((4, 2)), rng, components=comps)
    np.testing.assert_array_equal(out, comps)
    with pytest.raises(ValueError, match="components"):
        policy.sample(np.zeros((4, 2)), rng, components=np.array([0, 1, 2, 3]))


def test_entropy_and_kl_against_independent_formulas(rng):
    p = random_policy(rng, K=2, d=3, dx=1)
    q = random_policy(rng, K=2, d=3, dx=1)
    for j in range(2):
        assert p.component_entropy()[j] == pytest.approx(
            multivariate_normal(np.zeros(3), p.cov[j]).entropy(), rel=1e-12
        )
    x = rng.standard_normal((5, 1))
    w = rng.random((5, 2))
    kl = p.component_kl(q, x, w)
    for j in range(2):
        ref = 0.0
        for i in range(5):  # closed form with explicit inverse and determinants, per context
            mp, mq = p.A[j] @ [x[i, 0], 1.0], q.A[j] @ [x[i, 0], 1.0]
            Pq = np.linalg.inv(q.cov[j])
            ref += (
                w[i, j]
                * 0.5
                * (
                    np.trace(Pq @ p.cov[j])
                    + (mq - mp) @ Pq @ (mq - mp)
                    - 3
                    + np.log(np.linalg.det(q.cov[j]) / np.linalg.det(p.cov[j]))
                )
            )
        assert kl[j] == pytest.approx(ref / w[:, j].sum(), rel=1e-10)
    assert np.all(p.component_kl(p, x) == pytest.approx(0.0, abs=1e-12))
    gp, gq = p.gating_probs(x), q.gating_probs(x)
    assert p.gating_kl(q, x) == pytest.approx(np.mean(np.sum(gp * np.log(gp / gq), axis=1)))
    assert p.gating_entropy(x) == pytest.approx(np.mean(-np.sum(gp * np.log(gp), axis=1)))


def test_monte_carlo_kl(rng):
    p = random_policy(rng, K=1, d=2, dx=0)
    q = random_policy(rng, K=1, d=2, dx=0)
    t, _ = p.sample(np.zeros((200000, 0)), rng)
    x = np.zeros((len(t), 0))
    mc = np.mean(p.component_log_probs(x, t)[:, 0] - q.component_log_probs(x, t)[:, 0])
    assert p.component_kl(q, np.zeros((1, 0)))[0] == pytest.approx(mc, rel=0.02)


def test_save_load_round_trip_is_exact(tmp_path, rng):
    policy = random_policy(rng)
    path = tmp_path / "policy.npz"
    policy.save(path)
    loaded = GaussianMixturePolicy.load(path)
    assert loaded.equals(policy)
    assert [p.name for p in tmp_path.iterdir()] == ["policy.npz"]


def test_corrupt_file_names_the_file(tmp_path, rng):
    path = tmp_path / "policy.npz"
    random_policy(rng).save(path)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ValueError, match=r"policy\.npz"):
        GaussianMixturePolicy.load(path)


def test_from_means_and_replace(rng):
    means = rng.standard_normal((3, 2))
    policy = GaussianMixturePolicy.from_means(means, np.eye(2), [0.2, 0.3, 0.5], dim_context=1)
    np.testing.assert_allclose(
        policy.gating_probs(rng.standard_normal((4, 1))), [[0.2, 0.3, 0.5]] * 4
    )
    np.testing.assert_allclose(policy.means(np.ones((1, 1)))[0], means)
    other = policy.replace(cov=2 * np.stack([np.eye(2)] * 3))
    assert np.all(policy.cov == np.eye(2)) and np.all(other.cov == 2 * np.eye(2))


def test_arrays_are_copies_and_read_only(rng):
    A = rng.standard_normal((2, 3, 2))
    cov = np.stack([np.eye(3)] * 2)
    policy = GaussianMixturePolicy(A=A, cov=cov)
    A[0, 0, 0] = 99.0
    assert policy.A[0, 0, 0] != 99.0
    with pytest.raises(ValueError):
        policy.A[0, 0, 0] = 1.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"A": np.zeros((2, 3)), "cov": np.eye(3)}, "A must have shape"),
        ({"A": np.zeros((2, 3, 1)), "cov": np.eye(3)}, "cov must have shape"),
        (
            {"A": np.zeros((1, 2, 1)), "cov": np.array([[[1.0, 2.0], [2.0, 1.0]]])},
            "positive definite",
        ),
        ({"A": np.zeros((1, 2, 1)), "cov": np.array([[[1.0, 0.5], [0.0, 1.0]]])}, "symmetric"),
        ({"A": np.full((1, 2, 1), np.nan), "cov": np.eye(2)[None]}, "A contains NaN"),
        ({"A": np.zeros((1, 2, 2)), "cov": np.eye(2)[None], "rho": np.zeros((1, 2))}, "rho"),
        ({"A": np.zeros((0, 2, 1)), "cov": np.zeros((0, 2, 2))}, "K, dθ ≥ 1"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GaussianMixturePolicy(**kwargs)


def test_bad_calls(rng):
    policy = random_policy(rng)
    with pytest.raises(ValueError, match="contexts must have shape"):
        policy.gating_probs(np.zeros((3, 1)))
    with pytest.raises(ValueError, match="thetas must have shape"):
        policy.log_prob(np.zeros((3, 2)), np.zeros((3, 5)))
    with pytest.raises(ValueError, match="contexts contains NaN"):
        policy.sample(np.array([[0.0, np.nan]]), rng)
    with pytest.raises(ValueError, match=r"numpy\.random\.Generator"):
        policy.sample(np.zeros((1, 2)), 0)
