"""One run, one check: ``python -m ucmar.run`` checks the config, the backend, the run folder
and the resumed checkpoint once (in preflight; the loop's own check is not called) and
builds each env it needs once."""

import pytest
from cli_helpers import TINY

from ucmar import preflight, run
from ucmar.envs.pogema import PogemaEnv
from ucmar.training import checkpoint, loop


@pytest.fixture
def counts(monkeypatch):
    seen = {"validate": 0, "refuse_existing_run": 0, "load_checkpoint": 0, "envs": 0}

    def counted(module, name):
        real = getattr(module, name)

        def wrapper(*args, **kwargs):
            seen[name] += 1
            return real(*args, **kwargs)
        monkeypatch.setattr(module, name, wrapper)

    counted(preflight, "validate")
    counted(checkpoint, "refuse_existing_run")
    counted(checkpoint, "load_checkpoint")
    real_init = PogemaEnv.__init__

    def built(self, *args, **kwargs):
        seen["envs"] += 1
        real_init(self, *args, **kwargs)
    monkeypatch.setattr(PogemaEnv, "__init__", built)

    def not_again(cfg):
        raise AssertionError("the command's run was checked again by the loop")
    monkeypatch.setattr(loop, "check_training", not_again)
    return seen


def test_a_run_checks_once_and_builds_each_env_once(counts, invoke, tmp_path):
    where = f"hydra.run.dir={tmp_path / 'run'}"
    result = invoke(run.command, [*TINY, "eval.references=true", where], tmp_path)
    assert result.code == 0, result.lines
    # envs: preflight's train and eval checks, training, the held-out evaluation of the
    # policy and both references, the map and the animated episode
    assert counts == {"validate": 1, "refuse_existing_run": 1, "load_checkpoint": 0, "envs": 5}
    for key in counts:
        counts[key] = 0
    result = invoke(run.command, [*TINY, "eval.references=true", where, "resume=true"], tmp_path)
    assert result.code == 0, result.lines  # a finished run: its results, from one load
    assert counts == {"validate": 1, "refuse_existing_run": 1, "load_checkpoint": 1, "envs": 2}
