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
