"""Checkpoints and status files of a trial folder, so that nothing is lost when a run is killed.

* ``checkpoint.pkl`` — the whole :class:`~ladips.experiments.trial.TrialState` (learner with its reuse
  buffer, every generator's state, the metrics so far, the iteration), pickled behind a header.
  Written atomically after every ``checkpoint_every`` iterations; restoring it and continuing gives
  bit-identical results — with the same code. The file is::

      LADIPS-CHECKPOINT/2\n
      <header: one line of JSON>\n
      <pickle of the TrialState>

  The header, readable without unpickling anything, records the state-format version
  (:data:`STATE_FORMAT`), the code revision (:func:`code_revision`: the ladips version and a hash of
  its source files), the configuration (its trial hash and fields), the trial index and a SHA-256 of
  the pickle. Resuming is refused with :class:`CheckpointMismatch` — a message naming both sides and
  the way on (``--restart``) — when the checkpoint was written with another state format, by another
  revision of the code, or for another configuration or trial; these checks come before the pickle
  is loaded, since another code's pickle may not even load (a changed class layout) or, worse, load
  and continue differently, which would break the bit-identical-resume promise silently. A truncated
  or corrupt file raises :class:`~ladips.experiments.results.ResultFileError` naming it (never a
  silent restart from scratch).
* ``status.json`` — ``state`` ∈ {running, completed, failed, interrupted}, the iteration, the pid and
  host of the process, and a heartbeat (``updated``, seconds since the epoch) refreshed every
  iteration; a failed trial carries its traceback.

The source hash covers exactly the code that runs: every ``.py`` file of the imported ``ladips``
package, computed once per process.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import pickle
import socket
import time
from pathlib import Path
from typing import Any

from .._io import atomic_write_bytes, atomic_write_json
from ._version import package_version
from .config import ExperimentConfig, config_changes
from .results import ResultFileError, read_json
from .trial import TrialState

__all__ = [
    "CHECKPOINT",
    "STATE_FORMAT",
    "STATUS",
    "CheckpointMismatch",
    "code_revision",
    "load_checkpoint",
    "read_status",
    "save_checkpoint",
    "source_hash",
    "write_status",
]

CHECKPOINT = "checkpoint.pkl"
STATUS = "status.json"
STATES = ("running", "completed", "failed", "interrupted")

STATE_FORMAT = 3
"""Version of the pickled state's layout: bump it whenever :class:`TrialState` or an object it holds
(learners, the policy, :class:`~ladips.experiments.trial.MetricsLog`) changes what it pickles. (Any
source change also changes :func:`code_revision`; the format names the reason in the message and
still guards where the source hash is unavailable.) Format 1 was the header-less checkpoint of
ladips 0.1.0; format 3 added the versions and densities of SVSL's sample buffers."""

_MAGIC = b"LADIPS-CHECKPOINT/2\n"
_MAGIC_V1 = b"LADIPS-CHECKPOINT/1\n"  # format 1: pickle of (header, state), no JSON header


class CheckpointMismatch(ValueError):
    """A checkpoint belongs to another configuration, trial, state format or code revision."""


def source_hash(root: str | os.PathLike) -> str | None:
    """SHA-256 (first 16 hex digits) of every ``.py`` file under ``root``: their paths relative to
    ``root`` and their bytes, in sorted order; None if ``root`` holds no readable source (e.g. a
    package imported from a zip file)."""
    root = Path(root)
    digest = hashlib.sha256()
    try:
        files = sorted(p for p in root.rglob("*.py") if p.is_file())
        for path in files:
            digest.update(path.relative_to(root).as_posix().encode("utf-8") + b"\0")
            digest.update(path.read_bytes() + b"\0")
    except OSError:
        return None
    return digest.hexdigest()[:16] if files else None


@functools.cache
def code_revision() -> dict[str, str | None]:
    """The revision of the running code: ``{"ladips": version, "source": source_hash(package)}``.

    Computed once per process from the installed ``ladips`` package, so that an edit to any of its
    source files changes it (``source`` is None where the files cannot be read; then only the
    version is compared).
    """
    package = Path(__file__).resolve().parent.parent
    return {"ladips": package_version(), "source": source_hash(package)}


def _describe(revision: Any) -> str:
    if not isinstance(revision, dict):
        return "an unknown revision"
    source = revision.get("source")
    return f"ladips {revision.get('ladips')}" + (f" (source {source})" if source else "")


def save_checkpoint(folder: str | os.PathLike, state: TrialState) -> None:
    """Write ``folder/checkpoint.pkl`` atomically."""
    body = pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)
    header = {
        "state_format": STATE_FORMAT,
        "revision": code_revision(),
        "trial_hash": state.config.trial_hash(),
        "config": state.config.to_dict(),
        "index": state.index,
        "sha256": hashlib.sha256(body).hexdigest(),
    }
    line = json.dumps(header, sort_keys=True, separators=(",", ":")).encode("utf-8")
    atomic_write_bytes(Path(folder) / CHECKPOINT, _MAGIC + line + b"\n" + body)


def _read_header(path: Path, data: bytes) -> tuple[dict[str, Any], bytes]:
    """The header and the pickled body of a checkpoint's bytes (format 1: a minimal header)."""
    if data.startswith(_MAGIC_V1):
        return {"state_format": 1, "revision": None}, b""
    if not data.startswith(_MAGIC):
        raise ResultFileError(f"{path}: not a ladips checkpoint (truncated or corrupt)")
    line, newline, body = data[len(_MAGIC) :].partition(b"\n")
    try:
        header = json.loads(line) if newline else None
    except ValueError:
        header = None
    if not isinstance(header, dict):
        raise ResultFileError(f"{path}: truncated or corrupt checkpoint (unreadable header)")
    return header, body


def load_checkpoint(
    folder: str | os.PathLike, config: ExperimentConfig, index: int
) -> TrialState | None:
    """The state saved in ``folder`` (None if there is no checkpoint).

    Raises
    ------
    ResultFileError
        If the file is truncated or corrupt.
    CheckpointMismatch
        If it was written with another state format, by another code revision, or for another
        configuration or trial; the message names both sides.
    """
    path = Path(folder) / CHECKPOINT
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    header, body = _read_header(path, data)
    fmt = header.get("state_format")
    if fmt != STATE_FORMAT:
        raise CheckpointMismatch(
            f"{path}: written with checkpoint state format {fmt} by "
            f"{_describe(header.get('revision'))}; this code reads format {STATE_FORMAT} "
            f"({_describe(code_revision())}). Resume it with the code that wrote it, or use "
            "--restart to discard it"
        )
    if header.get("revision") != code_revision():
        raise CheckpointMismatch(
            f"{path}: written by {_describe(header.get('revision'))}, this is "
            f"{_describe(code_revision())}; another code revision may not continue it "
            "bit-identically. Resume it with the code that wrote it, or use --restart to discard it"
        )
    if header.get("trial_hash") != config.trial_hash() or header.get("index") != index:
        if header.get("trial_hash") == config.trial_hash():
            changes = f"trial {header.get('index')}, now {index}"
        else:
            changes = config_changes(header.get("config") or {}, config)
        raise CheckpointMismatch(
            f"{path}: written for another configuration ({changes}); "
            "use --restart to discard it or another --out folder"
        )
    if hashlib.sha256(body).hexdigest() != header.get("sha256"):
        raise ResultFileError(f"{path}: truncated or corrupt checkpoint (checksum mismatch)")
    try:
        state = pickle.loads(body)
    except Exception as err:  # any unpickling failure means a damaged file
        raise ResultFileError(f"{path}: truncated or corrupt checkpoint ({err!r})") from None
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
