"""The same error path in every command: ucmar.evaluate, the analyses, the render command;
and a few real subprocesses (the ``__main__`` entries, the debug switch)."""

import os
import subprocess
import sys

import pytest

from ucmar import evaluate
from ucmar import render_command as render
from ucmar.analysis import cost_utility, generalization, prior_methods, strategies, uncertainty
from ucmar.cli import command

ANALYSES = [cost_utility, generalization, prior_methods, strategies, uncertainty]


def one_line_error(result, code, fragment):
    assert result.code == code, result.lines
    assert len(result.lines) == 1 and "Traceback" not in result.out + result.err, result.lines
    assert fragment in result.err, result.err


@pytest.mark.parametrize("args, fragment", [
    (["checkpoint=/nowhere/checkpoint.pt"], "no checkpoint at '/nowhere/checkpoint.pt'"),
    (["checkpoint=x.pt", "num_threads=-1"], "num_threads=-1 is not valid"),
    (["checkpoint=x.pt", "bogus=1"], "Could not override 'bogus'"),
])
def test_evaluate_refuses_in_one_line(invoke, tmp_path, args, fragment):
    result = invoke(evaluate.command, args, tmp_path)
    one_line_error(result, 2, fragment)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("module", ANALYSES, ids=lambda m: m.__name__.rsplit(".", 1)[-1])
def test_every_analysis_refuses_a_bad_argument_in_one_line(invoke, tmp_path, module):
    result = invoke(lambda: command(module.main, bad_input=(ValueError,)),
                    [f"runs={tmp_path}", "bogus=1"], tmp_path)
    one_line_error(result, 2, "unrecognized arguments: --bogus=1")


def test_an_analysis_that_cannot_write_names_the_file(invoke, tmp_path):
    (tmp_path / "runs").mkdir()
    (tmp_path / "taken").write_text("a file, not a folder")
    result = invoke(lambda: command(strategies.main, bad_input=(ValueError,)),
                    [f"runs={tmp_path / 'runs'}", f"out={tmp_path / 'taken' / 'out'}"], tmp_path)
    one_line_error(result, 4, str(tmp_path / "taken"))


@pytest.mark.parametrize("args, code, fragment", [
    (["random", "density=1.5"], 2, "density=1.5 is not valid; expected a number in [0.0, 1.0]"),
    (["random", "walls"], 2, "option 'walls' is not valid; expected key=value"),
    (["warehouse", "preset=huge"], 2, "huge"),
    (["random", "--agents", "x"], 2, "argument --agents: invalid int value: 'x'"),
    (["random", "--out", "TMP/taken/map.png"], 4, "taken"),
])
def test_render_refuses_in_one_line(invoke, tmp_path, args, code, fragment):
    (tmp_path / "taken").write_text("a file, not a folder")
    args = [a.replace("TMP", str(tmp_path)) for a in args]
    result = invoke(lambda: command(render.main, bad_input=(ValueError,)), args, tmp_path)
    one_line_error(result, code, fragment)


def test_debug_shows_the_traceback_of_an_expected_failure(invoke, tmp_path):
    result = invoke(lambda: command(render.main, bad_input=(ValueError,)),
                    ["random", "density=1.5"], tmp_path)
    assert result.code == 2
    with pytest.raises(Exception, match="density=1.5"):
        invoke(lambda: command(render.main, bad_input=(ValueError,)),
               ["random", "density=1.5", "debug=true"], tmp_path)


def module_main(module, *args, cwd):
    env = {k: v for k, v in os.environ.items() if k not in ("UCMAR_DEBUG", "HYDRA_FULL_ERROR")}
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_the_run_command_as_a_process(tmp_path):
    out = module_main("ucmar.run", "env.size=1", "num_threads=1", cwd=tmp_path)
    assert out.returncode == 2
    assert out.stdout == "" and out.stderr == (
        "error: env: size=1 is not valid; expected None or an integer >= 2\n")
    assert list(tmp_path.iterdir()) == []
    debug = module_main("ucmar.run", "env.size=1", "num_threads=1", "debug=true", cwd=tmp_path)
    assert debug.returncode == 1 and "Traceback" in debug.stderr
    assert "size=1 is not valid" in debug.stderr


def test_the_render_command_as_a_process(tmp_path):
    out = module_main("ucmar.envs.render", "random", "density=1.5", cwd=tmp_path)
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert out.stderr.startswith("error: density=1.5 is not valid")


def test_the_render_command_names_itself_as_users_type_it(tmp_path):
    out = module_main("ucmar.envs.render", "--agents", "2", cwd=tmp_path)  # no family
    assert out.returncode == 2
    assert out.stderr.startswith("python -m ucmar.envs.render: error: ")
