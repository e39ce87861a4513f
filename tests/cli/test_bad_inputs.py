"""Every bad input to ``python -m ucmar.run`` ends in exit 2, one short message naming the
value, no traceback and no file written (run in-process: one Hydra call per case)."""

from pathlib import Path

import pytest
from cli_helpers import TINY, tree

from ucmar import run

MAPS = {  # map name -> map string, for the env=file cases
    "bad_char": "..%.\n....",
    "ragged": "....\n...",
    "empty": "   ",
    "walls": "###\n###",
    "unreachable": "a#A\n.#.",
    "split_pools": "@@#$$\n@@#$$",
    "one_letter": "a.A\n...",
}
FILE = ["env=file", "env.num_agents=2", "env.size=null"]


def file_case(name, extra=()):
    """A file holding map ``name`` alone (the loader checks every map of a file)."""
    return [*FILE, f"env.map_options.path=MAPS_DIR/{name}.yaml",
            f"env.map_options.map_name={name}", *extra]


# (overrides, a fragment the one-line message must hold)
CASES = {
    "size 1": (["env.size=1"], "size=1 is not valid"),
    "size 0": (["env.size=0"], "size=0 is not valid"),
    "too many agents": (["env.num_agents=200"], "num_agents=200 is too many"),
    "density above 1": (["++env.map_options.density=1.5"], "density=1.5 is not valid"),
    "density below 0": (["++env.map_options.density=-0.5"], "density=-0.5 is not valid"),
    "density nan": (["++env.map_options.density=nan"], "env.map_options.density=nan"),
    "unknown map option": (["++env.map_options.walls=3"], "['walls'] are not valid for family"),
    "unknown warehouse preset": (["env=warehouse", "env.map_options.preset=huge"], "huge"),
    "mazes size 3": (["env=mazes", "env.size=3", "env.num_agents=8"], "num_agents=8 is too many"),
    "file missing": ([*FILE, "env.map_options.path=MAPS_DIR/none.yaml"], "does not exist"),
    "file not yaml": ([*FILE, "env.map_options.path=MAPS_DIR/broken.yaml"], "not valid YAML"),
    "file not a mapping": ([*FILE, "env.map_options.path=MAPS_DIR/list.yaml"],
                           "non-empty YAML mapping"),
    "file unknown map": ([*FILE, "env.map_options.path=MAPS_DIR/walls.yaml",
                          "env.map_options.map_name=nope"], "map_name='nope' is not in"),
    "file bad characters": (file_case("bad_char"), "unsupported character '%'"),
    "file ragged rows": (file_case("ragged"), "row 1 of the map has 3 characters"),
    "file empty map": (file_case("empty"), "empty"),
    "file no free cells": (file_case("walls"), "num_agents=2 is too many"),
    "file unreachable goal": (file_case("unreachable", ["env.num_agents=1"]),
                              "agent 'a' cannot reach its goal"),
    "file pools apart": (file_case("split_pools"), "lie in different connected components"),
    "file too many letters": (file_case("one_letter"), "num_agents=2 is too many"),
    "file size mismatch": (file_case("one_letter", ["env.size=5"]), "size=5 does not match map"),
    "seed -1": (["seed=-1"], "seed=-1 is not valid; expected an integer >= 0"),
    "eval seed -3": (["eval.seed=-3"], "eval.seed=-3 is not valid"),
    "threads -1": (["num_threads=-1"], "num_threads=-1 is not valid"),
    "threads 0": (["num_threads=0"], "num_threads=0 is not valid"),
    "reward nan": (["env.reward.goal=nan"], "env.reward.goal=nan is not valid; expected a finite"),
    "lr inf": (["algo.lr=inf"], "algo.lr=inf is not valid"),
    "gamma nan": (["algo.gamma=nan"], "algo.gamma=nan is not valid"),
    "step cost -inf": (["env.reward.step_cost=-inf"], "env.reward.step_cost=-inf"),
    "radius negative": (["comm.selector.radius=-2"], "comm.selector.radius=-2.0 is not valid"),
    "minibatches 0": (["algo.minibatches=0"], "algo.minibatches=0 is not valid"),
    "unknown strategy": (["comm.name=bogus"], "comm.name='bogus' is not a registered strategy"),
    "unknown family": (["env.family=bogus"], "env.family='bogus' is not valid"),
    "unknown backend": (["logger.backend=bogus"], "logger.backend='bogus' is not valid"),
    "unknown key (Hydra)": (["bogus=1"], "Could not override 'bogus'"),
    "unknown strategy preset (Hydra)": (
        ["comm=bogus"], "Could not find 'comm/bogus'; Available options in 'comm': always, "
                        "ic3net, ic3net_rnn, nearest, none, random, tarmac, tarmac_rnn, ucmar, "
                        "ucmar_kl"),
    "unknown env preset (Hydra)": (["env=bogus"], "'env': file, mazes, random, warehouse"),
    "wrong type (Hydra)": (["env.size=abc"], "Value 'abc' of type 'str' could not be converted"),
}


@pytest.fixture(scope="module")
def maps_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("maps")
    for name, text in MAPS.items():
        rows = "".join(f"  {row}\n" for row in text.split("\n"))
        (d / f"{name}.yaml").write_text(f"{name}: |\n{rows}")
    (d / "broken.yaml").write_text("{: [\n")
    (d / "list.yaml").write_text("- a\n- b\n")
    return d


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_exits_2_with_one_line_and_writes_nothing(case, invoke, tmp_path, maps_dir):
    overrides, fragment = CASES[case]
    overrides = [o.replace("MAPS_DIR", str(maps_dir)) for o in overrides]
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    result = invoke(run.command, [*TINY, *overrides], cwd)
    assert result.code == 2, result.lines
    assert 1 <= len(result.lines) <= 3, result.lines
    assert "Traceback" not in result.out + result.err
    assert result.err.startswith("error: ")
    assert fragment in result.err, result.err
    assert tree(cwd) == {}  # no runs/ folder, no .hydra/, no log


def test_a_refused_run_removes_every_folder_made_for_it(invoke, tmp_path):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    target = tmp_path / "new" / "deeper" / "run"
    result = invoke(run.command, [*TINY, "seed=-1", f"hydra.run.dir={target}"], cwd)
    assert result.code == 2
    assert not (tmp_path / "new").exists() and tree(cwd) == {}


def test_a_refused_run_keeps_an_existing_empty_folder(invoke, tmp_path):
    target = tmp_path / "mine"
    target.mkdir()
    result = invoke(run.command, [*TINY, "seed=-1", f"hydra.run.dir={target}"], tmp_path)
    assert result.code == 2 and target.is_dir()


def test_a_refused_multirun_removes_its_job_and_sweep_folders(invoke, tmp_path):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    result = invoke(run.command, ["-m", *TINY, "seed=-1,-2", f"hydra.sweep.dir={cwd}/sweep"],
                    cwd)
    assert result.code == 2
    assert "seed=-1 is not valid" in result.err and "Traceback" not in result.err
    assert tree(cwd) == {}
