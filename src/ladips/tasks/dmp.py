r"""Dynamical movement primitives, batched over samples and degrees of freedom (docs/tasks.md §2).

One DMP per degree of freedom, formulated as in movement_primitives [2]_ (after Ijspeert et al. [1]_):

.. math::

    \tau^2 \ddot y = \alpha_y \big(\beta_y (g - y) - \tau \dot y\big) + f(s), \qquad
    f(s) = s\, \frac{\sum_k \psi_k(s)\, w_k}{\sum_k \psi_k(s)}, \qquad
    s(t) = e^{-\alpha_s t / \tau},

    \psi_k(s) = \exp\!\big(-h_k (s - c_k)^2\big), \quad c_k = s(t_k), \quad
    t_k = \frac{k\,\tau}{n_\text{basis} - 1}, \quad
    h_k = \frac{-\ln(\text{overlap})}{(c_{k+1} - c_k)^2}, \ h_{n-1} = h_{n-2}.

There is no ``(g − y_0)`` factor in front of the forcing term (with it, a joint whose start equals its
goal could never move). Centres are evenly spaced in *time*, and the phase decay α_s is a parameter: the
planar reaching task uses α_s = 2 (phase e⁻² at the end) so that the last basis functions still matter;
table tennis uses α_s = 3 with 25 basis functions.

Because the transformation system is linear and its inputs (weights, start, start velocity, goal) enter
linearly, on a fixed time grid the whole trajectory is a linear function of them:

.. math::

    (y_t, \dot y_t, \ddot y_t) = M_t \, (w_1, \dots, w_{n_\text{basis}}, y_0, \dot y_0, g).

:class:`DMP` computes the maps ``M_t`` once (by integrating the reference integrator on unit inputs)
and evaluates any number of parameter vectors with one matrix product (:meth:`DMP.rollout`). For fixed
weights, a trajectory is affine in its goal (:meth:`DMP.goal_affine`), which table tennis uses to learn
goals.

Differences to movement_primitives' ``DMP`` (same equations, same basis, same weight scale):

- movement_primitives fixes the phase at the end to 0.01 (``alpha_z = −ln 0.01 ≈ 4.6``); here α_s is a
  parameter. Map parameters by setting its ``forcing_term`` to
  ``ForcingTerm(n_dims, n_basis, τ, 0.0, overlap, alpha_z=α_s)``; the weights are then identical.
- Its RK4 step evaluates the forcing term at ``t, t + Δt/2, t + Δt`` where ``t`` is the *end* of the
  step, i.e. one control step late (for the reaching task's weights at ``dt = 0.01`` that shifts the
  trajectory by ~0.03 rad); its Euler step evaluates it one ``int_dt`` late. This module integrates
  with RK4 on sub-steps of ``int_dt`` with the forcing term at the correct times; it agrees with
  movement_primitives' Euler integrator at ``int_dt = 1e-4`` to ~5e-4 rad on the reaching task.

References
----------
.. [1] Ijspeert, A. J., Nakanishi, J., Hoffmann, H., Pastor, P., Schaal, S. (2013). Dynamical
   movement primitives: learning attractor models for motor behaviors. Neural Computation 25(2),
   328–373.
.. [2] Fabisch, A. (2021). movement_primitives: imitation learning of cartesian motion with movement
   primitives. https://github.com/dfki-ric/movement_primitives
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import check_array, check_count, check_positive

__all__ = ["DMP", "DMPTrajectory"]


@dataclass(frozen=True)
class DMPTrajectory:
    """Positions, velocities and accelerations of a batch of DMPs on the control grid.

    Attributes
    ----------
    times : array, shape (T,)
    positions : array, shape (n, T, n_dims)
    velocities : array, shape (n, T, n_dims)
    accelerations : array, shape (n, T, n_dims)
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray


def _steps(total: float, step: float, name: str) -> int:
    """Number of steps of size ``step`` in ``total``; they must divide evenly."""
    n = round(total / step)
    if n < 1 or abs(n * step - total) > 1e-9 * max(total, 1.0):
        raise ValueError(f"{name} must divide {total} into a whole number of steps, got {step}")
    return n


class DMP:
    r"""A batch of discrete DMPs with ``n_dims`` degrees of freedom on a fixed time grid.

    See the module docstring for the equations.

    Parameters
    ----------
    n_dims : int
        Degrees of freedom (one DMP each).
    n_basis : int
        Basis functions per degree of freedom (≥ 2).
    execution_time : float
        τ, the duration of the movement in seconds.
    dt : float
        Control (output) time step; the grid is ``0, dt, ..., τ`` (``T = τ/dt + 1`` points).
    alpha_y : float
        Spring-damper gain α_y (25).
    beta_y : float, optional
        β_y; default α_y/4 (critically damped).
    alpha_s : float
        Phase decay: s(τ) = exp(−α_s).
    overlap : float
        Value of a basis function at its neighbour's centre (0.8 as in movement_primitives).
    int_dt : float
        Sub-step of the RK4 reference integrator; must divide ``dt``.

    Examples
    --------
    >>> import numpy as np
    >>> dmp = DMP(n_dims=3, n_basis=5, alpha_s=2.0)
    >>> traj = dmp.rollout(np.zeros((4, 3, 5)), start=np.ones((4, 3)), goal=np.zeros((4, 3)))
    >>> traj.positions.shape
    (4, 101, 3)
    """

    def __init__(
        self,
        n_dims: int,
        n_basis: int = 5,
        *,
        execution_time: float = 1.0,
        dt: float = 0.01,
        alpha_y: float = 25.0,
        beta_y: float | None = None,
        alpha_s: float = 2.0,
        overlap: float = 0.8,
        int_dt: float = 1e-3,
    ) -> None:
        if int(n_basis) != n_basis or n_basis < 2:
            raise ValueError(f"n_basis must be an integer ≥ 2, got {n_basis!r}")
        self.n_dims = check_count(n_dims, "n_dims")
        self.n_basis = int(n_basis)
        self.execution_time = check_positive(execution_time, "execution_time")
        self.dt = check_positive(dt, "dt")
        self.alpha_y = check_positive(alpha_y, "alpha_y")
        self.beta_y = self.alpha_y / 4.0 if beta_y is None else check_positive(beta_y, "beta_y")
        self.alpha_s = check_positive(alpha_s, "alpha_s")
        self.overlap = check_positive(overlap, "overlap")
        if self.overlap >= 1.0:
            raise ValueError(f"overlap must be in (0, 1), got {overlap!r}")
        self.int_dt = check_positive(int_dt, "int_dt")
        self.n_steps = _steps(self.execution_time, self.dt, "dt")
        self.n_substeps = _steps(self.dt, self.int_dt, "int_dt")
        self.times = self.dt * np.arange(self.n_steps + 1)
        t_centres = np.linspace(0.0, self.execution_time, self.n_basis)
        self.centres = self.phase(t_centres)
        widths = -np.log(self.overlap) / np.diff(self.centres) ** 2
        self.widths = np.append(widths, widths[-1])
        self._maps: np.ndarray | None = None

    def __repr__(self) -> str:
        return (
            f"DMP(n_dims={self.n_dims}, n_basis={self.n_basis}, "
            f"execution_time={self.execution_time}, dt={self.dt}, alpha_s={self.alpha_s})"
        )

    # ------------------------------------------------------------------ basis

    def phase(self, t: np.ndarray) -> np.ndarray:
        """s(t) = exp(−α_s t / τ), same shape as ``t``."""
        return np.exp(-self.alpha_s * np.asarray(t, dtype=float) / self.execution_time)

    def design_matrix(self, t: np.ndarray) -> np.ndarray:
        """Forcing-term features s ψ_k(s) / Σ_l ψ_l(s), shape (len(t), n_basis), so f = X w."""
        s = self.phase(np.atleast_1d(t))[:, None]
        logits = -self.widths * (s - self.centres) ** 2
        psi = np.exp(logits - logits.max(axis=1, keepdims=True))
        return s * psi / psi.sum(axis=1, keepdims=True)

    # ------------------------------------------------------------------ reference integrator

    def _check_inputs(
        self,
        weights: np.ndarray,
        start: np.ndarray,
        goal: np.ndarray,
        start_velocity: np.ndarray | None,
    ) -> tuple[np.ndarray, ...]:
        weights = check_array(weights, "weights", (None, self.n_dims, self.n_basis))
        n = weights.shape[0]
        start = check_array(start, "start", (n, self.n_dims))
        goal = check_array(goal, "goal", (n, self.n_dims))
        if start_velocity is None:
            start_velocity = np.zeros_like(start)
        else:
            start_velocity = check_array(start_velocity, "start_velocity", (n, self.n_dims))
        return weights, start, goal, start_velocity

    def _acceleration(
        self, y: np.ndarray, v: np.ndarray, goal: np.ndarray, force: np.ndarray
    ) -> np.ndarray:
        tau = self.execution_time
        return (self.alpha_y * (self.beta_y * (goal - y) - tau * v) + force) / tau**2

    def integrate(
        self,
        weights: np.ndarray,
        start: np.ndarray,
        goal: np.ndarray,
        start_velocity: np.ndarray | None = None,
    ) -> DMPTrajectory:
        """Reference: integrate the DMPs step by step (RK4 on sub-steps of ``int_dt``).

        Parameters
        ----------
        weights : array, shape (n, n_dims, n_basis)
        start : array, shape (n, n_dims)
            y₀.
        goal : array, shape (n, n_dims)
            g.
        start_velocity : array, shape (n, n_dims), optional
            ẏ₀ (default 0: start at rest).

        Returns
        -------
        DMPTrajectory
            On the grid :attr:`times`.
        """
        weights, start, goal, start_velocity = self._check_inputs(
            weights, start, goal, start_velocity
        )
        h = self.int_dt
        fine = h * np.arange(self.n_steps * self.n_substeps + 1)
        half = fine[:-1] + 0.5 * h
        f_fine = np.einsum("tk,ndk->tnd", self.design_matrix(fine), weights)
        f_half = np.einsum("tk,ndk->tnd", self.design_matrix(half), weights)
        T = self.n_steps + 1
        pos = np.empty((T, *start.shape))
        vel = np.empty_like(pos)
        acc = np.empty_like(pos)
        y, v = start.copy(), start_velocity.copy()
        for i in range(self.n_steps * self.n_substeps):
            if i % self.n_substeps == 0:
                c = i // self.n_substeps
                pos[c], vel[c] = y, v
                acc[c] = self._acceleration(y, v, goal, f_fine[i])
            k1v = self._acceleration(y, v, goal, f_fine[i])
            k1y = v
            k2v = self._acceleration(y + 0.5 * h * k1y, v + 0.5 * h * k1v, goal, f_half[i])
            k2y = v + 0.5 * h * k1v
            k3v = self._acceleration(y + 0.5 * h * k2y, v + 0.5 * h * k2v, goal, f_half[i])
            k3y = v + 0.5 * h * k2v
            k4v = self._acceleration(y + h * k3y, v + h * k3v, goal, f_fine[i + 1])
            k4y = v + h * k3v
            y = y + h / 6.0 * (k1y + 2 * k2y + 2 * k3y + k4y)
            v = v + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        pos[-1], vel[-1] = y, v
        acc[-1] = self._acceleration(y, v, goal, f_fine[-1])
        return DMPTrajectory(
            self.times.copy(),
            np.moveaxis(pos, 0, 1),
            np.moveaxis(vel, 0, 1),
            np.moveaxis(acc, 0, 1),
        )

    # ------------------------------------------------------------------ linear maps

    @property
    def linear_maps(self) -> np.ndarray:
        """The maps M_t, shape (n_basis + 3, 3, T), computed once and cached (read-only).

        ``maps[c, k, t]`` is the value of quantity k (0 position, 1 velocity, 2 acceleration) at time
        step t for a unit value of input c, the inputs ordered (w_1, …, w_n_basis, y₀, ẏ₀, g).
        """
        if self._maps is None:
            m = self.n_basis + 3
            eye = np.eye(m)
            traj = self._unit_dmp().integrate(
                eye[:, None, : self.n_basis],
                eye[:, None, self.n_basis],
                eye[:, None, self.n_basis + 2],
                start_velocity=eye[:, None, self.n_basis + 1],
            )
            maps = np.stack([traj.positions, traj.velocities, traj.accelerations], axis=1)[..., 0]
            maps.setflags(write=False)
            self._maps = maps
        return self._maps

    def _unit_dmp(self) -> DMP:
        """A one-DoF copy with the same time constants (the maps are the same for every DoF)."""
        return DMP(
            1,
            self.n_basis,
            execution_time=self.execution_time,
            dt=self.dt,
            alpha_y=self.alpha_y,
            beta_y=self.beta_y,
            alpha_s=self.alpha_s,
            overlap=self.overlap,
            int_dt=self.int_dt,
        )

    def rollout(
        self,
        weights: np.ndarray,
        start: np.ndarray,
        goal: np.ndarray,
        start_velocity: np.ndarray | None = None,
    ) -> DMPTrajectory:
        """Trajectories of n parameter vectors by one matrix product with the cached linear maps.

        Same arguments and result as :meth:`integrate` (equal to it up to round-off).
        """
        weights, start, goal, start_velocity = self._check_inputs(
            weights, start, goal, start_velocity
        )
        n = weights.shape[0]
        params = np.concatenate(
            [weights, start[..., None], start_velocity[..., None], goal[..., None]], axis=2
        )  # (n, D, m)
        maps = self.linear_maps
        m, _, T = maps.shape
        out = params.reshape(n * self.n_dims, m) @ maps.reshape(m, 3 * T)
        out = out.reshape(n, self.n_dims, 3, T).transpose(2, 0, 3, 1)  # (3, n, T, D)
        pos, vel, acc = (np.ascontiguousarray(o) for o in out)
        return DMPTrajectory(self.times.copy(), pos, vel, acc)

    def goal_affine(
        self,
        weights: np.ndarray,
        start: np.ndarray,
        start_velocity: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """For fixed weights and start, the trajectory is affine in the goal: q_t = a_t + b_t g.

        Parameters
        ----------
        weights : array, shape (n_dims, n_basis)
        start : array, shape (n_dims,)
        start_velocity : array, shape (n_dims,), optional

        Returns
        -------
        offset : array, shape (3, T, n_dims)
            a_t for position, velocity, acceleration (the trajectory with goal 0).
        gain : array, shape (3, T)
            b_t, the same for every degree of freedom: ``offset + gain[..., None] * g``.
        """
        weights = check_array(weights, "weights", (self.n_dims, self.n_basis))
        start = check_array(start, "start", (self.n_dims,))
        sv = None if start_velocity is None else np.asarray(start_velocity, dtype=float)[None]
        traj = self.rollout(weights[None], start[None], np.zeros((1, self.n_dims)), sv)
        offset = np.stack([traj.positions[0], traj.velocities[0], traj.accelerations[0]])
        return offset, self.linear_maps[-1].copy()

    # ------------------------------------------------------------------ imitation

    def imitate(
        self,
        times: np.ndarray,
        positions: np.ndarray,
        *,
        regularization: float = 1e-8,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r"""Fit the weights to one demonstration by ridge regression.

        Target forces f_t = τ² ÿ_t − α_y(β_y(g − y_t) − τ ẏ_t) with g = y_T, y₀ = y_0 and ẏ, ÿ by
        finite differences (``numpy.gradient``; the final velocity and acceleration set to 0, as in
        movement_primitives); then w = (XᵀX + λI)⁻¹ Xᵀ f with X = :meth:`design_matrix`.

        Parameters
        ----------
        times : array, shape (T,)
            Increasing; the demonstration must last ``execution_time``.
        positions : array, shape (T, n_dims)
        regularization : float
            λ ≥ 0.

        Returns
        -------
        weights : array, shape (n_dims, n_basis)
        start : array, shape (n_dims,)
        goal : array, shape (n_dims,)
        """
        times = check_array(times, "times")
        if times.ndim != 1 or times.size < 3 or np.any(np.diff(times) <= 0):
            raise ValueError("times must be a 1-D increasing array with at least 3 entries")
        positions = check_array(positions, "positions", (times.size, self.n_dims))
        regularization = check_positive(regularization, "regularization", allow_zero=True)
        t = times - times[0]
        if abs(t[-1] - self.execution_time) > 1e-9 * self.execution_time:
            raise ValueError(f"times must span execution_time = {self.execution_time}, got {t[-1]}")
        vel = np.gradient(positions, t, axis=0)
        vel[-1] = 0.0
        acc = np.gradient(vel, t, axis=0)
        acc[-1] = 0.0
        start, goal = positions[0].copy(), positions[-1].copy()
        tau = self.execution_time
        forces = tau**2 * acc - self.alpha_y * (self.beta_y * (goal - positions) - tau * vel)
        X = self.design_matrix(t)
        gram = X.T @ X + regularization * np.eye(self.n_basis)
        weights = np.linalg.solve(gram, X.T @ forces).T
        return weights, start, goal
