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
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from ..._validation import check_array, check_count, check_positive, check_rng
from ...policy import GaussianMixturePolicy
from ...policy.local_experts import LocalExpertsPolicy, as_mixture
from .._options import SIMULATORS, Simulator, check_choice, refuse_physics
from ..dmp import DMP
from ..protocol import Scene, SummaryMetric
from . import draw as _draw
from . import evaluation as _evaluation
from .config import Scoring, Serve, StrokeDesign
from .launcher import LaunchTable
from .mujoco_simulation import MujocoTableTennis
from .outcome import stroke_details, stroke_outcome
from .physics import EVENT_LANDED, EVENT_NET, BallPhysics, Flight, racket_impulse, rk4_step
from .robot import Robot, contact_kernel
from .strokes import STROKE_NAMES, Stroke, design_stroke

__all__ = ["TableTennis"]


class TableTennis:
    r"""Table tennis with a 9-DoF robot and two imitated strokes, evaluated for whole batches.

    Every constant is part of a configuration group; a group left out is built with its own
    defaults (the scene of docs/table_tennis.md), which are written in its definition only.

    Parameters
    ----------
    ball : BallPhysics, optional
        Ball, table, net, racket restitution and the integration step ``dt``, which is also the
        robot's control step (default ``BallPhysics()``).
    robot : Robot, optional
        Geometry and joint limits of the robot (default ``Robot()``).
    serve : Serve, optional
        The incoming ball (:class:`~ladips.tasks.table_tennis.config.Serve`).
    design : StrokeDesign, optional
        The strokes' demonstrations and DMPs
        (:class:`~ladips.tasks.table_tennis.config.StrokeDesign`).
    scoring : Scoring, optional
        Targets, joint penalty, flight time, reaching
        (:class:`~ladips.tasks.table_tennis.config.Scoring`).
    initial_std : array, shape (9,)
        Standard deviations of the initial policy (:meth:`initial_policy`): 0.25 m for the base's
        x (it must explore the whole ±0.425 m range of arrival points), 0.1 m for its y and z,
        0.1 rad for the arm's joints (docs/table_tennis.md, "Initial policy").
    simulator : {"fast", "mujoco"}
        The simulator of :meth:`evaluate`: the fast analytic ball model (default) or the MuJoCo
        reference scene (:class:`~ladips.tasks.table_tennis.mujoco_simulation.MujocoTableTennis`;
        its details add ``diverged`` and ``sim_warning``).
    threads : int
        Threads of MuJoCo's batched rollouts (``simulator="mujoco"``).

    Notes
    -----
    The groups' values are also attributes of the task: :attr:`ball`, :attr:`robot`, ``dt``,
    ``restitution``, ``launch_position``, ``racket_start``, ``arrival_time``, ``arrival_range``
    (arrays), ``aim``, ``return_time``, ``base_weight``, ``stroke_time``, ``targets`` (P, 2),
    ``joint_penalty``, ``max_flight_time``, ``reach_radius``, ``reach_share``.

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

    @refuse_physics
    def __init__(
        self,
        *,
        ball: BallPhysics | None = None,
        robot: Robot | None = None,
        serve: Serve | None = None,
        design: StrokeDesign | None = None,
        scoring: Scoring | None = None,
        initial_std: Sequence[float] = (0.25, 0.1, 0.1) + (0.1,) * 6,
        simulator: Simulator = "fast",
        threads: int = 1,
    ) -> None:
        self.ball = BallPhysics() if ball is None else ball
        self.robot = Robot() if robot is None else robot
        self.serve = Serve() if serve is None else serve
        self.design = StrokeDesign() if design is None else design
        self.scoring = Scoring() if scoring is None else scoring
        self._read_serve(self.serve)
        self._read_scoring(self.scoring)
        self.initial_std = check_array(initial_std, "initial_std", (9,))
        if np.any(self.initial_std <= 0):
            raise ValueError(f"initial_std must be > 0, got {initial_std!r}")
        self.simulator = check_choice(simulator, "simulator", SIMULATORS)
        self.threads = check_count(threads, "threads")
        self._mujoco_scene: MujocoTableTennis | None = None
        self.restitution = self.ball.restitution
        self.dt = self.ball.dt
        self._design_strokes(self.design)
        self._launch = LaunchTable(
            self.ball,
            self.launch_position,
            self.racket_start,
            float(self.arrival_range[0]),
            self.arrival_time,
        )
        self.context_low, self.context_high = self._context_bounds()

    def _read_serve(self, serve: Serve) -> None:
        self.launch_position = check_array(serve.launch_position, "launch_position", (3,))
        self.racket_start = check_array(serve.racket_start, "racket_start", (3,))
        self.arrival_time = float(serve.arrival_time)
        self.arrival_range = check_array(serve.arrival_range, "arrival_range", (3,))

    def _read_scoring(self, scoring: Scoring) -> None:
        self.targets = check_array(scoring.targets, "targets", (None, 2))
        if self.targets.shape[0] < 1:
            raise ValueError("targets must hold at least one point")
        self.joint_penalty = float(scoring.joint_penalty)
        self.max_flight_time = float(scoring.max_flight_time)
        self.reach_radius = float(scoring.reach_radius)
        self.reach_share = float(scoring.reach_share)

    def _design_strokes(self, design: StrokeDesign) -> None:
        """The DMPs and the two strokes (:func:`~.strokes.design_stroke`), affine in their goals."""
        self.aim = check_array(design.aim, "aim", (2,))
        self.return_time = float(design.return_time)
        self.base_weight = float(design.base_weight)
        self.stroke_time = float(design.stroke_time)
        if self.arrival_time >= self.stroke_time:
            raise ValueError(
                f"arrival_time must be < stroke_time = {self.stroke_time}, got {self.arrival_time!r}"
            )
        self.dmp = DMP(
            9,
            design.n_basis,
            execution_time=self.stroke_time,
            dt=self.dt,
            alpha_s=design.alpha_s,
            int_dt=self.dt / 2,
        )
        self.n_basis = self.dmp.n_basis
        self.times = self.dmp.times
        self.n_steps = self.dmp.n_steps  # control steps of a stroke (T = n_steps + 1 grid points)
        # one BLAS thread, so that the task is the same wherever it is built
        with threadpool_limits(limits=1):
            self.strokes: tuple[Stroke, ...] = tuple(
                design_stroke(
                    name,
                    physics=self.ball,
                    robot=self.robot,
                    dmp=self.dmp,
                    launch_position=self.launch_position,
                    racket_start=self.racket_start,
                    arrival_time=self.arrival_time,
                    aim=self.aim,
                    return_time=self.return_time,
                    base_weight=self.base_weight,
                    restitution=self.restitution,
                    regularization=design.regularization,
                )
                for name in STROKE_NAMES
            )
        self._offset = np.stack([s.offset[0] for s in self.strokes])  # (2, T, 9)
        self._gain = self.strokes[0].gain[0].copy()  # (T,)
        self._offset_vel = np.stack([s.offset[1] for s in self.strokes])
        self._gain_vel = self.strokes[0].gain[1].copy()

    def __repr__(self) -> str:
        return f"TableTennis(dim_context=3, dim_theta=9, strokes={STROKE_NAMES})"

    @property
    def mujoco_scene(self) -> MujocoTableTennis:
        """The MuJoCo reference scene of this task (built on first use)."""
        if self._mujoco_scene is None:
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

    def ball_velocities(self, contexts: np.ndarray) -> np.ndarray:
        """The initial ball velocities (n, 3) of contexts (n, dx): here the contexts themselves."""
        return check_array(contexts, "contexts", (None, 3))

    def contexts_at(self, arrival: np.ndarray) -> np.ndarray:
        """The contexts of the serves that arrive at the points ``arrival`` (n, 3): their launch
        velocities."""
        return self.launch_velocities(arrival)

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
        contexts = check_array(contexts, "contexts", (None, self.dim_context))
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

    def evaluate(
        self, contexts: np.ndarray, thetas: np.ndarray, components: np.ndarray | None = None
    ) -> np.ndarray:
        """Rewards of a batch of strokes, shape (n,): :meth:`evaluate_details` without details."""
        return self.evaluate_details(contexts, thetas, components)[0]

    def evaluate_details(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        components: np.ndarray | None = None,
        *,
        paths: bool = False,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Rewards and details of a batch of strokes.

        Parameters
        ----------
        contexts : array, shape (n, dx)
            The serves: initial ball velocities (dx = 3; :meth:`ball_velocities` of a subclass's
            contexts).
        thetas : array, shape (n, 9)
            DMP goals.
        components : int array, shape (n,)
            Sub-policy index of every sample (required): stroke = component mod 2.
        paths : bool
            Also return whole trajectories (for pictures; slower).

        Returns
        -------
        rewards : array, shape (n,)
        details : dict
            ``hit`` (n,) bool; ``hit_time`` (n,) (NaN if no hit); ``landing`` (n, 2) where the ball
            landed on the table after the hit (either half; NaN if it did not); ``landed`` (n,) bool
            (on the opponent's half); ``nearest_target`` (n,) int (index into :attr:`targets` for a
            ball landed on the opponent's half, else −1); ``target_distance`` (n,) (distance to the
            nearest target of the landing or crossing point, NaN for a miss); ``outcome`` (n,) int
            (index into :data:`~ladips.tasks.table_tennis.outcome.OUTCOMES`); ``joint_violation``
            (n,); ``miss_distance`` (n,) (smallest ball–racket distance after the bounce);
            ``stroke`` (n,) int; ``ball_velocity_after_hit`` (n, 3) (NaN without a hit);
            ``valid_incoming`` (n,) bool.
            With ``paths``: ``times`` (P,), ``ball_path`` (n, P, 3) on the grid ``times`` (P covers the
            stroke and ``max_flight_time`` after it; frozen after the ball landed or hit the net),
            ``joint_positions`` (n, T, 9), ``racket_centre`` and ``racket_normal`` (n, T, 3) on the
            stroke's grid :attr:`times`.
        """
        contexts, thetas, components = self._check(contexts, thetas, components)
        velocities = self.ball_velocities(contexts)
        if self.simulator == "mujoco":
            return self.mujoco_scene.evaluate_details(velocities, thetas, components, paths=paths)
        return self._evaluate_fast(velocities, thetas, components, paths=paths)

    # ------------------------------------------------------------------ the fast simulator

    def _evaluate_fast(
        self, contexts: np.ndarray, thetas: np.ndarray, components: np.ndarray, *, paths: bool
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """:meth:`evaluate_details` with the analytic ball model on checked inputs."""
        n = contexts.shape[0]
        strokes = self.stroke_of(components)
        n_pre = self.n_steps + (round(self.max_flight_time / self.dt) if paths else 0)
        launch = np.broadcast_to(self.launch_position, (n, 3))
        pre = self.ball.fly(launch, contexts, n_pre, mode="incoming", record=True)
        ball, ball_vel, valid_in, k_bounce = self._incoming(launch, contexts, pre)
        hit, first, frac, miss_distance, violation = self._first_contact(
            ball, thetas, strokes, k_bounce
        )
        hit_time = np.full(n, np.nan)
        v_after = np.full((n, 3), np.nan)
        landing = np.full((n, 2), np.nan)
        cross = np.full((n, 2), np.nan)
        landed_any = np.zeros(n, dtype=bool)
        net = np.zeros(n, dtype=bool)
        post: Flight | None = None
        idx = np.flatnonzero(hit)
        if idx.size:
            s, kg = frac[idx], first[idx]  # where in its interval, and the interval's grid step
            t_hit = (kg + s) * self.dt
            hit_time[idx] = t_hit
            p_hit, v_new = self._hit(
                ball[idx, kg], ball_vel[idx, kg], thetas[idx], strokes[idx], kg, s
            )
            v_after[idx] = v_new
            post = self._outgoing(p_hit, v_new, kg, t_hit, record=paths)
            ev, xy = post.event, post.event_position[:, :2]
            landed_any[idx] = ev == EVENT_LANDED
            landing[idx[ev == EVENT_LANDED]] = xy[ev == EVENT_LANDED]
            net[idx] = ev == EVENT_NET
            cross[idx] = np.where((ev == 0)[:, None], post.position[:, :2], xy)
        outcome = stroke_outcome(hit, landed_any, landing[:, 1], net)
        rewards, details = stroke_details(
            hit=hit,
            hit_time=hit_time,
            outcome=outcome,
            landing=landing,
            cross=cross,
            miss_distance=miss_distance,
            violation=violation,
            strokes=strokes,
            velocity_after_hit=v_after,
            valid_incoming=valid_in,
            targets=self.targets,
            joint_penalty=self.joint_penalty,
        )
        if paths:
            details.update(self._paths(launch, pre, post, idx, first, thetas, components))
        return rewards, details

    def _incoming(
        self, launch: np.ndarray, contexts: np.ndarray, pre: Flight
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The ball before the hit on the stroke's grid (it depends on the context only): positions
        and velocities (n, T, 3), whether it bounced once on the robot's half without touching the
        net (n,), and the first grid step after that bounce (n,; T if none)."""
        T = self.n_steps + 1
        ball = np.concatenate([launch[:, None], pre.path[:, : T - 1]], axis=1)
        ball_vel = np.concatenate([contexts[:, None], pre.path_velocity[:, : T - 1]], axis=1)
        bounced = np.isfinite(pre.first_bounce_time)
        with np.errstate(invalid="ignore"):
            valid_in = bounced & (pre.first_bounce_position[:, 1] < 0) & (pre.event != EVENT_NET)
        # contact before the bounce is not simulated
        k_bounce = np.where(valid_in, np.ceil(np.nan_to_num(pre.first_bounce_time) / self.dt), T)
        k_bounce = np.minimum(k_bounce.astype(np.int64), T)
        return ball, ball_vel, valid_in, k_bounce

    def _first_contact(
        self, ball: np.ndarray, thetas: np.ndarray, strokes: np.ndarray, k_bounce: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The strokes (affine in the goals) and their first contact, in one compiled pass: hit
        (n,) bool, the grid step of the hit's interval (n,) int, where in it (n,; in [0, 1]), the
        miss distance and the joint-limit violation (n,)."""
        n = ball.shape[0]
        hit = np.zeros(n, dtype=bool)
        first = np.zeros(n, dtype=np.int64)
        frac = np.zeros(n)
        miss_distance = np.zeros(n)
        violation = np.zeros(n)
        rb = self.robot
        par = np.array([rb.upper_arm, rb.forearm, rb.hand, self.ball.radius, rb.racket_radius])
        contact_kernel(
            ball,
            self._offset,
            self._gain,
            thetas,
            strokes,
            k_bounce,
            par,
            rb.lower,
            rb.upper,
            hit,
            first,
            frac,
            miss_distance,
            violation,
        )
        return hit, first, frac, miss_distance, violation

    def _hit(
        self,
        p: np.ndarray,
        v: np.ndarray,
        thetas: np.ndarray,
        strokes: np.ndarray,
        kg: np.ndarray,
        s: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The ball's position (m, 3) and velocity after the racket's impulse at the hits: the ball
        integrated exactly from grid step ``kg`` for ``s`` of a step (state ``p``, ``v``), the
        racket at the linearly interpolated joint state."""
        T = self.n_steps + 1
        p_hit, v_hit = rk4_step(p, v, s * self.dt, self.ball.gravity, self.ball.drag)
        kh = np.minimum(kg + 1, T - 1)
        q_lo = self._offset[strokes, kg] + self._gain[kg, None] * thetas
        q_hi = self._offset[strokes, kh] + self._gain[kh, None] * thetas
        q_hit = q_lo + s[:, None] * (q_hi - q_lo)
        qd_lo = self._offset_vel[strokes, kg] + self._gain_vel[kg, None] * thetas
        qd_hi = self._offset_vel[strokes, kh] + self._gain_vel[kh, None] * thetas
        qd_hit = qd_lo + s[:, None] * (qd_hi - qd_lo)
        state = self.robot.forward_kinematics(q_hit, qd_hit)
        side = np.sign(np.sum((p_hit - state.centre) * state.normal, axis=1))
        side[side == 0] = 1.0
        n_face = side[:, None] * state.normal  # towards the ball
        contact = p_hit - self.ball.radius * n_face
        v_p = state.point_velocity(contact)
        return p_hit, racket_impulse(v_hit, n_face, v_p, self.restitution)

    def _outgoing(
        self,
        p_hit: np.ndarray,
        v_new: np.ndarray,
        kg: np.ndarray,
        t_hit: np.ndarray,
        *,
        record: bool,
    ) -> Flight:
        """The returned balls' flight, the whole batch at once, aligned with the global grid."""
        first_step = (kg + 1) * self.dt - t_hit
        first_step = np.where(first_step <= 1e-12, self.dt, first_step)
        return self.ball.fly(
            p_hit,
            v_new,
            round(self.max_flight_time / self.dt),
            mode="outgoing",
            start_time=t_hit,
            first_step=first_step,
            record=record,
        )

    def _paths(
        self,
        launch: np.ndarray,
        pre: Flight,
        post: Flight | None,
        idx: np.ndarray,
        first: np.ndarray,
        thetas: np.ndarray,
        components: np.ndarray,
    ) -> dict[str, np.ndarray]:
        """The ``paths`` details of :meth:`evaluate_details`: the ball's path from its launch (the
        returned ball's after a hit) and the robot's."""
        P = pre.path.shape[1] + 1
        path = np.concatenate([launch[:, None], pre.path], axis=1)  # (n, P, 3)
        if post is not None and idx.size:
            j = np.arange(P)[None, :] - (first[idx][:, None] + 1)  # post-hit step index
            ok = j >= 0  # past the post-hit flight's end: its last (frozen) state
            jj = np.clip(j, 0, max(post.path.shape[1] - 1, 0))
            post_path = np.take_along_axis(post.path, jj[..., None], axis=1)
            sub = path[idx]
            sub[ok] = post_path[ok]
            path[idx] = sub
        q = self.joint_trajectories(thetas, components)[0]
        centre, normal = self.robot.racket_pose(q)
        return {
            "times": self.dt * np.arange(P),
            "ball_path": path,
            "joint_positions": q,
            "racket_centre": centre,
            "racket_normal": normal,
        }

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
        policy: GaussianMixturePolicy | LocalExpertsPolicy,
        out: str | os.PathLike,
        rng: np.random.Generator,
        *,
        prefix: str = "",
        animate: bool = True,
        title: str = "",
    ) -> list[Path]:
        """Paper Fig. 3 and an animation of a policy's strokes, ``title`` naming the policy (e.g.
        its learner and trial): see :func:`ladips.tasks.table_tennis.draw.draw_figures` (a local
        mixture of experts is drawn in its softmax form, ``as_mixture``)."""
        return _draw.draw_figures(
            self,
            as_mixture(policy),
            out,
            check_rng(rng),
            prefix=prefix,
            animate=animate,
            title=title,
        )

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
        return _draw.render_subpolicies(
            self, policy, check_rng(rng), out_dir, width=width, height=height
        )
