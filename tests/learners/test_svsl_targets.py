"""SVSL's targets against independent computations (docs/algorithms.md §11.2–§11.5).

Every expected value here is computed from scratch in float64 with loops over samples and
components: the densities are scipy.stats.multivariate_normal's, the posteriors Bayes' rule on
them, the Nadaraya–Watson baseline an explicit double sum. Nothing of ladips is used for an
expected value except the model's parameters.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

import ladips.learners.svsl as svsl
from ladips.learners.svsl import SVSL
from ladips.learners.svsl_weights import weight_phase_data, weight_rewards
from ladips.policy.local_experts import LocalExpertsPolicy
from ladips.tasks.toy import ContextualQuadratic

from ._helpers import random_spd

ALPHA, BETA = 0.3, 0.7  # β ≠ α ≠ 0: every term of the targets has its own weight

# float64 against float64 (scipy's eigendecomposition-based log densities against ladips's
# Cholesky-based ones, on values of order 1–100): agreement to ~1e-12, checked with a margin.
RTOL, ATOL = 1e-9, 1e-9


def random_model(rng, K, d, dc):
    """A random LocalExpertsPolicy with non-uniform weights π(o)."""
    return LocalExpertsPolicy(
        A=0.5 * rng.standard_normal((K, d, dc + 1)),
        cov=np.stack([random_spd(rng, d) for _ in range(K)]),
        context_mean=rng.uniform(-1, 1, (K, dc)),
        context_cov=np.stack([random_spd(rng, dc, 0.3) for _ in range(K)]),
        log_weights=np.log(rng.dirichlet(np.full(K, 3.0))),
    )


def draw(policy, sizes, rng):
    """Samples (contexts, thetas, owner) drawn from each component's π(c|o), π(θ|c, o)."""
    owner = np.repeat(np.arange(len(sizes)), sizes)
    contexts, _ = policy.sample_contexts(owner.shape[0], rng, components=owner)
    thetas, _ = policy.sample(contexts, rng, components=owner)
    return contexts, thetas, owner


# ----------------------------------------------------------------------------- independent maths


def log_densities(A, cov, context_mean, context_cov, contexts, thetas):
    """log π(c_i|o) and log π(θ_i|c_i, o), (n, K) each, with scipy, one sample at a time."""
    n, K = contexts.shape[0], A.shape[0]
    log_context, log_expert = np.empty((n, K)), np.empty((n, K))
    for i in range(n):
        psi = np.append(contexts[i], 1.0)
        for o in range(K):
            log_context[i, o] = multivariate_normal(context_mean[o], context_cov[o]).logpdf(
                contexts[i]
            )
            log_expert[i, o] = multivariate_normal(A[o] @ psi, cov[o]).logpdf(thetas[i])
    return log_context, log_expert


def posteriors(log_weights, log_context, log_expert):
    """Bayes: log π(o|c_i) ∝ π(o) π(c_i|o) and log π(o|c_i, θ_i) ∝ π(o) π(c_i|o) π(θ_i|c_i, o)."""
    n, K = log_context.shape
    log_gate, log_resp = np.empty((n, K)), np.empty((n, K))
    for i in range(n):
        joint_c = log_weights + log_context[i]
        joint_ct = log_weights + log_context[i] + log_expert[i]
        log_gate[i] = joint_c - logsumexp(joint_c)
        log_resp[i] = joint_ct - logsumexp(joint_ct)
    return log_gate, log_resp


def entropies(covs):
    """H(N(·, S)) of each covariance, with scipy."""
    return np.array([multivariate_normal(np.zeros(S.shape[0]), S).entropy() for S in covs])


def nadaraya_watson(contexts, rewards, w):
    """V(c_i) = Σ_j k(c_i, c_j) w_j R_j / Σ_j k(c_i, c_j) w_j, k = exp(−‖c − c′‖²/0.5)."""
    n = contexts.shape[0]
    V = np.empty(n)
    for i in range(n):
        num = den = 0.0
        for j in range(n):
            k = np.exp(-np.sum((contexts[i] - contexts[j]) ** 2) / 0.5)
            num += k * w[j] * rewards[j]
            den += k * w[j]
        V[i] = num / den
    return V


# ----------------------------------------------------------------------------- the weight step


def test_weight_rewards_match_an_independent_computation():
    """r_o of weight_phase_data/weight_rewards against scipy densities, Bayes posteriors and an
    explicit float64 double sum for the Nadaraya–Watson baseline (§11.5, svsl_weights), under
    log weights moved away from the phase start's so that the baseline's w_j are not all 1."""
    rng = np.random.default_rng(11)
    K, d, dc = 3, 3, 2
    policy = random_model(rng, K, d, dc)  # the model at the phase's start
    contexts, thetas, owner = draw(policy, [7, 12, 9], rng)
    rewards = -np.sum(thetas**2, axis=1) + rng.normal(0.0, 2.0, owner.shape[0])
    data = weight_phase_data(policy, contexts, thetas, rewards, owner)
    log_weights = np.log(rng.dirichlet(np.full(K, 2.0)))  # π(o) after some steps
    assert np.max(np.abs(log_weights - policy.log_weights)) > 0.1
    r = weight_rewards(log_weights, data, alpha=ALPHA, beta=BETA)

    log_context, log_expert = log_densities(
        policy.A, policy.cov, policy.context_mean, policy.context_cov, contexts, thetas
    )
    log_gate0, _ = posteriors(policy.log_weights, log_context, log_expert)
    log_gate, log_resp = posteriors(log_weights, log_context, log_expert)
    h_expert, h_context = entropies(policy.cov), entropies(policy.context_cov)
    n = owner.shape[0]
    w = np.array([np.exp(log_gate[j, owner[j]] - log_gate0[j, owner[j]]) for j in range(n)])
    assert np.ptp(w) > 0.1  # the importance weights matter
    V = nadaraya_watson(contexts, rewards, w)
    expected = np.zeros(K)
    for o in range(K):
        rows = [i for i in range(n) if owner[i] == o]
        expected[o] = (
            np.mean(
                [
                    rewards[i]
                    + ALPHA * log_resp[i, o]
                    + ALPHA * h_expert[o]
                    + (BETA - ALPHA) * log_gate[i, o]
                    - V[i]
                    for i in rows
                ]
            )
            + BETA * h_context[o]
        )
    # The code holds the kernel and the two weighted sums Σ k w R, Σ k w in float32: each factor is
    # rounded to float32 (relative error ≤ 2⁻²⁴) and each sum of n products is accumulated in
    # float32, whose worst-case error is ≤ n·2⁻²⁴ Σ|terms| (Higham's γ_n). So the numerator is off
    # by at most (n + 2)·2⁻²⁴ Σ k w |R| and the denominator by (n + 2)·2⁻²⁴ Σ k w, which puts V(c_i)
    # within 2 (n + 2)·2⁻²⁴ max|R| of its float64 value, and r_o, a mean of targets minus V, too.
    # Everything else is float64 (RTOL, ATOL). n = 28: the bound is ~4e-5 for max|R| ~ 10, while
    # dropping any one term moves r_o by far more (e.g. the w_j, ~1e-2; the α terms, ~1).
    atol = 2 * (n + 2) * 2.0**-24 * np.max(np.abs(rewards)) + ATOL
    np.testing.assert_allclose(r, expected, rtol=RTOL, atol=atol)


# ----------------------------------------------------------------------------- the auxiliaries


@pytest.mark.parametrize("replace_contexts", [False, True])
def test_auxiliaries_are_the_bayes_posteriors(replace_contexts):
    """SVSL._auxiliaries against Bayes' rule on scipy densities: log π̃(o|c_i, θ_i) and
    log π̃(o|c_i) on each trained component's buffer rows, and the gating on all trained rows;
    with ``contexts``, the context distributions of the ``changed`` components (and only those)
    replaced by the given ones (§11.2, svsl's auxiliaries)."""
    rng = np.random.default_rng(12)
    K, d, dc = 4, 3, 2
    policy = random_model(rng, K, d, dc)
    trained = np.array([True, False, True, True])
    sizes = [6, 0, 9, 5]  # the buffers of the trained components, in order
    contexts, thetas, owner = draw(policy, sizes, rng)
    ends = np.cumsum([sizes[o] for o in np.flatnonzero(trained)])
    rows = np.split(np.arange(contexts.shape[0]), ends[:-1])
    densities = (  # what SVSL._densities hands on: the model's own densities of the buffers
        contexts,
        policy.context_log_probs(contexts),
        policy.component_log_probs(contexts, thetas),
        rows,
    )
    means, covs = policy.context_mean.copy(), policy.context_cov.copy()
    if replace_contexts:
        changed = np.array([True, False, False, True])  # component 2 trained but not changed
        # every entry differs from the policy's: those not changed must be ignored
        means = means + rng.normal(0.0, 0.3, means.shape)
        covs = np.stack([random_spd(rng, dc, 0.3) for _ in range(K)])
        out, gating = SVSL._auxiliaries(
            policy.log_weights, trained, densities, (means, covs, changed)
        )
        used_means = np.where(changed[:, None], means, policy.context_mean)
        used_covs = np.where(changed[:, None, None], covs, policy.context_cov)
    else:
        out, gating = SVSL._auxiliaries(policy.log_weights, trained, densities)
        used_means, used_covs = policy.context_mean, policy.context_cov

    log_context, log_expert = log_densities(
        policy.A, policy.cov, used_means, used_covs, contexts, thetas
    )
    log_gate, log_resp = posteriors(policy.log_weights, log_context, log_expert)
    assert sorted(out) == [0, 2, 3]
    for o, r in zip(np.flatnonzero(trained), rows, strict=True):
        assert np.all(owner[r] == o)
        np.testing.assert_allclose(out[o][0], log_resp[r, o], rtol=RTOL, atol=ATOL)
        np.testing.assert_allclose(out[o][1], log_gate[r, o], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(gating, log_gate, rtol=RTOL, atol=ATOL)


# ----------------------------------------------------------------------------- the MORE steps


def record_more_step(monkeypatch, fail=()):
    """Replace svsl.more_step by a wrapper that records every call's arguments (bound to the
    original's signature, whatever it is) and result; the calls numbered in ``fail`` (from 0)
    return None, a failed step."""
    original = svsl.more_step
    signature = inspect.signature(original)
    calls = []

    def recording(*args, **kwargs):
        result = original(*args, **kwargs)
        if len(calls) in fail:
            result = None
        arguments = signature.bind(*args, **kwargs).arguments
        calls.append(({k: np.array(v, copy=True) for k, v in arguments.items()}, result))
        return result

    monkeypatch.setattr(svsl, "more_step", recording)
    return calls


def owner_of(z, buffers):
    """The component whose buffer is exactly z."""
    found = [o for o, b in enumerate(buffers) if b.shape == z.shape and np.array_equal(b, z)]
    assert len(found) == 1
    return found[0]


@pytest.mark.parametrize(
    ("warmup", "fail"),
    # fail=(0,): the first context step fails, so only the other component's context changes
    [(0, ()), (2, ()), (2, (0,))],
)
def test_more_steps_get_the_targets_of_the_bound(monkeypatch, warmup, fail):
    """The targets the context and expert steps of one SVSL iteration hand to more_step, against
    scipy densities and Bayes posteriors: the context step's R_i + α log π̃(o|c_i, θ_i) +
    α H(π(θ|c, o)) + (β − α) log π̃(o|c_i) from the old model (§11.4), the expert step's
    R_i + α log π̃(o|c_i, θ_i) from the old experts and weights with the context distributions of
    the components whose context step succeeded replaced by the new ones (§11.3)."""
    rng = np.random.default_rng(13 + warmup)
    K, d, dc = 2, 3, 1
    task = ContextualQuadratic(dim_theta=d, dim_context=dc)
    policy = random_model(rng, K, d, dc)
    learner = SVSL(
        policy,
        n_additions=0,
        iterations_per_component=10,
        fine_tune_every=1,  # every component is trained on every iteration
        weight_iterations=0,
        alpha=ALPHA,
        beta=BETA,
    )
    for _ in range(warmup):  # then the buffers mix samples of several versions of the model
        contexts, thetas = learner.ask(rng)
        learner.tell(contexts, thetas, task.evaluate(contexts, thetas))
    calls = record_more_step(monkeypatch, fail)
    contexts, thetas = learner.ask(rng)
    old = learner.policy
    metrics = learner.tell(contexts, thetas, task.evaluate(contexts, thetas))
    new = learner.policy
    assert metrics["trained"].all()

    buffers = [learner.buffer(o) for o in range(K)]
    # the context step is the call with ψ = (1), one column; the context steps come first
    is_context = [arguments["psi"].shape[1] == 1 for arguments, _ in calls]
    n_context = sum(is_context)
    assert n_context == K and all(is_context[:n_context])
    context_calls, expert_calls = calls[:n_context], calls[n_context:]
    assert all(a["psi"].shape[1] == dc + 1 for a, _ in expert_calls)
    # no clipping here (σ_max = 3 is far above these contexts' spread), so a successful context
    # step's new distribution is exactly the (m′, S′) more_step returned
    assert not metrics["context_clipped"].any()
    changed = np.zeros(K, bool)
    means, covs = old.context_mean.copy(), old.context_cov.copy()

    # the context step: the auxiliaries of the old model
    h_expert = entropies(old.cov)
    for arguments, result in context_calls:
        o = owner_of(arguments["z"], [b[0] for b in buffers])
        c, t, R = buffers[o]
        log_context, log_expert = log_densities(
            old.A, old.cov, old.context_mean, old.context_cov, c, t
        )
        log_gate, log_resp = posteriors(old.log_weights, log_context, log_expert)
        expected = [
            R[i] + ALPHA * log_resp[i, o] + ALPHA * h_expert[o] + (BETA - ALPHA) * log_gate[i, o]
            for i in range(len(R))
        ]
        np.testing.assert_allclose(arguments["targets"], expected, rtol=RTOL, atol=ATOL)
        changed[o] = result is not None
        if result is not None:
            (m_new, S_new), _ = result
            means[o], covs[o] = m_new[:, 0], S_new
    assert changed.any(), "no context step succeeded: the expert step's check would not bite"
    assert changed.all() == (not fail)
    np.testing.assert_array_equal(changed, ~metrics["context_failed"])
    # where both steps succeeded, the new model holds the context step's result
    both = changed & metrics["updated"]
    assert both.any()
    np.testing.assert_allclose(new.context_mean[both], means[both], rtol=1e-12)
    np.testing.assert_allclose(new.context_cov[both], covs[both], rtol=1e-12)

    # the expert step: the old experts and weights, the new context distributions where changed
    experts = [
        owner_of(arguments["z"], [np.concatenate([b[1], b[0]], axis=1) for b in buffers])
        for arguments, _ in expert_calls
    ]
    assert len(set(experts)) == len(experts) and set(np.flatnonzero(changed)) <= set(experts)
    for (arguments, _), o in zip(expert_calls, experts, strict=True):
        c, t, R = buffers[o]
        log_context, log_expert = log_densities(old.A, old.cov, means, covs, c, t)
        _, log_resp = posteriors(old.log_weights, log_context, log_expert)
        expected = [R[i] + ALPHA * log_resp[i, o] for i in range(len(R))]
        np.testing.assert_allclose(arguments["targets"], expected, rtol=RTOL, atol=ATOL)
        # the new context distributions matter: the old ones give other targets
        log_context, _ = log_densities(old.A, old.cov, old.context_mean, old.context_cov, c, t)
        _, stale = posteriors(old.log_weights, log_context, log_expert)
        assert np.max(np.abs(ALPHA * (stale[:, o] - log_resp[:, o]))) > 1e3 * ATOL
