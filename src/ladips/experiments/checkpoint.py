"""Checkpoints and status files of a trial folder, so that nothing is lost when a run is killed.

* ``checkpoint.pkl`` — the whole :class:`~ladips.experiments.trial.TrialState` (learner with its reuse
  buffer, every generator's state, the metrics so far, the iteration), pickled behind a small header
  with the format, the ladips version and the configuration's trial hash. Written atomically after
  every ``checkpoint_every`` iterations; restoring it and continuing gives bit-identical results.
  A checkpoint of a different configuration or ladips version is refused with a clear message; a
  truncated or corrupt one raises :class:`~ladips.experiments.results.ResultFileError` naming it
  (never a silent restart from scratch).
* ``status.json`` — ``state`` ∈ {running, completed, failed, interrupted}, the iteration, the pid and
  host of the process, and a heartbeat (``updated``, seconds since the epoch) refreshed every
  iteration; a failed trial carries its traceback.
"""

from __future__ import annotations

import os
import pickle
import socket
import time
from pathlib import Path
from typing import Any

from .._io import atomic_write_bytes, atomic_write_json
from .config import ExperimentConfig, config_changes
from .results import ResultFileError, read_json
from .trial import TrialState

__all__ = [
    "CHECKPOINT",
    "STATUS",
    "CheckpointMismatch",
    "load_checkpoint",
    "read_status",
    "save_checkpoint",
    "write_status",
]

CHECKPOINT = "checkpoint.pkl"
STATUS = "status.json"
_MAGIC = b"LADIPS-CHECKPOINT/1\n"
STATES = ("running", "completed", "failed", "interrupted")


class CheckpointMismatch(ValueError):
    """A checkpoint belongs to another configuration or ladips version."""


def _version() -> str:
    from .. import __version__

    return __version__


def save_checkpoint(folder: str | os.PathLike, state: TrialState) -> None:
    """Write ``folder/checkpoint.pkl`` atomically."""
    header = {"version": _version(), "trial_hash": state.config.trial_hash(), "index": state.index}
    body = pickle.dumps((header, state), protocol=pickle.HIGHEST_PROTOCOL)
    atomic_write_bytes(Path(folder) / CHECKPOINT, _MAGIC + body)


def load_checkpoint(
    folder: str | os.PathLike, config: ExperimentConfig, index: int
) -> TrialState | None:
    """The state saved in ``folder`` (None if there is no checkpoint).

    Raises
    ------
    ResultFileError
        If the file is truncated or corrupt.
    CheckpointMismatch
        If it was written for another configuration, trial or ladips version.
    """
    path = Path(folder) / CHECKPOINT
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    if not data.startswith(_MAGIC):
        raise ResultFileError(f"{path}: not a ladips checkpoint (truncated or corrupt)")
    try:
        header, state = pickle.loads(data[len(_MAGIC) :])
    except Exception as err:  # any unpickling failure means a damaged file
        raise ResultFileError(f"{path}: truncated or corrupt checkpoint ({err!r})") from None
    if header.get("trial_hash") != config.trial_hash() or header.get("index") != index:
        if header.get("trial_hash") == config.trial_hash():
            changes = f"trial {header.get('index')}, now {index}"
        elif isinstance(state, TrialState):
            changes = config_changes(state.config, config)
        else:
            changes = f"hash {header.get('trial_hash')}, now {config.trial_hash()}"
        raise CheckpointMismatch(
            f"{path}: written for another configuration ({changes}); "
            "use --restart to discard it or another --out folder"
        )
    if header.get("version") != _version():
        raise CheckpointMismatch(
            f"{path}: written by ladips {header.get('version')}, this is {_version()}; "
            "use --restart to discard it"
        )
    if not isinstance(state, TrialState):
        raise ResultFileError(f"{path}: does not hold a trial state")
    return state


def write_status(folder: str | os.PathLike, state: str, **info: Any) -> None:
    """Write ``folder/status.json`` with ``state``, pid, host and heartbeat (plus ``info``)."""
    if state not in STATES:
        raise ValueError(f"state must be one of {STATES}, got {state!r}")
    atomic_write_json(
        Path(folder) / STATUS,
        {
            "state": state,
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "updated": time.time(),
            **info,
        },
    )


def read_status(folder: str | os.PathLike) -> dict[str, Any] | None:
    """The status of a trial folder, or None if it has none yet."""
    path = Path(folder) / STATUS
    if not path.exists():
        return None
    return read_json(path)
