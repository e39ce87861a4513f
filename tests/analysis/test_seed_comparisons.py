"""The two seed-paired comparison commands on hand-made run folders: the printed tables'
rows and columns, and the paired difference computed by hand."""

import csv

import pytest

from ucmar.analysis import benchmark_comparison, run_comparison


def table(text: str, header_start: str) -> list[list[str]]:
    """The body rows (cells) of the markdown table whose header starts ``header_start``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(header_start))
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def test_run_comparison_prints_seed_means_and_the_hand_computed_paired_difference(
        make_run, capsys):
    for label, values in {"mine": (0.5, 0.7), "base": (0.4, 0.4)}.items():
        for seed, sr in enumerate(values):
            make_run("ucmar", "random", seed, {"success_rate": [sr, sr],
                                               "episode_success": [0.0, 1.0]},
                     name=f"{label}_s{seed}")
    make_run("none", "random", 0, {"success_rate": [1.0]}, name="not_a_seed_folder")
    run_comparison.main([f"runs={make_run.root}/*", "baseline=base"])
    out = capsys.readouterr().out
    levels = table(out, "| label | seeds |")
    assert [r[:2] for r in levels] == [["base", "2"], ["mine", "2"]]
    assert levels[1][2].startswith("0.600 [")  # mean over seeds of 0.5 and 0.7
    assert levels[0][2] == "0.400 [0.400, 0.400]"
    diffs = table(out.split("Difference to base")[1], "| label | seeds |")
    # per-seed differences 0.1 and 0.3: mean 0.2; t(0.975, 1) * 0.1 = 1.2706
    assert diffs == [["mine", "2", "+0.200 [-1.071, +1.471] no", "+0.000 [+0.000, +0.000] n/a"]]


def test_run_comparison_refuses_a_bad_metric_and_an_empty_glob(make_run, capsys, tmp_path):
    make_run("none", "random", 0, {"success_rate": [1.0]}, name="none_s0")
    with pytest.raises(SystemExit) as exc:
        run_comparison.main([f"runs={make_run.root}/*", "diff_metrics=success_rate,ISR"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "diff_metrics='ISR' is not valid" in err and "episode_success" in err
    with pytest.raises(SystemExit):
        run_comparison.main([f"runs={tmp_path}/nothing_*"])
    assert "names no folder" in capsys.readouterr().err


def write_benchmark_run(root, name, own, rows):
    folder = root / name
    folder.mkdir(parents=True)
    with open(folder / "benchmark_results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, ["policy", "num_agents", "ISR", "CSR", "SoC", "success_rate",
                                "gate_rate"])
        w.writeheader()
        for policy, n, isr, csr in rows:
            w.writerow({"policy": policy, "num_agents": n, "ISR": isr, "CSR": csr, "SoC": 10,
                        "success_rate": isr, "gate_rate": "" if policy == "astar" else 0.5})


def test_benchmark_comparison_levels_references_and_paired_differences(tmp_path, capsys):
    # two instances per file: the per-seed mean is their mean
    write_benchmark_run(tmp_path, "mine_s0_random", "mine",
                        [("mine", 8, 0.6, 0.0), ("mine", 8, 0.8, 1.0), ("astar", 8, 1.0, 1.0)])
    write_benchmark_run(tmp_path, "mine_s1_random", "mine",
                        [("mine", 8, 0.9, 1.0), ("mine", 8, 0.9, 1.0)])
    write_benchmark_run(tmp_path, "none_s0_random", "none", [("none", 8, 0.5, 0.0)] * 2)
    write_benchmark_run(tmp_path, "none_s1_random", "none", [("none", 8, 0.6, 0.0)] * 2)
    benchmark_comparison.main([f"runs={tmp_path}/*_random"])
    out = capsys.readouterr().out
    levels = table(out, "| policy | agents | seeds |")
    assert [r[:3] for r in levels] == [["mine", "8", "2"], ["none", "8", "2"],
                                       ["astar (reference; over maps)", "8", "-"]]
    assert levels[0][3].startswith("0.800 [")  # ISR: mean of 0.7 (seed 0) and 0.9 (seed 1)
    assert levels[2][3] == "1.000 [1.000, 1.000]" and levels[2][8] == "-"  # no gate rate
    diffs = table(out.split("difference to none")[1], "| policy | agents | seeds |")
    # ISR differences 0.2 and 0.3: mean 0.25; CSR 0.5 and 1.0: mean 0.75
    assert [d[:4] for d in diffs] == [["mine", "8", "2", "+0.250 [-0.385, +0.885]"]]
    assert diffs[0][5].startswith("+0.750 [")
    benchmark_comparison.main([f"runs={tmp_path}/*_random", "differences_only=true",
                               "diff_metrics=CSR"])
    out = capsys.readouterr().out
    assert "mean [95% CI] over training seeds" not in out
    assert table(out, "| policy | agents | seeds |")[0][3].startswith("+0.750 [")


def test_benchmark_comparison_over_seeds_and_maps_pairs_by_map(tmp_path, capsys):
    # seed 0: mine beats none by 0.2 ISR on map 0 and by 0.4 on map 1; seed 1: by 0.3 on both
    write_benchmark_run(tmp_path, "mine_s0_random", "mine", [("mine", 8, 0.6, 0.0),
                                                             ("mine", 8, 0.9, 1.0)])
    write_benchmark_run(tmp_path, "none_s0_random", "none", [("none", 8, 0.4, 0.0),
                                                             ("none", 8, 0.5, 1.0)])
    write_benchmark_run(tmp_path, "mine_s1_random", "mine", [("mine", 8, 0.8, 1.0)] * 2)
    write_benchmark_run(tmp_path, "none_s1_random", "none", [("none", 8, 0.5, 1.0)] * 2)
    benchmark_comparison.main([f"runs={tmp_path}/*_random", "interval=seeds_and_maps"])
    out = capsys.readouterr().out
    assert "over training seeds and maps" in out
    levels = table(out, "| policy | agents | seeds |")
    assert levels[0][3].startswith("0.775 [")  # ISR: mean of 0.75 (seed 0) and 0.8 (seed 1)
    low, high = (float(x) for x in levels[0][3].split("[")[1].rstrip("]").split(","))
    # resampled seed means lie between the smallest and largest map value
    assert 0.6 <= low <= 0.775 <= high <= 0.9
    diffs = table(out.split("difference to none")[1], "| policy | agents | seeds |")
    assert "paired by seed and map" in out
    d_isr = diffs[0][3]  # per-map differences 0.2, 0.4 | 0.3, 0.3: mean 0.3, all positive
    assert d_isr.startswith("+0.300 [")
    assert float(d_isr.split("[")[1].split(",")[0]) >= 0.2 and diffs[0][4] == "yes"
    # CSR: differences 0, 0 | 0, 0 on every map: a zero-width interval, nothing to judge
    assert diffs[0][5] == "+0.000 [+0.000, +0.000]" and diffs[0][6] == "n/a"


def test_benchmark_comparison_refuses_an_unknown_interval(tmp_path):
    with pytest.raises(SystemExit):
        benchmark_comparison.main([f"runs={tmp_path}/*_random", "interval=maps"])
