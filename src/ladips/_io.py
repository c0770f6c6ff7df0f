"""Atomic file writes: a crash or a kill at any moment leaves either the old file or the new one.

Every file the package writes goes through :func:`atomic_write_bytes`: the data goes to a temporary file
in the same folder (name ``.<name>.<random>.tmp``), is flushed and fsync'ed, renamed over the target with
``os.replace`` (atomic on POSIX), and the folder is fsync'ed so that the rename itself survives a power
loss. :func:`clean_temporary_files` removes the leftovers of writes that were killed half-way.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "TMP_SUFFIX",
    "atomic_save_npz",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "clean_temporary_files",
    "npz_bytes",
]

TMP_SUFFIX = ".tmp"
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()  # what open() would give: mkstemp's 0600 would hide results


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename, fsync of the folder)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TMP_SUFFIX, dir=path.parent)
    try:
        os.fchmod(fd, _FILE_MODE)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def atomic_write_figure(path: str | os.PathLike, fig: Any, **savefig: Any) -> Path:
    """Save a matplotlib figure to ``path`` atomically (``fig.savefig`` into memory with the
    keyword arguments ``savefig``, e.g. ``format="png", dpi=110``, then :func:`atomic_write_bytes`);
    return the path."""
    buf = io.BytesIO()
    fig.savefig(buf, **savefig)
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write a UTF-8 text file atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as indented JSON atomically."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """The bytes of an uncompressed ``.npz`` of ``arrays``, reproducible to the byte.

    Members are written in sorted order with a fixed zip timestamp, so the same arrays always give the
    same bytes; ``numpy.load`` reads it like any ``.npz``. Object arrays are refused.
    """
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for key in sorted(arrays):
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_TIME)
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(arrays[key]), allow_pickle=False)
    return buf.getvalue()


def atomic_save_npz(path: str | os.PathLike, **arrays: np.ndarray) -> None:
    """Save arrays as a reproducible uncompressed ``.npz`` (:func:`npz_bytes`), atomically."""
    atomic_write_bytes(path, npz_bytes(arrays))


def clean_temporary_files(folder: str | os.PathLike) -> int:
    """Remove the temporary files of interrupted atomic writes below ``folder``; return how many."""
    folder = Path(folder)
    if not folder.exists():
        return 0
    count = 0
    for tmp in folder.rglob(f".*{TMP_SUFFIX}"):
        if tmp.is_file():
            tmp.unlink(missing_ok=True)
            count += 1
    return count
