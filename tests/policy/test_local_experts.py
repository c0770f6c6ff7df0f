"""LocalExpertsPolicy (docs/algorithms.md §11.1): densities against scipy, the Bayes gating, sampling,
the softmax form, information measures, immutability, I/O and argument checks."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from scipy.special import logsumexp as scipy_logsumexp
from scipy.stats import multivariate_normal

from ladips import GaussianMixturePolicy
from ladips._io import npz_bytes
from ladips.policy.local_experts import ComponentStart, LocalExpertsPolicy


def random_local(
    rng: np.random.Generator, K: int = 3, d: int = 4, dc: int = 2, groups=None
) -> LocalExpertsPolicy:
    A = rng.standard_normal((K, d, dc + 1))
    B = rng.standard_normal((K, d, d))
    C = rng.standard_normal((K, dc, dc))
    w = rng.uniform(0.2, 1.0, K)
    return LocalExpertsPolicy(
        A=A,
        cov=B @ np.swapaxes(B, 1, 2) + 0.5 * np.eye(d),
        context_mean=2.0 * rng.standard_normal((K, dc)),
        context_cov=C @ np.swapaxes(C, 1, 2) + 0.3 * np.eye(dc),
        log_weights=np.log(w / w.sum()),
        groups=groups,
    )


def scipy_context_logpdf(policy: LocalExpertsPolicy, contexts: np.ndarray) -> np.ndarray:
    """log N(c_i | m_o, S_o), sample by sample with scipy, shape (n, K)."""
    return np.stack(
        [
            multivariate_normal(policy.context_mean[o], policy.context_cov[o]).logpdf(contexts)
            for o in range(policy.n_components)
        ],
        axis=1,
    ).reshape(contexts.shape[0], -1)


def scipy_expert_logpdf(policy: LocalExpertsPolicy, contexts, thetas) -> np.ndarray:
    out = np.empty((contexts.shape[0], policy.n_components))
    for i, (c, t) in enumerate(zip(contexts, thetas, strict=True)):
        psi = np.append(c, 1.0)
        for o in range(policy.n_components):
            out[i, o] = multivariate_normal(policy.A[o] @ psi, policy.cov[o]).logpdf(t)
    return out


def bayes_gating(policy: LocalExpertsPolicy, contexts: np.ndarray) -> np.ndarray:
    """π(o|c) = π(o) π(c|o) / Σ_o' π(o') π(c|o'), with scipy's densities."""
    joint = np.log(policy.weights) + scipy_context_logpdf(policy, contexts)
    return np.exp(joint - scipy_logsumexp(joint, axis=1, keepdims=True))


# ---------------------------------------------------------------------- densities and gating


def test_densities_match_scipy(rng: np.random.Generator) -> None:
    policy = random_local(rng)
    c = rng.standard_normal((9, 2))
    t = rng.standard_normal((9, 4))
    ctx = scipy_context_logpdf(policy, c)
    np.testing.assert_allclose(policy.context_log_probs(c), ctx, rtol=1e-11)
    np.testing.assert_allclose(
        policy.context_log_prob(c),
        scipy_logsumexp(np.log(policy.weights) + ctx, axis=1),
        rtol=1e-11,
    )
    expert = scipy_expert_logpdf(policy, c, t)
    np.testing.assert_allclose(policy.component_log_probs(c, t), expert, rtol=1e-10)
    gating = bayes_gating(policy, c)
    np.testing.assert_allclose(
        policy.log_prob(c, t), scipy_logsumexp(np.log(gating) + expert, axis=1), rtol=1e-10
    )
    joint = np.log(gating) + expert
    np.testing.assert_allclose(
        policy.responsibilities(c, t),
        np.exp(joint - scipy_logsumexp(joint, axis=1, keepdims=True)),
        rtol=1e-9,
    )


def test_gating_is_bayes(rng: np.random.Generator) -> None:
    policy = random_local(rng, K=5, dc=3)
    c = 1.5 * rng.standard_normal((50, 3))
    np.testing.assert_allclose(policy.gating_probs(c), bayes_gating(policy, c), rtol=1e-9)
    np.testing.assert_allclose(
        policy.gating_log_probs(c), np.log(bayes_gating(policy, c)), rtol=1e-9, atol=1e-9
    )


def test_probabilities_sum_to_one_and_stay_finite_far_away(rng: np.random.Generator) -> None:
    policy = random_local(rng, K=4)
    assert policy.weights.sum() == pytest.approx(1.0, abs=1e-12)
    c = np.vstack([rng.standard_normal((20, 2)), [[1e3, -1e3], [-5e2, 0.0]]])
    t = rng.standard_normal((22, 4))
    gating = policy.gating_probs(c)
    resp = policy.responsibilities(c, t)
    assert np.all(np.isfinite(gating)) and np.all(np.isfinite(resp))
    np.testing.assert_allclose(gating.sum(axis=1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(resp.sum(axis=1), 1.0, rtol=1e-12)
    assert np.all(np.isfinite(policy.log_prob(c, t)))


def test_as_mixture_is_the_same_conditional_policy(rng: np.random.Generator) -> None:
    policy = random_local(rng, K=4, dc=3)
    mixture = policy.as_mixture()
    assert isinstance(mixture, GaussianMixturePolicy)
    c = rng.standard_normal((30, 3))
    t = rng.standard_normal((30, 4))
    np.testing.assert_allclose(mixture.gating_probs(c), policy.gating_probs(c), rtol=1e-9)
    np.testing.assert_allclose(mixture.log_prob(c, t), policy.log_prob(c, t), rtol=1e-10)
    np.testing.assert_array_equal(mixture.A, policy.A)
    np.testing.assert_array_equal(mixture.cov, policy.cov)
    # the same random stream draws the same components and parameters
    a = policy.sample(c, np.random.default_rng(4))
    b = mixture.sample(c, np.random.default_rng(4))
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_allclose(a[0], b[0], rtol=1e-13)


# ---------------------------------------------------------------------- sampling


def test_sample_contexts_follows_the_model(rng: np.random.Generator) -> None:
    policy = random_local(rng, K=3)
    contexts, components = policy.sample_contexts(60_000, np.random.default_rng(1))
    assert contexts.shape == (60_000, 2) and components.dtype == np.intp
    np.testing.assert_allclose(
        np.bincount(components, minlength=3) / 60_000, policy.weights, atol=0.01
    )
    for o in range(3):
        mine = contexts[components == o]
        np.testing.assert_allclose(mine.mean(axis=0), policy.context_mean[o], atol=0.05)
        np.testing.assert_allclose(np.cov(mine.T), policy.context_cov[o], atol=0.08)
    given = np.full(1000, 2)
    contexts, components = policy.sample_contexts(1000, np.random.default_rng(2), given)
    np.testing.assert_array_equal(components, given)
    assert policy.sample_contexts(0, rng)[0].shape == (0, 2)


def test_sample_draws_the_gating_then_the_expert(rng: np.random.Generator) -> None:
    policy = random_local(rng, K=3)
    c = np.repeat(policy.context_mean[:1] * 0.5, 60_000, axis=0)
    thetas, components = policy.sample(c, np.random.default_rng(3))
    np.testing.assert_allclose(
        np.bincount(components, minlength=3) / 60_000, policy.gating_probs(c[:1])[0], atol=0.01
    )
    o = int(np.argmax(np.bincount(components)))
    mine = thetas[components == o]
    np.testing.assert_allclose(mine.mean(axis=0), policy.means(c[:1])[0, o], atol=0.05)
    np.testing.assert_allclose(np.cov(mine.T), policy.cov[o], atol=0.15)
    forced = np.full(5, 1)
    _, drawn = policy.sample(c[:5], rng, components=forced)
    np.testing.assert_array_equal(drawn, forced)


def test_sampling_is_reproducible_and_leaves_numpy_global_state(rng: np.random.Generator) -> None:
    policy = random_local(rng)
    state = np.random.get_state()[1].copy()
    c, _ = policy.sample_contexts(10, np.random.default_rng(7))
    a = policy.sample(c, np.random.default_rng(8))
    b = policy.sample(c, np.random.default_rng(8))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(np.random.get_state()[1], state)


# ---------------------------------------------------------------------- information measures


def test_entropies_and_kls(rng: np.random.Generator) -> None:
    p, q = random_local(rng), random_local(rng)
    np.testing.assert_allclose(
        p.context_entropy(),
        [
            multivariate_normal(m, S).entropy()
            for m, S in zip(p.context_mean, p.context_cov, strict=True)
        ],
    )
    np.testing.assert_allclose(
        p.component_entropy(), [multivariate_normal(np.zeros(4), S).entropy() for S in p.cov]
    )
    assert p.weight_entropy() == pytest.approx(-np.sum(p.weights * np.log(p.weights)))
    assert p.weight_kl(q) == pytest.approx(np.sum(p.weights * np.log(p.weights / q.weights)))
    for o in range(3):
        m0, S0, m1, S1 = p.context_mean[o], p.context_cov[o], q.context_mean[o], q.context_cov[o]
        P1 = np.linalg.inv(S1)
        kl = 0.5 * (
            np.trace(P1 @ S0)
            + (m1 - m0) @ P1 @ (m1 - m0)
            - 2
            + np.log(np.linalg.det(S1) / np.linalg.det(S0))
        )
        assert p.context_kl(q)[o] == pytest.approx(kl, rel=1e-10)
    c = rng.standard_normal((5, 2))
    np.testing.assert_allclose(p.component_kl(q, c), p.as_mixture().component_kl(q.as_mixture(), c))
    np.testing.assert_allclose(p.context_kl(p), 0.0, atol=1e-12)


def test_groups_restrict_the_responsibilities(rng: np.random.Generator) -> None:
    policy = random_local(rng, K=4, groups=np.array([0, 0, 1, 1]))
    assert policy.n_groups == 2
    c = rng.standard_normal((6, 2))
    t = rng.standard_normal((6, 4))
    with pytest.raises(ValueError, match="components is required"):
        policy.log_prob(c, t)
    drew = np.array([0, 1, 2, 3, 0, 2])
    resp = policy.responsibilities(c, t, drew)
    same = policy.groups[drew][:, None] == policy.groups[None, :]
    np.testing.assert_array_equal(resp[~same], 0.0)
    np.testing.assert_allclose(resp.sum(axis=1), 1.0)


# ---------------------------------------------------------------------- immutability and editing


def test_arrays_are_copies_and_read_only(rng: np.random.Generator) -> None:
    mean = rng.standard_normal((2, 2))
    log_w = np.log([0.25, 0.75])
    policy = LocalExpertsPolicy(
        A=np.zeros((2, 3, 3)),
        cov=np.stack([np.eye(3)] * 2),
        context_mean=mean,
        context_cov=np.stack([np.eye(2)] * 2),
        log_weights=log_w,
    )
    before = policy.context_mean.copy()
    mean[:] = 99.0
    log_w[:] = 0.0
    np.testing.assert_array_equal(policy.context_mean, before)
    np.testing.assert_allclose(policy.weights, [0.25, 0.75])
    for name in (
        "A",
        "cov",
        "cholesky",
        "context_mean",
        "context_cov",
        "context_cholesky",
        "log_weights",
        "groups",
    ):
        with pytest.raises(ValueError, match="read-only"):
            getattr(policy, name)[...] = 0
    clone = pickle.loads(pickle.dumps(policy))
    assert clone.equals(policy)
    with pytest.raises(ValueError, match="read-only"):
        clone.context_mean[0, 0] = 1.0


def test_replace_select_append(rng: np.random.Generator) -> None:
    policy = random_local(rng, K=3)
    moved = policy.replace(context_mean=np.zeros((3, 2)))
    np.testing.assert_array_equal(moved.context_mean, 0.0)
    np.testing.assert_array_equal(moved.A, policy.A)
    assert not np.array_equal(policy.context_mean, 0.0)
    two = policy.select([2, 0])
    np.testing.assert_array_equal(two.context_cov, policy.context_cov[[2, 0]])
    w = policy.weights[[2, 0]]
    np.testing.assert_allclose(two.weights, w / w.sum())
    assert policy.select(np.array([True, False, True])).n_components == 2
    five = policy.append(two)
    assert five.n_components == 5
    np.testing.assert_allclose(five.weights, 0.2)
    np.testing.assert_array_equal(five.A[3:], two.A)
    with pytest.raises(ValueError, match="at least one"):
        policy.select([])
    with pytest.raises(ValueError, match="components must be in"):
        policy.select([3])
    with pytest.raises(ValueError, match="other must be a LocalExpertsPolicy"):
        policy.append(random_local(rng, d=2))


# ---------------------------------------------------------------------- persistence


def test_save_load_round_trip_is_exact(tmp_path, rng: np.random.Generator) -> None:
    policy = random_local(rng, K=4, groups=np.array([0, 1, 0, 1]))
    path = tmp_path / "local.npz"
    policy.save(path)
    loaded = LocalExpertsPolicy.load(path)
    assert loaded.equals(policy) and loaded.to_bytes() == policy.to_bytes()
    for key, value in policy.to_arrays().items():
        np.testing.assert_array_equal(loaded.to_arrays()[key], value)
    again = LocalExpertsPolicy.from_arrays(policy.to_arrays("p_"), "p_")
    assert again.equals(policy)
    assert not policy.equals(policy.replace(log_weights=np.log(np.full(4, 0.25))))
    assert not policy.equals(policy.as_mixture())


def test_foreign_and_corrupt_files_are_refused(tmp_path, rng: np.random.Generator) -> None:
    mixture_file = tmp_path / "mixture.npz"
    random_local(rng).as_mixture().save(mixture_file)
    with pytest.raises(ValueError, match="is not a saved LocalExpertsPolicy"):
        LocalExpertsPolicy.load(mixture_file)
    broken = tmp_path / "broken.npz"
    for data in (b"not a zip file", random_local(rng).to_bytes()[:300]):
        broken.write_bytes(data)
        with pytest.raises(ValueError, match=r"broken\.npz is not a readable saved policy"):
            LocalExpertsPolicy.load(broken)
    arrays = random_local(rng).to_arrays()
    del arrays["context_cov"]
    with pytest.raises(ValueError, match="context_cov"):
        LocalExpertsPolicy.from_bytes(
            npz_bytes({**arrays, "format": np.array("ladips.LocalExpertsPolicy/1")})
        )


# ---------------------------------------------------------------------- starts


def test_component_start_draws_the_documented_start() -> None:
    start = ComponentStart(
        expert_A=np.zeros((3, 3)),
        expert_cov=np.diag([5.0, 1.0, 1.0]),
        context_mean_loc=np.array([1.0, -1.0]),
        context_mean_std=np.array([0.5, 2.0]),
        context_cov=np.eye(2),
    )
    policy = start.draw(4, np.random.default_rng(0))
    np.testing.assert_array_equal(
        policy.context_mean, np.random.default_rng(0).normal([1.0, -1.0], [0.5, 2.0], size=(4, 2))
    )
    np.testing.assert_array_equal(policy.cov[3], np.diag([5.0, 1.0, 1.0]))
    np.testing.assert_allclose(policy.weights, 0.25)
    with pytest.raises(ValueError, match="read-only"):
        start.expert_cov[0, 0] = 1.0
    with pytest.raises(ValueError, match="K must be"):
        start.draw(0, np.random.default_rng(0))


def test_a_start_where_the_model_covers_the_box_worst() -> None:
    start = ComponentStart(
        expert_A=np.zeros((3, 3)),
        expert_cov=np.eye(3),
        context_mean_loc=np.zeros(2),
        context_mean_std=np.ones(2),
        context_cov=0.1 * np.eye(2),
        context_bounds=np.array([[0.0, 0.0], [4.0, 1.0]]),
    )
    model = start.at(np.array([[0.5, 0.5], [1.5, 0.5]]))  # covers the left of the box
    added = start.draw_uncovered(model, 200, np.random.default_rng(0))
    candidates = np.random.default_rng(0).uniform([0.0, 0.0], [4.0, 1.0], size=(200, 2))
    best = candidates[np.argmin(model.context_log_prob(candidates))]
    np.testing.assert_array_equal(added.context_mean, [best])
    assert added.context_mean[0, 0] > 3.5  # the far right
    np.testing.assert_array_equal(added.context_cov[0], 0.1 * np.eye(2))
    np.testing.assert_array_equal(added.A[0], np.zeros((3, 3)))
    one = start.draw_uncovered(model, 1, np.random.default_rng(1))
    np.testing.assert_array_equal(
        one.context_mean, np.random.default_rng(1).uniform([0.0, 0.0], [4.0, 1.0], size=(1, 2))
    )
    with pytest.raises(ValueError, match="n_candidates"):
        start.draw_uncovered(model, 0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="dθ"):
        start.draw_uncovered(_other(), 5, np.random.default_rng(0))
    without = ComponentStart(**{**_start_args(), "context_bounds": None})
    with pytest.raises(ValueError, match="context_bounds"):
        without.draw_uncovered(model, 5, np.random.default_rng(0))


def test_a_start_with_one_expert_per_group_follows_the_index() -> None:
    offsets = np.array([[0.0, 1.0], [0.0, -1.0]])  # (G, dθ = 2) of the experts' last column
    expert_A = np.stack([np.column_stack([np.zeros((2, 2)), o]) for o in offsets])
    expert_cov = np.stack([np.eye(2), 4.0 * np.eye(2)])
    start = ComponentStart(
        expert_A=expert_A,
        expert_cov=expert_cov,
        context_mean_loc=np.zeros(2),
        context_mean_std=np.ones(2),
        context_cov=np.eye(2),
        context_bounds=np.array([[-1.0, -1.0], [1.0, 1.0]]),
    )
    assert start.n_groups == 2 and start.expert_shape == (2, 3)
    model = start.draw(3, np.random.default_rng(0))
    np.testing.assert_array_equal(model.groups, [0, 1, 0])
    np.testing.assert_array_equal(model.A, expert_A[[0, 1, 0]])
    np.testing.assert_array_equal(model.cov, expert_cov[[0, 1, 0]])
    added = start.draw_uncovered(model, 10, np.random.default_rng(1))  # index 3: group 1
    np.testing.assert_array_equal(added.groups, [1])
    np.testing.assert_array_equal(added.A[0], expert_A[1])
    grown = model.append(added)
    np.testing.assert_array_equal(grown.groups, [0, 1, 0, 1])
    np.testing.assert_array_equal(start.draw(2, np.random.default_rng(0), first=5).groups, [1, 0])
    single = ComponentStart(**_start_args())
    assert single.n_groups == 1 and single.draw(2, np.random.default_rng(0)).n_groups == 1
    with pytest.raises(ValueError, match="expert_cov must have shape"):
        ComponentStart(**{**_start_args(), "expert_A": expert_A, "expert_cov": np.eye(2)})


def _start_args() -> dict:
    return {
        "expert_A": np.zeros((3, 3)),
        "expert_cov": np.eye(3),
        "context_mean_loc": np.zeros(2),
        "context_mean_std": np.ones(2),
        "context_cov": np.eye(2),
    }


def _other() -> LocalExpertsPolicy:
    return ComponentStart(
        **{**_start_args(), "expert_A": np.zeros((2, 3)), "expert_cov": np.eye(2)}
    ).draw(1, np.random.default_rng(0))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"context_bounds": np.array([[1.0, 0.0], [0.0, 1.0]])}, "context_bounds must be"),
        ({"context_bounds": np.zeros((2, 3))}, "context_bounds must have shape"),
        ({"expert_A": np.zeros((3, 1))}, "expert_A must have shape"),
        ({"expert_A": np.zeros((1, 1, 3, 3))}, "expert_A must have shape"),
        ({"expert_cov": np.eye(2)}, "expert_cov must have shape"),
        ({"expert_cov": -np.eye(3)}, "expert_cov is not a covariance"),
        ({"context_mean_std": np.array([-1.0, 1.0])}, "context_mean_std must be ≥ 0"),
        ({"context_cov": np.zeros((2, 2))}, "context_cov is not a stack of covariances"),
        ({"context_mean_loc": np.array([np.nan, 0.0])}, "context_mean_loc contains NaN"),
    ],
)
def test_bad_component_starts(kwargs: dict, match: str) -> None:
    args = {
        "expert_A": np.zeros((3, 3)),
        "expert_cov": np.eye(3),
        "context_mean_loc": np.zeros(2),
        "context_mean_std": np.ones(2),
        "context_cov": np.eye(2),
    }
    with pytest.raises(ValueError, match=match):
        ComponentStart(**{**args, **kwargs})


# ---------------------------------------------------------------------- argument checks


def _args(**change):
    args = {
        "A": np.zeros((2, 3, 3)),
        "cov": np.stack([np.eye(3)] * 2),
        "context_mean": np.zeros((2, 2)),
        "context_cov": np.stack([np.eye(2)] * 2),
    }
    return {**args, **change}


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"A": np.zeros((2, 3, 1))}, "dc ≥ 1"),
        ({"A": np.zeros((2, 3))}, "A must have shape"),
        ({"cov": np.stack([np.eye(3), -np.eye(3)])}, r"cov\[1\] is not positive definite"),
        ({"context_mean": np.zeros((3, 2))}, "context_mean must have shape"),
        ({"context_mean": np.array([[0.0, np.inf], [0.0, 0.0]])}, "context_mean contains NaN"),
        ({"context_cov": np.zeros((2, 3, 3))}, "context_cov must have shape"),
        ({"context_cov": np.stack([np.eye(2), np.zeros((2, 2))])}, "context_cov is not a stack"),
        ({"log_weights": np.zeros(2)}, "log_weights must be log-probabilities"),
        ({"log_weights": np.array([np.nan, 0.0])}, "log_weights contains NaN"),
        ({"groups": np.array([0, 1, 2])}, "groups must have shape"),
    ],
)
def test_bad_arguments(change: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        LocalExpertsPolicy(**_args(**change))


def test_bad_calls(rng: np.random.Generator) -> None:
    policy = random_local(rng)
    with pytest.raises(ValueError, match="contexts must have shape"):
        policy.gating_probs(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="contexts must have shape"):
        policy.context_log_probs(np.zeros(3))
    with pytest.raises(ValueError, match="thetas and contexts must have the same length"):
        policy.log_prob(np.zeros((3, 2)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match="components must have shape"):
        policy.sample(np.zeros((3, 2)), rng, components=np.zeros(2, dtype=int))
    with pytest.raises(ValueError, match="n must be an integer"):
        policy.sample_contexts(-2, rng)
    with pytest.raises(ValueError, match="rng must be"):
        policy.sample_contexts(2, None)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rng must be"):
        policy.sample(np.zeros((2, 2)), 3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="other must be a LocalExpertsPolicy of the same shape"):
        policy.context_kl(random_local(rng, K=2))


def test_policy_from_arrays_reads_either_class(rng: np.random.Generator) -> None:
    from ladips.policy import as_mixture, policy_from_arrays

    local = ComponentStart(**_start_args()).draw(3, rng)
    mixture = local.as_mixture()
    back = policy_from_arrays(local.to_arrays("policy_"), "policy_")
    assert isinstance(back, LocalExpertsPolicy)
    np.testing.assert_array_equal(back.context_mean, local.context_mean)
    again = policy_from_arrays(mixture.to_arrays("p_"), "p_")
    assert type(again) is type(mixture)
    np.testing.assert_array_equal(again.rho, mixture.rho)
    assert as_mixture(mixture) is mixture
    np.testing.assert_array_equal(as_mixture(local).rho, mixture.rho)
