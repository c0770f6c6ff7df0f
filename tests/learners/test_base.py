"""The learner base: sample reuse, non-finite rewards, the optimize loop, no global random state."""

from __future__ import annotations

import numpy as np
import pytest

import ladips
from ladips import ContextualMORE, LaDiPS
from ladips.tasks import ContextualQuadratic, FourOptima

from ._helpers import random_policy


def balance_heuristic(policies, counts, x, t):
    """Independent computation: c_i = π_now(θ_i|x_i) / Σ_t (n_t/n) π_t(θ_i|x_i), mean one."""
    dens = np.stack([np.exp(p.log_prob(x, t)) for p in policies], axis=1)
    mix = dens @ (np.asarray(counts) / np.sum(counts))
    c = dens[:, -1] / mix
    return c / c.mean()


def test_reuse_weights_are_the_balance_heuristic_over_the_buffer():
    rng = np.random.default_rng(0)
    task = ContextualQuadratic(dim_theta=3)
    learner = ContextualMORE(task.initial_policy(1, rng), xi=0.5, h=1.0, max_samples=120)
    policies, xs, ts = [], [], []
    for _ in range(5):
        policies.append(learner.policy)
        x = task.sample_contexts(50, rng)
        t = learner.ask(x, rng)
        xs.append(x)
        ts.append(t)
        m = learner.tell(x, t, task.evaluate(x, t))
        # the batch: the newest 120 samples; the last 70 of the kept ones and the 50 new
        X, T = np.concatenate(xs)[-120:], np.concatenate(ts)[-120:]
        drawn = np.repeat(np.arange(len(policies)), 50)[-120:]
        counts = np.bincount(drawn, minlength=len(policies))
        users = [p for p, c in zip(policies, counts, strict=True) if c > 0]
        c = balance_heuristic(users, counts[counts > 0], X, T)
        assert m["n_samples"] == X.shape[0]
        assert m["reuse_ess"] == pytest.approx(c.sum() ** 2 / np.sum(c**2), rel=1e-12)
    assert learner._buffer.size == 120 and len(learner._buffer.policies) == 3


def test_reuse_batch_weights_match_the_balance_heuristic_to_1e_12():
    rng = np.random.default_rng(3)
    task = FourOptima()
    learner = LaDiPS(task.initial_policy(4, rng), alpha=0.5, max_samples=200)
    policies, xs, ts = [], [], []
    seen = {}

    def spy(batch):
        seen["c"] = batch.importance
        return type(learner).update(learner, batch)

    for _ in range(4):
        policies.append(learner.policy)
        x = task.sample_contexts(60, rng)
        t = learner.ask(x, rng)
        xs.append(x)
        ts.append(t)
        object.__setattr__(learner, "update", spy)
        learner.tell(x, t, task.evaluate(x, t))
    X, T = np.concatenate(xs)[-200:], np.concatenate(ts)[-200:]
    counts = np.bincount(np.repeat(np.arange(4), 60)[-200:], minlength=4)
    expected = balance_heuristic(policies, counts, X, T)
    np.testing.assert_allclose(seen["c"], expected, rtol=1e-12, atol=0)


def test_nonfinite_rewards_can_be_dropped():
    rng = np.random.default_rng(0)
    learner = LaDiPS(random_policy(rng), nonfinite="drop")
    x = rng.uniform(-1, 1, (100, 1))
    t = learner.ask(x, rng)
    r = -np.sum(t**2, axis=1)
    r[[3, 7, 9]] = np.nan, np.inf, -np.inf  # infinities are dropped too, not "out of range"
    metrics = learner.tell(x, t, r)
    assert metrics["dropped"] == 3 and metrics["n_samples"] == 97


def test_optimize_callback_can_stop():
    rng = np.random.default_rng(0)
    task = ContextualQuadratic()
    learner = ContextualMORE(task.initial_policy(1, rng))
    history = ladips.optimize(learner, task, 50, 50, rng, callback=lambda it, lr, m: it == 2)
    assert len(history) == 3 and "mean_reward" in history[0]
    assert learner.n_updates == 3


def test_global_random_functions_are_never_called(monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("numpy's global random state was used")

    for name in (
        "random",
        "rand",
        "randn",
        "normal",
        "uniform",
        "standard_normal",
        "choice",
        "randint",
        "permutation",
        "shuffle",
        "seed",
        "multivariate_normal",
        "get_state",
    ):
        monkeypatch.setattr(np.random, name, forbidden)
    rng = np.random.default_rng(0)
    task = FourOptima()
    learner = LaDiPS(task.initial_policy(3, rng), alpha=0.5, max_samples=150)
    ladips.optimize(learner, task, 3, 100, rng)
    assert learner.n_updates == 3


@pytest.mark.parametrize(
    ("cls", "K"),
    [(LaDiPS, 3), (ContextualMORE, 1), (ladips.HiREPS, 3), (ladips.CREPS, 1)],
)
@pytest.mark.parametrize("max_samples", [0, 150])
def test_every_learner_reports_the_core_metrics_with_their_shapes(cls, K, max_samples):
    from ladips.learners.base import CORE_METRICS, check_core_metrics

    rng = np.random.default_rng(0)
    task = FourOptima()
    learner = cls(task.initial_policy(K, rng), max_samples=max_samples)
    for m in ladips.optimize(learner, task, 3, 60, rng):
        check_core_metrics(m, K)
        assert set(CORE_METRICS) <= set(m)
        for key in ("updated", "starved", "failed"):
            assert m[key].dtype == bool
        # per component, at most one of updated / starved / failed
        assert np.all(m["updated"].astype(int) + m["starved"] + m["failed"] <= 1)
        assert m["n_samples"] <= max(60, max_samples)


def test_svsl_reports_the_core_metrics_over_the_k_of_each_iteration():
    """SVSL (a learner that chooses its contexts) passes the same check: its per-component metrics
    are over the components of the iteration, whose number grows with each addition."""
    from ladips.learners import SVSL
    from ladips.learners.base import CORE_METRICS, check_core_metrics
    from ladips.tasks import PlanarObstacle

    rng = np.random.default_rng(0)
    task = PlanarObstacle()
    learner = SVSL(
        task.initial_local_experts(1, rng),
        start=task.component_start,
        n_additions=2,
        iterations_per_component=4,
        weight_iterations=2,
    )
    seen = set()
    while not learner.done:
        contexts, thetas = learner.ask(rng)
        K = learner.policy.n_components
        m = learner.tell(contexts, thetas, task.evaluate(contexts, thetas))
        check_core_metrics(m, K)
        assert set(CORE_METRICS) <= set(m)
        for key in ("updated", "starved", "failed"):
            assert m[key].dtype == bool
        assert np.all(m["updated"].astype(int) + m["starved"] + m["failed"] <= 1)
        seen.add(K)
    assert seen == {1, 2, 3}


def test_check_core_metrics_names_the_missing_or_misshaped_key():
    from ladips.learners.base import check_core_metrics

    rng = np.random.default_rng(0)
    learner = LaDiPS(FourOptima().initial_policy(2, rng))
    m = ladips.optimize(learner, FourOptima(), 1, 40, rng)[0]
    with pytest.raises(ValueError, match=r"lack the core keys \['kl'\]"):
        check_core_metrics({k: v for k, v in m.items() if k != "kl"}, 2)
    with pytest.raises(ValueError, match=r"metrics\['ess'\] must have shape \(2,\)"):
        check_core_metrics({**m, "ess": np.zeros(3)}, 2)
