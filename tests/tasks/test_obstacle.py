"""SVSL's planar obstacle reacher (docs/tasks.md §7): hand-computed cases, an
independent per-row implementation, the angle wrap, the initial policies and the argument checks."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from ladips import GaussianMixturePolicy
from ladips.policy.local_experts import LocalExpertsPolicy
from ladips.tasks.obstacle import CONTEXT_BOUNDS, OBSTACLES, PlanarObstacle, wrap_angle

PHI = math.atan(0.4)
"""A straight arm at this angle passes above the middle obstacle and below the upper one."""


@pytest.fixture(scope="module")
def task() -> PlanarObstacle:
    return PlanarObstacle()


# ---------------------------------------------------------------------- an independent reference


def _orientation(p, q, r) -> float:
    return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])


def _on_segment(p, q, r) -> bool:
    return min(p[0], q[0]) <= r[0] <= max(p[0], q[0]) and min(p[1], q[1]) <= r[1] <= max(p[1], q[1])


def segments_meet(p1, p2, q1, q2) -> bool:
    """Closed segments p1p2 and q1q2 intersect (orientation test, collinear cases included)."""
    d1, d2 = _orientation(q1, q2, p1), _orientation(q1, q2, p2)
    d3, d4 = _orientation(p1, p2, q1), _orientation(p1, p2, q2)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and 0 not in (d1, d2, d3, d4):
        return True
    return (
        (d1 == 0 and _on_segment(q1, q2, p1))
        or (d2 == 0 and _on_segment(q1, q2, p2))
        or (d3 == 0 and _on_segment(p1, p2, q1))
        or (d4 == 0 and _on_segment(p1, p2, q2))
    )


def wrapped(a: float) -> float:
    while a >= math.pi:
        a -= 2 * math.pi
    while a < -math.pi:
        a += 2 * math.pi
    return a


def reference_reward(context, theta) -> float:
    """The reward of one rollout, written out plainly from the task's definition."""
    points = [(0.0, 0.0)]
    angle = x = y = 0.0
    for t in theta:
        angle += t
        x, y = x + math.cos(angle), y + math.sin(angle)
        points.append((x, y))
    distance2 = (x - context[0]) ** 2 + (y - context[1]) ** 2
    regularizer = sum(wrapped(float(t)) ** 2 for t in theta[1:])
    collision = False
    for (x0, y0), (x1, y1) in OBSTACLES:
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        edges = [(corners[k], corners[(k + 1) % 4]) for k in range(4)]
        for a, b in itertools.pairwise(points):
            collision |= any(segments_meet(a, b, e0, e1) for e0, e1 in edges)
    (lx, ly), (hx, hy) = CONTEXT_BOUNDS
    outside = not (lx <= context[0] <= hx and ly <= context[1] <= hy)
    return -2 * distance2 - regularizer - 3 * collision - 10 * outside


def test_rewards_equal_an_independent_implementation(task: PlanarObstacle) -> None:
    rng = np.random.default_rng(17)
    n = 1000
    # the authors' start distribution (many collisions), wide angles, targets also outside the box
    start = task.initial_policy(1, rng)
    contexts = rng.uniform([3.5, -8.0], [8.0, 8.0], size=(n, 2))
    thetas = np.where(
        (np.arange(n) % 2 == 0)[:, None],
        start.sample(contexts, rng)[0],
        rng.uniform(-4.0, 4.0, size=(n, 10)),
    )
    rewards, details = task.evaluate_details(contexts, thetas)
    expected = np.array([reference_reward(c, t) for c, t in zip(contexts, thetas, strict=True)])
    np.testing.assert_allclose(rewards, expected, rtol=0, atol=1e-12)
    # the sample exercises every term
    assert 0.05 < details["collision"].mean() < 0.95
    assert 0.1 < details["outside"].mean() < 0.6
    np.testing.assert_array_equal(task.evaluate(contexts, thetas), rewards)


def crossings_by_orientation(points: np.ndarray) -> np.ndarray:
    """Any link meets any obstacle edge, by proper crossings of orientations (arrays, no screen)."""
    p, q = points[:, :-1, None, None], points[:, 1:, None, None]  # (n, L, 1, 1, 2)
    low, high = np.asarray(OBSTACLES)[:, 0], np.asarray(OBSTACLES)[:, 1]
    corners = np.stack(
        [low, np.stack([high[:, 0], low[:, 1]], 1), high, np.stack([low[:, 0], high[:, 1]], 1)], 1
    )  # (M, 4, 2), counter-clockwise
    e0, e1 = corners, np.roll(corners, -1, axis=1)

    def orient(a, b, c):
        return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
            c[..., 0] - a[..., 0]
        )

    d1, d2 = orient(e0, e1, p), orient(e0, e1, q)
    d3, d4 = orient(p, q, e0), orient(p, q, e1)
    return np.any((d1 * d2 < 0) & (d3 * d4 < 0), axis=(1, 2, 3))


def test_the_screened_crossing_test_misses_nothing(task: PlanarObstacle) -> None:
    rng = np.random.default_rng(11)
    n = 40_000
    thetas = rng.normal(size=(n, 10)) * rng.choice([0.05, 0.3, 1.0, 3.0], size=(n, 1))
    thetas[:, 0] = rng.uniform(-1.5, 1.5, n)
    thetas[:2000, 1:] = 0.0  # straight arms, some along the axes
    thetas[:2000, 0] = rng.choice([0.0, np.pi / 2, -np.pi / 2, np.pi, PHI], 2000)
    _, details = task.evaluate_details(np.full((n, 2), 5.0), thetas)
    expected = crossings_by_orientation(task.joint_positions(thetas))
    # proper crossings agree everywhere except where a link ends exactly on an edge (none here)
    np.testing.assert_array_equal(details["collision"], expected)
    assert 0.1 < expected.mean() < 0.9


# ---------------------------------------------------------------------- hand-computed cases


def test_straight_arm_crosses_the_middle_obstacle(task: PlanarObstacle) -> None:
    rewards, details = task.evaluate_details(np.array([[7.0, 0.0]]), np.zeros((1, 10)))
    np.testing.assert_allclose(details["end_effector"], [[10.0, 0.0]])
    assert details["collision"][0] and not details["outside"][0]
    assert details["distance"][0] == pytest.approx(3.0)
    assert rewards[0] == pytest.approx(-2 * 9.0 - 3.0)  # −21


def test_arm_between_the_obstacles_does_not_collide(task: PlanarObstacle) -> None:
    theta = np.zeros((1, 10))
    theta[0, 0] = PHI
    target = 7.0 * np.array([[math.cos(PHI), math.sin(PHI)]])  # (6.50, 2.60), on the arm's line
    rewards, details = task.evaluate_details(target, theta)
    assert not details["collision"][0] and not details["outside"][0]
    assert rewards[0] == pytest.approx(-2 * 3.0**2)  # θ_1 is not regularised


def test_each_obstacle_is_seen(task: PlanarObstacle) -> None:
    # straight arms through the centres of the three rectangles
    centres = np.mean(np.asarray(OBSTACLES), axis=1)
    theta = np.zeros((3, 10))
    theta[:, 0] = np.arctan2(centres[:, 1], centres[:, 0])
    _, details = task.evaluate_details(np.full((3, 2), 5.0), theta)
    np.testing.assert_array_equal(details["collision"], [True, True, True])
    # touching a corner counts; passing just beside it does not
    (x0, _), (_, y1) = OBSTACLES[0]  # the upper left corner (2.5, 0.5) of the middle obstacle
    corner = math.atan2(y1, x0)
    theta = np.zeros((2, 10))
    theta[:, 0] = [corner - 1e-9, corner + 1e-6]
    _, details = task.evaluate_details(np.full((2, 2), 5.0), theta)
    np.testing.assert_array_equal(details["collision"], [True, False])


def test_target_outside_the_box_costs_ten_once(task: PlanarObstacle) -> None:
    theta = np.zeros((4, 10))
    theta[:, 0] = PHI
    inside = np.array([[6.0, 2.0], [4.5, -6.0], [7.0, 6.0]])  # the bounds themselves are inside
    targets = np.vstack([inside, [[8.0, 7.0]]])  # both coordinates outside: still 10 once
    rewards, details = task.evaluate_details(targets, theta)
    np.testing.assert_array_equal(details["outside"], [False, False, False, True])
    end = 10.0 * np.array([math.cos(PHI), math.sin(PHI)])
    expected = -2 * np.sum((targets - end) ** 2, axis=1) - 10.0 * details["outside"]
    np.testing.assert_allclose(rewards, expected, rtol=1e-13)
    np.testing.assert_array_equal(task.outside(targets), details["outside"])


def test_success_needs_the_target_and_no_collision(task: PlanarObstacle) -> None:
    # eight links between the obstacles, the last two folded back along −x: ee = 8u − (2, 0)
    psi = math.pi - PHI
    theta = np.zeros((1, 10))
    theta[0, 0], theta[0, 8] = PHI, psi
    end = 8.0 * np.array([math.cos(PHI), math.sin(PHI)]) - [2.0, 0.0]  # (5.43, 2.97)
    targets = end + np.array([[0.0, 0.0], [0.0, 0.05], [0.15, 0.0]])
    thetas = np.repeat(theta, 3, axis=0)
    rewards, details = task.evaluate_details(targets, thetas)
    assert not details["collision"].any()
    assert rewards[0] == pytest.approx(-(psi**2), abs=1e-12)
    np.testing.assert_array_equal(task.success(targets, thetas), [True, True, False])
    # the straight arm ending on a target would collide: no success
    straight = np.zeros((1, 10))
    assert not task.success(np.array([[10.0, 0.0]]), straight)[0]


# ---------------------------------------------------------------------- the wrap


def test_wrap_angle() -> None:
    a = np.array([0.0, 0.5, -3.0, math.pi, -math.pi, 3 * math.pi, 7.0, -7.0])
    w = wrap_angle(a)
    assert np.all((w >= -math.pi) & (w < math.pi))
    np.testing.assert_allclose(w[:3], a[:3])
    np.testing.assert_allclose(w[3:6], -math.pi)
    np.testing.assert_allclose(w[6:], [7.0 - 2 * math.pi, -7.0 + 2 * math.pi])


def test_rewards_do_not_change_with_whole_turns(task: PlanarObstacle) -> None:
    rng = np.random.default_rng(3)
    contexts = task.sample_contexts(50, rng)
    thetas = rng.uniform(-2.0, 2.0, size=(50, 10))
    turns = 2 * np.pi * rng.integers(-3, 4, size=(50, 10))
    np.testing.assert_allclose(
        task.evaluate(contexts, thetas + turns), task.evaluate(contexts, thetas), atol=1e-9
    )
    # the base angle is not regularised: a far base turn costs nothing
    base = np.zeros((1, 10))
    base[0, 0] = PHI + 20 * np.pi
    target = 7.0 * np.array([[math.cos(PHI), math.sin(PHI)]])
    assert task.evaluate(target, base)[0] == pytest.approx(-18.0, abs=1e-9)


# ---------------------------------------------------------------------- contexts and start


def test_contexts_are_uniform_in_the_box(task: PlanarObstacle) -> None:
    np.testing.assert_array_equal(task.context_bounds, [[4.5, -6.0], [7.0, 6.0]])
    assert (task.dim_context, task.dim_theta) == (2, 10)
    c = task.sample_contexts(20_000, np.random.default_rng(0))
    assert c.shape == (20_000, 2) and not task.outside(c).any()
    np.testing.assert_allclose(c.mean(axis=0), [5.75, 0.0], atol=0.06)
    np.testing.assert_allclose(c.std(axis=0), [2.5 / math.sqrt(12), 12 / math.sqrt(12)], rtol=0.02)
    assert task.sample_contexts(0, np.random.default_rng(0)).shape == (0, 2)


def test_initial_policies_are_the_authors_start(task: PlanarObstacle) -> None:
    local = task.initial_local_experts(3, np.random.default_rng(1))
    assert isinstance(local, LocalExpertsPolicy) and local.n_components == 3
    np.testing.assert_array_equal(local.A, 0.0)
    expected_cov = np.diag([5.0] + [0.19] * 9)
    np.testing.assert_allclose(local.cov, np.broadcast_to(expected_cov, (3, 10, 10)), rtol=1e-15)
    np.testing.assert_array_equal(local.context_cov, np.broadcast_to(np.eye(2), (3, 2, 2)))
    np.testing.assert_allclose(local.weights, 1 / 3)
    means = np.random.default_rng(1).normal([5.75, 0.0], [1.5, 3.0], size=(3, 2))
    np.testing.assert_array_equal(local.context_mean, means)
    mixture = task.initial_policy(3, np.random.default_rng(1))
    assert isinstance(mixture, GaussianMixturePolicy)
    contexts = task.sample_contexts(100, np.random.default_rng(2))
    np.testing.assert_allclose(
        mixture.gating_probs(contexts), local.gating_probs(contexts), rtol=1e-9, atol=1e-12
    )


def test_performance_of_a_policy_as_it_plays(task: PlanarObstacle) -> None:
    policy = task.initial_local_experts(2, np.random.default_rng(5))
    got = task.test_performance(policy, np.random.default_rng(6), n=400)
    rng = np.random.default_rng(6)
    contexts = task.sample_contexts(400, rng)
    thetas, _ = policy.sample(contexts, rng)
    assert got["reward"] == pytest.approx(task.evaluate(contexts, thetas).mean(), rel=1e-12)
    assert got["success"] == pytest.approx(task.success(contexts, thetas).mean())
    assert 0 < got["collision"] < 1
    mixture = task.test_performance(policy.as_mixture(), np.random.default_rng(6), n=400)
    assert mixture["reward"] == pytest.approx(got["reward"], rel=1e-9)
    with pytest.raises(ValueError, match="n must be"):
        task.test_performance(policy, rng, n=0)


def test_constructor_arguments() -> None:
    task = PlanarObstacle(
        n_links=4,
        link_length=2.0,
        obstacles=[[[10.0, 10.0], [11.0, 11.0]]],
        context_bounds=[[0.0, 0.0], [1.0, 1.0]],
        distance_weight=1.0,
        regularizer_weight=0.0,
        collision_penalty=0.0,
        outside_penalty=0.0,
    )
    assert task.dim_theta == 4
    rewards, details = task.evaluate_details(np.array([[0.5, 0.5], [9.0, 0.0]]), np.zeros((2, 4)))
    np.testing.assert_allclose(details["end_effector"], [[8.0, 0.0], [8.0, 0.0]])
    np.testing.assert_allclose(rewards, [-(7.5**2 + 0.25), -1.0])


# ---------------------------------------------------------------------- argument checks


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_links": 0}, "n_links"),
        ({"link_length": -1.0}, "link_length"),
        ({"obstacles": [[1.0, 2.0]]}, "obstacles must have shape"),
        ({"obstacles": [[[1.0, 0.0], [0.0, 1.0]]]}, "min < max"),
        ({"context_bounds": [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]}, "context_bounds must have shape"),
        ({"context_bounds": [[1.0, 0.0], [0.0, 1.0]]}, "low ≤ high"),
        ({"distance_weight": -2.0}, "distance_weight"),
        ({"regularizer_weight": float("nan")}, "regularizer_weight"),
        ({"collision_penalty": -3.0}, "collision_penalty"),
        ({"outside_penalty": "a"}, "outside_penalty"),
    ],
)
def test_bad_constructor_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        PlanarObstacle(**kwargs)


def test_bad_calls(task: PlanarObstacle) -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="contexts must have shape"):
        task.evaluate(np.zeros((3, 3)), np.zeros((3, 10)))
    with pytest.raises(ValueError, match="thetas must have shape"):
        task.evaluate(np.zeros((3, 2)), np.zeros((2, 10)))
    with pytest.raises(ValueError, match="thetas must have shape"):
        task.success(np.zeros((3, 2)), np.zeros((3, 9)))
    with pytest.raises(ValueError, match="contexts contains NaN"):
        task.evaluate(np.array([[np.nan, 0.0]]), np.zeros((1, 10)))
    with pytest.raises(ValueError, match="thetas contains NaN"):
        task.evaluate(np.zeros((1, 2)), np.full((1, 10), np.inf))
    with pytest.raises(ValueError, match="n must be"):
        task.sample_contexts(-1, rng)
    with pytest.raises(ValueError, match=r"rng must be a numpy\.random\.Generator"):
        task.sample_contexts(3, 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="K must be"):
        task.initial_policy(0, rng)


@pytest.mark.parametrize("local", [True, False])
def test_the_figure_shows_obstacles_box_regions_and_postures(
    task: PlanarObstacle, tmp_path, local: bool
) -> None:
    from ladips.tasks.obstacle_draw import policy_figure

    rng = np.random.default_rng(0)
    K, n = 3, 4
    policy = task.initial_local_experts(K, rng) if local else task.initial_policy(K, rng)
    ax = policy_figure(task, policy, rng, postures=n, title="t").axes[0]
    assert len(ax.patches) == len(OBSTACLES) + 1 + (K if local else 0)
    assert len(ax.lines) == K * n
    assert len(ax.collections) == K
    for line in ax.lines:  # every arm starts at the base and has a point per joint
        assert line.get_xydata().shape == (task.dim_theta + 1, 2)
        np.testing.assert_array_equal(line.get_xydata()[0], [0.0, 0.0])
    paths = task.draw_figures(policy, tmp_path, rng, prefix="svsl_")
    assert [p.name for p in paths] == ["svsl_obstacle.png"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_figure_refuses_a_policy_of_another_task(task: PlanarObstacle, tmp_path) -> None:
    from ladips.tasks.obstacle_draw import draw_policy

    other = PlanarObstacle(n_links=5).initial_local_experts(2, np.random.default_rng(0))
    with pytest.raises(ValueError, match="dθ"):
        draw_policy(task, other, tmp_path / "x.png", np.random.default_rng(0))
    with pytest.raises(ValueError, match="postures"):
        draw_policy(
            task,
            task.initial_local_experts(1, np.random.default_rng(0)),
            tmp_path / "x.png",
            np.random.default_rng(0),
            postures=0,
        )
