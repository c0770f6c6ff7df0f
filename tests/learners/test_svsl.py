"""SVSL (docs/algorithms.md §11): the bounds of every step on the returned model, the schedule, the
curriculum interface, argument checks, and learning on the obstacle reacher."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ladips.experiments import TASKS
from ladips.learners import check_core_metrics
from ladips.learners.svsl import SVSL, SVSLParams, check_curriculum_task, sample_sizes
from ladips.policy.local_experts import ComponentStart, LocalExpertsPolicy
from ladips.tasks.obstacle import PlanarObstacle
from ladips.tasks.toy import ContextualQuadratic

from ._helpers import random_spd

TOL = 1e-3


def random_model(rng, K=2, d=3, dc=1):
    return LocalExpertsPolicy(
        A=0.5 * rng.standard_normal((K, d, dc + 1)),
        cov=np.stack([random_spd(rng, d) for _ in range(K)]),
        context_mean=rng.uniform(-1, 1, (K, dc)),
        context_cov=np.stack([random_spd(rng, dc, 0.3) for _ in range(K)]),
    )


def start_for(policy, bounds=1.0):
    d, dc = policy.dim_theta, policy.dim_context
    return ComponentStart(
        expert_A=np.zeros((d, dc + 1)),
        expert_cov=np.eye(d),
        context_mean_loc=np.zeros(dc),
        context_mean_std=np.ones(dc),
        context_cov=0.3 * np.eye(dc),
        context_bounds=None if bounds is None else np.array([[-bounds] * dc, [bounds] * dc]),
    )


def rewards_of(kind, contexts, thetas, scale):
    target = contexts.sum(axis=1, keepdims=True)
    base = {
        "quadratic": lambda: -np.sum((thetas - target) ** 2, axis=1),
        "multimodal": lambda: (
            -np.min([np.sum((thetas - c) ** 2, axis=1) for c in (-1.5, 0.0, 1.5)], axis=0)
        ),
        "box": lambda: -np.sum(thetas**2, axis=1) - 10.0 * (np.abs(contexts) > 1).any(axis=1),
        "constant": lambda: np.zeros(len(thetas)),
    }[kind]()
    return scale * base


def gaussian_kl(m_p, S_p, m_q, S_q):
    """KL(N(m_p, S_p) ‖ N(m_q, S_q)) for rows of means (n, d) and one pair of covariances."""
    d = S_p.shape[0]
    P_q = np.linalg.inv(S_q)
    diff = m_p - m_q
    maha = np.einsum("ni,ij,nj->n", diff, P_q, diff)
    logdets = np.linalg.slogdet(S_q)[1] - np.linalg.slogdet(S_p)[1]
    return 0.5 * (np.trace(P_q @ S_p) + maha - d + logdets)


def entropy(S):
    return 0.5 * (np.linalg.slogdet(S)[1] + S.shape[0] * (np.log(2 * np.pi) + 1))


def check_step(learner, old, metrics):
    """Every bound of docs/algorithms.md §11.3–§11.5, from the returned model and the buffers."""
    new, p = learner.policy, learner.params
    check_core_metrics(metrics, old.n_components)
    floor, keep = p.entropy_floor, p.entropy_keep
    for o in range(old.n_components):
        contexts, _, _ = learner.buffer(o)
        psi = np.concatenate([contexts, np.ones((len(contexts), 1))], axis=1)
        # the expected KL over the buffer with the weights the step learned from (§11.7)
        c = learner.importance(o)
        kls = gaussian_kl(psi @ new.A[o].T, new.cov[o], psi @ old.A[o].T, old.cov[o])
        kl = float(c @ kls / c.sum()) if len(c) else 0.0
        assert metrics["kl"][o] == pytest.approx(kl, rel=1e-6, abs=1e-10)
        if metrics["updated"][o]:
            assert kl <= p.expert_kl * (1 + TOL)
            h_old = entropy(old.cov[o])
            assert entropy(new.cov[o]) >= floor + keep * (h_old - floor) - TOL
        else:
            np.testing.assert_array_equal(new.A[o], old.A[o])
            np.testing.assert_array_equal(new.cov[o], old.cov[o])
        ckl = gaussian_kl(
            new.context_mean[o][None],
            new.context_cov[o],
            old.context_mean[o][None],
            old.context_cov[o],
        )[0]
        assert ckl <= p.context_kl * (1 + TOL) + 1e-12
        if metrics["context_clipped"][o]:  # eigenvalues in [σ_min², σ_max²] (§11.4)
            assert metrics["trained"][o] and not metrics["context_failed"][o]
            lam = np.linalg.eigvalsh(new.context_cov[o])
            low, high = p.context_std_min**2, p.context_std_max**2
            rounding = 1e-12 * lam.max()  # eigvalsh's, of the clipped matrix
            assert lam.min() >= low * (1 - 1e-9) - rounding, (lam, low)
            assert lam.max() <= high * (1 + 1e-9) + rounding, (lam, high)
        if metrics["trained"][o] and not metrics["context_failed"][o]:
            h_old = entropy(old.context_cov[o])
            assert entropy(new.context_cov[o]) >= floor + keep * (h_old - floor) - TOL
        else:
            np.testing.assert_array_equal(new.context_mean[o], old.context_mean[o])
        assert np.all(np.linalg.eigvalsh(new.context_cov[o]) > 0)
        assert np.all(np.linalg.eigvalsh(new.cov[o]) > 0)
    w_new, w_old = new.weights, old.weights
    assert float(w_new @ (new.log_weights - old.log_weights)) <= p.weight_kl * (1 + TOL) + 1e-12
    if metrics["phase"] == "weights" and not metrics["gating_failed"]:
        assert (
            -(w_new @ new.log_weights) >= p.weight_entropy_keep * -(w_old @ old.log_weights) - TOL
        )
    else:
        np.testing.assert_array_equal(new.log_weights, old.log_weights)


def _run(learner, rng, reward=lambda c, t: -np.sum(t**2, axis=1), iterations=None):
    """The metrics of ask/tell iterations until the schedule is done (or ``iterations``)."""
    history = []
    while not learner.done and (iterations is None or len(history) < iterations):
        contexts, thetas = learner.ask(rng)
        history.append(learner.tell(contexts, thetas, reward(contexts, thetas)))
    return history


# ----------------------------------------------------------------------------- the steps


@settings(max_examples=16, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    kind=st.sampled_from(["quadratic", "multimodal", "box", "constant"]),
    log_scale=st.sampled_from([-6, 0, 6]),
    K=st.integers(1, 3),
    dc=st.integers(1, 2),
    bounds=st.sampled_from(
        # (ε_θ, ε_c, ε_o, γ, γ_o, α, β, σ_min): the authors' and tighter / looser ones; the looser
        # ε_c lets the clipping to [σ_min², σ_max²] (σ_max = 0.5) act at both ends
        [
            (0.01, 0.001, 0.01, 0.99, 0.99, 1e-4, 1.0, 5e-5),
            (0.1, 0.05, 0.2, 0.9, 0.5, 0.0, 0.0, 0.3),
            (1e-3, 1e-4, 1e-3, 0.999, 0.999, 0.5, 2.0, 5e-5),
        ]
    ),
    start_candidates=st.sampled_from([0, 20]),
    # in 3 of 5 examples a twin with remove_threshold > 0 above the `removed` lightest weights
    removed=st.sampled_from([None, None, 1, 2, "all"]),
)
def test_every_step_respects_its_bounds(
    seed, kind, log_scale, K, dc, bounds, start_candidates, removed
):
    rng = np.random.default_rng(seed)
    policy = random_model(rng, K=K, d=3, dc=dc)
    eps_theta, eps_c, eps_o, keep, keep_o, alpha, beta, std_min = bounds
    start = start_for(policy, bounds=1.0)
    assert start.n_groups == 1  # a start of several groups needs remove_threshold = 0
    options = dict(
        n_additions=1,
        iterations_per_component=3,
        fine_tune_every=2,
        weight_iterations=2,
        start=start,
        context_std_min=std_min,
        context_std_max=0.5,  # the clipping, and its check, come into play
        expert_kl=eps_theta,
        context_kl=eps_c,
        weight_kl=eps_o,
        entropy_keep=keep,
        weight_entropy_keep=keep_o,
        alpha=alpha,
        beta=beta,
        start_candidates=start_candidates,
    )
    # the last step's removal would renumber the components: the bounds are checked without it
    learner = SVSL(policy, remove_threshold=0.0, **options)
    replay, models = pickle.dumps(rng), []
    while not learner.done:
        contexts, thetas = learner.ask(rng)
        before = learner.policy  # after this iteration's addition, if any
        metrics = learner.tell(
            contexts, thetas, rewards_of(kind, contexts, thetas, 10.0**log_scale)
        )
        check_step(learner, before, metrics)
        models.append(learner.policy)
    if removed is None:
        return
    # the removal, on a twin asked and told the same: a threshold drawn from a range would seldom
    # remove anything (the final weights range from 1e-4 to 0.93), so it is put halfway between
    # the `removed` lightest of the final weights and the others (ties apart), else above them all
    w = learner.policy.weights
    order = np.sort(w)
    gaps = np.flatnonzero(np.diff(order) > 1e-6 * order[1:])
    if removed != "all" and removed <= len(gaps):
        threshold = 0.5 * (order[gaps[removed - 1]] + order[gaps[removed - 1] + 1])
    else:
        threshold = 0.5 * (order[-1] + 1.0)
    pruned = SVSL(policy, remove_threshold=threshold, **options)
    rng = pickle.loads(replay)
    for model in models:
        contexts, thetas = pruned.ask(rng)
        pruned_metrics = pruned.tell(
            contexts, thetas, rewards_of(kind, contexts, thetas, 10.0**log_scale)
        )
        assert pruned.done or pruned.policy.equals(model)  # the same until the end
    # at the end, the components of weight ≤ the threshold are removed (none if that is all of
    # them), the others kept as they are with their weights renormalised
    assert pruned.done
    final = pruned.policy
    kept = np.flatnonzero(w > threshold)
    kept = kept if len(kept) else np.arange(len(w))
    assert pruned_metrics["removed"] == len(w) - len(kept)
    assert pruned_metrics["K"] == final.n_components == len(kept)
    for name in ("A", "cov", "context_mean", "context_cov"):
        np.testing.assert_array_equal(getattr(final, name), getattr(learner.policy, name)[kept])
    np.testing.assert_allclose(final.weights, w[kept] / w[kept].sum(), rtol=1e-12)
    assert final.weights.sum() == pytest.approx(1.0, abs=1e-12)
    assert set(pruned_metrics) == set(metrics)
    others = {key: value for key, value in pruned_metrics.items() if key not in ("removed", "K")}
    np.testing.assert_equal(others, {key: metrics[key] for key in others})


# ----------------------------------------------------------------------------- the schedule


def test_the_schedule_adds_trains_fine_tunes_and_learns_the_weights():
    rng = np.random.default_rng(1)
    policy = random_model(rng, K=1, d=3, dc=1)
    learner = SVSL(
        policy,
        start=start_for(policy),
        n_additions=2,
        iterations_per_component=6,
        fine_tune_every=3,
        weight_iterations=4,
        delete_factor=0.0,
    )
    n_buffer, n_later = sample_sizes(1, 3, learner.params)
    assert (n_buffer, n_later) == (int(1.5 * 15), int(0.6 * int(1.5 * 3)) + int(0.6 * 22))
    assert learner.n_iterations == 6 * 3 + 4
    sizes, Ks, trained = [], [], []
    while not learner.done:
        contexts, thetas, comps = learner.ask(rng, return_components=True)
        metrics = learner.tell(contexts, thetas, -np.sum(thetas**2, axis=1))
        assert {"context_kl", "context_entropy", "K", "phase", "n_rollouts"} <= set(metrics)
        sizes.append(np.bincount(comps, minlength=metrics["K"]).tolist())
        Ks.append(metrics["K"])
        trained.append(metrics["trained"].tolist())
    assert Ks == [1] * 6 + [2] * 6 + [3] * 10
    assert sizes[0] == [n_buffer] and sizes[1] == [n_later]
    assert sizes[6] == [n_later, n_buffer]  # iteration 6: an addition and fine-tuning
    assert sizes[7] == [0, n_later] and trained[7] == [False, True]  # the newest only
    assert sizes[9] == [n_later, n_later]  # fine-tuning
    assert sizes[18] == [n_buffer] * 3 and sizes[19:] == [[0, 0, 0]] * 3  # the weight phase
    with pytest.raises(ValueError, match="complete"):
        learner.ask(rng)


def test_a_bad_newest_component_is_deleted_before_the_next_addition():
    rng = np.random.default_rng(2)
    policy = random_model(rng, K=1, d=2, dc=1)
    learner = SVSL(
        policy,
        start=start_for(policy),
        n_additions=2,
        iterations_per_component=4,
        weight_iterations=0,
    )
    deleted, Ks = [], []
    while not learner.done:
        contexts, thetas, comps = learner.ask(rng, return_components=True)
        rewards = np.where(comps == 0, -1.0, -100.0)  # every new component is 100 times worse
        metrics = learner.tell(contexts, thetas, rewards)
        deleted.append(metrics["deleted"])
        Ks.append(metrics["K"])
    assert deleted[8] == 1 and sum(deleted) == 1  # at the second addition, the first is deleted
    assert Ks == [1] * 4 + [2] * 8


def test_components_of_negligible_weight_are_removed_at_the_end():
    rng = np.random.default_rng(3)
    policy = random_model(rng, K=2, d=2, dc=1)
    learner = SVSL(
        policy,
        n_additions=0,
        iterations_per_component=2,
        weight_iterations=30,
        remove_threshold=0.45,
    )
    trained = None
    while not learner.done:
        if learner.phase == "weights" and trained is None:
            trained = learner.policy
        contexts, thetas, comps = learner.ask(rng, return_components=True)
        metrics = learner.tell(contexts, thetas, np.where(comps == 0, 0.0, -5.0))
    assert metrics["removed"] == 1 and metrics["K"] == 1
    assert learner.policy.n_components == 1
    assert trained is not None and learner.policy.equals(trained.select([0]))


def test_same_seed_gives_the_same_model_and_the_arguments_are_not_modified():
    def once():
        rng = np.random.default_rng(4)
        policy = random_model(rng, K=1, d=3, dc=2)
        learner = SVSL(policy, start=start_for(policy), n_additions=1, iterations_per_component=3)
        while learner.iteration < 8:
            contexts, thetas = learner.ask(rng)
            frozen = (contexts.copy(), thetas.copy())
            rewards = -np.sum(thetas**2, axis=1)
            learner.tell(contexts, thetas, rewards)
            np.testing.assert_array_equal(contexts, frozen[0])
        return learner.policy

    assert once().equals(once())


def test_failed_steps_keep_the_old_distributions_and_are_reported(monkeypatch):
    import ladips.learners.bonus as bonus
    import ladips.learners.svsl as svsl

    monkeypatch.setattr(bonus, "solve_subpolicy", lambda pb, warm, tol: None)
    monkeypatch.setattr(svsl, "categorical_step", lambda *args, **kwargs: None)
    rng = np.random.default_rng(6)
    policy = random_model(rng, K=2, d=3, dc=1)
    learner = SVSL(policy, n_additions=0, iterations_per_component=2, weight_iterations=2)
    history = _run(learner, rng)
    for metrics in history[:2]:
        check_core_metrics(metrics, 2)
        assert metrics["failed"].all() and metrics["context_failed"].all()
        assert not metrics["updated"].any() and not metrics["gating_failed"]
    assert all(m["gating_failed"] for m in history[2:])
    assert learner.policy.equals(policy)


def test_a_pickled_learner_resumes_exactly():
    def step(learner, rng):
        contexts, thetas = learner.ask(rng)
        learner.tell(contexts, thetas, -np.sum((thetas - contexts[:, :1]) ** 2, axis=1))

    rng = np.random.default_rng(5)
    policy = random_model(rng, K=1, d=3, dc=1)
    learner = SVSL(
        policy,
        start=start_for(policy),
        n_additions=2,
        iterations_per_component=4,
        weight_iterations=3,
    )
    for _ in range(6):
        step(learner, rng)
    saved = pickle.dumps((learner, rng))
    while not learner.done:
        step(learner, rng)
    resumed, rng2 = pickle.loads(saved)
    while not resumed.done:
        step(resumed, rng2)
    assert resumed.policy.equals(learner.policy)


# ----------------------------------------------------------------------------- interface


def test_the_learner_needs_a_task_that_declares_its_contexts():
    policy = PlanarObstacle().initial_local_experts(1, np.random.default_rng(0))
    bounds = check_curriculum_task(PlanarObstacle(), policy)
    np.testing.assert_array_equal(bounds, [[4.5, -6.0], [7.0, 6.0]])
    with pytest.raises(ValueError, match="context_bounds"):
        check_curriculum_task(ContextualQuadratic(), policy)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"beta": 1e-5}, "beta must be ≥ alpha"),
        ({"n_additions": 2.5}, "n_additions must be an integer"),
        ({"expert_kl": 0.0}, "expert_kl"),
        ({"entropy_keep": 1.5}, "entropy_keep"),
        ({"n_additions": 1}, "start must be a ComponentStart"),
        ({"nonfinite": "ignore"}, "nonfinite"),
        ({"context_std_min": 4.0}, "context_std_min"),
        ({"lr": 1.0}, "not a hyper-parameter"),
    ],
)
def test_bad_hyper_parameters(kwargs, match):
    policy = random_model(np.random.default_rng(0))
    with pytest.raises(ValueError, match=match):
        SVSL(policy, **({"n_additions": 0} | kwargs))


def test_bad_arguments_name_themselves():
    rng = np.random.default_rng(0)
    policy = random_model(rng)
    with pytest.raises(ValueError, match="policy must be a LocalExpertsPolicy"):
        SVSL(policy.as_mixture())
    with pytest.raises(ValueError, match="params must be a SVSLParams"):
        SVSL(policy, object())
    learner = SVSL(policy, SVSLParams(n_additions=0))
    with pytest.raises(ValueError, match="tell must follow an ask"):
        learner.tell(np.zeros((1, 1)), np.zeros((1, 3)), np.zeros(1))
    with pytest.raises(ValueError, match="rng"):
        learner.ask(0)
    contexts, thetas = learner.ask(rng)
    n = len(contexts)
    with pytest.raises(ValueError, match="contexts and thetas must be those of the last ask"):
        learner.tell(contexts + 1.0, thetas, np.zeros(n))
    with pytest.raises(ValueError, match="thetas must have shape"):
        learner.tell(contexts, thetas[:, :2], np.zeros(n))
    with pytest.raises(ValueError, match="rewards must have shape"):
        learner.tell(contexts, thetas, np.zeros(n + 1))
    bad = np.zeros(n)
    bad[3] = np.nan
    with pytest.raises(ValueError, match="rewards contains NaN"):
        learner.tell(contexts, thetas, bad)


def test_an_added_component_starts_where_the_model_covers_the_box_worst():
    rng = np.random.default_rng(2)
    policy = random_model(rng, K=1, d=3, dc=2)
    start = start_for(policy, bounds=2.0)
    learner = SVSL(
        policy, n_additions=1, iterations_per_component=2, start=start, start_candidates=50
    )
    for _ in range(2):
        contexts, thetas = learner.ask(rng)
        learner.tell(contexts, thetas, -np.sum(thetas**2, axis=1))
    before, state = learner.policy, pickle.dumps(rng.bit_generator.state)
    learner.ask(rng)  # the addition
    rng2 = np.random.default_rng(0)
    rng2.bit_generator.state = pickle.loads(state)
    expect = start.draw_uncovered(before, 50, rng2)
    np.testing.assert_array_equal(learner.policy.context_mean[-1], expect.context_mean[0])
    with pytest.raises(ValueError, match="start_candidates > 0 needs a start with context_bounds"):
        SVSL(policy, n_additions=1, start=start_for(policy, bounds=None), start_candidates=5)
    SVSL(policy, n_additions=1, start=start_for(policy, bounds=None), start_candidates=0)
    with pytest.raises(ValueError, match="start_candidates must be an integer"):
        SVSL(policy, n_additions=1, start=start, start_candidates=2.5)


def grouped_start(d=3, dc=1, G=2):
    """A start with G experts whose offsets are g (component j starts at θ = j mod G)."""
    expert_A = np.zeros((G, d, dc + 1))
    expert_A[:, :, -1] = np.arange(G)[:, None]
    return ComponentStart(
        expert_A=expert_A,
        expert_cov=np.broadcast_to(np.eye(d), (G, d, d)),
        context_mean_loc=np.zeros(dc),
        context_mean_std=np.ones(dc),
        context_cov=0.3 * np.eye(dc),
        context_bounds=np.array([[-1.0] * dc, [1.0] * dc]),
    )


@pytest.mark.parametrize("start_candidates", [0, 20])
def test_with_one_expert_per_group_a_component_keeps_the_group_of_its_index(start_candidates):
    """Odd components are made bad, so that every odd newest one is deleted; the next one takes
    its index and its group, and the groups stay j mod 2 (table tennis's strokes)."""
    rng = np.random.default_rng(3)
    start = grouped_start()
    learner = SVSL(
        start.draw(1, rng),
        start=start,
        n_additions=5,
        iterations_per_component=2,
        weight_iterations=1,
        remove_threshold=0.0,
        start_candidates=start_candidates,
    )
    deleted = 0
    while not learner.done:
        contexts, thetas, comps = learner.ask(rng, return_components=True)
        if learner.iteration % 2 == 0:  # the first iteration of a phase: the newest starts at g
            newest = learner.policy.n_components - 1
            np.testing.assert_array_equal(learner.policy.A[newest][:, -1] % 2 > 0, newest % 2 > 0)
        rewards = -np.sum(thetas**2, axis=1) - 1e3 * (comps % 2)
        old = learner.policy
        metrics = learner.tell(contexts, thetas, rewards)
        check_step(learner, old, metrics)
        deleted += metrics["deleted"]
        K = learner.policy.n_components
        np.testing.assert_array_equal(learner.policy.groups, np.arange(K) % 2)
    assert deleted >= 2


def test_a_start_of_several_groups_keeps_every_component():
    rng = np.random.default_rng(0)
    start = grouped_start()
    with pytest.raises(ValueError, match="remove_threshold must be 0 with a start of 2 groups"):
        SVSL(start.draw(1, rng), start=start, n_additions=1)
    with pytest.raises(ValueError, match=r"policy\.groups must be the components' indices mod 2"):
        SVSL(random_model(rng, K=2), start=start, n_additions=1, remove_threshold=0.0)
    with pytest.raises(ValueError, match=r"start\.expert_A must have experts of shape"):
        SVSL(random_model(rng, K=1, d=2), start=start, n_additions=1, remove_threshold=0.0)


def test_non_finite_rewards_can_be_dropped():
    rng = np.random.default_rng(0)
    learner = SVSL(random_model(rng, K=1), n_additions=0, nonfinite="drop")
    contexts, thetas = learner.ask(rng)
    rewards = -np.sum(thetas**2, axis=1)
    rewards[:5] = np.inf
    metrics = learner.tell(contexts, thetas, rewards)
    assert metrics["dropped"] == 5 and learner.buffer(0)[2].shape == (len(rewards) - 5,)
    assert metrics["updated"].all()


def test_a_failed_expert_step_takes_back_its_components_context_step(monkeypatch):
    """A component is updated as a whole (docs/algorithms.md §8.3): when only its expert step
    fails, it keeps its old context distribution too and is reported failed; the other component
    is updated; the gating metrics are those of the returned model."""
    import ladips.learners.svsl as svsl

    real = svsl.more_step

    def expert_of_component_0_fails(mean_map, *args, **kwargs):
        if mean_map.shape[1] > 1 and np.array_equal(mean_map, state["A0"]):
            return None  # the expert step (ψ = (c, 1)) of component 0
        return real(mean_map, *args, **kwargs)

    rng = np.random.default_rng(7)
    policy = random_model(rng, K=2, d=3, dc=1)
    state = {"A0": policy.A[0]}
    monkeypatch.setattr(svsl, "more_step", expert_of_component_0_fails)
    learner = SVSL(policy, n_additions=0, iterations_per_component=3, weight_iterations=0)
    (metrics,) = _run(learner, rng, iterations=1)
    new = learner.policy
    check_core_metrics(metrics, 2)
    assert metrics["failed"].tolist() == [True, False]
    assert metrics["updated"].tolist() == [False, True]
    assert not metrics["context_failed"].any()
    np.testing.assert_array_equal(new.context_mean[0], policy.context_mean[0])
    np.testing.assert_array_equal(new.context_cov[0], policy.context_cov[0])
    np.testing.assert_array_equal(new.A[0], policy.A[0])
    assert not np.array_equal(new.context_mean[1], policy.context_mean[1])
    assert metrics["context_kl"][0] == 0.0 and metrics["context_kl"][1] > 0
    c = np.concatenate([learner.buffer(o)[0] for o in range(2)])
    log_p, log_q = new.gating_log_probs(c), policy.gating_log_probs(c)
    kl = np.mean(np.sum(np.exp(log_p) * (log_p - log_q), axis=1))
    assert metrics["gating_kl"] == pytest.approx(kl, rel=1e-9, abs=1e-15)


def test_a_failed_context_step_skips_the_expert_step(monkeypatch):
    import ladips.learners.svsl as svsl

    real, calls = svsl.more_step, []

    def context_steps_fail(mean_map, *args, **kwargs):
        calls.append(mean_map.shape[1])
        return None if mean_map.shape[1] == 1 else real(mean_map, *args, **kwargs)

    monkeypatch.setattr(svsl, "more_step", context_steps_fail)
    rng = np.random.default_rng(8)
    policy = random_model(rng, K=2, d=3, dc=1)
    learner = SVSL(policy, n_additions=0, iterations_per_component=2, weight_iterations=0)
    (metrics,) = _run(learner, rng, iterations=1)
    assert calls == [1, 1]  # two context steps, no expert step
    assert metrics["failed"].all() and metrics["context_failed"].all()
    assert learner.policy.equals(policy)


def test_starved_components_keep_their_parameters_and_warn_once():
    """With min_ess above the buffer's ESS every trained component is starved: nothing moves, and
    after STARVATION_PATIENCE iterations a StarvationWarning is raised once."""
    from ladips.learners import StarvationWarning

    rng = np.random.default_rng(9)
    policy = random_model(rng, K=2, d=3, dc=1)
    learner = SVSL(
        policy, n_additions=0, iterations_per_component=8, weight_iterations=0, min_ess=1e6
    )
    with pytest.warns(StarvationWarning, match="SVSL: every component") as caught:
        history = _run(learner, rng)
    assert len([w for w in caught if issubclass(w.category, StarvationWarning)]) == 1
    for metrics in history:
        check_core_metrics(metrics, 2)
        assert metrics["starved"].all() and not metrics["failed"].any()
        assert not metrics["updated"].any()
    assert learner.policy.equals(policy)


@pytest.mark.parametrize("scale", [1e-300, 1e-120, 1e120])
def test_rewards_too_large_or_too_small_to_standardise_are_refused(scale):
    rng = np.random.default_rng(10)
    learner = SVSL(random_model(rng, K=1), n_additions=0)
    contexts, thetas = learner.ask(rng)
    with pytest.raises(ValueError, match="rewards must have magnitudes"):
        learner.tell(contexts, thetas, -scale * (1 + np.sum(thetas**2, axis=1)))


def test_the_weight_step_learns_from_rewards_of_magnitude_1e20():
    """The weight step's dual is solved on standardised targets (docs/algorithms.md §11.5): with
    rewards and α, β scaled by 1e20 it moves π(o) as at unit scale."""
    runs = []
    for scale in (1.0, 1e20):
        rng = np.random.default_rng(11)
        learner = SVSL(
            random_model(rng, K=3),
            n_additions=0,
            iterations_per_component=2,
            weight_iterations=3,
            alpha=1e-4 * scale,
            beta=0.5 * scale,
        )
        history = _run(
            learner, rng, reward=lambda c, t, s=scale: -s * np.sum((t - c[:, :1]) ** 2, 1)
        )
        assert not any(m["gating_failed"] for m in history[2:])
        runs.append(learner.policy.log_weights)
    assert np.abs(runs[0] - np.log(1 / 3)).max() > 1e-3  # the weights moved
    np.testing.assert_allclose(runs[1], runs[0], rtol=1e-5, atol=1e-8)


def test_reused_samples_carry_balance_heuristic_weights_and_uniform_ones_without():
    """After a few steps the buffer holds samples of two versions of the component: their
    weights are not all one (and their ESS is the reported ess); balance_reuse = 0 keeps ones."""
    weights = {}
    for reuse in (1, 0):
        rng = np.random.default_rng(12)
        learner = SVSL(
            random_model(rng, K=1, d=3, dc=1),
            n_additions=0,
            iterations_per_component=4,
            weight_iterations=0,
            balance_reuse=reuse,
            expert_kl=0.1,
            context_kl=0.05,
        )
        history = _run(
            learner, rng, reward=lambda c, t: -np.sum((t - c) ** 2, axis=1), iterations=3
        )
        c = learner.importance(0)
        weights[reuse] = c
        assert c.shape == (learner.buffer(0)[2].shape[0],) and c.mean() == pytest.approx(1.0)
        ess = c.sum() ** 2 / (c @ c)
        assert history[-1]["ess"][0] == pytest.approx(ess)
    assert np.std(weights[1]) > 0.01 and history[-1]["ess"][0] == len(weights[0])
    np.testing.assert_array_equal(weights[0], np.ones_like(weights[0]))


# ----------------------------------------------------------------------------- learning


def learn_obstacle(additions, iterations, seed=0):
    """SVSL with the settings the task ``obstacle`` is registered with (β = 0.2; what
    ``ladips run obstacle --algo svsl`` and benchmarks/svsl_obstacle.py run) but for the schedule."""
    schedule = ("n_additions", "iterations_per_component")
    registered = {k: v for k, v in TASKS["obstacle"].params["svsl"].items() if k not in schedule}
    task = PlanarObstacle()
    rng = np.random.default_rng(seed)
    learner = SVSL(
        task.initial_local_experts(1, rng),
        start=task.component_start,
        n_additions=additions,
        iterations_per_component=iterations,
        **registered,
    )
    rollouts = 0
    while not learner.done:
        contexts, thetas = learner.ask(rng)
        metrics = learner.tell(contexts, thetas, task.evaluate(contexts, thetas))
        rollouts += metrics["n_rollouts"]
        assert not metrics["failed"].any()
    return task.test_performance(learner.policy, np.random.default_rng(99)), rollouts


def test_svsl_learns_the_obstacle_reacher_short():
    """One addition, 100 iterations each (17,744 rollouts): the start's mean test reward is −237,
    after this run −3.04 (seed 0)."""
    perf, rollouts = learn_obstacle(additions=1, iterations=100)
    assert rollouts < 20_000
    assert perf["reward"] > -10.0


@pytest.mark.slow
def test_svsl_learns_the_obstacle_reacher():
    """Issue 17's bar (success ≥ 25 %, mean test reward ≥ −1.1 at ≤ 800k rollouts) on one seed,
    with 27 additions of 250 iterations each (the authors' run script: 20 of 350 within this
    budget) and the registered settings. Seed 0 reaches 769,748 rollouts and, on these test
    targets, −0.893 and 60.6 % (on the benchmark's −0.871 and 61.3 %; the median over 5 seeds is
    −0.871 and 62.8 %: benchmarks/svsl_obstacle.py, benchmarks/README.md)."""
    perf, rollouts = learn_obstacle(additions=27, iterations=250)
    assert rollouts <= 800_000
    assert perf["success"] >= 0.25 and perf["reward"] >= -1.1
