"""What a run leaves on disk: an existing run is never rewritten by a refused or finished
command, stale temporaries are removed, file modes follow the umask."""

import os
import stat
from dataclasses import replace

import pytest
from cli_helpers import TINY, tree

from ucmar import run, run_files
from ucmar.training import loop
from ucmar.training.checkpoint import load_checkpoint, save_checkpoint


@pytest.fixture
def finished_run(invoke, tmp_path):
    run_dir = tmp_path / "run"
    result = invoke(run.command, [*TINY, f"hydra.run.dir={run_dir}"], tmp_path)
    assert result.code == 0, result.lines
    return run_dir


def test_a_refused_or_finished_command_changes_no_byte_of_an_existing_run(finished_run, invoke,
                                                                         tmp_path):
    before = tree(finished_run)
    assert {".hydra/overrides.yaml", "checkpoint.pt", "results.json", "metrics.csv",
            "policy.pt", "eval_episodes.csv", "config.yaml"} <= set(before)
    where = f"hydra.run.dir={finished_run}"
    for args, code in (([*TINY, where], 2),  # the same folder again, without resume
                       ([*TINY, where, "resume=true", "seed=1"], 2),  # resume, another config
                       ([*TINY, where, "resume=true"], 0)):  # resume a finished run
        result = invoke(run.command, args, tmp_path)
        assert result.code == code, result.lines
        assert tree(finished_run) == before, args
    assert "resume=true" not in (finished_run / ".hydra" / "overrides.yaml").read_text()


def test_resuming_a_finished_run_prints_its_results(finished_run, invoke, tmp_path):
    result = invoke(run.command, [*TINY, f"hydra.run.dir={finished_run}", "resume=true"],
                    tmp_path)
    assert result.code == 0
    assert result.out.strip().startswith("ucmar on random: 2 held-out episodes")


def test_run_files_follow_the_umask(invoke, tmp_path):
    old = os.umask(0o002)
    try:
        result = invoke(run.command, [*TINY, f"hydra.run.dir={tmp_path / 'run'}"], tmp_path)
    finally:
        os.umask(old)
    assert result.code == 0
    for name in ("checkpoint.pt", "metrics.csv", "results.json", "policy.pt", "config.yaml",
                 "eval_episodes.csv"):
        assert stat.S_IMODE((tmp_path / "run" / name).stat().st_mode) == 0o664, name


def test_write_bytes_creates_files_with_the_umask_mode(tmp_path):
    old = os.umask(0o027)
    try:
        run_files.write_bytes(tmp_path / "a.bin", b"xyz")
        save_checkpoint(tmp_path / "checkpoint.pt", iteration=1)
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.bin").stat().st_mode) == 0o640
    assert stat.S_IMODE((tmp_path / "checkpoint.pt").stat().st_mode) == 0o640
    assert (tmp_path / "a.bin").read_bytes() == b"xyz"


class Killed(BaseException):
    """Stands for a kill: nothing after it runs."""


def test_a_resume_removes_the_stale_temporaries_of_a_killed_run(tiny, monkeypatch):
    cfg = tiny()  # 4 iterations, a checkpoint every 2
    real_log = loop.RunLogger.log
    calls = []

    def log_then_die(self, row):
        calls.append(row["iteration"])
        real_log(self, row)
        if row["iteration"] == 2:  # after the checkpoint of iteration 2
            raise Killed

    monkeypatch.setattr(loop.RunLogger, "log", log_then_die)
    with pytest.raises(Killed):
        loop.train(cfg)
    run_dir = tiny().run_dir
    stale = [f"{run_dir}/checkpoint.ptab12cd34.tmp", f"{run_dir}/metrics.csv.tmp",
             f"{run_dir}/results.json.77.0011aabb.tmp"]
    for path in stale:
        open(path, "wb").close()
    keep = f"{run_dir}/notes.tmp"  # not one of the run's files: left alone
    open(keep, "w").close()
    monkeypatch.setattr(loop.RunLogger, "log", real_log)
    loop.train(replace(cfg, resume=True))
    assert not any(os.path.exists(p) for p in stale)
    assert os.path.exists(keep)
    assert load_checkpoint(f"{run_dir}/checkpoint.pt")["iteration"] == 4


@pytest.mark.parametrize("key", ["hydra.run.dir", "hydra.sweep.dir"])
def test_a_run_folder_that_cannot_be_made_exits_4_in_one_line(key, invoke, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    target = blocker / "run"  # below a regular file: mkdir fails with ENOTDIR
    args = [*TINY, f"{key}={target}"] + (["-m"] if key == "hydra.sweep.dir" else [])
    result = invoke(run.command, args, tmp_path)
    assert result.code == 4, result.lines
    assert result.lines == [f"error: {key}={target} cannot be created: Not a directory"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_a_portable_path_is_relative_inside_the_working_directory(tmp_path, monkeypatch):
    inside = tmp_path / "runs" / "a" / "checkpoint.pt"
    monkeypatch.chdir(tmp_path)
    assert run_files.portable_path(inside) == os.path.join("runs", "a", "checkpoint.pt")
    assert run_files.portable_path("runs/./a/../a/checkpoint.pt") == os.path.join(
        "runs", "a", "checkpoint.pt")
    outside = tmp_path.parent / "elsewhere.yaml"
    assert run_files.portable_path(outside) == str(outside.resolve())
