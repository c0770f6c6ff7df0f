r"""SVSL's weight phase: the targets r_o of the step on π(o) (docs/algorithms.md §11.5).

With experts and contexts frozen, the phase's data (every component's fresh buffer, its model
densities and the Nadaraya–Watson kernel of the baseline) is fixed; each step only re-weights it
under the current log π(o). r_o is the mean over o's samples of

    R_i + α log π̃(o|c_i, θ_i) + α H(π(θ|c, o)) + (β − α) log π̃(o|c_i) − V(c_i),

plus β H(π(c|o)), with V(c) = Σ_j k(c, c_j) w_j R_j / Σ_j k(c, c_j) w_j, k(c, c′) =
exp(−‖c − c′‖²/0.5) and w_j = π̃(o_j|c_j) / π̃₀(o_j|c_j) (the gating now over the gating at the
phase's start). The kernel is held as float32 (docs/design-notes.md).
"""

from __future__ import annotations

import numpy as np

from .._math import logsumexp
from ..policy.local_experts import LocalExpertsPolicy

__all__ = ["KERNEL_SCALE", "weight_phase_data", "weight_rewards"]

KERNEL_SCALE = 0.5
"""Nadaraya–Watson kernel exp(−‖c − c′‖²/0.5) of the weight step's baseline (the authors')."""


def weight_phase_data(
    policy: LocalExpertsPolicy,
    contexts: np.ndarray,
    thetas: np.ndarray,
    rewards: np.ndarray,
    owner: np.ndarray,
) -> dict[str, np.ndarray]:
    """The fixed parts of the weight phase's targets: densities, kernel, start gating.

    Parameters
    ----------
    policy : LocalExpertsPolicy
        The model at the phase's start (K components).
    contexts : array, shape (N, dc)
    thetas : array, shape (N, dθ)
    rewards : array, shape (N,)
    owner : int array, shape (N,)
        The component whose buffer holds each sample.

    Returns
    -------
    dict of arrays: ``rewards``, ``owner``, ``log_context`` (N, K), ``log_expert`` (N, K),
    ``kernel`` (N, N) float32, ``context_entropy`` and ``expert_entropy`` (K,), ``log_gate0`` (N,).
    """
    norms = np.sum(contexts * contexts, axis=1)
    sq = np.maximum(norms[:, None] + norms[None, :] - 2.0 * (contexts @ contexts.T), 0.0)
    data = {
        "rewards": rewards,
        "owner": owner,
        "log_context": policy.context_log_probs(contexts),  # (N, K) log π(c_i|o)
        "log_expert": policy.component_log_probs(contexts, thetas),
        "kernel": np.exp(-sq / KERNEL_SCALE).astype(np.float32),
        "context_entropy": policy.context_entropy(),
        "expert_entropy": policy.component_entropy(),
    }
    data["log_gate0"] = _log_gating(policy.log_weights, data)
    return data


def _log_gating(log_weights: np.ndarray, data: dict[str, np.ndarray]) -> np.ndarray:
    """log π(o_i|c_i) of each sample's own component under the weights ``log_weights``."""
    joint = log_weights + data["log_context"]
    rows = np.arange(joint.shape[0])
    return joint[rows, data["owner"]] - logsumexp(joint, axis=1)


def weight_rewards(
    log_weights: np.ndarray, data: dict[str, np.ndarray], *, alpha: float, beta: float
) -> np.ndarray:
    """r_o of the weight step under ``log_weights`` (K,), from :func:`weight_phase_data`'s data."""
    owner = data["owner"]
    rows = np.arange(owner.shape[0])
    log_gate = _log_gating(log_weights, data)
    joint = log_weights + data["log_context"] + data["log_expert"]
    log_resp = joint[rows, owner] - logsumexp(joint, axis=1)
    w = np.exp(log_gate - data["log_gate0"])
    sums = data["kernel"] @ np.stack([w * data["rewards"], w], axis=1).astype(np.float32)
    baseline = sums[:, 0].astype(float) / sums[:, 1]
    targets = (
        data["rewards"]
        + alpha * log_resp
        + alpha * data["expert_entropy"][owner]
        + (beta - alpha) * log_gate
        - baseline
    )
    K = log_weights.shape[0]
    counts = np.bincount(owner, minlength=K)
    sums = np.bincount(owner, weights=targets, minlength=K)
    return sums / np.maximum(counts, 1) + beta * data["context_entropy"]
