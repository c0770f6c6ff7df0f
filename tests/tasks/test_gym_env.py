"""Tests of the Gymnasium environments of the tasks (episodic convention, docs/tasks.md §5)."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from ladips.tasks.gym_env import (  # noqa: E402
    ENV_ID,
    OBSTACLE_ENV_ID,
    TABLE_TENNIS_ARRIVAL_ENV_ID,
    TABLE_TENNIS_ENV_ID,
    PlanarObstacleEnv,
    PlanarReachingEnv,
    TableTennisArrivalEnv,
    TableTennisEnv,
)
from ladips.tasks.obstacle import PlanarObstacle  # noqa: E402
from ladips.tasks.reaching import PlanarReaching  # noqa: E402
from ladips.tasks.table_tennis import ArrivalTableTennis, TableTennis  # noqa: E402


@pytest.fixture(scope="module")
def table_tennis() -> TableTennis:
    return TableTennis()


def _check(env: gymnasium.Env, **kwargs: bool) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # the action is θ itself, not a normalised [-1, 1] box: check_env only recommends that
        warnings.filterwarnings("ignore", message=".*symmetric and normalized.*")
        check_env(env, **kwargs)


@pytest.mark.parametrize("tracking", ["dynamics", "ideal"])
def test_check_env_passes(tracking: str) -> None:
    _check(gymnasium.make(ENV_ID, tracking=tracking).unwrapped)
    # built directly it has no spec, so there is no alternative render mode to try
    _check(PlanarReachingEnv(PlanarReaching(tracking=tracking)), skip_render_check=True)


def test_step_is_one_rollout_of_the_wrapped_task() -> None:
    task = PlanarReaching(tracking="ideal")
    env = PlanarReachingEnv(task)
    obs, info = env.reset(seed=3)
    assert obs.shape == (1,) and env.observation_space.contains(obs) and info == {}
    action = np.random.default_rng(0).standard_normal(15)
    obs2, reward, terminated, truncated, info = env.step(action)
    assert terminated and not truncated
    np.testing.assert_array_equal(obs2, obs)
    rewards, details = task.evaluate_details(obs[None], action[None])
    assert reward == rewards[0]
    np.testing.assert_array_equal(info["end_effector_via"], details["end_effector"][0, 50])
    np.testing.assert_array_equal(info["end_effector_final"], details["end_effector"][0, 100])
    assert info["diverged"] is False


def test_reset_is_seeded_and_accepts_a_context() -> None:
    env = PlanarReachingEnv(tracking="ideal")
    a, _ = env.reset(seed=7)
    b, _ = env.reset(seed=7)
    np.testing.assert_array_equal(a, b)
    c, _ = env.reset(options={"context": 0.25})
    np.testing.assert_array_equal(c, [0.25])
    _, reward, *_ = env.step(np.zeros(15))
    expect = PlanarReaching(tracking="ideal").evaluate(np.array([[0.25]]), np.zeros((1, 15)))
    assert reward == expect[0]


def test_bad_use_raises() -> None:
    env = PlanarReachingEnv(tracking="ideal")
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(15))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(14))
    with pytest.raises(ValueError, match="context"):
        env.reset(options={"context": [0.1, 0.2]})
    with pytest.raises(ValueError, match="render_mode"):
        PlanarReachingEnv(render_mode="human")
    with pytest.raises(ValueError, match="action_bound"):
        PlanarReachingEnv(action_bound=0.0)
    with pytest.raises(ValueError, match="task_kwargs"):
        PlanarReachingEnv(PlanarReaching(), tracking="ideal")


def test_module_prefixed_id_and_optional_dependency() -> None:
    env = gymnasium.make("ladips.tasks.gym_env:" + ENV_ID, tracking="ideal")
    assert isinstance(env.unwrapped, PlanarReachingEnv)
    # `import ladips` neither needs nor imports gymnasium
    code = "import sys, ladips; assert 'gymnasium' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("make", ["reaching", "table_tennis"])
def test_step_after_termination_requires_reset(make: str, table_tennis: TableTennis) -> None:
    if make == "reaching":
        env, action = PlanarReachingEnv(tracking="ideal"), np.zeros(15)
    else:
        env, action = TableTennisEnv(table_tennis), table_tennis.strokes[0].goal.copy()
    env.reset(seed=0)
    *_, terminated, _, _ = env.step(action)
    assert terminated
    with pytest.raises(gymnasium.error.ResetNeeded, match="reset"):
        env.step(action)
    env.reset()
    env.step(action)  # fine again after a reset


@pytest.mark.parametrize(
    ("context", "match"),
    [([0.1, 0.2], "entries"), ([np.nan], "finite"), ([0.7], "range"), ("abc", "numeric")],
)
def test_reaching_reset_validates_the_context(context: object, match: str) -> None:
    env = PlanarReachingEnv(tracking="ideal")
    with pytest.raises(ValueError, match=match):
        env.reset(options={"context": context})


def test_table_tennis_check_env_passes(table_tennis: TableTennis) -> None:
    _check(gymnasium.make(TABLE_TENNIS_ENV_ID, task=table_tennis).unwrapped)
    _check(TableTennisEnv(table_tennis, stroke="backhand"), skip_render_check=True)


def test_table_tennis_step_is_one_rollout(table_tennis: TableTennis) -> None:
    env = TableTennisEnv(table_tennis)
    nominal = table_tennis.launch_velocities(table_tennis.racket_start[None])[0]
    obs, _ = env.reset(seed=1, options={"context": nominal, "stroke": "backhand"})
    np.testing.assert_array_equal(obs, nominal)
    assert env.observation_space.contains(obs)
    goal = table_tennis.strokes[1].goal.copy()
    _, reward, terminated, truncated, info = env.step(goal)
    assert terminated and not truncated
    expect = table_tennis.evaluate(nominal[None], goal[None], [1])
    assert reward == expect[0]
    assert info["stroke"] == "backhand" and info["hit"] and info["landed"]
    assert info["outcome"] == "landed" and info["nearest_target"] == 2
    assert info["landing"].shape == (2,) and info["joint_violation"] == 0.0
    # the stroke stays until changed; sampled contexts lie in the observation space
    obs, _ = env.reset(seed=2)
    assert env.stroke == "backhand" and env.observation_space.contains(obs)
    *_, info = env.step(goal)
    assert info["stroke"] == "backhand"


def test_table_tennis_bad_use(table_tennis: TableTennis) -> None:
    env = TableTennisEnv(table_tennis)
    with pytest.raises(ValueError, match="stroke"):
        TableTennisEnv(table_tennis, stroke="smash")
    with pytest.raises(ValueError, match="stroke"):
        env.reset(options={"stroke": "lob"})
    with pytest.raises(ValueError, match="entries"):
        env.reset(options={"context": [0.0, -5.9]})
    with pytest.raises(ValueError, match="range"):
        env.reset(options={"context": [0.0, -3.0, 1.7]})
    with pytest.raises(ValueError, match="finite"):
        env.reset(options={"context": [np.inf, -5.9, 1.7]})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(8))
    with pytest.raises(ValueError, match="action"):
        env.step(np.full(9, np.nan))
    with pytest.raises(ValueError, match="action_margin"):
        TableTennisEnv(table_tennis, action_margin=-1.0)
    with pytest.raises(ValueError, match="task must be"):
        TableTennisEnv(PlanarReaching())


def test_table_tennis_arrival_env_plays_the_arrival_task() -> None:
    task = ArrivalTableTennis()
    _check(gymnasium.make(TABLE_TENNIS_ARRIVAL_ENV_ID, task=task).unwrapped)
    env = TableTennisArrivalEnv(task, stroke="backhand")
    np.testing.assert_array_equal(env.observation_space.low, [-1.0])
    np.testing.assert_array_equal(env.observation_space.high, [1.0])
    obs, _ = env.reset(seed=3)
    assert obs.shape == (1,) and env.observation_space.contains(obs)
    obs, _ = env.reset(options={"context": [0.5]})
    goal = task.strokes[1].goal.copy()
    _, reward, terminated, _, info = env.step(goal)
    assert terminated and info["stroke"] == "backhand"
    assert reward == task.evaluate(np.array([[0.5]]), goal[None], [1])[0]
    with pytest.raises(ValueError, match="range"):
        env.reset(options={"context": [1.5]})
    with pytest.raises(ValueError, match="task must be a ArrivalTableTennis"):
        TableTennisArrivalEnv(TableTennis())


def test_obstacle_check_env_passes() -> None:
    _check(gymnasium.make(OBSTACLE_ENV_ID).unwrapped)
    _check(PlanarObstacleEnv(PlanarObstacle(n_links=5)), skip_render_check=True)


def test_obstacle_step_is_one_reach_of_the_wrapped_task() -> None:
    task = PlanarObstacle()
    env = PlanarObstacleEnv(task)
    obs, info = env.reset(seed=4)
    assert obs.shape == (2,) and env.observation_space.contains(obs) and info == {}
    np.testing.assert_array_equal(env.reset(seed=4)[0], obs)
    np.testing.assert_array_equal(env.observation_space.low, task.context_bounds[0])
    action = np.random.default_rng(1).normal(0.0, 0.3, 10)
    obs2, reward, terminated, truncated, info = env.step(action)
    assert terminated and not truncated
    np.testing.assert_array_equal(obs2, obs)
    rewards, details = task.evaluate_details(obs[None], action[None])
    assert reward == rewards[0]
    np.testing.assert_array_equal(info["end_effector"], details["end_effector"][0])
    assert info["collision"] == bool(details["collision"][0])
    assert info["success"] == bool(task.success(obs[None], action[None])[0])
    # a straight arm reaches (10, 0): the target (7, 0) is 3 away, no success
    env.reset(options={"context": [7.0, 0.0]})
    _, reward, *_, info = env.step(np.zeros(10))
    assert info["distance"] == pytest.approx(3.0) and not info["success"]
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(10))
    with pytest.raises(ValueError, match="context"):
        env.reset(options={"context": [0.0, 0.0]})  # outside the box
    with pytest.raises(ValueError, match="action_bound"):
        PlanarObstacleEnv(action_bound=-1.0)
