"""Checkpoints refuse the wrong code: another state format or another code revision."""

import json
from pathlib import Path

import pytest

import ladips
import ladips.experiments.checkpoint as checkpoint
from ladips.experiments import ResultFileError, run_experiment
from ladips.experiments.checkpoint import (
    CHECKPOINT,
    STATE_FORMAT,
    CheckpointMismatch,
    code_revision,
    load_checkpoint,
    save_checkpoint,
    source_hash,
)
from ladips.experiments.factory import build_task
from ladips.experiments.results import trial_folder
from ladips.experiments.trial import start_trial, step


@pytest.fixture
def saved(toy_config, tmp_path):
    """A checkpoint of trial 0 of ``toy_config`` after one iteration, in the run folder's
    ``trial_000`` (so that a run of the same configuration resumes it)."""
    from ladips.experiments.runner import prepare_run_folder

    prepare_run_folder(tmp_path, toy_config, restart=False)
    folder = trial_folder(tmp_path, 0)
    folder.mkdir(parents=True)
    state = start_trial(toy_config, 0)
    step(state, build_task(toy_config))
    save_checkpoint(folder, state)
    return folder


def _header(folder: Path) -> dict:
    data = (folder / CHECKPOINT).read_bytes()
    return json.loads(data.split(b"\n", 2)[1])


def test_the_header_records_format_revision_and_configuration(toy_config, saved):
    header = _header(saved)
    assert header["state_format"] == STATE_FORMAT
    assert header["revision"] == code_revision()
    assert header["revision"]["ladips"] == ladips.__version__
    assert header["trial_hash"] == toy_config.trial_hash() and header["index"] == 0
    assert load_checkpoint(saved, toy_config, 0).iteration == 1


def test_another_state_format_is_refused_naming_both(toy_config, saved, monkeypatch):
    monkeypatch.setattr(checkpoint, "STATE_FORMAT", STATE_FORMAT + 1)
    pattern = (
        rf"checkpoint\.pkl: written with checkpoint state format {STATE_FORMAT} by ladips .*; "
        rf"this code reads format {STATE_FORMAT + 1} .*use --restart to discard it"
    )
    with pytest.raises(CheckpointMismatch, match=pattern):
        load_checkpoint(saved, toy_config, 0)


def test_a_format_1_checkpoint_is_refused(toy_config, saved):
    (saved / CHECKPOINT).write_bytes(b"LADIPS-CHECKPOINT/1\n" + b"\x80\x05old pickle")
    with pytest.raises(
        CheckpointMismatch, match=rf"state format 1 .*reads format {STATE_FORMAT}.*--restart"
    ):
        load_checkpoint(saved, toy_config, 0)


def test_another_code_revision_is_refused_naming_both(toy_config, saved, tmp_path, monkeypatch):
    ours = code_revision()
    other = {"ladips": ours["ladips"], "source": "0123456789abcdef"}
    monkeypatch.setattr(checkpoint, "code_revision", lambda: other)
    pattern = (
        rf"written by ladips {ours['ladips']} \(source {ours['source']}\), this is "
        rf"ladips {ours['ladips']} \(source 0123456789abcdef\).*--restart to discard it"
    )
    with pytest.raises(CheckpointMismatch, match=pattern):
        load_checkpoint(saved, toy_config, 0)
    # through the runner: the trial fails with that message, --restart starts afresh
    outcome = run_experiment(toy_config, tmp_path, progress=False)
    assert outcome.completed == [1] and "another code revision" in outcome.failed[0]
    assert run_experiment(toy_config, tmp_path, progress=False, restart=True).completed == [0, 1]


def test_another_ladips_version_is_refused(toy_config, saved, monkeypatch):
    other = {**code_revision(), "ladips": "9.9.9"}
    monkeypatch.setattr(checkpoint, "code_revision", lambda: other)
    with pytest.raises(CheckpointMismatch, match=r"this is ladips 9\.9\.9"):
        load_checkpoint(saved, toy_config, 0)


def test_a_damaged_body_fails_its_checksum(toy_config, saved):
    path = saved / CHECKPOINT
    data = bytearray(path.read_bytes())
    data[-10] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(ResultFileError, match=r"checkpoint\.pkl: truncated or corrupt .*checksum"):
        load_checkpoint(saved, toy_config, 0)


def test_the_source_hash_follows_every_source_file(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    before = source_hash(tmp_path)
    assert before is not None and len(before) == 16
    (tmp_path / "notes.txt").write_text("not code")
    assert source_hash(tmp_path) == before
    (tmp_path / "sub" / "b.py").write_text("y = 3\n")
    edited = source_hash(tmp_path)
    assert edited != before
    (tmp_path / "sub" / "b.py").rename(tmp_path / "b.py")
    assert source_hash(tmp_path) not in (before, edited)
    assert source_hash(tmp_path / "sub") is None


def test_the_revision_is_that_of_the_imported_package():
    package = Path(ladips.__file__).parent
    assert code_revision()["source"] == source_hash(package)
    assert code_revision() is code_revision()  # computed once per process
    assert set(code_revision()) == {"ladips", "source"}
    assert len(list(package.rglob("*.py"))) > 10
