r"""The table tennis task of the paper (paper IV-C): return a ball to one of three targets.

A ball launched from the opponent's end bounces once on the robot's half and arrives, at a fixed
time, at a point that varies ±0.425 m in x around the racket's initial centre
(:mod:`~ladips.tasks.table_tennis.launcher`); the context x ∈ ℝ³ is the ball's initial velocity. The
9-DoF robot (:mod:`~ladips.tasks.table_tennis.robot`) plays one of two fixed strokes, a forehand or a
backhand (:mod:`~ladips.tasks.table_tennis.strokes`), whose DMP goals θ ∈ ℝ⁹ the policy chooses.
Racket and ball follow :mod:`~ladips.tasks.table_tennis.physics`. See docs/table_tennis.md for the
scene, the equations and a picture of the robot.

Strokes and sub-policies: sub-policy j of a mixture plays the forehand if j is even and the backhand if
j is odd (its *group* j mod 2, which :meth:`TableTennis.initial_policy` stores in the policy's
``groups``); :meth:`TableTennis.evaluate` therefore needs the sub-policy index of every sample
(``components``).

Reward (three tiers; every term ≥ 0 so that the tiers never overlap without the penalty):

.. math::

    r = \begin{cases}
      -\min_k \lVert p_\text{land} - t_k\rVert & \text{lands on the opponent's half} \\
      -1 - d/(1 + d) & \text{hit, but net, out or own half} \\
      -2 - d_\text{miss} & \text{no hit}
    \end{cases}
    \;-\; w_\text{lim}\, v_\text{lim},

with the targets t_k = (±0.6625, 1.27) (the far corners) and (0, 0.30) (the centre near the net); d the
distance from the nearest target to the point where the returned ball crosses the table's contact
height (for a net ball: the point where it meets the net, projected on the table plane); d_miss the
smallest distance between the ball's and the racket's centres after the bounce; v_lim the joint-limit
violation of the whole stroke (:meth:`Robot.limit_violation`, Σ over joints of the largest excess, m or
rad) and w_lim = ``joint_penalty`` (1 per m or rad). No point of the opponent's half is 1 m or more from
the nearest target (the farthest, the side corners at the net, are 0.82 m away), so a landed ball
always ranks above a ball that was hit but did not land, and that one above a miss.

Hit detection (no tunnelling): on every step of the 2 ms grid after the bounce the signed distance
δ = n·(p_ball − c) of the ball's centre from the racket's plane is interpolated linearly within the
step; the ball touches the face when |δ| first reaches the ball's radius (from either side: the racket
has two faces) — also when a fast racket carries the face across the ball within one step — and the
point where it touches is within the racket's radius of the face centre. The ball's state at that
moment is integrated exactly (a partial RK4 step); the racket's at the linearly interpolated joint
state. Contact before the bounce (a volley) is not simulated.

Speed (rollouts without a Python loop over samples): the ball's flight before the hit depends only on
the context; a stroke is affine in its goals (q_t = a_t + b_t g, no time loop for the robot); the
racket's pose on the whole hit window is one vectorised forward kinematics; the flights are one numba
kernel call for the whole batch each.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, overload

import numpy as np
from threadpoolctl import threadpool_limits

from ..._validation import check_array, check_count, check_positive, check_rng
from ...policy import GaussianMixturePolicy
from ..dmp import DMP
from ..protocol import Scene, SummaryMetric
from . import evaluation as _evaluation
from .launcher import LaunchTable
from .physics import EVENT_LANDED, EVENT_NET, BallPhysics, racket_impulse, rk4_step
from .robot import LOWER, UPPER, Robot, contact_kernel
from .strokes import STROKE_NAMES, Stroke, design_stroke

__all__ = [
    "OUTCOMES",
    "TARGETS",
    "TableTennis",
    "stroke_rewards",
]

TARGETS = ((-0.6625, 1.27), (0.6625, 1.27), (0.0, 0.30))

#: codes of ``details["outcome"]``
OUTCOMES = ("miss", "landed", "net", "out", "own_half")
_MISS, _LANDED, _NET, _OUT, _OWN = range(5)


def stroke_rewards(
    hit: np.ndarray,
    landed: np.ndarray,
    cross: np.ndarray,
    miss_distance: np.ndarray,
    violation: np.ndarray,
    targets: np.ndarray,
    joint_penalty: float,
    *,
    diverged: np.ndarray | None = None,
    worst: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reward of the module docstring for simulated strokes (either simulator).

    Parameters
    ----------
    hit, landed : bool array, shape (n,)
        The racket hit the ball; the returned ball landed on the opponent's half.
    cross : array, shape (n, 2)
        Where the returned ball crosses the table's contact height (a net ball: where it meets the
        net); NaN for a miss.
    miss_distance : array, shape (n,)
        Smallest ball–racket distance after the bounce (non-finite: 10 m is used).
    violation : array, shape (n,)
        Joint-limit violation v_lim of the stroke.
    targets : array, shape (P, 2)
    joint_penalty : float
        w_lim.
    diverged : bool array, shape (n,), optional
        Unhealthy simulations: reward ``worst`` (before the joint penalty).
    worst : float
        Required with ``diverged``.

    Returns
    -------
    rewards : array, shape (n,)
    target_distance : array, shape (n,)
        Distance of ``cross`` to the nearest target (NaN without a hit).
    nearest : int array, shape (n,)
        Index of the nearest target of a landed ball, else −1.
    """
    dist_t = np.linalg.norm(cross[:, None, :] - targets, axis=2)  # (n, P)
    with np.errstate(invalid="ignore"):
        target_distance = np.where(hit, np.nan_to_num(dist_t, nan=np.inf).min(axis=1), np.nan)
    nearest = np.where(landed, np.argmin(np.nan_to_num(dist_t, nan=np.inf), axis=1), -1)
    d = np.where(hit, target_distance, 0.0)
    md = np.where(np.isfinite(miss_distance), miss_distance, 10.0)
    rewards = np.where(landed, -d, np.where(hit, -1.0 - d / (1.0 + d), -2.0 - md))
    if diverged is not None:
        if worst is None:
            raise ValueError("worst is required with diverged")
        rewards = np.where(diverged, worst, rewards)
    rewards = rewards - joint_penalty * violation
    return rewards, target_distance, nearest.astype(np.int64)


class TableTennis:
    r"""Table tennis with a 9-DoF robot and two imitated strokes, evaluated for whole batches.

    All constants are arguments; the defaults are the scene of docs/table_tennis.md.

    Parameters
    ----------
    gravity, drag, ball_radius, ball_mass : float
        g = 9.802 m/s², C_d = 0.1414 1/m, 0.02 m, 0.0027 kg.
    table_length, table_width, table_height, net_height, net_overhang : float
        ITTF: 2.74, 1.525, 0.76, 0.1525, 0.1525 m.
    bounce : array, shape (3,)
        Table bounce coefficients (0.68, 0.72, −0.88).
    restitution : float
        Racket restitution e = 0.78.
    dt : float
        Ball integration step and the robot's control step (0.002 s).
    launch_position : array, shape (3,)
        Where the ball is shot from: (0, 1.37, 1.01).
    racket_start : array, shape (3,)
        The racket's initial centre (0, −1.60, 1.00) = the nominal arrival point.
    arrival_time : float
        Fixed arrival time of the ball at its arrival point, and the demonstrations' hit time (0.7 s).
    arrival_range : array, shape (3,)
        Half-widths of the uniform arrival offsets in x, y, z: (0.425, 1e-4, 1e-4) m.
    targets : array, shape (P, 2)
        Targets on the opponent's half.
    aim : array, shape (2,)
        Landing point of the demonstrations' nominal return: (0, 1.01), the point of the
        opponent's half equidistant (0.71 m, to 2 mm) from the three default targets, so that the
        demonstrations favour none of them. The first version aimed at (0, 0.75), 0.45 m from the
        centre target and 0.84 m from the corners: from there LaDiPS reached the centre target
        only, in 10 trials; from (0, 1.01) two or more targets in 12 of 20 (docs/table_tennis.md,
        "Initial policy").
    return_time : float
        Flight time of the demonstrations' nominal return (0.55 s).
    base_weight : float
        Weight of the base joints relative to the arm's in the demonstrations' hit velocity
        (:func:`~ladips.tasks.table_tennis.strokes.design_stroke`): 15, so that the strokes swing
        mostly with the arm. The first version's 10 keeps the forehand's back swing inside the
        base's y limit for the return to (0, 0.75) only; to (0, 1.01) it overshoots by 0.019 m
        (with 15 it stays 4 mm inside).
    stroke_time : float
        Duration of a stroke (1.0 s).
    n_basis, alpha_s, regularization : int, float, float
        DMPs: 25 basis functions per joint, phase decay 3, imitation ridge 1e-8.
    upper_arm, forearm, hand, racket_radius : float
        Robot geometry: 0.55, 0.45, 0.25, 0.076 m.
    joint_lower, joint_upper : array, shape (9,)
        Joint limits (m, rad).
    joint_penalty : float
        w_lim of the reward (per m or rad of limit violation).
    max_flight_time : float
        Longest simulated flight after the hit (s); a ball still in the air then counts as out.
    initial_std : array, shape (9,)
        Standard deviations of the initial policy (:meth:`initial_policy`): 0.25 m for the base's
        x, 0.1 m for its y and z, 0.1 rad for the arm's joints. The base's x must explore the whole
        ±0.425 m range of arrival points: with the first version's 0.03 m for the base and 0.05 rad
        for the arm, LaDiPS with the paper's settings never learned to follow the ball (landing
        rate 0.19 after 100 iterations, 2 trials; see docs/table_tennis.md, "Initial policy").
    reach_radius, reach_share : float
        A sub-policy *reaches* a target when at least ``reach_share`` (0.5) of the balls it plays
        land within ``reach_radius`` (0.2 m) of it (the results table, :meth:`summary_metrics`).
    physics : {"analytic", "mujoco"}
        The simulator of :meth:`evaluate`: the analytic ball model (default) or the MuJoCo
        reference scene (:class:`~ladips.tasks.table_tennis.mujoco_scene.MujocoTableTennis`; its
        details add ``diverged`` and ``sim_warning``). The attribute is :attr:`simulator`
        (:attr:`physics` is the ball model).
    threads : int
        Threads of MuJoCo's batched rollouts (``physics="mujoco"``).

    Examples
    --------
    >>> import numpy as np
    >>> task = TableTennis()
    >>> rng = np.random.default_rng(0)
    >>> contexts = task.sample_contexts(4, rng)
    >>> policy = task.initial_policy(2, rng)
    >>> thetas, components = policy.sample(contexts, rng)
    >>> rewards = task.evaluate(contexts, thetas, components)
    >>> rewards.shape
    (4,)
    """

    dim_context = 3
    dim_theta = 9
    reward_axis = "linear"
    """Rewards lie in about [−3, 0] in three tiers: a linear axis
    (:class:`~ladips.tasks.protocol.DeclaresRewardAxis`)."""

    def __init__(
        self,
        *,
        gravity: float = 9.802,
        drag: float = 0.1414,
        ball_radius: float = 0.02,
        ball_mass: float = 0.0027,
        table_length: float = 2.74,
        table_width: float = 1.525,
        table_height: float = 0.76,
        net_height: float = 0.1525,
        net_overhang: float = 0.1525,
        bounce: Sequence[float] = (0.68, 0.72, -0.88),
        restitution: float = 0.78,
        dt: float = 0.002,
        launch_position: Sequence[float] = (0.0, 1.37, 1.01),
        racket_start: Sequence[float] = (0.0, -1.60, 1.00),
        arrival_time: float = 0.7,
        arrival_range: Sequence[float] = (0.425, 1e-4, 1e-4),
        targets: Sequence[Sequence[float]] = TARGETS,
        aim: Sequence[float] = (0.0, 1.01),
        return_time: float = 0.55,
        base_weight: float = 15.0,
        stroke_time: float = 1.0,
        n_basis: int = 25,
        alpha_s: float = 3.0,
        regularization: float = 1e-8,
        upper_arm: float = 0.55,
        forearm: float = 0.45,
        hand: float = 0.25,
        racket_radius: float = 0.076,
        joint_lower: Sequence[float] = LOWER,
        joint_upper: Sequence[float] = UPPER,
        joint_penalty: float = 1.0,
        max_flight_time: float = 2.0,
        initial_std: Sequence[float] = (0.25, 0.1, 0.1) + (0.1,) * 6,
        reach_radius: float = 0.2,
        reach_share: float = 0.5,
        physics: Literal["analytic", "mujoco"] = "analytic",
        threads: int = 1,
    ) -> None:
        self.physics = BallPhysics(
            gravity=gravity,
            drag=drag,
            radius=ball_radius,
            mass=ball_mass,
            table_length=table_length,
            table_width=table_width,
            table_height=table_height,
            net_height=net_height,
            net_overhang=net_overhang,
            bounce=tuple(bounce),
            dt=dt,
        )
        self.robot = Robot(
            upper_arm=upper_arm,
            forearm=forearm,
            hand=hand,
            racket_radius=racket_radius,
            lower=joint_lower,
            upper=joint_upper,
        )
        self.restitution = check_positive(restitution, "restitution", allow_zero=True)
        self.dt = self.physics.dt
        self.launch_position = check_array(launch_position, "launch_position", (3,))
        self.racket_start = check_array(racket_start, "racket_start", (3,))
        self.arrival_time = check_positive(arrival_time, "arrival_time")
        self.arrival_range = check_array(arrival_range, "arrival_range", (3,))
        if np.any(self.arrival_range < 0):
            raise ValueError(f"arrival_range must be ≥ 0, got {arrival_range!r}")
        self.targets = check_array(targets, "targets", (None, 2))
        if self.targets.shape[0] < 1:
            raise ValueError("targets must hold at least one point")
        self.aim = check_array(aim, "aim", (2,))
        self.return_time = check_positive(return_time, "return_time")
        self.base_weight = check_positive(base_weight, "base_weight")
        self.stroke_time = check_positive(stroke_time, "stroke_time")
        if self.arrival_time >= self.stroke_time:
            raise ValueError(
                f"arrival_time must be < stroke_time = {self.stroke_time}, got {arrival_time!r}"
            )
        self.joint_penalty = check_positive(joint_penalty, "joint_penalty", allow_zero=True)
        self.max_flight_time = check_positive(max_flight_time, "max_flight_time")
        self.initial_std = check_array(initial_std, "initial_std", (9,))
        if np.any(self.initial_std <= 0):
            raise ValueError(f"initial_std must be > 0, got {initial_std!r}")
        self.reach_radius = check_positive(reach_radius, "reach_radius")
        self.reach_share = check_positive(reach_share, "reach_share")
        if physics not in ("analytic", "mujoco"):
            raise ValueError(f"physics must be 'analytic' or 'mujoco', got {physics!r}")
        self.simulator = physics
        self.threads = check_count(threads, "threads")
        self._mujoco_scene: Any = None
        if self.reach_share > 1:
            raise ValueError(f"reach_share must be in (0, 1], got {reach_share!r}")
        self.dmp = DMP(
            9,
            n_basis,
            execution_time=self.stroke_time,
            dt=self.dt,
            alpha_s=alpha_s,
            int_dt=self.dt / 2,
        )
        self.n_basis = self.dmp.n_basis
        self.times = self.dmp.times
        self.n_steps = self.dmp.n_steps  # control steps of a stroke (T = n_steps + 1 grid points)
        # one BLAS thread: threaded sums change the designed strokes by up to 8e-7 (SLSQP), and
        # learning amplifies that; so the task is the same wherever it is built
        with threadpool_limits(limits=1):
            self.strokes: tuple[Stroke, ...] = tuple(
                design_stroke(
                    name,
                    physics=self.physics,
                    robot=self.robot,
                    dmp=self.dmp,
                    launch_position=self.launch_position,
                    racket_start=self.racket_start,
                    arrival_time=self.arrival_time,
                    aim=self.aim,
                    return_time=self.return_time,
                    base_weight=self.base_weight,
                    restitution=self.restitution,
                    regularization=regularization,
                )
                for name in STROKE_NAMES
            )
        self._offset = np.stack([s.offset[0] for s in self.strokes])  # (2, T, 9)
        self._gain = self.strokes[0].gain[0].copy()  # (T,)
        self._offset_vel = np.stack([s.offset[1] for s in self.strokes])
        self._gain_vel = self.strokes[0].gain[1].copy()
        self._launch = LaunchTable(
            self.physics,
            self.launch_position,
            self.racket_start,
            float(self.arrival_range[0]),
            self.arrival_time,
        )
        self.context_low, self.context_high = self._context_bounds()

    def __repr__(self) -> str:
        return f"TableTennis(dim_context=3, dim_theta=9, strokes={STROKE_NAMES})"

    @property
    def mujoco_scene(self) -> Any:
        """The MuJoCo reference scene of this task (built on first use)."""
        if self._mujoco_scene is None:
            from .mujoco_scene import MujocoTableTennis

            self._mujoco_scene = MujocoTableTennis(self, threads=self.threads)
        return self._mujoco_scene

    # ------------------------------------------------------------------ contexts

    def arrival_points(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Arrival points p* = racket_start + U[±arrival_range], shape (n, 3)."""
        if int(n) != n or n < 0:
            raise ValueError(f"n must be an integer ≥ 0, got {n!r}")
        u = check_rng(rng).uniform(-1.0, 1.0, size=(int(n), 3))
        return self.racket_start + u * self.arrival_range

    def launch_velocities(self, arrival: np.ndarray) -> np.ndarray:
        """Contexts (initial ball velocities) for arrival points (n, 3), by the launcher."""
        return self._launch.solve(arrival)

    def sample_contexts(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Initial ball velocities for arrival points drawn uniformly, shape (n, 3).

        Every context's ball bounces once on the robot's half and is at its arrival point at
        ``arrival_time`` (to 1e-9 m).
        """
        return self.launch_velocities(self.arrival_points(n, rng))

    def _context_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """A box holding every context the launcher can produce (extremes of a grid, plus a margin)."""
        ax = np.linspace(-1.0, 1.0, 9)
        grid = np.array(np.meshgrid(ax, [-1.0, 1.0], [-1.0, 1.0], indexing="ij")).reshape(3, -1).T
        v = self.launch_velocities(self.racket_start + grid * self.arrival_range)
        lo, hi = v.min(axis=0), v.max(axis=0)
        margin = 1e-3 + 0.02 * (hi - lo)
        low, high = lo - margin, hi + margin
        low.setflags(write=False)
        high.setflags(write=False)
        return low, high

    def context_condition_number(self, n: int = 2000, seed: int = 0) -> float:
        """Condition number of the covariance of n sampled contexts (about 2e6 with the defaults).

        The context is nearly one-dimensional: v_y and v_z are almost functions of v_x, so any
        regression on raw contexts is ill-conditioned; learners must whiten or regularise the contexts.
        """
        contexts = self.sample_contexts(n, np.random.default_rng(seed))
        return float(np.linalg.cond(np.cov(contexts.T)))

    # ------------------------------------------------------------------ policy

    def stroke_of(self, components: np.ndarray) -> np.ndarray:
        """Stroke index (0 forehand, 1 backhand) of sub-policy indices: ``components % 2``."""
        return np.asarray(components) % 2

    def initial_policy(
        self, K: int, rng: np.random.Generator, *, jitter: float = 0.5
    ) -> GaussianMixturePolicy:
        """K sub-policies alternating forehand (even j) and backhand (odd j), ``groups`` = j mod 2.

        Means: every sub-policy starts at its stroke's demonstration goals plus ``jitter`` ·
        ``initial_std`` · N(0, I) (so that the sub-policies of a stroke are not identical). No
        context dependence; covariance diag(``initial_std``²); uniform gating.
        """
        K = check_count(K, "K")
        rng = check_rng(rng)
        jitter = check_positive(jitter, "jitter", allow_zero=True)
        S = len(self.strokes)
        groups = np.arange(K) % S
        goals = np.stack([s.goal for s in self.strokes])[groups]
        means = goals + jitter * self.initial_std * rng.standard_normal((K, 9))
        return GaussianMixturePolicy.from_means(
            means, np.diag(self.initial_std**2), dim_context=self.dim_context, groups=groups
        )

    # ------------------------------------------------------------------ evaluation

    def _check(
        self, contexts: np.ndarray, thetas: np.ndarray, components: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        contexts = check_array(contexts, "contexts", (None, 3))
        thetas = check_array(thetas, "thetas", (contexts.shape[0], 9))
        if components is None:
            raise ValueError(
                "components is required: the sub-policy index of every sample decides its stroke "
                "(even: forehand, odd: backhand)"
            )
        comp = np.asarray(components)
        if comp.shape != (contexts.shape[0],):
            raise ValueError(f"components must have shape ({contexts.shape[0]},), got {comp.shape}")
        if comp.size and (
            not np.issubdtype(comp.dtype, np.integer)
            and not np.all(np.isfinite(comp) & (comp == np.round(comp)))
        ):
            raise ValueError("components must hold integers")
        comp = comp.astype(np.int64)
        if np.any(comp < 0):
            raise ValueError("components must be ≥ 0")
        return contexts, thetas, comp

    def joint_trajectories(
        self, thetas: np.ndarray, components: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions and velocities of the strokes, each shape (n, T, 9)."""
        thetas = check_array(thetas, "thetas", (None, 9))
        s = self.stroke_of(np.asarray(components, dtype=np.int64))
        q = self._offset[s] + self._gain[None, :, None] * thetas[:, None, :]
        qd = self._offset_vel[s] + self._gain_vel[None, :, None] * thetas[:, None, :]
        return q, qd

    @overload
    def evaluate(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        components: np.ndarray | None = ...,
        return_details: Literal[False] = ...,
        *,
        paths: bool = ...,
    ) -> np.ndarray: ...
    @overload
    def evaluate(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        components: np.ndarray | None,
        return_details: Literal[True],
        *,
        paths: bool = ...,
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]: ...
    @overload
    def evaluate(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        components: np.ndarray | None = ...,
        *,
        return_details: Literal[True],
        paths: bool = ...,
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]: ...
    @overload
    def evaluate(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        components: np.ndarray | None = ...,
        return_details: bool = ...,
        *,
        paths: bool = ...,
    ) -> np.ndarray | tuple[np.ndarray, dict[str, np.ndarray]]: ...
    def evaluate(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        components: np.ndarray | None = None,
        return_details: bool = False,
        *,
        paths: bool = False,
    ) -> np.ndarray | tuple[np.ndarray, dict[str, np.ndarray]]:
        """Rewards of a batch of strokes.

        Parameters
        ----------
        contexts : array, shape (n, 3)
            Initial ball velocities.
        thetas : array, shape (n, 9)
            DMP goals.
        components : int array, shape (n,)
            Sub-policy index of every sample (required): stroke = component mod 2.
        return_details : bool
        paths : bool
            With ``return_details``, also return whole trajectories (for pictures; slower).

        Returns
        -------
        rewards : array, shape (n,)
        details : dict, only if ``return_details``
            ``hit`` (n,) bool; ``hit_time`` (n,) (NaN if no hit); ``landing`` (n, 2) where the ball
            landed on the table after the hit (either half; NaN if it did not); ``landed`` (n,) bool
            (on the opponent's half); ``nearest_target`` (n,) int (index into :attr:`targets` for a
            ball landed on the opponent's half, else −1); ``target_distance`` (n,) (distance to the
            nearest target of the landing or crossing point, NaN for a miss); ``outcome`` (n,) int
            (index into :data:`OUTCOMES`); ``joint_violation`` (n,); ``miss_distance`` (n,) (smallest
            ball–racket distance after the bounce); ``stroke`` (n,) int.
            With ``paths``: ``times`` (P,), ``ball_path`` (n, P, 3) on the grid ``times`` (P covers the
            stroke and ``max_flight_time`` after it; frozen after the ball landed or hit the net),
            ``joint_positions`` (n, T, 9), ``racket_centre`` and ``racket_normal`` (n, T, 3) on the
            stroke's grid :attr:`times`.
        """
        contexts, thetas, components = self._check(contexts, thetas, components)
        if self.simulator == "mujoco":
            return self.mujoco_scene.evaluate(
                contexts, thetas, components, return_details, paths=paths
            )
        rewards, details = self._evaluate_analytic(contexts, thetas, components, paths=paths)
        return (rewards, details) if return_details else rewards

    def _evaluate_analytic(
        self, contexts: np.ndarray, thetas: np.ndarray, components: np.ndarray, *, paths: bool
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """:meth:`evaluate` with the analytic ball model on checked inputs: rewards and details."""
        n = contexts.shape[0]
        T = self.n_steps + 1
        phys, robot, dt, r = self.physics, self.robot, self.dt, self.physics.radius
        strokes = self.stroke_of(components)

        # ---- the ball before the hit (depends on the context only)
        n_pre = self.n_steps
        if paths:
            n_pre += round(self.max_flight_time / dt)
        launch = np.broadcast_to(self.launch_position, (n, 3))
        pre = phys.fly(launch, contexts, n_pre, mode="incoming", record=True)
        ball = np.concatenate([launch[:, None], pre.path[:, : T - 1]], axis=1)  # (n, T, 3)
        ball_vel = np.concatenate([contexts[:, None], pre.path_velocity[:, : T - 1]], axis=1)
        bounced = np.isfinite(pre.first_bounce_time)
        with np.errstate(invalid="ignore"):
            valid_in = bounced & (pre.first_bounce_position[:, 1] < 0) & (pre.event != EVENT_NET)
        # first grid step after the bounce (contact before the bounce is not simulated)
        k_bounce = np.where(valid_in, np.ceil(np.nan_to_num(pre.first_bounce_time) / dt), T)
        k_bounce = np.minimum(k_bounce.astype(np.int64), T)

        # ---- the strokes (affine in the goals) and the first contact, in one compiled pass
        hit = np.zeros(n, dtype=bool)
        first = np.zeros(n, dtype=np.int64)
        frac = np.zeros(n)
        miss_distance = np.zeros(n)
        violation = np.zeros(n)
        par = np.array([robot.upper_arm, robot.forearm, robot.hand, r, robot.racket_radius])
        contact_kernel(
            ball,
            self._offset,
            self._gain,
            thetas,
            strokes,
            k_bounce,
            par,
            robot.lower,
            robot.upper,
            hit,
            first,
            frac,
            miss_distance,
            violation,
        )
        hit_time = np.full(n, np.nan)
        v_after = np.full((n, 3), np.nan)
        landing = np.full((n, 2), np.nan)
        cross = np.full((n, 2), np.nan)
        outcome = np.full(n, _MISS)
        post = None
        idx = np.flatnonzero(hit)
        if idx.size:
            s = frac[idx]
            kg = first[idx]  # grid step at the start of the interval
            t_hit = (kg + s) * dt
            hit_time[idx] = t_hit
            p_hit, v_hit = rk4_step(
                ball[idx, kg], ball_vel[idx, kg], s * dt, phys.gravity, phys.drag
            )
            st = strokes[idx]
            kh = np.minimum(kg + 1, T - 1)
            q_lo = self._offset[st, kg] + self._gain[kg, None] * thetas[idx]
            q_hi = self._offset[st, kh] + self._gain[kh, None] * thetas[idx]
            q_hit = q_lo + s[:, None] * (q_hi - q_lo)
            qd_lo = self._offset_vel[st, kg] + self._gain_vel[kg, None] * thetas[idx]
            qd_hi = self._offset_vel[st, kh] + self._gain_vel[kh, None] * thetas[idx]
            qd_hit = qd_lo + s[:, None] * (qd_hi - qd_lo)
            state = robot.forward_kinematics(q_hit, qd_hit)
            side = np.sign(np.sum((p_hit - state.centre) * state.normal, axis=1))
            side[side == 0] = 1.0
            n_face = side[:, None] * state.normal  # towards the ball
            contact = p_hit - r * n_face
            v_p = state.point_velocity(contact)
            v_new = racket_impulse(v_hit, n_face, v_p, self.restitution)
            v_after[idx] = v_new
            # ---- the ball after the hit, the whole batch at once (aligned with the global grid)
            first_step = (kg + 1) * dt - t_hit
            first_step = np.where(first_step <= 1e-12, dt, first_step)
            n_post = round(self.max_flight_time / dt)
            post = phys.fly(
                p_hit,
                v_new,
                n_post,
                mode="outgoing",
                start_time=t_hit,
                first_step=first_step,
                record=paths,
            )
            ev = post.event
            xy = post.event_position[:, :2]
            landed_any = ev == EVENT_LANDED
            landing[idx[landed_any]] = xy[landed_any]
            on_opp = landed_any & (xy[:, 1] >= 0)
            res = np.full(idx.size, _OUT)
            res[on_opp] = _LANDED
            res[landed_any & ~on_opp] = _OWN
            res[ev == EVENT_NET] = _NET
            outcome[idx] = res
            xy_end = np.where((ev == 0)[:, None], post.position[:, :2], xy)
            cross[idx] = xy_end
        landed = outcome == _LANDED
        rewards, target_distance, nearest = stroke_rewards(
            hit, landed, cross, miss_distance, violation, self.targets, self.joint_penalty
        )
        details: dict[str, Any] = {
            "hit": hit,
            "hit_time": hit_time,
            "landing": landing,
            "landed": landed,
            "nearest_target": nearest,
            "target_distance": target_distance,
            "outcome": outcome.astype(np.int64),
            "joint_violation": violation,
            "miss_distance": miss_distance,
            "stroke": strokes,
            "ball_velocity_after_hit": v_after,
            "valid_incoming": valid_in,
        }
        if paths:
            P = n_pre + 1
            times = dt * np.arange(P)
            path = np.concatenate([launch[:, None], pre.path], axis=1)  # (n, P, 3)
            if post is not None and idx.size:
                kg_all = first[idx]
                j = np.arange(P)[None, :] - (kg_all[:, None] + 1)  # post-hit step index
                ok = j >= 0  # past the post-hit flight's end: its last (frozen) state
                jj = np.clip(j, 0, max(post.path.shape[1] - 1, 0))
                post_path = np.take_along_axis(post.path, jj[..., None], axis=1)
                sub = path[idx]
                sub[ok] = post_path[ok]
                path[idx] = sub
            q = self.joint_trajectories(thetas, components)[0]
            c_full, n_full = robot.racket_pose(q)
            details.update(
                times=times,
                ball_path=path,
                joint_positions=q,
                racket_centre=c_full,
                racket_normal=n_full,
            )
        return rewards, details

    # ------------------------------------------------------------------ the runner's protocols

    def evaluate_subpolicies(
        self, policy: GaussianMixturePolicy, rng: np.random.Generator, n_per_component: int = 10
    ) -> dict[str, Any]:
        """Per-iteration evaluation (:class:`~ladips.tasks.protocol.EvaluatesSubpolicies`): see
        :func:`ladips.tasks.table_tennis.evaluation.evaluate_subpolicies`."""
        return _evaluation.evaluate_subpolicies(self, policy, check_rng(rng), n_per_component)

    def summary_metrics(self, arrays: Mapping[str, np.ndarray]) -> dict[str, SummaryMetric]:
        """The results table's columns (:class:`~ladips.tasks.protocol.ReportsSummary`): see
        :func:`ladips.tasks.table_tennis.evaluation.summary_metrics`."""
        return _evaluation.summary_metrics(self, arrays)

    def scene(
        self, policy: GaussianMixturePolicy, rng: np.random.Generator, n_per_component: int = 10
    ) -> Scene:
        """Top view of the returned balls (:class:`~ladips.tasks.protocol.DrawsScene`): see
        :func:`ladips.tasks.table_tennis.evaluation.scene`."""
        return _evaluation.scene(self, policy, check_rng(rng), n_per_component)

    def draw_figures(
        self,
        policy: GaussianMixturePolicy,
        out: str | os.PathLike,
        rng: np.random.Generator,
        *,
        prefix: str = "",
        animate: bool = True,
    ) -> list[Path]:
        """Paper Fig. 3 and an animation of a policy's strokes: see
        :func:`ladips.tasks.table_tennis.draw.draw_figures`."""
        from .draw import draw_figures

        return draw_figures(self, policy, out, check_rng(rng), prefix=prefix, animate=animate)

    def render_subpolicies(
        self,
        policy: GaussianMixturePolicy,
        rng: np.random.Generator,
        out_dir: str | os.PathLike,
        *,
        width: int = 640,
        height: int = 480,
    ) -> list[Path]:
        """MuJoCo pictures and a GIF of the active sub-policies' strokes
        (:class:`~ladips.tasks.protocol.Renders`, ``ladips render``): ``subpolicy_{j}.png`` per
        active sub-policy (the robot and racket at the hit, the ball's path) and
        ``subpolicies.gif``; see :func:`ladips.tasks.table_tennis.draw.render_subpolicies`."""
        from .draw import render_subpolicies

        return render_subpolicies(self, policy, check_rng(rng), out_dir, width=width, height=height)
