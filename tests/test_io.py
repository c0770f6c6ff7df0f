"""Atomic writes: reproducible npz bytes, umask-respecting modes, no leftovers on failure."""

from __future__ import annotations

import os

import numpy as np
import pytest

from ladips import _io
from ladips._io import (
    TMP_SUFFIX,
    atomic_save_npz,
    atomic_write_bytes,
    atomic_write_json,
    clean_temporary_files,
    npz_bytes,
)


def test_npz_bytes_are_reproducible_and_load(tmp_path):
    arrays = {"b": np.arange(3.0), "a": np.eye(2, dtype=bool)}
    data = npz_bytes(arrays)
    assert data == npz_bytes(dict(reversed(arrays.items())))
    atomic_save_npz(tmp_path / "x.npz", **arrays)
    assert (tmp_path / "x.npz").read_bytes() == data
    with np.load(tmp_path / "x.npz") as loaded:
        np.testing.assert_array_equal(loaded["b"], arrays["b"])
        assert loaded["a"].dtype == bool


def test_written_files_follow_the_umask(tmp_path):
    atomic_write_json(tmp_path / "a.json", {"x": 1})
    mode = (tmp_path / "a.json").stat().st_mode & 0o777
    mask = os.umask(0)
    os.umask(mask)
    assert mode == 0o666 & ~mask


def test_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "r.bin"
    atomic_write_bytes(target, b"old")

    def broken_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(_io.os, "replace", broken_replace)
    with pytest.raises(OSError, match="No space left"):
        atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"old"
    assert not list(tmp_path.glob(f"*{TMP_SUFFIX}"))


def test_clean_temporary_files(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / f".result.npz.abc{TMP_SUFFIX}").write_bytes(b"partial")
    (tmp_path / "keep.npz").write_bytes(b"x")
    assert clean_temporary_files(tmp_path) == 1
    assert [p.name for p in tmp_path.rglob("*") if p.is_file()] == ["keep.npz"]


def test_a_figure_is_written_as_savefig_renders_it_and_no_temporary_stays(tmp_path):
    import io

    pytest.importorskip("matplotlib")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2, 2))
    fig.add_subplot().plot([0, 1], [1, 0])
    path = _io.atomic_write_figure(tmp_path / "sub" / "f.png", fig, format="png", dpi=50)
    expected = io.BytesIO()
    fig.savefig(expected, format="png", dpi=50)
    assert path == tmp_path / "sub" / "f.png"
    assert path.read_bytes() == expected.getvalue()
    assert [p.name for p in path.parent.iterdir()] == ["f.png"]
