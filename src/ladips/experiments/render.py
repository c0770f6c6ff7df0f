"""Pictures and a video of the learned sub-policies of a finished run (``ladips render``).

A task renders through the :class:`~ladips.tasks.protocol.Renders` protocol (reaching: a picture per
active sub-policy and a GIF of them all; a second task plugs in by implementing
``render_subpolicies``); this module rebuilds the task and the final policy of one trial of a run
folder and hands them over.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..tasks.protocol import Renders
from .factory import build_task
from .results import load_run

__all__ = ["render_run"]


def render_run(
    folder: str | os.PathLike,
    out: str | os.PathLike | None = None,
    *,
    trial: int | None = None,
    width: int = 640,
    height: int = 480,
    seed: int = 0,
) -> list[Path]:
    """Pictures and a video of the final policy of one trial of a finished run folder.

    Parameters
    ----------
    folder : path
        A run folder (``ladips run``'s ``--out``).
    out : path, optional
        Output folder (default ``folder/render``).
    trial : int, optional
        Trial index (default: the first finished trial).
    width, height : int
        Frame size.
    seed : int
        Seed of the rollouts' randomness (contexts), if the task draws any.

    Returns
    -------
    list of Path
        The written files.

    Raises
    ------
    ValueError
        If the task cannot render (no :class:`~ladips.tasks.protocol.Renders`) or the trial is not
        finished.
    """
    run = load_run(folder)
    k = run.position(trial)
    task = build_task(run.config)
    if not isinstance(task, Renders):
        raise ValueError(
            f"task {run.config.task!r} cannot render (it has no render_subpolicies; see "
            "ladips.tasks.protocol.Renders)"
        )
    policy = run.final_mixture(k)
    out = Path(folder) / "render" if out is None else Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    return list(task.render_subpolicies(policy, rng, out, width=width, height=height))
