r"""Forehand and backhand demonstrations, designed by inverse kinematics and imitated by DMPs.

Each demonstration is built for the *nominal* ball (arrival point = the racket's initial centre, no
context offset) in four steps:

1. **Ball before and after the hit.** The nominal ball arrives at p_a with velocity v_in at the hit time
   t_h = 0.7 s. The wanted return v_out sends it from p_a to the aim point (0, 1.01) on the opponent's
   half (centre at the table's contact height; equidistant from the three targets) in 0.55 s of drag
   flight (Newton, like the launcher).
2. **Racket at the hit.** Racket contact v_out = v_in − (1 + e)((v_in − v_p)·n) n fixes the face normal
   n = (v_out − v_in)/‖v_out − v_in‖ and the normal speed of the racket v_p·n = v_in·n +
   ‖v_out − v_in‖/(1 + e); the racket moves along n (no tangential velocity, no rotation). The
   racket centre is c_h = p_a − r n (the ball touches the face at the face centre).
3. **Poses by inverse kinematics** with a posture preference: the hitting pose minimises
   Σ_i w_i (q_i − q_pref,i)² (w = 1 for the base, 0.05 for the arm: the base stays near its
   preferred place (±0.4, −2.2, 1.1), the arm is nearly free) subject to the centre at c_h and the face normal along ±n (forehand: the
   front face, local +z; backhand: the back face, local −z, and a posture on the other side of the
   ball), inside the joint limits (SLSQP). The start pose has the racket centre at the racket's initial
   position with the same face normal, nearest to the hitting pose. The joint velocity at the hit is
   the weighted least-norm solution of J(q_h) q̇ = (v_p, 0) (base joints weighted ``base_weight`` = 15
   times the arm's, so that the demonstration swings mostly with the arm).
4. **Two quintic segments** per joint: 0 → t_h from the start pose at rest to the hitting pose with
   q̇_h (zero acceleration at both ends), then t_h → 1 s to the follow-through pose
   q_h + ½ (1 − t_h) q̇_h, at rest.

The demonstration (on the DMP's 2 ms grid) is imitated by one DMP per joint (25 basis functions, phase
decay 3, ridge 1e-8, :meth:`ladips.tasks.dmp.DMP.imitate`); the weights then stay fixed, and a stroke is
affine in its goals: q_t = a_t + b_t g (:meth:`ladips.tasks.dmp.DMP.goal_affine`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares, minimize

from .launcher import solve_launch
from .physics import BallPhysics
from .robot import Robot

__all__ = ["STROKE_NAMES", "Stroke", "design_stroke", "quintic", "solve_return"]

STROKE_NAMES = ("forehand", "backhand")

# posture preferences (b_x, b_y, b_z, q1..q6) of the hitting pose; the base on the far side of the ball
_PREFERENCE = {
    "forehand": np.array([-0.4, -2.2, 1.1, -0.8, 0.0, -1.0, 0.8, 0.0, 0.0]),
    "backhand": np.array([0.4, -2.2, 1.1, 0.8, 0.0, 1.0, 0.8, 0.0, 0.0]),
}
_SIDE = {"forehand": 1.0, "backhand": -1.0}


@dataclass(frozen=True)
class Stroke:
    """One designed and imitated stroke.

    Attributes
    ----------
    name : str
    times : array, shape (T,)
        The DMP's control grid (s).
    demonstration : array, shape (T, 9)
        The designed joint trajectory.
    weights : array, shape (9, n_basis)
        Imitated DMP weights (fixed).
    start, goal : array, shape (9,)
        DMP start (the start pose) and the demonstration's goal (the follow-through pose).
    offset : array, shape (3, T, 9)
        a_t of position, velocity, acceleration (the DMP with goal 0).
    gain : array, shape (3, T)
        b_t: the stroke is ``offset + gain[..., None] * g``.
    hit_time : float
    hit_pose, hit_velocity : array, shape (9,)
        Designed q_h, q̇_h.
    """

    name: str
    times: np.ndarray
    demonstration: np.ndarray
    weights: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    offset: np.ndarray
    gain: np.ndarray
    hit_time: float
    hit_pose: np.ndarray
    hit_velocity: np.ndarray

    def positions(self, goals: np.ndarray) -> np.ndarray:
        """Joint trajectories for goals (n, 9): shape (n, T, 9)."""
        return self.offset[0] + self.gain[0][None, :, None] * goals[:, None, :]


def quintic(
    t: np.ndarray,
    t0: float,
    t1: float,
    q0: np.ndarray,
    v0: np.ndarray,
    q1: np.ndarray,
    v1: np.ndarray,
) -> np.ndarray:
    """Quintic from (q0, v0) at t0 to (q1, v1) at t1 with zero acceleration at both ends.

    Parameters
    ----------
    t : array, shape (T,)
    t0, t1 : float
    q0, v0, q1, v1 : array, shape (d,)

    Returns
    -------
    array, shape (T, d)
    """
    D = t1 - t0
    s = ((np.asarray(t, dtype=float) - t0) / D)[:, None]
    h00 = 1 - 10 * s**3 + 15 * s**4 - 6 * s**5
    h10 = s - 6 * s**3 + 8 * s**4 - 3 * s**5
    h01 = 10 * s**3 - 15 * s**4 + 6 * s**5
    h11 = -4 * s**3 + 7 * s**4 - 3 * s**5
    return h00 * q0 + D * h10 * v0 + h01 * q1 + D * h11 * v1


def solve_return(
    physics: BallPhysics,
    position: np.ndarray,
    target: np.ndarray,
    flight_time: float,
    guess: np.ndarray,
    *,
    tol: float = 1e-10,
    max_iter: int = 30,
) -> np.ndarray:
    """Velocity that carries a ball from ``position`` (3,) to ``target`` (3,) in ``flight_time`` (free
    drag flight; Newton with central finite differences)."""
    n_steps = round(flight_time / physics.dt)
    v = np.asarray(guess, dtype=float).copy()
    h = 1e-6
    offsets = np.concatenate([np.zeros((1, 3)), h * np.eye(3), -h * np.eye(3)])
    for _ in range(max_iter):
        trial = v + offsets
        end = physics.fly(np.tile(position, (7, 1)), trial, n_steps, mode="free").position
        res = end[0] - target
        if np.linalg.norm(res) < tol:
            break
        jac = (end[1:4] - end[4:7]).T / (2 * h)
        v = v - np.linalg.solve(jac, res)
    return v


def _ik(
    robot: Robot,
    centre: np.ndarray,
    normal: np.ndarray | None,
    preference: np.ndarray,
    weights: np.ndarray,
    start: np.ndarray,
) -> np.ndarray:
    """Pose nearest the preference (weighted) with the racket centre (and face normal) given."""
    cons = [{"type": "eq", "fun": lambda q: robot.racket_pose(q)[0] - centre}]
    if normal is not None:
        basis = np.linalg.svd(normal[None])[2][1:]  # two unit vectors orthogonal to the normal
        cons.append({"type": "eq", "fun": lambda q: basis @ robot.racket_pose(q)[1]})
        cons.append({"type": "ineq", "fun": lambda q: robot.racket_pose(q)[1] @ normal})
    margin = 0.05 * (robot.upper - robot.lower)
    lo, hi = robot.lower + margin, robot.upper - margin
    bounds = list(zip(lo, hi, strict=True))

    def task_residual(q: np.ndarray) -> np.ndarray:
        c, m = robot.racket_pose(q)
        res = [c - centre]
        if normal is not None:
            res.append(m - normal)
        return np.concatenate([*res, 1e-3 * np.sqrt(weights) * (q - preference)])

    # a feasible start: the task constraints by least squares, barely regularised to the preference
    start = least_squares(task_residual, np.clip(start, lo, hi), bounds=(lo, hi)).x
    result = minimize(
        lambda q: np.sum(weights * (q - preference) ** 2),
        start,
        jac=lambda q: 2 * weights * (q - preference),
        method="SLSQP",
        bounds=bounds,
        constraints=cons,
        options={"ftol": 1e-14, "maxiter": 500},
    )
    q = result.x
    c, n = robot.racket_pose(q)
    bad = np.linalg.norm(c - centre) > 1e-7 or (
        normal is not None and np.linalg.norm(n - normal) > 1e-6
    )
    if bad:  # pragma: no cover - the design is checked by the tests
        raise RuntimeError(f"inverse kinematics failed: {result.message}")
    return q


def design_stroke(
    name: str,
    *,
    physics: BallPhysics,
    robot: Robot,
    dmp,
    launch_position: np.ndarray,
    racket_start: np.ndarray,
    arrival_time: float,
    aim: np.ndarray,
    return_time: float,
    restitution: float,
    base_weight: float,
    regularization: float = 1e-8,
) -> Stroke:
    """Design the forehand or backhand demonstration and imitate it (see the module docstring).

    Parameters
    ----------
    name : {"forehand", "backhand"}
    physics : BallPhysics
    robot : Robot
    dmp : ladips.tasks.dmp.DMP
        9 DoF; its grid is the stroke's (``execution_time`` = the stroke's duration).
    launch_position : array, shape (3,)
    racket_start : array, shape (3,)
        The racket's initial centre = the nominal arrival point.
    arrival_time : float
        t_h.
    aim : array, shape (2,)
        Landing point (x, y) of the nominal return.
    return_time : float
        Flight time of the nominal return.
    restitution : float
    base_weight : float
        Weight of the base joints relative to the arm's in the hit velocity's least-norm solution.
    regularization : float
        Ridge of the imitation.
    """
    if name not in STROKE_NAMES:
        raise ValueError(f"name must be one of {STROKE_NAMES}, got {name!r}")
    v0 = solve_launch(physics, launch_position, racket_start[None], arrival_time)
    n_arr = round(arrival_time / physics.dt)
    flight = physics.fly(np.asarray(launch_position)[None], v0, n_arr, mode="incoming")
    p_a, v_in = flight.position[0], flight.velocity[0]
    target = np.array([aim[0], aim[1], physics.contact_height])
    guess = (target - p_a) / return_time + np.array([0.0, 0.0, 0.5 * physics.gravity * return_time])
    v_out = solve_return(physics, p_a, target, return_time, guess)
    dv = v_out - v_in
    n = dv / np.linalg.norm(dv)
    speed = v_in @ n + np.linalg.norm(dv) / (1.0 + restitution)
    v_p = speed * n
    c_hit = p_a - physics.radius * n
    side = _SIDE[name]
    w = np.where(np.arange(9) < 3, 1.0, 0.05)  # keep the base where preferred, the arm is free
    pref = _PREFERENCE[name]
    q_hit = _ik(robot, c_hit, side * n, pref, w, pref)
    q_start = _ik(robot, np.asarray(racket_start, float), side * n, q_hit, w, q_hit)
    w = np.where(np.arange(9) < 3, base_weight, 1.0)
    J = robot.jacobian(q_hit)
    Winv = np.diag(1.0 / w)
    qd_hit = Winv @ J.T @ np.linalg.solve(J @ Winv @ J.T, np.concatenate([v_p, np.zeros(3)]))
    T = dmp.execution_time
    times = dmp.times
    q_end = q_hit + 0.5 * (T - arrival_time) * qd_hit
    first = times <= arrival_time + 1e-12
    demo = np.empty((times.size, 9))
    zero = np.zeros(9)
    demo[first] = quintic(times[first], 0.0, arrival_time, q_start, zero, q_hit, qd_hit)
    demo[~first] = quintic(times[~first], arrival_time, T, q_hit, qd_hit, q_end, zero)
    weights, start, goal = dmp.imitate(times, demo, regularization=regularization)
    offset, gain = dmp.goal_affine(weights, start)
    for a in (times, demo, weights, start, goal, offset, gain, q_hit, qd_hit):
        a.setflags(write=False)
    return Stroke(
        name, times, demo, weights, start, goal, offset, gain, float(arrival_time), q_hit, qd_hit
    )
