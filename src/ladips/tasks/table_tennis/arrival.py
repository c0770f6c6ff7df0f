r"""Table tennis whose context is where the ball arrives: the task for a learner that chooses its
contexts (SVSL, docs/algorithms.md §11; docs/table_tennis.md, "Arrival contexts").

:class:`~ladips.tasks.table_tennis.task.TableTennis` takes the ball's initial velocity as the context.
Its serves are a one-parameter family (the arrival point varies ±0.425 m in x, ±0.1 mm in y and z),
so the velocities lie on a thin curve of their bounding box (``context_condition_number`` ≈ 2e6) and a
learner that chooses its own contexts in that box would mostly choose serves the task never plays.
:class:`ArrivalTableTennis` takes the serve's one free coordinate instead,

.. math::

    u \in [-1, 1], \qquad p^* = p_\text{racket} + (u\, a_x, 0, 0), \qquad
    x_0 = \text{launcher}(p^*),

with a_x the arrival half-width in x: the context is the arrival offset in units of the range, the
test distribution u ~ U[−1, 1] (the same serves as ``TableTennis`` with the y and z offsets at 0 —
they are 1/200 of the ball's radius there), and the accepted contexts the box [−1, 1]. A context
outside the box plays the serve at the box's edge (u clipped) and costs ``outside_penalty`` (3: the
whole width of the reward's three tiers, so that no serve outside ranks above one inside), as SVSL's
obstacle reacher penalises a target outside its box. Everything else — strokes, physics, reward,
sub-policy j playing stroke j mod 2, figures, the MuJoCo simulator — is ``TableTennis``'s.

SVSL's components start from :attr:`ArrivalTableTennis.component_start`: one expert per stroke
(component j plays stroke j mod 2 and starts at that stroke's demonstration goals with covariance
diag(``initial_std``²), no context dependence), a context mean drawn from N(0, 0.5²) and a context
standard deviation of 0.3 (the obstacle reacher's proportions to its box). Because the stroke is the
component's index, SVSL runs here with ``remove_threshold = 0`` (removing a component would renumber
the later ones); the registration sets it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..._validation import check_array, check_positive, check_rng
from ...policy.local_experts import ComponentStart, LocalExpertsPolicy
from .._options import Simulator
from ..protocol import outside_bounds
from .task import TableTennis

__all__ = ["ArrivalTableTennis"]

_BOUNDS = np.array([[-1.0], [1.0]])
_BOUNDS.setflags(write=False)
CONTEXT_MEAN_STD = 0.5
"""Standard deviation of a starting component's context mean (the box's half-width is 1)."""
CONTEXT_STD = 0.3
"""A starting component's context standard deviation."""


class ArrivalTableTennis(TableTennis):
    """Table tennis with the arrival offset u ∈ [−1, 1] as the context (module docstring).

    Parameters
    ----------
    outside_penalty : float
        Paid by a context outside [−1, 1] (3), which plays the serve at the clipped offset.
    simulator : {"fast", "mujoco"}
        As :class:`~ladips.tasks.table_tennis.task.TableTennis`'s.
    **options
        The other keyword arguments of :class:`~ladips.tasks.table_tennis.task.TableTennis`.

    Attributes
    ----------
    context_bounds : array, shape (2, 1)
        ((−1,), (1,)): the accepted contexts and the support of the test distribution.
    component_start : ComponentStart
        SVSL's start: one expert per stroke (module docstring).

    Examples
    --------
    >>> import numpy as np
    >>> task = ArrivalTableTennis()
    >>> rng = np.random.default_rng(0)
    >>> policy = task.initial_local_experts(2, rng)
    >>> contexts, _ = policy.sample_contexts(4, rng)
    >>> thetas, components = policy.sample(contexts, rng)
    >>> task.evaluate(contexts, thetas, components).shape
    (4,)
    """

    dim_context = 1

    def __init__(
        self, *, outside_penalty: float = 3.0, simulator: Simulator = "fast", **options: Any
    ) -> None:
        super().__init__(simulator=simulator, **options)
        self.outside_penalty = check_positive(outside_penalty, "outside_penalty", allow_zero=True)
        self.context_bounds = _BOUNDS
        self.component_start = ComponentStart(
            expert_A=np.stack(
                [np.column_stack([np.zeros(9), stroke.goal]) for stroke in self.strokes]
            ),
            expert_cov=np.stack([np.diag(self.initial_std**2)] * len(self.strokes)),
            context_mean_loc=np.zeros(1),
            context_mean_std=np.full(1, CONTEXT_MEAN_STD),
            context_cov=np.full((1, 1), CONTEXT_STD**2),
            context_bounds=_BOUNDS,
        )

    def __repr__(self) -> str:
        return f"ArrivalTableTennis(simulator={self.simulator!r})"

    def _context_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``context_low``, ``context_high`` (the Gymnasium observation box): [−1, 1]."""
        return _BOUNDS[0], _BOUNDS[1]

    # ------------------------------------------------------------------ contexts

    def sample_contexts(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Arrival offsets u uniform in [−1, 1] (the test distribution), shape (n, 1)."""
        if isinstance(n, bool | np.bool_) or int(n) != n or n < 0:
            raise ValueError(f"n must be an integer ≥ 0, got {n!r}")
        return check_rng(rng).uniform(-1.0, 1.0, size=(int(n), 1))

    def outside(self, contexts: np.ndarray) -> np.ndarray:
        """bool (n,): the offset lies outside [−1, 1]."""
        return outside_bounds(check_array(contexts, "contexts", (None, 1)), self.context_bounds)

    def arrival_of(self, contexts: np.ndarray) -> np.ndarray:
        """The arrival points (n, 3) of offsets (n, 1), clipped to the box."""
        low, high = self.context_bounds
        u = np.clip(check_array(contexts, "contexts", (None, 1)), low, high)[:, 0]
        arrival = np.tile(self.racket_start, (u.shape[0], 1))
        arrival[:, 0] += u * self.arrival_range[0]
        return arrival

    def ball_velocities(self, contexts: np.ndarray) -> np.ndarray:
        """The initial ball velocities (n, 3) of offsets (n, 1), by the launcher."""
        return self.launch_velocities(self.arrival_of(contexts))

    def contexts_at(self, arrival: np.ndarray) -> np.ndarray:
        """The offsets (n, 1) of arrival points (n, 3) (their x; y and z are not a context here)."""
        arrival = check_array(arrival, "arrival", (None, 3))
        if self.arrival_range[0] == 0:
            return np.zeros((arrival.shape[0], 1))
        return (arrival[:, :1] - self.racket_start[0]) / self.arrival_range[0]

    # ------------------------------------------------------------------ evaluation

    def evaluate_details(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        components: np.ndarray | None = None,
        *,
        paths: bool = False,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """:meth:`TableTennis.evaluate_details` of the offsets' serves, ``outside_penalty`` off
        the reward of a context outside [−1, 1]; details add ``outside`` (n,) bool."""
        rewards, details = super().evaluate_details(contexts, thetas, components, paths=paths)
        outside = self.outside(contexts)
        details["outside"] = outside
        return np.where(outside, rewards - self.outside_penalty, rewards), details

    # ------------------------------------------------------------------ initial policies

    def initial_local_experts(self, K: int, rng: np.random.Generator) -> LocalExpertsPolicy:
        """SVSL's start: K components from :attr:`component_start` (component j plays stroke
        j mod 2)."""
        return self.component_start.draw(K, rng)
