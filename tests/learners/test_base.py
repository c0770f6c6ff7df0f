"""The learner base: sample reuse, non-finite rewards, the optimize loop, no global random state."""

from __future__ import annotations

import numpy as np
import pytest

import ladips
from ladips import ContextualMORE, LaDiPS
from ladips.tasks import ContextualQuadratic, FourOptima

from .test_ladips import random_policy


def test_sample_reuse_weights_and_buffer():
    rng = np.random.default_rng(0)
    task = ContextualQuadratic(dim_theta=3)
    learner = ContextualMORE(task.initial_policy(1, rng), xi=0.5, h=1.0, max_samples=120)
    q0 = learner.policy
    x1 = task.sample_contexts(50, rng)
    t1 = learner.ask(x1, rng)
    m1 = learner.tell(x1, t1, task.evaluate(x1, t1))
    assert m1["n_samples"] == 50 and m1["reuse_ess"] == pytest.approx(50)
    q1 = learner.policy
    x2 = task.sample_contexts(50, rng)
    t2 = learner.ask(x2, rng)
    m2 = learner.tell(x2, t2, task.evaluate(x2, t2))
    assert m2["n_samples"] == 100
    c = np.r_[np.exp(q1.log_prob(x1, t1) - q0.log_prob(x1, t1)), np.ones(50)]
    c /= c.mean()
    assert m2["reuse_ess"] == pytest.approx(c.sum() ** 2 / np.sum(c**2), rel=1e-10)
    for _ in range(3):
        x = task.sample_contexts(50, rng)
        t = learner.ask(x, rng)
        m = learner.tell(x, t, task.evaluate(x, t))
    assert m["n_samples"] == 120 and learner._kept[0].shape[0] == 120
    assert 1 <= m["reuse_ess"] <= 120


def test_nonfinite_rewards_can_be_dropped():
    rng = np.random.default_rng(0)
    learner = LaDiPS(random_policy(rng), nonfinite="drop")
    x = rng.uniform(-1, 1, (100, 1))
    t = learner.ask(x, rng)
    r = -np.sum(t**2, axis=1)
    r[[3, 7]] = np.nan
    metrics = learner.tell(x, t, r)
    assert metrics["dropped"] == 2 and metrics["n_samples"] == 98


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
