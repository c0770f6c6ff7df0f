"""Result files of a run and how to read them back.

Layout of a run folder (``ladips run ... --out DIR``)::

    DIR/run.json               the configuration, its trial hash, the ladips version
    DIR/trial_000/result.npz   per-iteration metrics (first axis = iteration) and the final policy
    DIR/trial_000/result.json  configuration, trial index, seed entropy and spawn key, package versions,
                               git revision (null outside a git checkout), wall time per iteration
    DIR/trial_000/status.json  running / completed / failed / interrupted, with a heartbeat
    DIR/trial_000/checkpoint.pkl  while the trial is unfinished (see ``checkpoint``)
    DIR/figures/               ``ladips plot DIR``

Every file is written atomically (:mod:`ladips._io`). The ``.npz`` is byte-for-byte reproducible: its
zip entries carry a fixed timestamp, so the same trial gives the same file on any machine; the wall
times, which differ between runs, live in the JSON file.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import zipfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_save_npz, atomic_write_json
from ..policy import GaussianMixturePolicy
from ..policy.local_experts import LocalExpertsPolicy, as_mixture, policy_from_arrays
from .config import ExperimentConfig
from .trial import TrialResult, trial_seeds

__all__ = [
    "ResultFileError",
    "RunResults",
    "git_revision",
    "load_run",
    "load_trial",
    "package_versions",
    "read_json",
    "trial_folder",
    "untrained_warning",
    "write_run_info",
    "write_trial_result",
]

RESULT_NPZ = "result.npz"
RESULT_JSON = "result.json"
RUN_JSON = "run.json"


_LEGACY_PRESENTATION: dict[str, Any] = {"reward_axis": "log-negative", "summary": []}


class ResultFileError(ValueError):
    """A result, status or checkpoint file is missing, truncated or corrupt (names the file)."""


def trial_folder(run_folder: str | os.PathLike, index: int) -> Path:
    """``run_folder/trial_<index:03d>``."""
    return Path(run_folder) / f"trial_{int(index):03d}"


def package_versions() -> dict[str, str | None]:
    """Versions of python, ladips, numpy, scipy and numba (None if not installed)."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in ("ladips", "numpy", "scipy", "numba"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


_GIT_REVISION: list[str | None] = []


def git_revision() -> str | None:
    """The git commit of the ladips source tree (suffix ``-dirty`` with local changes), or None."""
    if not _GIT_REVISION:
        here = Path(__file__).resolve().parent
        try:
            rev = subprocess.run(
                ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
            )
            if rev.returncode != 0:
                raise OSError(rev.stderr)
            status = subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no"],
                cwd=here,
                capture_output=True,
                text=True,
                timeout=5,
            )
            dirty = "-dirty" if status.returncode == 0 and status.stdout.strip() else ""
            _GIT_REVISION.append(rev.stdout.strip() + dirty)
        except (OSError, subprocess.SubprocessError):
            _GIT_REVISION.append(None)
    return _GIT_REVISION[0]


def read_json(path: str | os.PathLike) -> dict[str, Any]:
    """Parse a JSON file; a missing, truncated or corrupt file raises :class:`ResultFileError`."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ResultFileError(f"{path}: file not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ResultFileError(f"{path}: not a valid JSON file ({err})") from None
    if not isinstance(data, dict):
        raise ResultFileError(f"{path}: expected a JSON object")
    return data


def write_run_info(run_folder: str | os.PathLike, config: ExperimentConfig) -> None:
    """Write ``run.json`` (configuration, trial hash, ladips version)."""
    atomic_write_json(
        Path(run_folder) / RUN_JSON,
        {
            "config": config.to_dict(),
            "trial_hash": config.trial_hash(),
            "versions": package_versions(),
        },
    )


def write_trial_result(result: TrialResult, folder: str | os.PathLike) -> None:
    """Write ``result.npz`` and ``result.json`` of a finished trial into ``folder`` (atomically;
    the JSON last, so that its presence means the trial's files are complete)."""
    folder = Path(folder)
    seq = trial_seeds(result.config.seed, result.index)["contexts"]
    meta = {
        "config": result.config.to_dict(),
        "trial_hash": result.config.trial_hash(),
        "trial": result.index,
        "seed": {"entropy": seq.entropy, "spawn_key": [result.index]},
        "versions": package_versions(),
        "git_revision": git_revision(),
        "wall_time": [float(t) for t in result.wall_time],
        "presentation": result.presentation,
        "arrays": sorted(result.arrays),
    }
    atomic_save_npz(folder / RESULT_NPZ, **result.arrays)
    atomic_write_json(folder / RESULT_JSON, meta)


def load_trial(folder: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays and the metadata of one finished trial folder.

    Raises
    ------
    ResultFileError
        If a file is missing, truncated or corrupt.
    """
    folder = Path(folder)
    meta = read_json(folder / RESULT_JSON)
    path = folder / RESULT_NPZ
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except FileNotFoundError:
        raise ResultFileError(f"{path}: file not found") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise ResultFileError(f"{path}: truncated or corrupt ({err})") from None
    missing = set(meta.get("arrays", [])) - set(arrays)
    if missing:
        raise ResultFileError(f"{path}: arrays {sorted(missing)} are missing")
    return arrays, meta


@dataclass
class RunResults:
    """The finished trials of one run folder.

    Attributes
    ----------
    folder : Path
    config : ExperimentConfig
    trials : list of int
        Indices of the finished trials, ascending (every ``trial_NNN`` folder with results, also
        beyond the configuration's ``trials``).
    arrays : list of dict
        Each finished trial's arrays (same order as ``trials``).
    meta : list of dict
        Each finished trial's metadata.
    """

    folder: Path
    config: ExperimentConfig
    trials: list[int]
    arrays: list[dict[str, np.ndarray]]
    meta: list[dict[str, Any]]

    @property
    def label(self) -> str:
        """Legend name of the run."""
        return self.config.display_label

    @property
    def presentation(self) -> dict[str, Any]:
        """How the run's results are shown (:attr:`~ladips.experiments.trial.TrialResult.presentation`
        of its first finished trial): ``reward_axis``, ``summary``, ``scene_unit``. Results written
        before this existed get the axis they were drawn with then (``log-negative``)."""
        if not self.meta:
            return dict(_LEGACY_PRESENTATION)
        return {**_LEGACY_PRESENTATION, **self.meta[0].get("presentation", {})}

    def has(self, key: str) -> bool:
        """Whether every finished trial has array ``key``."""
        return bool(self.arrays) and all(key in a for a in self.arrays)

    def stack(self, key: str) -> np.ndarray:
        """Array ``key`` of every finished trial, stacked: shape (n_trials, ...)."""
        if not self.has(key):
            raise KeyError(f"{self.folder}: not every trial has {key!r}")
        return np.stack([a[key] for a in self.arrays])

    def position(self, trial: int | None) -> int:
        """Position in :attr:`arrays` of trial index ``trial`` (None: the first finished trial).

        Raises
        ------
        ValueError
            If trial ``trial`` is not finished.
        """
        if trial is None:
            return 0
        if trial not in self.trials:
            finished = ", ".join(map(str, self.trials)) or "none"
            raise ValueError(
                f"trial: {self.folder} has no finished trial {trial} (finished: {finished})"
            )
        return self.trials.index(trial)

    def final_policy(self, position: int = 0) -> GaussianMixturePolicy | LocalExpertsPolicy:
        """The final policy of the ``position``-th finished trial (its ``policy_*`` arrays): a
        :class:`~ladips.policy.local_experts.LocalExpertsPolicy` where they hold context
        distributions (SVSL), else a :class:`~ladips.policy.GaussianMixturePolicy`."""
        return policy_from_arrays(self.arrays[position], "policy_")

    def final_mixture(self, position: int = 0) -> GaussianMixturePolicy:
        """:meth:`final_policy` as a :class:`~ladips.policy.GaussianMixturePolicy` (a local mixture
        of experts in its softmax form, :meth:`~ladips.policy.local_experts.LocalExpertsPolicy.as_mixture`),
        for the task protocols that draw or render a mixture."""
        return as_mixture(self.final_policy(position))

    def rollouts(self) -> np.ndarray:
        """Cumulative learning rollouts after every iteration of every finished trial, shape
        (n_trials, iterations): the recorded ``rollouts`` of a learner that chooses its contexts
        (its batch varies), else iteration × ``samples``."""
        if self.has("rollouts"):
            return self.stack("rollouts").astype(float)
        iterations = self.stack("mean_reward").shape[1]
        counts = np.arange(1, iterations + 1, dtype=float) * self.config.budget.samples
        return np.tile(counts, (len(self.trials), 1))


RENAMED_TASK_OPTIONS = {"physics": ("simulator", {"analytic": "fast"})}
"""Task options of earlier releases: old name -> (new name, old value -> new value)."""


def _renamed_options(config: dict[str, Any]) -> dict[str, Any]:
    """A stored configuration with the task options of earlier releases renamed, so that their run
    folders can still be read (resuming them is refused: their trials' hashes differ)."""
    options = dict(config.get("task_options") or {})
    for old, (new, values) in RENAMED_TASK_OPTIONS.items():
        if old in options and new not in options:
            value = options.pop(old)
            options[new] = values.get(value, value) if isinstance(value, str) else value
    return {**config, "task_options": options} if options else config


def load_run(folder: str | os.PathLike, *, require: bool = True) -> RunResults:
    """Read a run folder: its configuration and every finished trial.

    Parameters
    ----------
    folder : path
    require : bool
        Raise :class:`ResultFileError` if no trial is finished.
    """
    folder = Path(folder)
    info = read_json(folder / RUN_JSON)
    try:
        config = ExperimentConfig.from_dict(_renamed_options(info["config"]))
    except (KeyError, ValueError, TypeError) as err:
        raise ResultFileError(f"{folder / RUN_JSON}: invalid configuration ({err})") from None
    trials, arrays, metas = [], [], []
    for sub in sorted(folder.glob("trial_[0-9][0-9][0-9]")):
        if not (sub / RESULT_JSON).exists():
            continue
        a, m = load_trial(sub)
        if m.get("trial_hash") != info.get("trial_hash"):
            raise ResultFileError(
                f"{sub / RESULT_JSON}: results of another configuration than {folder / RUN_JSON}"
            )
        trials.append(int(sub.name.removeprefix("trial_")))
        arrays.append(a)
        metas.append(m)
    if require and not trials:
        raise ResultFileError(f"{folder}: no finished trial")
    return RunResults(folder, config, trials, arrays, metas)


def untrained_warning(run: RunResults) -> str | None:
    """A warning if no update of any finished trial of ``run`` changed any sub-policy (every one
    starved of samples, or failed), else None — such a run's curves only show the initial policy."""
    if not run.has("n_updated") or np.any(run.stack("n_updated") > 0):
        return None
    config = run.config
    if run.has("n_starved") and np.all(run.stack("n_starved") >= config.components):
        why = (
            f"every sub-policy update was starved ({config.samples} samples per iteration are too "
            f"few for K = {config.components} sub-policies at the learner's starvation threshold; "
            "raise --samples or lower --components)"
        )
    else:
        why = "every update was starved or failed (see the tell_* metrics in result.npz)"
    return f"{run.label} ({run.folder}): nothing was learned: {why}"
