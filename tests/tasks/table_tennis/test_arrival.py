"""Table tennis with the arrival offset as the context (ArrivalTableTennis): the same serves and
rewards as TableTennis, the box and its penalty, SVSL's start, and SVSL learning it."""

from __future__ import annotations

import numpy as np
import pytest

import ladips
from ladips.learners import SVSL, check_core_metrics
from ladips.learners.curriculum import check_curriculum_task
from ladips.tasks.protocol import DeclaresContextBounds, ProvidesLocalExperts
from ladips.tasks.table_tennis import ArrivalTableTennis, TableTennis
from ladips.tasks.table_tennis.evaluation import evaluate_subpolicies


@pytest.fixture(scope="module")
def task() -> ArrivalTableTennis:
    return ArrivalTableTennis()


@pytest.fixture(scope="module")
def velocity_task() -> TableTennis:
    return TableTennis()


def test_interface_and_protocols(task: ArrivalTableTennis) -> None:
    assert ladips.tasks.ArrivalTableTennis is ArrivalTableTennis
    assert (task.dim_context, task.dim_theta) == (1, 9)
    assert isinstance(task, DeclaresContextBounds) and isinstance(task, ProvidesLocalExperts)
    policy = task.initial_local_experts(3, np.random.default_rng(0))
    np.testing.assert_array_equal(check_curriculum_task(task, policy), [[-1.0], [1.0]])
    # the Gymnasium observation box is the context box, not the velocity task's
    np.testing.assert_array_equal([task.context_low, task.context_high], [[-1.0], [1.0]])
    contexts = task.sample_contexts(500, np.random.default_rng(1))
    assert contexts.shape == (500, 1) and np.all(np.abs(contexts) <= 1)
    np.testing.assert_array_equal(
        contexts[:, 0], np.random.default_rng(1).uniform(-1, 1, size=(500, 1))[:, 0]
    )


def test_the_serves_and_rewards_are_table_tenniss(
    task: ArrivalTableTennis, velocity_task: TableTennis
) -> None:
    """An offset u plays the serve arriving at racket_start + (u a_x, 0, 0), with the reward
    TableTennis gives that serve's velocity; contexts_at inverts it."""
    rng = np.random.default_rng(2)
    u = task.sample_contexts(40, rng)
    arrival = task.racket_start + u * np.array([task.arrival_range[0], 0.0, 0.0])
    velocities = velocity_task.launch_velocities(arrival)
    np.testing.assert_array_equal(task.ball_velocities(u), velocities)
    np.testing.assert_allclose(task.contexts_at(arrival), u, atol=1e-15)
    thetas, comps = velocity_task.initial_policy(4, rng).sample(velocities, rng)
    np.testing.assert_array_equal(
        task.evaluate(u, thetas, comps), velocity_task.evaluate(velocities, thetas, comps)
    )


def test_a_context_outside_the_box_plays_the_edge_and_pays(task: ArrivalTableTennis) -> None:
    rng = np.random.default_rng(3)
    inside = np.array([[1.0], [-1.0], [0.3]])
    outside = np.array([[1.7], [-4.0], [0.3]])
    thetas, comps = task.initial_policy(2, rng).sample(inside, rng)
    r_in, d_in = task.evaluate_details(inside, thetas, comps)
    r_out, d_out = task.evaluate_details(outside, thetas, comps)
    np.testing.assert_array_equal(d_out["outside"], [True, True, False])
    assert not d_in["outside"].any()
    np.testing.assert_array_equal(r_out, r_in - np.array([3.0, 3.0, 0.0]))
    free = ArrivalTableTennis(outside_penalty=0.0)
    np.testing.assert_array_equal(free.evaluate(outside, thetas, comps), r_in)
    with pytest.raises(ValueError, match="outside_penalty"):
        ArrivalTableTennis(outside_penalty=-1.0)
    with pytest.raises(ValueError, match="contexts must have shape"):
        task.evaluate(np.zeros((3, 3)), thetas, comps)
    with pytest.raises(ValueError, match="n must be an integer ≥ 0"):
        task.sample_contexts(-1, rng)


def test_svsls_start_has_one_expert_per_stroke(task: ArrivalTableTennis) -> None:
    start = task.component_start
    assert start.n_groups == 2
    policy = task.initial_local_experts(4, np.random.default_rng(4))
    np.testing.assert_array_equal(policy.groups, [0, 1, 0, 1])
    for j in range(4):
        stroke = task.strokes[task.stroke_of(np.array([j]))[0]]
        np.testing.assert_array_equal(policy.A[j][:, -1], stroke.goal)  # no context slope
        np.testing.assert_array_equal(policy.A[j][:, 0], 0.0)
        np.testing.assert_array_equal(policy.cov[j], np.diag(task.initial_std**2))


def test_svsl_learns_to_return_the_balls(task: ArrivalTableTennis) -> None:
    """Two components of 60 iterations (7,655 rollouts, seed 0): the start's mixture lands 2 % of
    the balls (policy reward −2.33); after the run 82 % (−0.62), the bar 70 % and −0.9. The
    components keep their strokes."""
    rng = np.random.default_rng(0)
    learner = SVSL(
        task.initial_local_experts(1, rng),
        start=task.component_start,
        n_additions=1,
        iterations_per_component=60,
        weight_iterations=10,
        remove_threshold=0.0,
        beta=0.2,
    )
    before = evaluate_subpolicies(task, learner.policy.as_mixture(), np.random.default_rng(9), 50)
    rollouts = 0
    while not learner.done:
        contexts, thetas, comps = learner.ask(rng, return_components=True)
        metrics = learner.tell(contexts, thetas, task.evaluate(contexts, thetas, comps))
        check_core_metrics(metrics, learner.policy.n_components)
        rollouts += metrics["n_rollouts"]
    after = evaluate_subpolicies(task, learner.policy.as_mixture(), np.random.default_rng(9), 50)
    assert rollouts < 8000
    assert before["landed"] < 0.1 and before["policy_reward"] < -2.0
    assert after["landed"] >= 0.7 and after["policy_reward"] > -0.9
    np.testing.assert_array_equal(learner.policy.groups, [0, 1])
