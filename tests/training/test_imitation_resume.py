"""Imitation survives a kill: cached demonstrations, a checkpoint per cloning epoch, and a
resumed run that ends exactly where an uninterrupted one does."""

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from helpers import tiny_config
from test_train import read_rows

from ucmar import run_files
from ucmar.config import ImitationConfig
from ucmar.losses import cloning
from ucmar.training import imitation, loop
from ucmar.training.checkpoint import load_checkpoint


class Killed(Exception):
    pass


def cloning_config(tiny, name, tmp_path, *, frames=0, cache=None, epochs=3):
    cfg = tiny(run_dir=str(tmp_path / name))
    icfg = ImitationConfig(episodes=3, epochs=epochs, minibatch=4,
                           cache=str(cache) if cache else None)
    cfg = replace(cfg, algo=replace(cfg.algo, total_frames=frames, imitation=icfg))
    return replace(cfg, env=replace(cfg.env, on_target="nothing", collision_system="soft"))


def csv_text(cfg, name):
    return (Path(cfg.run_dir) / name).read_text()


def policy_state(cfg):
    return load_checkpoint(Path(cfg.run_dir) / run_files.CHECKPOINT)["policy"]


def assert_same_state(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def die_at_minibatch(monkeypatch, n):
    """The n-th cloning minibatch (counted from 1) raises :class:`Killed`."""
    real = cloning.quantile_critic_loss  # once per minibatch, in the cloning loss only
    calls = {"n": 0}

    def dying(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == n:
            raise Killed
        return real(*args, **kwargs)

    monkeypatch.setattr(cloning, "quantile_critic_loss", dying)
    return calls


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The uninterrupted run of each budget, trained once for every cut."""
    runs = {}

    def get(frames):
        if frames not in runs:
            root = tmp_path_factory.mktemp(f"full{frames}")
            cfg = cloning_config(lambda run_dir: tiny_config(run_dir), "full", root,
                                 frames=frames)
            loop.train(cfg)
            runs[frames] = cfg
        return runs[frames]

    return get


@pytest.mark.parametrize("frames", [0, 64])  # cloning alone; cloning, then PPO
@pytest.mark.parametrize("cut", ["first epoch", "last epoch", "between epochs"])
def test_a_cloning_cut_anywhere_resumes_to_the_uninterrupted_numbers(tiny, tmp_path, monkeypatch,
                                                                    uninterrupted, frames, cut):
    full = uninterrupted(frames)
    per_epoch = -(-imitation.demonstrations(full)[0].shape[0] // 4)
    broken = cloning_config(tiny, "broken", tmp_path, frames=frames)
    at = {"first epoch": 2, "last epoch": 2 * per_epoch + 2,
          "between epochs": per_epoch + 1}[cut]
    die_at_minibatch(monkeypatch, at)
    with pytest.raises(Killed):
        loop.train(broken)
    monkeypatch.undo()
    checkpoint = Path(broken.run_dir) / run_files.CHECKPOINT
    done = (at - 1) // per_epoch  # the epochs finished before the cut: none lost but its own
    if done == 0:
        assert not checkpoint.exists()
    else:
        assert load_checkpoint(checkpoint)["imitation"]["epochs_done"] == done
    loop.train(replace(broken, resume=True))
    assert csv_text(broken, run_files.IMITATION_CSV) == csv_text(full, run_files.IMITATION_CSV)
    assert_same_state(policy_state(broken), policy_state(full))
    if frames:
        assert read_rows(broken.run_dir) == read_rows(full.run_dir)


def test_a_run_with_cached_demonstrations_plans_nothing_and_repeats_the_first(tiny, tmp_path,
                                                                            monkeypatch):
    cache = tmp_path / "cache"
    first = cloning_config(tiny, "first", tmp_path, cache=cache, frames=64)
    loop.train(first)
    assert len(list(cache.glob("*.pt"))) == 1

    def no_planning(*args, **kwargs):
        raise AssertionError("planned although the cache holds the demonstrations")

    monkeypatch.setattr(imitation, "collect_demonstrations", no_planning)
    second = cloning_config(tiny, "second", tmp_path, cache=cache, frames=64)
    loop.train(second)
    assert csv_text(second, run_files.IMITATION_CSV) == csv_text(first, run_files.IMITATION_CSV)
    assert read_rows(second.run_dir) == read_rows(first.run_dir)


def test_corrupt_and_stale_caches_are_said_and_rebuilt_never_used(tiny, tmp_path, capsys):
    cache = tmp_path / "cache"
    cfg = cloning_config(tiny, "run", tmp_path, cache=cache)
    fresh, summary = imitation.demonstrations(cfg)
    store = imitation.DemonstrationCache(cache)
    path = store.path(imitation.demonstration_key(cfg))
    good = path.read_bytes()

    path.write_bytes(good[: len(good) // 2])  # a truncated file
    capsys.readouterr()
    again, _ = imitation.demonstrations(cfg)
    assert "is corrupt" in capsys.readouterr().out
    assert (again == fresh).all() and path.read_bytes() != good[: len(good) // 2]

    # the same file name with another key inside: made by other settings or code
    other = replace(cfg, algo=replace(cfg.algo, gamma=0.5))
    store.save(imitation.demonstration_key(other), fresh, summary)
    os.replace(store.path(imitation.demonstration_key(other)), path)
    capsys.readouterr()
    again, _ = imitation.demonstrations(cfg)
    assert "is stale" in capsys.readouterr().out
    assert (again == fresh).all()
    assert store.load(imitation.demonstration_key(cfg)) is not None  # rebuilt in place

    payload = torch.load(path, weights_only=True)  # one observation changed, digest kept
    payload["tensors"]["agents/observation"][0].view(-1)[0] ^= 1
    torch.save(payload, path)
    capsys.readouterr()
    assert store.load(imitation.demonstration_key(cfg)) is None
    assert "digest does not match" in capsys.readouterr().out


def test_the_key_holds_everything_that_determines_the_demonstrations(tiny, tmp_path):
    cfg = cloning_config(tiny, "run", tmp_path)
    key = imitation.demonstration_key(cfg)
    changed = [replace(cfg, seed=1), replace(cfg, env=replace(cfg.env, num_agents=4)),
               replace(cfg, algo=replace(cfg.algo, gamma=0.9)),
               replace(cfg, algo=replace(cfg.algo, num_envs=4)),
               replace(cfg, algo=replace(cfg.algo, imitation=replace(cfg.algo.imitation,
                                                                     attempts=2)))]
    assert all(imitation.demonstration_key(c) != key for c in changed)
    same = replace(cfg, algo=replace(cfg.algo, lr=1.0, imitation=replace(
        cfg.algo.imitation, epochs=9, lr=0.5)))  # what cloning does with them is not the key
    assert imitation.demonstration_key(same) == key


def test_the_phases_report_progress_through_the_logger(tiny, tmp_path, monkeypatch):
    seen = []
    monkeypatch.setattr(loop.RunLogger, "log_phase",
                        lambda self, phase, numbers: seen.append((phase, dict(numbers))))
    loop.train(cloning_config(tiny, "run", tmp_path, epochs=2))
    phases = [p for p, _ in seen]
    assert phases[0] == "demonstrations" and phases.count("cloning") == 2
    demo = [n for p, n in seen if p == "demonstrations"]
    assert all(0.0 < n["solved"] <= 1.0 for n in demo)
    cloning = [n for p, n in seen if p == "cloning"]
    assert [n["epoch"] for n in cloning] == [0, 1]
    assert all({"loss_bc", "accuracy"} <= n.keys() for n in cloning)


def test_a_real_kill_9_during_cloning_resumes_to_the_uninterrupted_numbers(tmp_path):
    """``python -m ucmar.run`` with cloning alone, killed with SIGKILL as soon as its first
    cloning checkpoint exists, then resumed: the same imitation.csv and results as a run
    never killed."""
    args = [sys.executable, "-m", "ucmar.run", "env.size=8", "env.num_agents=3",
            "env.max_steps=16", "env.on_target=nothing", "env.collision_system=soft",
            "model.hidden=16", "model.conv_channels=8", "model.message_dim=16",
            "model.quantiles=4", "algo.num_envs=2", "algo.rollout_steps=16",
            "algo.total_frames=0", "algo.imitation.episodes=12", "algo.imitation.epochs=4",
            "algo.imitation.minibatch=2", "algo.imitation.cache=null", "eval.episodes=4",
            "eval.num_envs=2", "eval.references=false", "logger=none", "num_threads=1"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}

    def run(name, *extra, wait=True):
        cmd = [*args, f"hydra.run.dir={tmp_path / name}", *extra]
        if wait:
            subprocess.run(cmd, check=True, env=env, capture_output=True, timeout=300)
            return None
        return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)

    run("full")
    proc = run("killed", wait=False)
    checkpoint = tmp_path / "killed" / run_files.CHECKPOINT
    deadline = time.monotonic() + 240
    while not checkpoint.is_file() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    if proc.poll() is not None:
        pytest.fail("the run ended before its first cloning checkpoint could be killed")
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (tmp_path / "killed" / run_files.RESULTS_JSON).exists()
    done = load_checkpoint(checkpoint)["imitation"]["epochs_done"]
    assert 1 <= done < 4
    run("killed", "resume=true")
    for name in (run_files.IMITATION_CSV, run_files.EVAL_EPISODES_CSV):
        assert (tmp_path / "killed" / name).read_text() == (tmp_path / "full" / name).read_text()
