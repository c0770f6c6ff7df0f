"""Tests of the 3-link planar arm: kinematics, dynamics (against MuJoCo), tracking, divergence."""

from __future__ import annotations

import numpy as np
import pytest

from ladips.tasks.arm import PlanarArm
from ladips.tasks.dmp import DMP


@pytest.fixture(scope="module")
def arm() -> PlanarArm:
    return PlanarArm()


@pytest.fixture(scope="module")
def mujoco_model(arm: PlanarArm):
    mujoco = pytest.importorskip("mujoco")
    model = mujoco.MjModel.from_xml_string(arm.to_mjcf(timestep=0.001, integrator="Euler"))
    return mujoco, model


def _random_states(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, (n, 3)), rng.uniform(-5.0, 5.0, (n, 3))


def test_straight_up_arm_touches_the_red_point(arm: PlanarArm) -> None:
    np.testing.assert_allclose(arm.forward_kinematics(np.zeros(3)), [0.0, 3.0], atol=1e-15)
    joints = arm.joint_positions(np.zeros((1, 3)))
    np.testing.assert_allclose(joints[0], [[0, 0], [0, 1], [0, 2], [0, 3]], atol=1e-15)
    # angles from the vertical, positive = counter-clockwise
    np.testing.assert_allclose(arm.forward_kinematics([np.pi / 2, 0, 0]), [-3.0, 0.0], atol=1e-12)


def test_kinematics_matches_joint_positions(arm: PlanarArm) -> None:
    q, _ = _random_states(7, 0)
    np.testing.assert_allclose(arm.joint_positions(q)[:, -1], arm.forward_kinematics(q))
    links = np.linalg.norm(np.diff(arm.joint_positions(q), axis=1), axis=2)
    np.testing.assert_allclose(links, 1.0)


def test_mass_matrix_and_bias_forces_equal_mujoco(arm: PlanarArm, mujoco_model) -> None:
    mujoco, model = mujoco_model
    data = mujoco.MjData(model)
    q, qd = _random_states(20, 1)
    M, h = arm.mass_matrix(q), arm.bias_forces(q, qd)
    full = np.zeros((3, 3))
    for i in range(len(q)):
        data.qpos[:], data.qvel[:] = q[i], qd[i]
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        np.testing.assert_allclose(M[i], full, atol=1e-9)
        np.testing.assert_allclose(h[i], data.qfrc_bias, atol=1e-9)
        site = data.site("end_effector").xpos[:2]
        np.testing.assert_allclose(arm.forward_kinematics(q[i]), site, atol=1e-12)


def test_trajectory_under_torques_equals_mujoco(arm: PlanarArm, mujoco_model) -> None:
    mujoco, model = mujoco_model
    data = mujoco.MjData(model)
    t = np.arange(100) * 0.01
    torques = np.stack([8 * np.sin(3 * t), 3 * np.cos(5 * t), np.sin(7 * t)], axis=-1)
    q0 = np.array([0.2, -0.1, 0.3])
    ours = arm.simulate(q0[None], np.zeros((1, 3)), torques[None], control_dt=0.01, substeps=10)
    data.qpos[:], data.qvel[:] = q0, 0.0
    path = [data.qpos.copy()]
    for step in range(100):
        data.ctrl[:] = torques[step]
        for _ in range(10):
            mujoco.mj_step(model, data)
        path.append(data.qpos.copy())
    path = np.array(path)
    assert np.abs(path - q0).max() > 1.0  # the arm really moves (it falls and swings)
    np.testing.assert_allclose(ours.positions[0], path, atol=1e-4)
    assert not ours.diverged[0]


def test_inverse_and_forward_dynamics_are_consistent(arm: PlanarArm) -> None:
    q, qd = _random_states(10, 2)
    qdd = np.random.default_rng(3).standard_normal((10, 3))
    tau = arm.inverse_dynamics(q, qd, qdd)
    np.testing.assert_allclose(arm.forward_dynamics(q, qd, tau), qdd, atol=1e-10)
    M = arm.mass_matrix(q)
    np.testing.assert_allclose(tau, (M @ qdd[..., None])[..., 0] + arm.bias_forces(q, qd))
    np.testing.assert_allclose(M, np.swapaxes(M, 1, 2))
    assert np.all(np.linalg.eigvalsh(M) > 0)
    # gravity torques alone: holding the arm horizontal to the left needs τ_1 = −g Σ m_i x_i
    grav = arm.gravity_forces(np.array([[np.pi / 2, 0, 0]]))
    np.testing.assert_allclose(grav[0, 0], -9.81 * (0.5 + 1.5 + 2.5))


def test_pd_feed_forward_tracks_a_dmp(arm: PlanarArm) -> None:
    rng = np.random.default_rng(4)
    dmp = DMP(3, 5, alpha_s=2.0)
    n = 100
    start = np.zeros((n, 3))
    start[:, 0] = rng.uniform(-0.5, 0.5, n)
    desired = dmp.rollout(312.5 * rng.standard_normal((n, 3, 5)), start, np.zeros((n, 3)))
    result = arm.track(desired.positions, desired.velocities, desired.accelerations)
    error = np.abs(result.positions - desired.positions).max(axis=(1, 2))
    assert not result.diverged.any()
    assert error.max() < 0.02
    assert np.median(error) < 0.01
    assert result.torques.shape == (n, 100, 3)


def test_upright_equilibrium_is_held(arm: PlanarArm) -> None:
    zeros = np.zeros((2, 101, 3))
    result = arm.track(zeros, zeros, zeros)
    assert np.abs(result.positions).max() < 1e-12


def test_diverging_rollouts_are_flagged_and_stay_finite(arm: PlanarArm) -> None:
    dmp = DMP(3, 5, alpha_s=2.0)
    weights = np.zeros((3, 3, 5))
    weights[1] = 1e5
    weights[2] = -1e7
    desired = dmp.rollout(weights, np.zeros((3, 3)), np.zeros((3, 3)))
    result = arm.track(desired.positions, desired.velocities, desired.accelerations)
    np.testing.assert_array_equal(result.diverged, [False, True, True])
    for a in (result.positions, result.velocities, result.torques):
        assert np.all(np.isfinite(a))
    assert np.abs(result.velocities).max() <= 100.0


def test_open_loop_fall_is_flagged_with_a_low_speed_limit(arm: PlanarArm) -> None:
    torques = np.zeros((1, 100, 3))
    fall = arm.simulate(np.array([[0.3, 0.0, 0.0]]), np.zeros((1, 3)), torques)
    assert not fall.diverged[0]  # no speed limit in open loop
    zeros = np.zeros((1, 101, 3))
    zeros_start = np.array([[0.3, 0.0, 0.0]])
    limited = arm.track(
        zeros, zeros, zeros, zeros, q0=zeros_start, kp=np.zeros(3), kd=np.zeros(3), max_velocity=2.0
    )
    assert limited.diverged[0]


def test_mjcf_has_the_documented_names(arm: PlanarArm, mujoco_model) -> None:
    _, model = mujoco_model
    assert model.nq == 3 and model.nu == 3
    assert [model.joint(i).name for i in range(3)] == ["joint1", "joint2", "joint3"]
    assert model.site("end_effector").id == 0
    np.testing.assert_allclose(model.opt.gravity, [0.0, -9.81, 0.0])
    assert model.body_mass[1:].tolist() == [1.0, 1.0, 1.0]


def test_mjcf_markers_and_render_camera(arm: PlanarArm, mujoco_model) -> None:
    mujoco, _ = mujoco_model
    points = np.array([[-1.0, 2.0], [0.0, 3.0]])
    model = mujoco.MjModel.from_xml_string(arm.to_mjcf(markers=points))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.site("marker1").xpos, [0.0, 3.0, 0.0])
    np.testing.assert_allclose(data.site("end_effector").xpos, [0.0, 3.0, 0.0], atol=1e-12)
    assert model.camera("front").id == 0


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"lengths": (1.0, -1.0, 1.0)}, "lengths"),
        ({"masses": (1.0, 1.0)}, "masses"),
        ({"gravity": -9.81}, "gravity"),
    ],
)
def test_bad_arm_arguments_raise(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        PlanarArm(**kwargs)


def test_bad_tracking_arguments_raise(arm: PlanarArm) -> None:
    zeros = np.zeros((2, 11, 3))
    with pytest.raises(ValueError, match="q_des"):
        arm.track(np.zeros((2, 11, 2)), zeros, zeros)
    with pytest.raises(ValueError, match="qdd_des"):
        arm.track(zeros, zeros, np.zeros((2, 10, 3)))
    with pytest.raises(ValueError, match="kp"):
        arm.track(zeros, zeros, zeros, kp=np.ones(4))
    with pytest.raises(ValueError, match="substeps"):
        arm.track(zeros, zeros, zeros, substeps=0)
    with pytest.raises(ValueError, match="integrator"):
        arm.to_mjcf(integrator="leapfrog")
    with pytest.raises(ValueError, match="markers"):
        arm.to_mjcf(markers=np.zeros((2, 3)))
