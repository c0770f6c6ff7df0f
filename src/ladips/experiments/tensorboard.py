"""Watch a run: a trial's per-iteration metrics as TensorBoard event files, written as it runs.

``tensorboard --logdir RUN_FOLDER/tensorboard`` (or ``--logdir runs/`` for every run and sweep point
below) shows live curves of every trial. :class:`MetricsWriter` writes one event per iteration —
every scalar of the iteration's record (:func:`ladips.experiments.trial.step`) plus the phase
timings it is given — and flushes it to disk at once, so the files grow every iteration. The event
files are a view only: nothing in the result files depends on them and resuming does not need them.

Tags (:func:`scalars`): a scalar metric ``m`` is the tag ``m``; a per-component array (K,) is one tag
``m/k`` per sub-policy k (TensorBoard shows them together in the section ``m``); an array (K, q)
is ``m/k/j``; booleans are 0/1; non-numeric values and larger arrays are left out. Phase timings
(seconds) are ``time/<phase>``. The step of iteration i is i (0-based, the index of the iteration in
the trial's result arrays).

Needs the extra ``ladips[tensorboard]`` (``tensorboardX``; reading the files back, ``tensorboard``
or ``tbparse``). Events are written synchronously with tensorboardX's ``EventsWriter`` — not its
``SummaryWriter``, whose ``flush()`` does not wait for the queue of its writer thread.
"""

from __future__ import annotations

import importlib
import os
import time
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from .results import trial_folder

__all__ = ["EXTRA", "MetricsWriter", "require_writer", "scalars", "trial_log_dir"]

EXTRA = "ladips[tensorboard]"
"""The extra that installs the writer's dependency."""


def _import_tensorboardx() -> tuple[ModuleType, ModuleType, Any]:
    """tensorboardX's event and summary protocol buffers and its synchronous ``EventsWriter``."""
    try:
        modules = [
            importlib.import_module(f"tensorboardX.{name}")
            for name in ("proto.event_pb2", "proto.summary_pb2", "event_file_writer")
        ]
    except ImportError:
        raise ImportError(
            f"TensorBoard event files need tensorboardX: pip install '{EXTRA}'"
        ) from None
    return modules[0], modules[1], modules[2].EventsWriter


def require_writer() -> None:
    """Raise the ImportError naming the extra (``pip install 'ladips[tensorboard]'``) unless the
    writer's dependency is installed (a run checks before any trial starts)."""
    _import_tensorboardx()


def trial_log_dir(run_folder: str | os.PathLike, index: int) -> Path:
    """``run_folder/tensorboard/trial_<index:03d>``: the event files of trial ``index``."""
    return trial_folder(Path(run_folder) / "tensorboard", index)


def scalars(record: Mapping[str, Any]) -> dict[str, float]:
    """Tag -> value of one iteration's record (see the module description for the tags)."""
    out: dict[str, float] = {}
    for key, value in record.items():
        arr = np.asarray(value)
        if arr.dtype.kind not in "biuf" or arr.ndim > 2:
            continue
        values = arr.astype(float)
        if arr.ndim == 0:
            out[key] = float(values)
        else:
            for index in np.ndindex(values.shape):
                out["/".join([key, *map(str, index)])] = float(values[index])
    return out


class MetricsWriter:
    """The event file of one trial: :meth:`write` once per iteration, flushed at once.

    Parameters
    ----------
    folder : path
        The trial's log directory (:func:`trial_log_dir`), created if needed. A writer opened again
        on the same folder (a resumed trial) adds a new event file there.
    start : int
        The first iteration this writer will write (a resumed trial: the iterations done). For
        ``start`` > 0 it writes a restart marker (``SessionLog.START`` at step ``start``), so that
        TensorBoard drops what an interrupted attempt wrote for iterations ≥ ``start``.

    Examples
    --------
    >>> with MetricsWriter(tmp / "tensorboard" / "trial_000") as writer:  # doctest: +SKIP
    ...     writer.write(0, {"mean_reward": -1.0, "tell_kl": [0.1, 0.2]}, timing={"update": 0.02})
    """

    def __init__(self, folder: str | os.PathLike, *, start: int = 0) -> None:
        if isinstance(start, bool) or not isinstance(start, int) or start < 0:
            raise ValueError(f"start must be an integer ≥ 0, got {start!r}")
        self._event_pb2, self._summary_pb2, events_writer = _import_tensorboardx()
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        # TensorBoard reads a folder's files in name order: the suffix keeps a resumed trial's file
        # after the interrupted one's even within the same second
        self._writer = events_writer(str(self.folder / "events"), f".{time.time_ns()}")
        self._closed = False
        if start > 0:
            restart = self._event_pb2.SessionLog(status=self._event_pb2.SessionLog.START)
            self._emit(self._event_pb2.Event(step=start, session_log=restart))

    def _emit(self, event: Any) -> None:
        event.wall_time = time.time()
        self._writer.write_event(event)
        self._writer.flush()

    def write(
        self,
        iteration: int,
        record: Mapping[str, Any],
        timing: Mapping[str, float] | None = None,
    ) -> None:
        """Write iteration ``iteration``'s metrics (``record``) and phase timings (seconds)."""
        if self._closed:
            raise RuntimeError("the MetricsWriter is closed")
        values = scalars(record)
        values.update({f"time/{phase}": float(s) for phase, s in (timing or {}).items()})
        summary = self._summary_pb2.Summary(
            value=[
                self._summary_pb2.Summary.Value(tag=tag, simple_value=value)
                for tag, value in values.items()
            ]
        )
        self._emit(self._event_pb2.Event(step=int(iteration), summary=summary))

    def close(self) -> None:
        """Close the event file (the events are already on disk)."""
        if not self._closed:
            self._closed = True
            self._writer.close()

    def __enter__(self) -> MetricsWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
