"""Tests of the Gymnasium environment of the reaching task (episodic convention, SPEC §4)."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from ladips.tasks.gym_env import ENV_ID, PlanarReachingEnv  # noqa: E402
from ladips.tasks.reaching import PlanarReaching  # noqa: E402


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
    rewards, details = task.evaluate(obs[None], action[None], return_details=True)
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
