"""Small configurations shared by the runner tests."""

import pytest

from ladips.experiments import ExperimentConfig


@pytest.fixture
def toy_config() -> ExperimentConfig:
    """A LaDiPS run on the contextual quadratic: milliseconds per trial."""
    return ExperimentConfig(
        task="quadratic",
        components=3,
        iterations=3,
        samples=40,
        trials=2,
        eval_samples=4,
        workers=1,
    )


@pytest.fixture
def reaching_config() -> ExperimentConfig:
    """A tiny reaching run with the arm dynamics: well under a second per trial."""
    return ExperimentConfig(
        task="reaching",
        components=3,
        iterations=2,
        samples=50,
        trials=2,
        eval_samples=3,
        workers=1,
        params={"alpha": "ln2"},
    )


SVSL_TINY = {"n_additions": 2, "iterations_per_component": 5, "weight_iterations": 3}
"""A tiny SVSL schedule: 3 phases of 5 iterations and 3 weight steps (18 iterations)."""


@pytest.fixture
def svsl_config() -> ExperimentConfig:
    """SVSL on the obstacle reacher with :data:`SVSL_TINY`, evaluated every 4 iterations: about
    half a second per trial."""
    return ExperimentConfig(
        task="obstacle",
        algorithm="svsl",
        params=SVSL_TINY,
        eval_every=4,
        eval_samples=3,
        trials=2,
        workers=1,
    )
