"""What curriculum learners share (learners/curriculum.py): the FIFO sample buffer and its
balance-heuristic weights."""

from __future__ import annotations

import numpy as np
from scipy.stats import multivariate_normal

from ladips.learners.curriculum import ComponentVersion, SampleBuffer


def test_the_buffer_keeps_the_newest_samples_in_order():
    buffer = SampleBuffer.empty(2, 3)
    assert buffer.n == 0 and buffer.contexts.shape == (0, 2) and buffer.thetas.shape == (0, 3)
    for start in (0, 4, 8):
        rows = np.arange(start, start + 4, dtype=float)
        buffer.push(np.stack([rows, rows], 1), np.stack([rows] * 3, 1), -rows, capacity=6)
    assert buffer.n == 6
    np.testing.assert_array_equal(buffer.rewards, -np.arange(6.0, 12.0))
    np.testing.assert_array_equal(buffer.contexts[:, 0], np.arange(6.0, 12.0))
    np.testing.assert_array_equal(buffer.thetas[:, 2], np.arange(6.0, 12.0))


def _versions(rng, n_versions, dc=2, d=3):
    """Random one-component models (the versions of one component) and their ComponentVersions."""
    from ladips.policy.local_experts import LocalExpertsPolicy

    from ._helpers import random_spd

    models = [
        LocalExpertsPolicy(
            A=0.5 * rng.standard_normal((1, d, dc + 1)),
            cov=random_spd(rng, d)[None],
            context_mean=rng.uniform(-1, 1, (1, dc)),
            context_cov=random_spd(rng, dc, 0.3)[None],
        )
        for _ in range(n_versions)
    ]
    return models, [ComponentVersion.of(m, 0) for m in models]


def _joint_log_density(model, c, t):
    """log π(c|o) + log π(θ|c, o) by scipy, row by row."""
    out = []
    for ci, ti in zip(c, t, strict=True):
        mean = model.A[0] @ np.append(ci, 1.0)
        out.append(
            multivariate_normal(model.context_mean[0], model.context_cov[0]).logpdf(ci)
            + multivariate_normal(mean, model.cov[0]).logpdf(ti)
        )
    return np.array(out)


def test_the_balance_heuristic_weights_of_a_buffer_match_a_direct_computation():
    """c_i = π_now(z_i) / Σ_t (n_t/n) π_t(z_i) over the versions that drew the kept rows
    (docs/algorithms.md §11.7), against scipy densities; a version whose rows have all left the
    buffer leaves the mixture."""
    rng = np.random.default_rng(4)
    models, versions = _versions(rng, 3)
    buffer = SampleBuffer.empty(2, 3)
    drawn = []  # (model index, c, t) per pushed batch
    for k, size in enumerate((7, 5, 6)):
        c, _ = models[k].sample_contexts(size, rng, components=np.zeros(size, np.intp))
        t, _ = models[k].sample(c, rng, components=np.zeros(size, np.intp))
        buffer.push(c, t, -np.sum(t**2, axis=1), 15, versions[k])
        drawn.append((k, c, t))
    # 15 kept: the last 4 of version 0, all 5 of version 1, all 6 of version 2
    c = np.concatenate([x[1] for x in drawn])[-15:]
    t = np.concatenate([x[2] for x in drawn])[-15:]
    counts = np.array([4, 5, 6])
    dens = np.stack([_joint_log_density(m, c, t) for m in models], axis=1)
    mix = np.log(np.exp(dens) @ (counts / 15))
    expected = np.exp(dens[:, 2] - mix)
    np.testing.assert_allclose(buffer.importance(), expected / expected.mean(), rtol=1e-9)
    assert len(buffer.versions) == 3
    # four more rows from model 2 push out version 0's last four rows: it leaves the mixture
    c2, _ = models[2].sample_contexts(4, rng, components=np.zeros(4, np.intp))
    t2, _ = models[2].sample(c2, rng, components=np.zeros(4, np.intp))
    buffer.push(c2, t2, np.zeros(4), 15, ComponentVersion.of(models[2], 0))
    assert len(buffer.versions) == 3
    np.testing.assert_array_equal(np.bincount(buffer.source), [5, 6, 4])
    c, t = np.concatenate([c[4:], c2]), np.concatenate([t[4:], t2])
    dens = np.stack([_joint_log_density(m, c, t) for m in models[1:]], axis=1)
    expected = np.exp(dens[:, 1]) / (np.exp(dens) @ np.array([5 / 15, 10 / 15]))
    np.testing.assert_allclose(buffer.importance(), expected / expected.mean(), rtol=1e-9)


def test_a_buffer_of_one_version_or_without_versions_has_unit_weights():
    rng = np.random.default_rng(5)
    models, versions = _versions(rng, 1)
    c, _ = models[0].sample_contexts(9, rng, components=np.zeros(9, np.intp))
    t, _ = models[0].sample(c, rng, components=np.zeros(9, np.intp))
    tracked, plain = SampleBuffer.empty(2, 3), SampleBuffer.empty(2, 3)
    tracked.push(c, t, np.zeros(9), 20, versions[0])
    plain.push(c, t, np.zeros(9), 20)
    np.testing.assert_allclose(tracked.importance(), np.ones(9), rtol=1e-12)
    np.testing.assert_array_equal(plain.importance(), np.ones(9))
    tracked.clear()
    assert tracked.n == 0 and tracked.versions == [] and tracked.importance().shape == (0,)
