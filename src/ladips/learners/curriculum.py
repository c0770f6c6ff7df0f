"""What a learner that chooses its training contexts (a curriculum learner, e.g. SVSL) needs.

* :func:`check_curriculum_task` — the box of contexts a task accepts (``context_bounds``), or a
  clear error for a task that declares none;
* :class:`SampleBuffer` — a component's newest (context, θ, reward) samples, first in first out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import check_array
from ..policy.local_experts import LocalExpertsPolicy

__all__ = ["SampleBuffer", "check_curriculum_task"]


def check_curriculum_task(task: object, policy: LocalExpertsPolicy) -> np.ndarray:
    """The box of contexts ``task`` accepts, ``context_bounds`` (2, dc), or a ``ValueError``.

    A learner that chooses its training contexts needs the task to say which contexts it accepts.
    """
    bounds = getattr(task, "context_bounds", None)
    if bounds is None:
        raise ValueError(
            f"task {type(task).__name__} does not declare the contexts it accepts "
            "(context_bounds), so a learner that chooses its training contexts (SVSL) cannot run "
            "on it; use a learner that takes the task's contexts (LaDiPS, HiREPS, ContextualMORE)"
        )
    return check_array(bounds, "task.context_bounds", (2, policy.dim_context))


@dataclass
class SampleBuffer:
    """A FIFO of a component's newest samples: contexts (n, dc), thetas (n, dθ), rewards (n,).

    :meth:`push` appends and keeps the newest ``capacity`` rows.
    """

    contexts: np.ndarray
    thetas: np.ndarray
    rewards: np.ndarray

    @classmethod
    def empty(cls, dc: int, d: int) -> SampleBuffer:
        return cls(np.empty((0, dc)), np.empty((0, d)), np.empty(0))

    @property
    def n(self) -> int:
        return self.rewards.shape[0]

    def push(self, c: np.ndarray, t: np.ndarray, r: np.ndarray, capacity: int) -> None:
        self.contexts = np.concatenate([self.contexts, c])[-capacity:]
        self.thetas = np.concatenate([self.thetas, t])[-capacity:]
        self.rewards = np.concatenate([self.rewards, r])[-capacity:]
