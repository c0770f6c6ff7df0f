r"""The table tennis scene in MuJoCo: the reference simulator of the analytic ball model
(docs/table_tennis.md, "MuJoCo reference scene").

:func:`scene_mjcf` generates the MJCF from the task's own parameters (one source of truth): the
table (a box whose top is at ``table_height``), the net (a thin box in the plane y = 0 with its
overhang), the ball (a free sphere of ``ball_radius`` and ``ball_mass`` with the inertia of a thin
shell, 2/3 m r²) and the robot of :class:`~ladips.tasks.table_tennis.robot.Robot` — three slide
joints carrying the shoulder, the shoulder's R_z R_x R_y hinges, the upper arm along local y, the
elbow's R_x, the forearm roll R_y, the wrist R_x and a round racket (a thin cylinder of
``racket_radius``, its axis the face normal, local z) at ``hand`` from the wrist. In the zero pose
the arm points along +y, face up, exactly as :meth:`Robot.racket_pose`.

**Contacts** are explicit ``<pair>`` elements (every geom has ``contype = conaffinity = 0``):
ball–table, ball–net and ball–racket, each with direct ``solref`` values (−stiffness, −damping) and
a constant impedance (``solimp`` 0.99). A linear spring-damper contact of damping ratio ζ has the
restitution exp(−πζ/√(1 − ζ²)); the damping of :data:`TABLE_CONTACT` and :data:`RACKET_CONTACT`
was tuned (bisection on drop and at-rest racket tests at the task's impact speeds) so that the
measured restitutions are 0.88 and 0.78. The racket contact is frictionless (``condim`` 1), as the
analytic impulse. The table's tangential factors (0.68, 0.72) come from friction: MuJoCo's soft
friction with an elliptic cone and a coefficient that never saturates (μ = 1) acts like a viscous
friction on the contact point's slip — the tangential factor is then nearly independent of the
impact's angle, unlike Coulomb sliding — and its damping (``solreffriction``) is tuned to give
0.72 on the main direction of play (y). MuJoCo's friction is isotropic in the contact plane, so x
gets 0.72 too (residual 0.04 against 0.68, on |v_x| < 1 m/s). The table's friction spins the ball;
the analytic model is spin-free, but without a Magnus force (below) and with a frictionless racket
the spin changes nothing until the landing.

**Air drag**: MuJoCo's ellipsoid fluid model on the ball's geom. For a sphere its quadratic
("blunt") drag is a = −ρ C_blunt π r² ‖v‖ v / m, so ρ = 1.2 kg/m³ (air) and
C_blunt = C_d m / (ρ π r²) give the analytic C_d exactly; its virtual-mass term adds a lift
ρ V/2 · ω × v on a spinning ball that a Magnus coefficient of 0.5 cancels exactly (the tests check
both); slender, angular and Kutta coefficients are 0, viscosity 0.

**Tracking: PD + inverse-dynamics feed-forward inside the simulation.** Per joint three actuators:
a motor carrying the feed-forward torque, a position servo kp (q^d − q) (``general``,
``biasprm = (0, −kp, 0)``) and a velocity servo kd (q̇^d − q̇). ``mujoco.rollout`` is open-loop, so
the feedback must be part of the model; the desired trajectory of a DMP stroke is known in advance
(affine in its goals), so every control vector of every step is computed before the rollout. The
feed-forward is the robot's inverse dynamics M(q^d) q̈^d + h(q^d, q̇^d) computed batched over all
states by :meth:`MujocoTableTennis.inverse_dynamics` (recursive Newton–Euler on the compiled
model's bodies; equal to ``mj_inverse``, which takes one state per call — checked in the tests). The
gains are set per joint from the joint's inertia at the start pose, kp = M_jj ω², kd = 2 M_jj ω
(critically damped, ω = 300 rad/s); with ``implicitfast`` the damping is implicit and ω·Δt ≪ 1
keeps the explicit stiffness stable. The ball's 2.7 g hardly disturbs the robot, so the racket
follows the stroke to well under a millimetre.

**Integration**: ``implicitfast`` at 0.5 ms (a contact lasts about 6 ms at the table and 3 ms at the
racket, so 6–12 steps resolve it; at 1 ms the measured restitution scatters by ±0.03 with the
impact's phase within a step).

**Health**: the helpers of :mod:`ladips.tasks.mujoco_health` (shared with the reaching arm) — auto-reset disabled, one
padding step, a rollout whose time stops advancing raised a bad-state or bad-control warning
(``mujoco.rollout`` stops a rollout on ``mjWARN_BADQACC``, ``BADQVEL``, ``BADQPOS``, ``BADCTRL``);
also a non-finite state, a ball faster than ``max_ball_speed`` or a joint faster than
``max_joint_speed``. Such a rollout is never scored: ``details["diverged"]``, the worst reward, no
hit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..._validation import check_count, check_positive
from ..mujoco_health import LazySimulation, build_simulation, checked_rollout, unhealthy_steps
from ..render import import_mujoco

if TYPE_CHECKING:
    from .task import TableTennis

__all__ = [
    "RACKET_CONTACT",
    "TABLE_CONTACT",
    "MujocoRollouts",
    "MujocoTableTennis",
    "compare_simulators",
    "following_strokes",
    "scene_mjcf",
]

#: ball–table contact: (stiffness 1/s², damping 1/s, friction coefficient, friction damping 1/s)
TABLE_CONTACT = (252525.0, 38.72, 1.0, 161.6)
#: ball–racket contact: (stiffness 1/s², damping 1/s), frictionless
RACKET_CONTACT = (1010101.0, 146.9)
#: ball–net contact: (stiffness, damping): critically damped, the ball stops
NET_CONTACT = (252525.0, 1005.0)
AIR_DENSITY = 1.2
TRACKING_OMEGA = 300.0
WORST_REWARD = -12.0
"""Reward of an unhealthy rollout: a miss with the analytic model's fallback distance of 10 m."""

_SOLIMP = "0.99 0.99 0.001"
_CHUNK = 48
_RACKET_HALF_THICKNESS = 0.002
_NET_HALF_THICKNESS = 0.002
_BODIES = (
    "base_x",
    "base_y",
    "base_z",
    "shoulder_yaw",
    "shoulder_pitch",
    "upper_arm",
    "elbow",
    "forearm",
    "wrist",
)
_MASSES = (8.0, 8.0, 4.0, 0.6, 0.6, 1.6, 0.8, 1.0, 0.25)  # kg, the last with the racket (0.17)


def _fmt(*values: float) -> str:
    return " ".join(f"{float(v):.12g}" for v in values)


def scene_mjcf(task: TableTennis, *, timestep: float = 5e-4) -> str:
    """The MJCF of the scene (table, net, ball, robot, contacts, actuators, sensors) of a task.

    Parameters
    ----------
    task : TableTennis
        Its ``physics`` (ball, table, net, drag, gravity) and ``robot`` (geometry) are used.
    timestep : float
        MuJoCo's time step (s, at most 1 ms).

    Returns
    -------
    str
    """
    timestep = check_positive(timestep, "timestep")
    if timestep > 1e-3:
        raise ValueError(f"timestep must be ≤ 1 ms, got {timestep!r}")
    ph, rb = task.physics, task.robot
    r, m = ph.radius, ph.mass
    hl, hw, th = 0.5 * ph.table_length, 0.5 * ph.table_width, ph.table_height
    shell = 2.0 / 3.0 * m * r * r
    c_blunt = ph.drag * m / (AIR_DENSITY * np.pi * r * r)
    l1, l2, l3, R = rb.upper_arm, rb.forearm, rb.hand, rb.racket_radius
    kt, bt, mu, bf = TABLE_CONTACT
    kr, br = RACKET_CONTACT
    kn, bn = NET_CONTACT
    none = 'contype="0" conaffinity="0"'

    def rod(length: float, mass: float, radius: float) -> str:  # a link along local y
        i_perp = mass * (3 * radius**2 + length**2) / 12.0
        return (
            f'<inertial pos="0 {length / 2:.12g} 0" mass="{mass}" '
            f'diaginertia="{_fmt(i_perp, 0.5 * mass * radius**2, i_perp)}"/>'
            f'<geom type="capsule" fromto="0 0 0 0 {length:.12g} 0" size="{radius}" {none} '
            'rgba="0.55 0.55 0.6 1"/>'
        )

    point = '<inertial pos="0 0 0" mass="{}" diaginertia="{} {} {}"/>'
    jn = ["base_x", "base_y", "base_z", "shoulder_yaw", "shoulder_pitch", "shoulder_roll"]
    jn += ["elbow", "forearm_roll", "wrist"]
    racket_mass = 0.17
    hand_mass = _MASSES[8] - racket_mass
    i_hand = hand_mass * l3**2 / 12.0
    # hand rod (COM at l3/2) + racket disc (at l3): combined inertia about the combined COM
    y_c = (hand_mass * 0.5 * l3 + racket_mass * l3) / _MASSES[8]
    i_disc_xy, i_disc_z = racket_mass * R**2 / 4.0, racket_mass * R**2 / 2.0
    ix = i_hand + hand_mass * (0.5 * l3 - y_c) ** 2 + i_disc_xy + racket_mass * (l3 - y_c) ** 2
    iz = i_hand + hand_mass * (0.5 * l3 - y_c) ** 2 + i_disc_xy + racket_mass * (l3 - y_c) ** 2
    iz += i_disc_z - i_disc_xy  # the disc's axis is local z
    iy = i_disc_xy + 1e-5
    xml = f"""<mujoco model="ladips_table_tennis">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{timestep:.12g}" gravity="0 0 {-ph.gravity:.12g}" integrator="implicitfast"
          cone="elliptic" density="{AIR_DENSITY}" viscosity="0"/>
  <visual><global offwidth="1280" offheight="960"/></visual>
  <worldbody>
    <light pos="0 -1 4" dir="0 0.3 -1"/>
    <geom name="floor" type="plane" size="4 4 0.1" rgba="0.8 0.8 0.8 1" {none}/>
    <geom name="table" type="box" size="{_fmt(hw, hl, 0.02)}" pos="0 0 {th - 0.02:.12g}"
          rgba="0.1 0.3 0.6 1" {none}/>
    <geom name="net" type="box" size="{
        _fmt(hw + ph.net_overhang, _NET_HALF_THICKNESS, 0.5 * ph.net_height)
    }"
          pos="0 0 {th + 0.5 * ph.net_height:.12g}" rgba="0.9 0.9 0.9 0.6" {none}/>
    <site name="net_zone" type="box" size="{
        _fmt(hw + ph.net_overhang + 0.01, 0.01, 0.5 * ph.net_height + 0.004)
    }"
          pos="0 0 {th + 0.5 * ph.net_height + 0.006:.12g}" rgba="0 0 0 0"/>
    <body name="{_BODIES[0]}">
      <joint name="{jn[0]}" type="slide" axis="1 0 0"/>
      {point.format(_MASSES[0], 1, 1, 1)}
      <body name="{_BODIES[1]}">
        <joint name="{jn[1]}" type="slide" axis="0 1 0"/>
        {point.format(_MASSES[1], 1, 1, 1)}
        <body name="{_BODIES[2]}">
          <joint name="{jn[2]}" type="slide" axis="0 0 1"/>
          {point.format(_MASSES[2], 0.02, 0.02, 0.02)}
          <geom type="sphere" size="0.06" rgba="0.3 0.3 0.3 1" {none}/>
          <body name="{_BODIES[3]}">
            <joint name="{jn[3]}" type="hinge" axis="0 0 1"/>
            {point.format(_MASSES[3], 0.002, 0.002, 0.002)}
            <body name="{_BODIES[4]}">
              <joint name="{jn[4]}" type="hinge" axis="1 0 0"/>
              {point.format(_MASSES[4], 0.002, 0.002, 0.002)}
              <body name="{_BODIES[5]}">
                <joint name="{jn[5]}" type="hinge" axis="0 1 0"/>
                {rod(l1, _MASSES[5], 0.04)}
                <body name="{_BODIES[6]}" pos="0 {l1:.12g} 0">
                  <joint name="{jn[6]}" type="hinge" axis="1 0 0"/>
                  {point.format(_MASSES[6], 0.002, 0.002, 0.002)}
                  <body name="{_BODIES[7]}">
                    <joint name="{jn[7]}" type="hinge" axis="0 1 0"/>
                    {rod(l2, _MASSES[7], 0.03)}
                    <body name="{_BODIES[8]}" pos="0 {l2:.12g} 0">
                      <joint name="{jn[8]}" type="hinge" axis="1 0 0"/>
                      <inertial pos="0 {y_c:.12g} 0" mass="{_MASSES[8]}"
                                diaginertia="{_fmt(ix, iy, iz)}"/>
                      <geom type="capsule" fromto="0 0 0 0 {l3 - R:.12g} 0" size="0.015"
                            rgba="0.55 0.55 0.6 1" {none}/>
                      <geom name="racket" type="cylinder" pos="0 {l3:.12g} 0"
                            size="{_fmt(R, _RACKET_HALF_THICKNESS)}" rgba="0.8 0.1 0.1 1" {none}/>
                      <site name="racket_centre" pos="0 {l3:.12g} 0" size="0.005"/>
                      <site name="racket_zone" type="cylinder" pos="0 {l3:.12g} 0"
                            size="{_fmt(R + 0.01, _RACKET_HALF_THICKNESS + 0.01)}" rgba="0 0 0 0"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="ball" pos="{_fmt(*task.launch_position)}">
      <freejoint name="ball"/>
      <inertial pos="0 0 0" mass="{m:.12g}" diaginertia="{_fmt(shell, shell, shell)}"/>
      <geom name="ball" type="sphere" size="{r:.12g}" rgba="1 0.6 0.1 1" {none}
            fluidshape="ellipsoid" fluidcoef="{c_blunt:.12g} 0 0 0 0.5"/>
    </body>
  </worldbody>
  <contact>
    <pair name="ball_table" geom1="ball" geom2="table" condim="3" friction="{mu} {mu} 0 0 0"
          solref="{_fmt(-kt, -bt)}" solreffriction="-1 {-bf:.12g}" solimp="{_SOLIMP}"/>
    <pair name="ball_racket" geom1="ball" geom2="racket" condim="1"
          solref="{_fmt(-kr, -br)}" solimp="{_SOLIMP}"/>
    <pair name="ball_net" geom1="ball" geom2="net" condim="1"
          solref="{_fmt(-kn, -bn)}" solimp="{_SOLIMP}"/>
  </contact>
  <actuator>
{chr(10).join(f'    <motor name="ff_{j}" joint="{j}"/>' for j in jn)}
{chr(10).join(f'    <general name="kp_{j}" joint="{j}" biastype="affine"/>' for j in jn)}
{chr(10).join(f'    <general name="kd_{j}" joint="{j}" biastype="affine"/>' for j in jn)}
  </actuator>
  <sensor>
    <touch name="racket_touch" site="racket_zone"/>
    <touch name="net_touch" site="net_zone"/>
  </sensor>
</mujoco>
"""
    return xml


@dataclass(frozen=True)
class MujocoRollouts:
    """Simulated strokes (states on the physics steps that matter, events).

    Attributes
    ----------
    ball : array, shape (n, S, 3)
        Ball centre after every physics step (S = all simulated steps; frozen after a stop).
    ball_velocity : array, shape (n, S, 3)
    time : array, shape (S,)
        Time after each step.
    joints : array, shape (n, T, 9)
        Robot joint positions at the stroke's control grid.
    racket_touch, net_touch : bool array, shape (n, S)
        A ball contact with the racket / net in that step.
    warned : bool array, shape (n,)
        MuJoCo raised a bad-state or bad-control warning.
    diverged : bool array, shape (n,)
        Unhealthy (``warned``, non-finite, too fast).
    """

    ball: np.ndarray
    ball_velocity: np.ndarray
    time: np.ndarray
    joints: np.ndarray
    racket_touch: np.ndarray
    net_touch: np.ndarray
    warned: np.ndarray
    diverged: np.ndarray


class MujocoTableTennis(LazySimulation):
    """The task's rollouts simulated by MuJoCo (see the module docstring).

    Parameters
    ----------
    task : TableTennis
    timestep : float
        MuJoCo's step (s); must divide the task's control step ``task.dt``.
    threads : int
        Threads of ``mujoco.rollout`` (1: the calling thread).
    max_ball_speed, max_joint_speed : float
        Speeds (m/s; m/s or rad/s) above which a rollout counts as diverged.
    post_segment : float
        Length (s) of each continuation after the stroke, run only for balls still flying.
    """

    def __init__(
        self,
        task: TableTennis,
        *,
        timestep: float = 5e-4,
        threads: int = 1,
        max_ball_speed: float = 60.0,
        max_joint_speed: float = 200.0,
        post_segment: float = 0.3,
    ) -> None:
        self.task = task
        self.timestep = check_positive(timestep, "timestep")
        ratio = task.dt / self.timestep
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"timestep must divide the control step {task.dt}, got {timestep!r}")
        self.substeps = round(ratio)
        self.threads = check_count(threads, "threads")
        self.max_ball_speed = check_positive(max_ball_speed, "max_ball_speed")
        self.max_joint_speed = check_positive(max_joint_speed, "max_joint_speed")
        self.post_segment = check_positive(post_segment, "post_segment")
        self.xml = scene_mjcf(task, timestep=self.timestep)
        self._offset_acc = np.stack([s.offset[2] for s in task.strokes])  # (2, T, 9)
        self._gain_acc = task.strokes[0].gain[2].copy()
        self._sim: dict[str, Any] | None = None

    def __repr__(self) -> str:
        return f"MujocoTableTennis(timestep={self.timestep:g}, threads={self.threads})"

    # ------------------------------------------------------------------ the model

    def _make_simulation(self) -> dict[str, Any]:
        """:func:`~ladips.tasks.mujoco_health.build_simulation`, then the servo gains."""
        sim = build_simulation(self.xml, self.threads)
        mj, model = sim["mujoco"], sim["model"]
        ball_q = int(model.jnt_qposadr[model.joint("ball").id])
        ball_v = int(model.jnt_dofadr[model.joint("ball").id])
        if ball_q != 9 or ball_v != 9:
            raise RuntimeError("unexpected joint layout (robot first, then the ball)")
        bodies = [model.body(b).id for b in _BODIES]
        if not np.allclose(model.body_quat[bodies], [1, 0, 0, 0]):
            raise RuntimeError("robot bodies must not be rotated in the reference pose")
        # gains from the joints' inertia at the forehand's start pose
        data = mj.MjData(model)
        data.qpos[:9] = self.task.strokes[0].offset[0, 0] + self.task.strokes[0].gain[0, 0] * (
            self.task.strokes[0].goal
        )
        mj.mj_forward(model, data)
        M = np.zeros((model.nv, model.nv))
        mj.mj_fullM(model, data, M)
        inertia = np.diag(M)[:9]
        w = TRACKING_OMEGA
        kp, kd = inertia * w * w, 2.0 * inertia * w
        model.actuator_gainprm[9:18, 0] = kp
        model.actuator_biasprm[9:18, :3] = np.stack([0 * kp, -kp, 0 * kp], axis=1)
        model.actuator_gainprm[18:27, 0] = kd
        model.actuator_biasprm[18:27, :3] = np.stack([0 * kd, 0 * kd, -kd], axis=1)
        return {
            **sim,
            "bodies": bodies,
            "kp": kp,
            "kd": kd,
            "racket_touch": int(model.sensor_adr[model.sensor("racket_touch").id]),
            "net_touch": int(model.sensor_adr[model.sensor("net_touch").id]),
        }

    # ------------------------------------------------------------------ dynamics

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Joint forces of the robot for given states and accelerations (recursive Newton–Euler,
        batched over all states; equals ``mj_inverse`` of the robot without contacts).

        Parameters
        ----------
        q, qd, qdd : array, shape (..., 9)

        Returns
        -------
        array, shape (..., 9)
        """
        sim = self._built()
        model = sim["model"]
        shape = np.shape(q)
        q, qd, qdd = (np.asarray(a, dtype=float).reshape(-1, 9) for a in (q, qd, qdd))
        N = q.shape[0]
        R = np.broadcast_to(np.eye(3), (N, 3, 3))
        o = np.zeros((N, 3))
        w = np.zeros((N, 3))
        al = np.zeros((N, 3))
        a = np.broadcast_to(-model.opt.gravity, (N, 3)).copy()  # gravity as base acceleration
        frames = []
        for i, b in enumerate(sim["bodies"]):
            j = int(model.body_jntadr[b])
            z = R @ model.jnt_axis[j]  # (N, 3) world axis
            d = R @ model.body_pos[b]
            if int(model.jnt_type[j]) == int(sim["mujoco"].mjtJoint.mjJNT_SLIDE):
                r = d + z * q[:, i, None]
                a = (
                    a
                    + np.cross(al, r)
                    + np.cross(w, np.cross(w, r))
                    + 2.0 * np.cross(w, z * qd[:, i, None])
                    + z * qdd[:, i, None]
                )
                o = o + r
            else:
                a = a + np.cross(al, d) + np.cross(w, np.cross(w, d))
                o = o + d
                al = al + z * qdd[:, i, None] + np.cross(w, z * qd[:, i, None])
                w = w + z * qd[:, i, None]
                c, s = np.cos(q[:, i]), np.sin(q[:, i])
                R = R @ _axis_rotation(model.jnt_axis[j], c, s)
            c_w = R @ model.body_ipos[b]
            a_c = a + np.cross(al, c_w) + np.cross(w, np.cross(w, c_w))
            rot_i = np.empty((3, 3))
            sim["mujoco"].mju_quat2Mat(rot_i.ravel(), model.body_iquat[b])
            I_loc = rot_i @ np.diag(model.body_inertia[b]) @ rot_i.T
            I_w = R @ I_loc @ np.swapaxes(R, 1, 2)
            mass = float(model.body_mass[b])
            F = mass * a_c
            Nc = np.einsum("nij,nj->ni", I_w, al) + np.cross(w, np.einsum("nij,nj->ni", I_w, w))
            frames.append((o.copy(), z, c_w, F, Nc, int(model.jnt_type[j])))
        tau = np.empty((N, 9))
        f_next = np.zeros((N, 3))
        n_next = np.zeros((N, 3))
        o_next = None
        slide = int(sim["mujoco"].mjtJoint.mjJNT_SLIDE)
        for i in range(8, -1, -1):
            o_i, z, c_w, F, Nc, jtype = frames[i]
            lever = np.zeros_like(o_i) if o_next is None else o_next - o_i
            f = F + f_next
            n = Nc + np.cross(c_w, F) + n_next + np.cross(lever, f_next)
            tau[:, i] = np.sum(z * (f if jtype == slide else n), axis=1)
            f_next, n_next, o_next = f, n, o_i
        return tau.reshape(shape)

    def desired(
        self, thetas: np.ndarray, components: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired joint positions, velocities and accelerations of the strokes, (n, T, 9) each."""
        q, qd = self.task.joint_trajectories(thetas, components)
        s = self.task.stroke_of(np.asarray(components, dtype=np.int64))
        qdd = self._offset_acc[s] + self._gain_acc[None, :, None] * np.asarray(thetas)[:, None]
        return q, qd, qdd

    def controls(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """The control vector of every MuJoCo step of the stroke, shape (n, (T − 1) S, 27).

        Feed-forward (motors, ``ff_*``) interpolated linearly between control steps; position
        targets (``kp_*``) by cubic Hermite interpolation of (q, q̇) on the control grid, velocity
        targets (``kd_*``) its derivative, each at the start of the MuJoCo step.

        Parameters
        ----------
        q, qd, qdd : array, shape (n, T, 9)
        """
        S, dt = self.substeps, self.task.dt
        n, T, _ = q.shape
        ff = self.inverse_dynamics(q, qd, qdd)
        u = (np.arange(S) / S)[None, None, :, None]  # (1, 1, S, 1)
        q0, q1 = q[:, :-1, None], q[:, 1:, None]
        v0, v1 = qd[:, :-1, None] * dt, qd[:, 1:, None] * dt
        h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
        h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
        pos = h00 * q0 + h10 * v0 + h01 * q1 + h11 * v1
        vel = (
            (6 * u**2 - 6 * u) * q0
            + (3 * u**2 - 4 * u + 1) * v0
            + (-6 * u**2 + 6 * u) * q1
            + (3 * u**2 - 2 * u) * v1
        ) / dt
        f0 = ff[:, :-1, None]
        force = f0 + u * (ff[:, 1:, None] - f0)
        out = np.concatenate([force, pos, vel], axis=-1)  # (n, T−1, S, 27)
        return out.reshape(n, (T - 1) * S, 27)

    # ------------------------------------------------------------------ rollouts

    def _rollout(
        self, initial: np.ndarray, ctrl: np.ndarray, nstep: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`~ladips.tasks.mujoco_health.checked_rollout` on this scene: states
        (m, nstep, 1 + nq + nv), sensors (m, nstep, ns) and the first step that raised a warning
        (``nstep`` if none)."""
        state, sensor, first_bad = checked_rollout(
            self._built(), initial, ctrl, nstep, self.timestep
        )
        return state, sensor, np.maximum(first_bad, 0)

    def simulate(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        components: np.ndarray,
        *,
        controls: np.ndarray | None = None,
        initial: np.ndarray | None = None,
    ) -> MujocoRollouts:
        """Simulate the strokes: the stroke itself, then (for balls hit and still flying) the
        flight in segments of ``post_segment`` up to ``max_flight_time`` after the stroke's end.

        Parameters
        ----------
        contexts : array, shape (n, 3)
        thetas : array, shape (n, 9)
        components : int array, shape (n,)
        controls : array, shape (n, (T − 1) S, 27), optional
            The MuJoCo controls themselves (fault injection in tests).
        initial : array, shape (n, 1 + nq + nv), optional
            Initial MuJoCo states (time, qpos, qvel) instead of the stroke's start and the launch.

        Returns
        -------
        MujocoRollouts
        """
        sim = self._built()
        model = sim["model"]
        task = self.task
        n = contexts.shape[0]
        T, S = task.n_steps + 1, self.substeps
        q, qd, qdd = self.desired(thetas, components)
        nstate = 1 + model.nq + model.nv
        if initial is None:
            initial = np.zeros((n, nstate))
            initial[:, 1:10] = q[:, 0]
            initial[:, 10:13] = task.launch_position
            initial[:, 13] = 1.0
            initial[:, 1 + model.nq : 10 + model.nq] = qd[:, 0]
            initial[:, 10 + model.nq : 13 + model.nq] = contexts
        initial = np.asarray(initial, dtype=float)
        steps = (T - 1) * S
        if controls is not None:
            controls = np.asarray(controls, dtype=float)  # may hold NaN on purpose
            if controls.shape != (n, steps, 27):
                raise ValueError(f"controls must have shape {(n, steps, 27)}, got {controls.shape}")
        hold = np.concatenate(
            [self.inverse_dynamics(q[:, -1], 0 * qd[:, -1], 0 * qd[:, -1]), q[:, -1], qd[:, -1]],
            axis=1,
        )  # (n, 27): the follow-through pose, held
        n_seg = max(1, int(np.ceil(task.max_flight_time / self.post_segment)))
        seg_steps = round(self.post_segment / self.timestep)
        total = steps + n_seg * seg_steps
        ball = np.full((n, total, 3), np.nan)
        ball_v = np.full((n, total, 3), np.nan)
        racket = np.zeros((n, total), dtype=bool)
        net = np.zeros((n, total), dtype=bool)
        joints = np.empty((n, T, 9))
        first_bad = np.full(n, total)
        last = np.empty((n, nstate))
        ir, inet = sim["racket_touch"], sim["net_touch"]
        picks = np.arange(S - 1, steps, S)
        nq = model.nq
        for lo in range(0, n, _CHUNK):  # chunks of rollouts, each one batched call
            rows = slice(lo, min(n, lo + _CHUNK))
            if controls is None:
                ctrl = self.controls(q[rows], qd[rows], qdd[rows])
            else:
                ctrl = controls[rows]
            state, sensor, bad = self._rollout(initial[rows], ctrl, steps)
            ball[rows, :steps] = state[:, :, 10:13]
            ball_v[rows, :steps] = state[:, :, 10 + nq : 13 + nq]
            racket[rows, :steps] = sensor[:, :, ir] > 0
            net[rows, :steps] = sensor[:, :, inet] > 0
            joints[rows] = np.concatenate([initial[rows, None, 1:10], state[:, picks, 1:10]], 1)
            first_bad[rows] = np.where(bad < steps, bad, total)
            last[rows] = state[:, -1]
        # continue the balls that were hit in the stroke and have not stopped yet
        hit = racket[:, :steps].any(axis=1)
        active = hit & (first_bad == total)
        for k in range(n_seg):
            a0 = steps + k * seg_steps
            idx = np.flatnonzero(active & ~self._stopped(ball[:, :a0], net[:, :a0]))
            if not idx.size:
                break
            for lo in range(0, idx.size, _CHUNK):
                sel = idx[lo : lo + _CHUNK]
                state, sensor, bad = self._rollout(last[sel], hold[sel, None], seg_steps)
                cols = slice(a0, a0 + seg_steps)
                ball[sel, cols] = state[:, :, 10:13]
                ball_v[sel, cols] = state[:, :, 10 + nq : 13 + nq]
                racket[sel, cols] = sensor[:, :, ir] > 0
                net[sel, cols] = sensor[:, :, inet] > 0
                first_bad[sel] = np.where(bad < seg_steps, a0 + bad, first_bad[sel])
                last[sel] = state[:, -1]
        time = self.timestep * np.arange(1, total + 1)
        warned = first_bad < total
        speed = np.linalg.norm(ball_v, axis=2)
        # steps never simulated (the ball's flight had ended) hold NaN: not unhealthy
        speed = np.where(np.isnan(ball).all(axis=2), np.nan_to_num(speed, nan=0.0), speed)
        fast_ball = unhealthy_steps(speed=speed[..., None], max_speed=self.max_ball_speed)
        bad_joint = unhealthy_steps(joints).any(axis=1) | unhealthy_steps(
            speed=np.diff(joints, axis=1) / task.dt, max_speed=self.max_joint_speed
        ).any(axis=1)
        diverged = warned | fast_ball.any(axis=1) | bad_joint
        return MujocoRollouts(ball, ball_v, time, joints, racket, net, warned, diverged)

    def _stopped(self, ball: np.ndarray, net: np.ndarray) -> np.ndarray:
        """Balls whose flight already ended: net contact or centre below the contact height."""
        zc = self.task.physics.contact_height
        with np.errstate(invalid="ignore"):
            low = np.nan_to_num(ball[:, -1, 2], nan=-1.0) < zc - 0.05
        return net.any(axis=1) | low

    # ------------------------------------------------------------------ evaluation

    def evaluate(
        self,
        contexts: np.ndarray,
        thetas: np.ndarray,
        components: np.ndarray,
        return_details: bool = False,
        *,
        paths: bool = False,
        controls: np.ndarray | None = None,
        initial: np.ndarray | None = None,
    ) -> np.ndarray | tuple[np.ndarray, dict[str, np.ndarray]]:
        """Rewards and details as :meth:`TableTennis.evaluate`, simulated by MuJoCo.

        Details add ``diverged`` (n,) bool (unhealthy: never scored, reward
        :data:`WORST_REWARD` minus the joint penalty, no hit) and ``sim_warning`` (n,) bool
        (MuJoCo raised a bad-state or bad-control warning). ``controls`` and ``initial`` as
        :meth:`simulate` (fault injection). ``hit_time`` is the first MuJoCo step with a
        ball–racket contact; ``landing`` the point where the returned ball's centre crosses the
        contact height (interpolated within the step).
        """
        from .task import _LANDED, _MISS, _NET, _OUT, _OWN, stroke_rewards

        task = self.task
        ph = task.physics
        n = contexts.shape[0]
        T = task.n_steps + 1
        strokes = task.stroke_of(components)
        sim = self.simulate(contexts, thetas, components, controls=controls, initial=initial)
        ball, vel, time = sim.ball, sim.ball_velocity, sim.time
        total = time.size
        S = self.substeps
        steps_stroke = (T - 1) * S
        zc, hl, hw = ph.contact_height, 0.5 * ph.table_length, 0.5 * ph.table_width
        z = np.nan_to_num(ball[:, :, 2], nan=-np.inf)
        down = (z[:, :-1] >= zc) & (z[:, 1:] < zc)  # crossing between steps j and j + 1
        down = np.concatenate([np.zeros((n, 1), dtype=bool), down], axis=1)  # at step j
        frac = np.zeros((n, total))
        with np.errstate(invalid="ignore", divide="ignore"):
            frac[:, 1:] = (z[:, :-1] - zc) / (z[:, :-1] - z[:, 1:])
        prev = np.concatenate([ball[:, :1], ball[:, :-1]], axis=1)
        cross_xy = prev[:, :, :2] + np.nan_to_num(frac)[..., None] * (ball - prev)[:, :, :2]
        on_table = (np.abs(cross_xy[:, :, 0]) <= hw) & (np.abs(cross_xy[:, :, 1]) <= hl)
        step = np.arange(total)[None, :]
        # the bounce before the hit
        first_down = np.where(down.any(axis=1), down.argmax(axis=1), total)
        rows = np.arange(n)
        fd = np.minimum(first_down, total - 1)
        bounce_xy = cross_xy[rows, fd]
        valid_in = (first_down < total) & on_table[rows, fd] & (bounce_xy[:, 1] < 0)
        net_before = (sim.net_touch & (step <= first_down[:, None])).any(axis=1)
        valid_in &= ~net_before
        # the hit: the first racket contact after the bounce, within the stroke
        after_bounce = step > first_down[:, None]
        touch = sim.racket_touch & after_bounce & (step < steps_stroke)
        hit = touch.any(axis=1) & valid_in & ~sim.diverged
        k_hit = np.where(hit, touch.argmax(axis=1), total)
        hit_time = np.where(hit, self.timestep * k_hit, np.nan)
        # end of the racket contact: the first step after the hit without it
        released = ~sim.racket_touch & (step > k_hit[:, None])
        k_rel = np.where(released.any(axis=1), released.argmax(axis=1), total - 1)
        v_after = np.where(hit[:, None], vel[rows, k_rel], np.nan)
        # after the hit: net, then landing / out at the first downward crossing of the plane
        post = step > k_rel[:, None]
        down_post = down & post
        k_down = np.where(down_post.any(axis=1), down_post.argmax(axis=1), total)
        net_post = sim.net_touch & post
        k_net = np.where(net_post.any(axis=1), net_post.argmax(axis=1), total)
        limit = k_hit + round(task.max_flight_time / self.timestep)
        kd_ = np.minimum(k_down, total - 1)
        landed_any = hit & (k_down < k_net) & (k_down < limit) & on_table[rows, kd_]
        xy_down = cross_xy[rows, kd_]
        is_net = hit & (k_net <= k_down) & (k_net < limit) & (k_net < total)
        outcome = np.full(n, _MISS)
        outcome[hit] = _OUT
        outcome[landed_any & (xy_down[:, 1] >= 0)] = _LANDED
        outcome[landed_any & (xy_down[:, 1] < 0)] = _OWN
        outcome[is_net] = _NET
        landing = np.where(landed_any[:, None], xy_down, np.nan)
        k_net_c = np.minimum(k_net, total - 1)
        last_ok = np.minimum(np.where(np.isfinite(ball[:, :, 0]), step, 0).max(axis=1), limit)
        last_ok = np.minimum(last_ok, total - 1)
        cross = np.where(
            is_net[:, None],
            ball[rows, k_net_c, :2],
            np.where((k_down < total)[:, None], xy_down, ball[rows, last_ok, :2]),
        )
        cross = np.where(hit[:, None], cross, np.nan)
        # miss distance on the control grid after the bounce (until the hit)
        grid = np.arange(T) * S - 1  # state after the step ending at each grid time
        ball_grid = np.concatenate([ball[:, :1] * np.nan, ball[:, grid[1:]]], axis=1)
        centre, _ = task.robot.racket_pose(np.nan_to_num(sim.joints))
        dist = np.linalg.norm(ball_grid - centre, axis=2)
        k_b = np.ceil(first_down / S)
        k_h = np.where(hit, k_hit / S, T)
        window = (np.arange(T)[None] >= k_b[:, None]) & (np.arange(T)[None] <= k_h[:, None])
        with np.errstate(invalid="ignore"):
            miss = np.where(window & np.isfinite(dist), dist, np.inf).min(axis=1)
        q_des = task.joint_trajectories(thetas, components)[0]
        violation = task.robot.limit_violation(q_des)
        landed = outcome == _LANDED
        rewards, target_distance, nearest = stroke_rewards(
            hit,
            landed,
            cross,
            miss,
            violation,
            task.targets,
            task.joint_penalty,
            diverged=sim.diverged,
            worst=WORST_REWARD,
        )
        if not return_details:
            return rewards
        details: dict[str, Any] = {
            "hit": hit,
            "hit_time": hit_time,
            "landing": landing,
            "landed": landed,
            "nearest_target": nearest,
            "target_distance": target_distance,
            "outcome": outcome.astype(np.int64),
            "joint_violation": violation,
            "miss_distance": miss,
            "stroke": strokes,
            "ball_velocity_after_hit": v_after,
            "valid_incoming": valid_in,
            "diverged": sim.diverged,
            "sim_warning": sim.warned,
        }
        if paths:
            P = task.n_steps + round(task.max_flight_time / task.dt) + 1
            j = np.minimum(np.arange(P) * S - 1, total - 1)
            path = ball[:, np.maximum(j, 0)]
            path[:, 0] = task.launch_position
            filled = np.isfinite(path[:, :, 0])
            last = np.maximum.accumulate(np.where(filled, np.arange(P)[None], 0), axis=1)
            path = np.take_along_axis(path, last[..., None], axis=1)
            c_full, n_full = task.robot.racket_pose(sim.joints)
            details.update(
                times=task.dt * np.arange(P),
                ball_path=path,
                joint_positions=sim.joints,
                racket_centre=c_full,
                racket_normal=n_full,
            )
        return rewards, details


def _axis_rotation(axis: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Rotations about a unit axis by angles with cosines c and sines s (N,), shape (N, 3, 3)."""
    x, y, zz = axis
    K = np.array([[0.0, -zz, y], [zz, 0.0, -x], [-y, x, 0.0]])
    out = np.eye(3) + s[:, None, None] * K + (1.0 - c)[:, None, None] * (K @ K)
    return out


def _crossing_velocities(
    z: np.ndarray, v: np.ndarray, level: float
) -> tuple[np.ndarray, np.ndarray]:
    """Velocities (interpolated) where a path first crosses ``level`` downwards and then upwards."""
    zz = z - level
    down = np.flatnonzero((zz[:-1] >= 0) & (zz[1:] < 0))[0]
    up = np.flatnonzero((zz[:-1] < 0) & (zz[1:] >= 0))
    up = up[up > down][0]

    def at(i: int) -> np.ndarray:
        return v[i] + (v[i + 1] - v[i]) * (zz[i] / (zz[i] - zz[i + 1]))

    return at(down), at(up)


def measure_table_bounce(
    scene: MujocoTableTennis, velocity: np.ndarray, *, phases: int = 8
) -> np.ndarray:
    """Measured bounce factors (v′_x/v_x, v′_y/v_y, v′_z/v_z) of a ball hitting the table in MuJoCo.

    The ball starts just above the table (its centre 1 cm above the contact height, at (0.3, −0.6))
    with ``velocity``; the factors compare the velocities where the centre crosses the contact
    height on the way down and up (interpolated within the step), averaged over ``phases``
    start heights spread over one step (the impact's phase within a MuJoCo step).

    Parameters
    ----------
    scene : MujocoTableTennis
    velocity : array, shape (3,)
        Incoming velocity (v_z < 0).

    Returns
    -------
    array, shape (phases, 3)
    """
    mj = import_mujoco()
    model = scene.model
    zc = scene.task.physics.contact_height
    velocity = np.asarray(velocity, dtype=float)
    out = np.empty((phases, 3))
    for p in range(phases):  # a measurement: one ball per phase, stepped one at a time
        data = mj.MjData(model)
        data.qpos[:9] = [0.0, -2.2, 1.4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # racket far away
        data.ctrl[9:18] = data.qpos[:9]
        h0 = 0.01 + (p / phases) * abs(velocity[2]) * scene.timestep
        data.qpos[9:13] = [0.3, -0.6, zc + h0, 1.0]
        data.qvel[9:12] = velocity
        steps = int(0.04 / scene.timestep)
        z, v = np.empty(steps + 1), np.empty((steps + 1, 3))
        z[0], v[0] = data.qpos[11], velocity
        for k in range(steps):
            mj.mj_step(model, data)
            z[k + 1], v[k + 1] = data.qpos[11], data.qvel[9:12]
        v_in, v_out = _crossing_velocities(z, v, zc)
        out[p] = v_out / v_in
    return out


def measure_racket_restitution(
    scene: MujocoTableTennis, speed: float, *, phases: int = 8
) -> np.ndarray:
    """Measured restitution of a ball dropped onto the racket held at rest (face up) in MuJoCo.

    The robot holds its zero arm pose (face up) with the shoulder at (0, −2.2, 0.9), the racket's
    centre at (0, −0.95, 0.9), by its position servos; the ball starts 1 cm above the face with
    the downward ``speed``. Returns −v′_n / v_n at the touching height, one per phase.

    Returns
    -------
    array, shape (phases,)
    """
    mj = import_mujoco()
    model = scene.model
    rb = scene.task.robot
    pose = np.array([0.0, -2.2, 0.9, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    centre, _ = rb.racket_pose(pose)
    level = centre[2] + _RACKET_HALF_THICKNESS + scene.task.physics.radius
    out = np.empty(phases)
    for p in range(phases):
        data = mj.MjData(model)
        data.qpos[:9] = pose
        data.ctrl[:9] = scene.inverse_dynamics(pose, 0 * pose, 0 * pose)
        data.ctrl[9:18] = pose
        h0 = 0.01 + (p / phases) * speed * scene.timestep
        data.qpos[9:13] = [centre[0] + 0.02, centre[1] - 0.01, level + h0, 1.0]
        data.qvel[11] = -speed
        steps = int(0.03 / scene.timestep)
        z, v = np.empty(steps + 1), np.empty((steps + 1, 3))
        z[0], v[0] = data.qpos[11], data.qvel[9:12]
        for k in range(steps):
            mj.mj_step(model, data)
            z[k + 1], v[k + 1] = data.qpos[11], data.qvel[9:12]
        v_in, v_out = _crossing_velocities(z, v, level)
        out[p] = -v_out[2] / v_in[2]
    return out


def following_strokes(
    task: TableTennis, n: int, rng: np.random.Generator, *, noise: float = 0.2
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Strokes that follow the ball: contexts (n, 3), goals (n, 9) and sub-policies (n,) 0 or 1.

    Each ball gets a random stroke's demonstration goals with the base's x goal moved by the
    arrival point's offset (through the DMP's gain at the arrival time), plus ``noise`` ·
    ``initial_std`` · N(0, I): many hits, many near the racket's rim (docs/table_tennis.md,
    "MuJoCo reference scene").
    """
    arrival = task.arrival_points(n, rng)
    contexts = task.launch_velocities(arrival)
    components = rng.integers(0, 2, n)
    thetas = np.stack([s.goal for s in task.strokes])[components]
    gain = task.strokes[0].gain[0][round(task.arrival_time / task.dt)]
    thetas[:, 0] += (arrival[:, 0] - task.racket_start[0]) / gain
    thetas += noise * task.initial_std * rng.standard_normal((n, 9))
    return contexts, thetas, components


def compare_simulators(
    analytic: TableTennis,
    simulated: TableTennis,
    contexts: np.ndarray,
    thetas: np.ndarray,
    components: np.ndarray,
) -> dict[str, Any]:
    """The same strokes in the analytic model and in MuJoCo.

    Returns ``agreement`` (share of strokes both call a hit or both a miss), ``hits`` (analytic,
    MuJoCo), ``landing_difference`` (m, for the balls both land on the table), ``longer`` (mean
    y-offset of MuJoCo's landing from the analytic one, m) and ``diverged`` (MuJoCo rollouts
    flagged unhealthy).
    """
    _, a = analytic.evaluate(contexts, thetas, components, return_details=True)
    _, b = simulated.evaluate(contexts, thetas, components, return_details=True)
    both = np.isfinite(a["landing"][:, 0]) & np.isfinite(b["landing"][:, 0])
    offset = (b["landing"] - a["landing"])[both]
    return {
        "agreement": float(np.mean(a["hit"] == b["hit"])),
        "hits": (int(a["hit"].sum()), int(b["hit"].sum())),
        "landing_difference": np.linalg.norm(offset, axis=1),
        "longer": float(offset[:, 1].mean()) if offset.size else float("nan"),
        "diverged": int(np.sum(b["diverged"])),
    }
