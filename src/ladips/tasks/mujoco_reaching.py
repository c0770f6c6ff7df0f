r"""The reaching arm in MuJoCo: PD + feed-forward tracking inside the simulation, batched rollouts
with ``mujoco.rollout`` on several threads, and the simulation's health (docs/tasks.md §3.1).

:class:`MujocoArm` runs the same controller as :meth:`PlanarArm.track
<ladips.tasks.arm.PlanarArm.track>` — only the physics differs, so the two agreeing checks the
fast physics:

* **PD in the simulation.** ``mujoco.rollout`` is open-loop (a control vector per physics step), so
  the feedback must be part of the model: :meth:`PlanarArm.to_mjcf` with ``servo=(kp, kd)`` adds
  fixed tendons along the eigenvectors u_k of the (symmetric, full) gain matrices and a ``general``
  actuator on each, with force λ_k (ctrl − u_kᵀ q) (``biasprm = (0, −λ_k, 0)``) or
  μ_k (ctrl − u_kᵀ q̇). They sum to K_p (q^d − q) + K_d (q̇^d − q̇) and are evaluated by MuJoCo at
  every 1 ms step from the current state.
* **Controls per physics step.** The position targets u_kᵀ q^d are the desired state extrapolated
  cubically from the last control step, the velocity targets are taken half a step earlier, and
  the feed-forward torque (motors) is interpolated linearly between control steps — exactly the
  fast physics' servo (docs/tasks.md §3).
* **Feed-forward.** ID(q^d, q̇^d, q̈^d) = M(q^d) q̈^d + h(q^d, q̇^d) of the desired trajectory,
  computed batched by :meth:`PlanarArm.inverse_dynamics`, which equals MuJoCo's ``mj_inverse``
  on these states (tests/tasks/test_reaching_mujoco.py checks it) — ``mj_inverse`` itself takes
  one state per call, a Python loop over every step of every rollout.
* **Integrator.** ``Euler`` (semi-implicit, actuator forces explicit) at ``control_dt / substeps``
  = 1 ms, as the fast physics.

**Health** (the helpers of :mod:`ladips.tasks.mujoco_health`, shared with the table tennis
scene). MuJoCo handles a diverging simulation by itself: a bad position, velocity, acceleration
or control (``mjWARN_BADQPOS``, ``BADQVEL``, ``BADQACC``, ``BADCTRL``: NaN, inf or above 10¹⁰)
raises a warning counter in ``data.warning``, and by default resets the data to the model's
reference pose — here q = 0, the arm upright with the end effector *on the red point*: a
silently reset rollout would score well. ``mujoco.rollout`` resets its ``MjData`` for every rollout
(only the last one's counters survive), so the warnings cannot be read per rollout from the data;
instead, when a step raises one of these warnings, ``mujoco.rollout`` stops that rollout and repeats
its last state for the remaining steps, so its **time stops advancing**. :meth:`MujocoArm.track`
therefore

1. disables the auto-reset (``mjDSBL_AUTORESET``): the state of the step that raised the warning
   stays what it was (NaN, huge), never a plausible reset pose;
2. appends one padding step (the last control held), so that a warning in the last real step also
   shows as a stall;
3. flags a rollout as ``warned`` when its time column (part of ``mjSTATE_FULLPHYSICS``) ever fails to
   advance by one time step, the warning having fired at the last step that did advance;
4. and, as the fast physics, when its state at a control step is non-finite or a joint is faster
   than ``max_velocity``.

Such a rollout is ``diverged``: its state is frozen at its last healthy control step (velocity 0),
never NaN, and the task gives it ``worst_reward``. The tests check this detection against
``data.warning`` read step by step with a plain ``mj_step`` loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validation import check_array, check_count, check_positive
from .arm import PlanarArm
from .mujoco_health import LazySimulation, checked_rollout, freeze, unhealthy_steps

__all__ = ["MujocoArm", "MujocoTrackingResult"]

_CHUNK = 128
"""Rollouts per ``mujoco.rollout`` call (bounds the control and state arrays to ~10 MB each)."""


@dataclass(frozen=True)
class MujocoTrackingResult:
    """Joint trajectories of a batch of rollouts simulated by MuJoCo.

    Attributes
    ----------
    positions, velocities : array, shape (n, T, 3)
        At control steps 0..T−1; frozen at the last healthy control step (velocity 0) from the
        first unhealthy one on.
    diverged : bool array, shape (n,)
        Unhealthy: ``warned``, a non-finite state or a joint speed above ``max_velocity``.
    warned : bool array, shape (n,)
        MuJoCo raised a bad-state or bad-control warning (the rollout's time stopped advancing).
    """

    positions: np.ndarray
    velocities: np.ndarray
    diverged: np.ndarray
    warned: np.ndarray


class MujocoArm(LazySimulation):
    """PD + feed-forward tracking of a :class:`~ladips.tasks.arm.PlanarArm` in MuJoCo.

    Parameters
    ----------
    arm : PlanarArm
    kp, kd : array, shape (3, 3) or (3,)
        Symmetric PD gain matrices (a (3,) array is diagonal).
    control_dt : float
        Control step in s.
    substeps : int
        MuJoCo steps per control step (time step ``control_dt / substeps``).
    max_velocity : float
        Joint speed (rad/s) above which a rollout counts as diverged.
    threads : int
        Threads of ``mujoco.rollout`` (1: on the calling thread).
    markers : array, shape (P, 2), optional
        Points shown as red spheres when rendering.

    Notes
    -----
    The MuJoCo model, its data and the thread pool are built on first use and not pickled (a
    pickled copy builds its own).
    """

    def __init__(
        self,
        arm: PlanarArm,
        kp: np.ndarray,
        kd: np.ndarray,
        *,
        control_dt: float = 0.01,
        substeps: int = 10,
        max_velocity: float = 100.0,
        threads: int = 1,
        markers: np.ndarray | None = None,
    ) -> None:
        if not isinstance(arm, PlanarArm):
            raise ValueError(f"arm must be a PlanarArm, got {type(arm).__name__}")
        self.arm = arm
        self.kp = arm._gain(kp, "kp")
        self.kd = arm._gain(kd, "kd")
        self.control_dt = check_positive(control_dt, "control_dt")
        self.substeps = check_count(substeps, "substeps")
        self.timestep = self.control_dt / self.substeps
        self.max_velocity = check_positive(max_velocity, "max_velocity")
        self.threads = check_count(threads, "threads")
        self.markers = None if markers is None else check_array(markers, "markers", (None, 2))
        self.xml = arm.to_mjcf(
            timestep=self.timestep,
            integrator="Euler",
            markers=self.markers,
            servo=(self.kp, self.kd),
        )
        _, self._p_modes = np.linalg.eigh(0.5 * (self.kp + self.kp.T))
        _, self._d_modes = np.linalg.eigh(0.5 * (self.kd + self.kd.T))
        self._sim: dict[str, Any] | None = None

    def __repr__(self) -> str:
        return f"MujocoArm(timestep={self.timestep:g}, threads={self.threads})"

    # ------------------------------------------------------------------ controls

    def controls(
        self, q_des: np.ndarray, qd_des: np.ndarray, qdd_des: np.ndarray, feed_forward: np.ndarray
    ) -> np.ndarray:
        """The control vector of every MuJoCo step, shape (n, (T − 1) substeps, 9).

        Motors: the feed-forward interpolated linearly between control steps; ``kp{k}``: u_kᵀ of
        the desired position extrapolated cubically from the last control step (with the jerk
        between control steps); ``kd{k}``: u_kᵀ of the desired velocity half a step earlier (the
        semi-implicit Euler velocity's time), as :meth:`PlanarArm.track`.

        Parameters
        ----------
        q_des, qd_des, qdd_des, feed_forward : array, shape (n, T, 3)
        """
        S, h = self.substeps, self.timestep
        q0, v0, a0 = q_des[:, :-1], qd_des[:, :-1], qdd_des[:, :-1]  # (n, T−1, 3)
        jerk = (qdd_des[:, 1:] - a0) / self.control_dt
        s = (np.arange(S) * h)[None, None, :, None]  # (1, 1, S, 1)
        r = s - 0.5 * h
        u = (np.arange(S) / S)[None, None, :, None]
        q0, v0, a0, jerk = (x[:, :, None, :] for x in (q0, v0, a0, jerk))
        position = q0 + s * (v0 + s * (0.5 * a0 + s * jerk / 6.0))
        velocity = v0 + r * (a0 + 0.5 * r * jerk)
        ff0 = feed_forward[:, :-1, None, :]
        ff = ff0 + u * (feed_forward[:, 1:, None, :] - ff0)
        n, steps = q_des.shape[0], (q_des.shape[1] - 1) * S
        out = np.concatenate(
            [ff, position @ self._p_modes, velocity @ self._d_modes], axis=-1
        )  # (n, T−1, S, 9)
        return out.reshape(n, steps, 9)

    # ------------------------------------------------------------------ rollouts

    def track(
        self,
        q_des: np.ndarray,
        qd_des: np.ndarray,
        qdd_des: np.ndarray,
        feed_forward: np.ndarray | None = None,
        *,
        q0: np.ndarray | None = None,
        qd0: np.ndarray | None = None,
        controls: np.ndarray | None = None,
    ) -> MujocoTrackingResult:
        """Track desired joint trajectories in MuJoCo (batched ``mujoco.rollout``).

        Parameters
        ----------
        q_des, qd_des, qdd_des : array, shape (n, T, 3)
            Desired positions, velocities and accelerations at the control steps.
        feed_forward : array, shape (n, T, 3), optional
            Default ``arm.inverse_dynamics(q_des, qd_des, qdd_des)``.
        q0, qd0 : array, shape (n, 3), optional
            Initial state (default: the desired one at step 0).
        controls : array, shape (n, (T − 1) substeps, 9), optional
            The MuJoCo controls themselves instead of :meth:`controls` (fault injection in tests).

        Returns
        -------
        MujocoTrackingResult
        """
        q_des = check_array(q_des, "q_des")
        if q_des.ndim != 3 or q_des.shape[2] != 3 or q_des.shape[1] < 2:
            raise ValueError(f"q_des must have shape (n, T ≥ 2, 3), got {q_des.shape}")
        n, T, _ = q_des.shape
        qd_des = check_array(qd_des, "qd_des", q_des.shape)
        qdd_des = check_array(qdd_des, "qdd_des", q_des.shape)
        steps = (T - 1) * self.substeps
        if controls is None:
            if feed_forward is None:
                feed_forward = self.arm.inverse_dynamics(q_des, qd_des, qdd_des)
            feed_forward = check_array(feed_forward, "feed_forward", q_des.shape)
        else:
            controls = np.asarray(controls, dtype=float)  # may hold NaN on purpose
            if controls.shape != (n, steps, 9):
                raise ValueError(f"controls must have shape {(n, steps, 9)}, got {controls.shape}")
        q0 = q_des[:, 0] if q0 is None else np.asarray(q0, dtype=float)
        qd0 = qd_des[:, 0] if qd0 is None else np.asarray(qd0, dtype=float)
        if q0.shape != (n, 3) or qd0.shape != (n, 3):
            raise ValueError(f"q0 and qd0 must have shape {(n, 3)}, got {q0.shape}, {qd0.shape}")
        positions = np.empty((n, T, 3))
        velocities = np.empty((n, T, 3))
        warned = np.zeros(n, dtype=bool)
        for lo in range(0, n, _CHUNK):  # chunks of rollouts, each one batched call
            rows = slice(lo, min(n, lo + _CHUNK))
            if controls is None:
                assert feed_forward is not None
                ctrl = self.controls(q_des[rows], qd_des[rows], qdd_des[rows], feed_forward[rows])
            else:
                ctrl = controls[rows]
            pos, vel, warn = self._rollout(q0[rows], qd0[rows], ctrl)
            positions[rows], velocities[rows], warned[rows] = pos, vel, warn
        return self._health(positions, velocities, warned)

    def _rollout(
        self, q0: np.ndarray, qd0: np.ndarray, ctrl: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One ``mujoco.rollout`` call: states at the control steps and the warned flag."""
        m, S, nstep = q0.shape[0], self.substeps, ctrl.shape[1]
        initial = np.concatenate([np.zeros((m, 1)), q0, qd0], axis=1)
        state, _, first_bad_step = checked_rollout(
            self._built(), initial, ctrl, nstep, self.timestep
        )
        warned = first_bad_step < nstep
        picks = np.arange(S - 1, ctrl.shape[1], S)  # state after each control step
        q = np.concatenate([q0[:, None], state[:, picks, 1:4]], axis=1)
        qd = np.concatenate([qd0[:, None], state[:, picks, 4:7]], axis=1)
        steps_done = np.concatenate([[-1], picks])  # step whose result each control step shows
        bad = steps_done[None, :] >= first_bad_step[:, None]  # (m, T)
        q[bad] = np.nan  # frozen below
        return q, qd, np.asarray(warned, dtype=bool)

    def _health(
        self, positions: np.ndarray, velocities: np.ndarray, warned: np.ndarray
    ) -> MujocoTrackingResult:
        """Freeze every rollout at its last healthy control step (the fast physics' rule)."""
        bad = unhealthy_steps(
            positions, velocities, speed=velocities, max_speed=self.max_velocity
        )  # (n, T)
        diverged = bad.any(axis=1) | warned
        positions, velocities = freeze(positions, velocities, bad)
        return MujocoTrackingResult(positions, velocities, diverged, warned)
