"""Disk problems: one line naming the file and the OS error (exit 4), the last good
checkpoint kept, no partial or temporary file left. Writes are refused by a patched
``os.open``/``os.write`` (the tests run as root, for whom chmod does not block writes)."""

import errno
import os
from pathlib import Path

import pytest
from cli_helpers import TINY

from ucmar import run, run_files
from ucmar.training.checkpoint import load_checkpoint, save_checkpoint
from ucmar.training.logging import RunLogger

REAL_OPEN = os.open


def refuse_writes(monkeypatch, code: int, name: str, after: int = 0):
    """Creating a temporary file of ``name`` fails with ``code`` after ``after`` successes."""
    seen = {"n": 0}

    def fake_open(path, flags, *args, **kwargs):
        if Path(path).name.startswith(name + ".") and flags & os.O_CREAT:
            seen["n"] += 1
            if seen["n"] > after:
                raise OSError(code, os.strerror(code), str(path))
        return REAL_OPEN(path, flags, *args, **kwargs)

    monkeypatch.setattr(os, "open", fake_open)


def full_disk_on_write(monkeypatch):
    """Every ``os.write`` fails with ENOSPC after the file was created (a partial file)."""
    def fake_write(fd, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "write", fake_write)


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS, errno.EPERM])
def test_a_refused_checkpoint_write_ends_in_one_line_and_keeps_the_last_good_one(
        code, invoke, tmp_path, monkeypatch):
    run_dir = tmp_path / "run"
    refuse_writes(monkeypatch, code, "checkpoint.pt", after=1)  # the 2nd checkpoint fails
    result = invoke(run.command, [*TINY, f"hydra.run.dir={run_dir}"], tmp_path)
    assert result.code == 4
    assert len(result.lines) == 1 and "Traceback" not in result.err
    assert result.err.strip() == f"error: {run_dir / 'checkpoint.pt'}: {os.strerror(code)}"
    assert load_checkpoint(run_dir / "checkpoint.pt")["iteration"] == 1
    assert not list(run_dir.glob("*.tmp"))


def test_a_full_disk_mid_write_leaves_the_previous_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, iteration=1)
    before = path.read_bytes()
    full_disk_on_write(monkeypatch)
    with pytest.raises(OSError) as info:
        save_checkpoint(path, iteration=2)
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]


def test_a_full_disk_while_logging_leaves_no_metrics_temporary(tiny, tmp_path, monkeypatch):
    cfg = tiny()
    Path(cfg.run_dir).mkdir(parents=True)
    logger = RunLogger(cfg.logger, cfg.run_dir, {})
    logger.log({"iteration": 0, "frames": 32, "reward": 0.5})
    before = (Path(cfg.run_dir) / "metrics.csv").read_bytes()
    full_disk_on_write(monkeypatch)
    with pytest.raises(OSError, match="metrics.csv"):
        logger.log({"iteration": 1, "frames": 64, "reward": 0.25})
    logger.close()
    assert (Path(cfg.run_dir) / "metrics.csv").read_bytes() == before
    assert sorted(p.name for p in Path(cfg.run_dir).iterdir()) == ["metrics.csv"]


def test_json_is_strict_with_nan_and_infinity_as_null(tmp_path):
    import numpy as np

    run_files.write_json(tmp_path / "r.json", {"a": float("nan"), "b": (1, float("inf")),
                                               "c": np.float32(0.5), "d": [-float("inf")]})
    assert (tmp_path / "r.json").read_text() == (
        '{\n  "a": null,\n  "b": [\n    1,\n    null\n  ],\n  "c": 0.5,\n  "d": [\n    null\n'
        '  ]\n}\n')
