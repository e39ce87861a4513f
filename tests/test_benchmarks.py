"""Every performance script of ``benchmarks/`` at its smallest settings: it runs, prints its
table's header, and its figures are finite numbers (the scripts' ``main(argv)``, in this
process; ``nox -s bench`` runs them at full size)."""

import importlib
import math
import re
import sys
from pathlib import Path

import pytest
import torch

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def run(name: str, argv: list[str], capsys) -> str:
    sys.path.insert(0, str(BENCHMARKS))
    try:
        module = importlib.import_module(name)
        code = module.main(argv)
    finally:
        sys.path.remove(str(BENCHMARKS))
    assert code in (None, 0)
    return capsys.readouterr().out


def numbers(line: str) -> list[float]:
    values = [float(x) for x in NUMBER.findall(line)]
    assert values and all(math.isfinite(v) for v in values), line
    return values


def table_rows(out: str, header: str) -> list[list[str]]:
    lines = out.splitlines()
    i = next(i for i, line in enumerate(lines) if line.startswith(header))
    rows = []
    for line in lines[i + 2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    assert rows, out
    return rows


def test_env_throughput(capsys):
    out = run("env_throughput", ["--seconds", "0.05", "--agents", "2", "--sizes", "8",
                                 "--repeats", "1"], capsys)
    lines = out.splitlines()
    assert lines[1].split()[:6] == ["map", "N", "raw", "ucmar", "B=1", "ucmar"]
    (row,) = [line for line in lines[2:] if line.strip()]
    assert row.split()[:2] == ["8x8", "2"] and min(numbers(row.split("8x8")[1])) >= 0


def test_actor_forward(capsys):
    out = run("actor_forward", ["--agents", "2", "--layout", "env1", "--warmup", "0",
                                "--repeats", "1"], capsys)
    (row,) = table_rows(out, "| N | envs | train us/agent |")
    assert row[:2] == ["2", "1"] and all(x > 0 for x in numbers(" ".join(row[2:8])))


def test_attention_paths(capsys):
    out = run("attention_paths", ["--sizes", "2", "--agents", "8", "--k", "2", "--d", "8",
                                  "--repeats", "1", "--calls", "1"], capsys)
    (row,) = table_rows(out, "| N | envs | old ms | gather ms | dense ms |")
    assert row[:2] == ["2", "4"] and row[-1] in ("dense", "gather")
    assert all(x > 0 for x in numbers(" ".join(row[2:7])))


def test_value_estimator(capsys):
    out = run("value_estimator", ["--repeats", "1"], capsys)
    assert out.startswith("rollout (16, 64) x 8 agents")
    lines = out.splitlines()
    assert [line.split(":")[0].strip() for line in lines[1:3]] == ["reuse", "full"]
    for line in lines[1:3]:
        numbers(line)
    for line in lines[3:5]:  # the reused values are the ones a pass would compute
        assert line.strip().startswith("reuse vs full") and numbers(line)[-1] < 1e-5


def test_bptt_update_time(capsys):
    out = run("bptt_update_time", ["--lengths", "1", "16", "--repeats", "1"], capsys)
    lines = out.splitlines()
    assert lines[0].startswith("PPO update of one iteration")
    assert [line.split(":")[0] for line in lines[1:3]] == ["bptt_length=  1", "bptt_length= 16"]
    assert lines[1].endswith("x1.00 of bptt_length=1") and numbers(lines[2])[1] > 0


def test_inactive_agents(capsys):
    out = run("inactive_agents", ["--repeats", "1"], capsys)
    lines = out.splitlines()
    assert lines[0].startswith("untrained default policy: comm=ucmar")
    assert "all agents:" in lines[1] and "active agents:" in lines[2]
    assert numbers(lines[1])[-1] > 0 and numbers(lines[2])[-1] > 0
    assert lines[3].strip().startswith("active / all =") and numbers(lines[3])[1] < 1e-5


def test_run_outputs(capsys):
    out = run("run_outputs", ["--agents", "2"], capsys)
    lines = out.splitlines()
    assert lines[0].startswith("ucmar, 2 agents on random")
    assert lines[1].strip().startswith("export_policy:") and numbers(lines[1])[0] > 0
    assert lines[2].strip().startswith("animate_policy:") and numbers(lines[2])[0] > 0


def test_threads_precision_one_configuration(capsys):
    # the measurement of one table cell (the full table runs 8 of them, each in a process)
    out = run("threads_precision", ["--child", "1,fp32", "--updates", "1", "--minibatch", "1"],
              capsys)
    (seconds,) = numbers(out)
    assert seconds > 0


def test_device_check_without_a_gpu(capsys):
    if torch.cuda.is_available():
        pytest.skip("a CUDA device: the check itself is run as `python benchmarks/device_check.py`")
    assert run("device_check", [], capsys).strip() == "no CUDA device; not run"


def test_train_throughput(capsys):
    out = run("train_throughput", ["--agents", "2", "--iterations", "1", "--frames", "128",
                                   "--num-envs", "2", "--threads", "1"], capsys)
    lines = out.splitlines()
    assert lines[0].startswith("training agent-steps/s") and "128 env steps" in lines[0]
    names = [line.split(":")[0].split()[-1] for line in lines[2:-1]]
    assert names == ["none", "always", "random", "nearest", "ic3net", "tarmac", "ucmar",
                     "none-mlp", "ucmar-mlp"]
    for line in lines[1:-1]:
        assert line.startswith("N=  2") and all(x > 0 for x in numbers(line.split(":", 1)[1]))
    assert lines[-1].startswith("N=  2  none / plain =") and "ucmar / none" in lines[-1]
    assert all(x > 0 for x in numbers(lines[-1].split("N=  2", 1)[1]))


def test_inference_time(capsys):
    out = run("inference_time", ["--agents", "3", "--steps", "2", "--episodes", "1",
                                 "--warmup", "0"], capsys)
    assert out.startswith("pogema_v0 + PogemaAgent (greedy, shield none): 3 agents, 2 steps")
    header = "| file | pogema s | obs+guidance s | forward s | shield s | total s | CPU s |"
    rows = table_rows(out, header)
    assert [row[0] for row in rows] == ["policy.pt", "policy.pt2"]
    for row in rows:
        assert all(float(row[i]) > 0 for i in (1, 3, 5, 6)) and float(row[2]) >= 0
        assert float(row[4]) == 0.0 and row[7] == "2"  # no shield, no shield time
    # enough agent-steps (16 x 32) for the shield's seconds to show at the table's 3 decimals
    out = run("inference_time", ["--agents", "16", "--steps", "32", "--episodes", "1",
                                 "--warmup", "0", "--files", "pt", "--shield", "pibt"], capsys)
    (row,) = table_rows(out, header)
    assert row[0] == "policy.pt" and float(row[4]) > 0


def test_demonstration_memory(capsys):
    out = run("demonstration_memory", ["--episodes", "8", "--agents", "8"], capsys)
    line = out.strip().splitlines()[-1]
    assert line.startswith("8 episodes at 8 agents (")
    assert float(re.search(r"data (\S+) MiB", line).group(1)) > 0
    assert "x the data" in line and all(math.isfinite(x) for x in numbers(line))
