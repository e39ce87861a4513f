"""Fig. 7 and Table 1: out-of-distribution map families and zero-shot team sizes.

    python -m ucmar.analysis.generalization runs=multirun/reduced
        [out=docs/results/generalization] [parts=ood,scaling] [episodes=32] [seed=...]
        [methods=none,always,random@0.5,ucmar] [train_families=warehouse]
        [targets=random,mazes,warehouse]
        [scaling_methods=ucmar] [train_agents=8] [agents=8,16,32,64] [scale_env=auto]
        [evaluate=true] [num_envs=8] [num_threads=1]

**OOD (Fig. 7).** Every run of ``methods`` trained on a family (``train_families``, default
all) is evaluated on each target family other than its own: the target's preset
(``conf/env/<target>.yaml``) with the run's agent count and the run's observation
(``observation``, ``obs_radius``: what the network reads, which the map family does not
set). One radar per (trained ->
evaluated) pair, oriented as in Fig. 4 (larger = better on every axis).

**Zero-shot scaling (Table 1).** Every run of ``scaling_methods`` trained with
``train_agents`` agents is evaluated on its own env with each count of ``agents``. With
``scale_env=auto`` (default) the map grows with the team so that the agent density stays
that of training, and the horizon grows with the map: side and ``max_steps`` times
``sqrt(N / N_train)`` (rounded up); for warehouse maps the shelf rows, shelf columns and
side margin scale instead of the side. With ``scale_env=keep`` the trained map and
horizon are kept (where N agents do not fit, that cell is skipped with a note).

The evaluations are those of :func:`ucmar.checkpoint_evaluation.evaluate_checkpoint` on
``episodes`` held-out episodes (eval seed ``seed``, default: each run's ``eval.seed``).
They are cached in ``<run>/eval/<family>_n<N>/`` (``eval_summary.json`` +
``eval_episodes.csv``, what ``python -m ucmar.evaluate`` writes): an existing evaluation
whose env, episode count and seed match is read instead of recomputed, and with
``evaluate=false`` nothing new is computed (missing cells are skipped with a note).
Aggregation: per-seed means, then mean and 95% interval across seeds. Writes
``generalization_ood.png``, ``generalization_scaling.png``, ``generalization_ood.csv``,
``generalization_scaling.csv`` and ``generalization.md``.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import math
from dataclasses import asdict, replace
from pathlib import Path

from matplotlib.ticker import ScalarFormatter

from ucmar.analysis.aggregate import aggregate_rows
from ucmar.analysis.cli import boolean, command_line, csv_list, int_list, make_parser, parse_args
from ucmar.analysis.methods import method_label, parse_method, style
from ucmar.analysis.plots import plt, radar_figure, save_figure
from ucmar.analysis.radar import RADAR_FLOOR, RADAR_METRICS, radar_axis_labels, radar_scores
from ucmar.analysis.report import (
    AGGREGATION_NOTE,
    fmt_agg,
    md_table,
    metric_label,
    seeds_episodes_caption,
    write_csv,
    write_markdown,
)
from ucmar.analysis.runs import (
    EVAL_CSV,
    EVAL_SUMMARY,
    FAMILIES,
    find_runs,
    group_runs,
    order_families,
)
from ucmar.config import env_preset, to_dataclass
from ucmar.csv_rows import read_csv_rows
from ucmar.metrics import METRICS, TASK_METRICS

NAME = "generalization"
DEFAULT_METHODS = ("none", "always", "random@0.5", "ucmar")
SCALING_METRICS = (*TASK_METRICS, "gate_rate", "messages_per_agent_step")


# --------------------------------------------------------------------------- envs


def normalise_env(env: dict) -> dict:
    """``env`` with every :class:`~ucmar.config.EnvConfig` field (defaults filled in)."""
    return asdict(to_dataclass({"env": copy.deepcopy(env)}).env)


OWN_ENV_FIELDS = ("num_agents", "observation", "obs_radius")
"""What an OOD target env takes from the trained run: the team size and what the network
reads (a guided policy is evaluated with guidance on every family)."""


def ood_env(run, target: str) -> dict:
    """The target family's preset (``conf/env/<target>.yaml``) with the run's
    :data:`OWN_ENV_FIELDS`."""
    own = normalise_env(run.env)
    return asdict(replace(env_preset(target), **{k: own[k] for k in OWN_ENV_FIELDS}))


def scaled_env(run, num_agents: int, mode: str = "auto") -> dict:
    """The run's env with ``num_agents`` agents; ``mode="auto"`` scales the map and the
    horizon by ``sqrt(num_agents / trained agents)`` (see the module docstring)."""
    env = normalise_env(run.env)
    n0 = env["num_agents"]
    env["num_agents"] = num_agents
    if mode == "keep" or num_agents == n0:
        return env
    if mode != "auto":
        raise ValueError(f"scale_env={mode!r} is not valid; expected 'auto' or 'keep'")
    f = math.sqrt(num_agents / n0)
    opts = env["map_options"]
    if env["family"] == "warehouse" and env["size"] is None:
        from ucmar.envs.maps import WAREHOUSE_PRESETS

        layout = dict(WAREHOUSE_PRESETS[opts.get("preset", "default")])
        layout.update({k: v for k, v in opts.items() if k in layout and v is not None})
        for k in ("num_shelf_rows", "num_shelf_cols", "side_margin"):
            opts[k] = math.ceil(layout[k] * f)
        env["max_steps"] = math.ceil(env["max_steps"] * f)
    elif isinstance(env["size"], int):
        env["size"] = math.ceil(env["size"] * f)
        env["max_steps"] = math.ceil(env["max_steps"] * f)
    return env


# --------------------------------------------------------------------------- evaluations


def _eval_seed(run, seed):
    return int(run.config.get("eval", {}).get("seed", 0)) if seed is None else int(seed)


def find_evaluation(run, env: dict, episodes: int, seed: int) -> Path | None:
    """An eval folder of ``run`` (written by ucmar.evaluate) with this env, episode count and
    eval seed (sampled actions), or None."""
    want = normalise_env(env)
    for f in sorted((run.path / "eval").glob(f"*/{EVAL_SUMMARY}")):
        try:
            s = json.loads(f.read_text())
            same = (normalise_env(s["eval_env"]) == want and s.get("episodes") == episodes
                    and s.get("eval_seed") == seed and not s.get("greedy", False))
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if same and (f.parent / EVAL_CSV).is_file():
            return f.parent
    return None


def evaluation_rows(run, env: dict, *, episodes: int, seed: int | None, evaluate: bool,
                    num_envs: int = 8) -> tuple[list[dict] | None, str | None, str]:
    """``(episode rows of the run's policy, None, source)`` or ``(None, why, "")``."""
    seed = _eval_seed(run, seed)
    found = find_evaluation(run, env, episodes, seed)
    source = "cached"
    if found is None:
        if not evaluate:
            return None, "no matching evaluation (evaluate=false)", ""
        if not run.checkpoint.is_file():
            return None, f"no checkpoint.pt in {run.path}", ""
        from ucmar.checkpoint_evaluation import EVAL_SUMMARY, evaluate_checkpoint
        from ucmar.config import ConfigError, env_label
        from ucmar.training.checkpoint import CheckpointError

        found = run.path / "eval" / env_label(env)
        if (found / EVAL_SUMMARY).is_file():  # taken by another env: a folder of its own
            digest = hashlib.sha1(json.dumps([env, episodes, seed], sort_keys=True,
                                             default=str).encode()).hexdigest()[:8]
            found = found.with_name(f"{found.name}-{digest}")
        try:
            evaluate_checkpoint(run.checkpoint, env, episodes, seed=seed, num_envs=num_envs,
                                out=found)
        except (ConfigError, CheckpointError) as exc:
            return None, str(exc).splitlines()[0] + (
                " " + " ".join(s.strip() for s in str(exc).splitlines()[1:])), ""
        source = "evaluated"
    rows = [r for r in read_csv_rows(found / EVAL_CSV) if str(r.get("policy")) ==
            run.strategy]
    return rows, None, source


def evaluate_by_seed(runs, env_of, args, notes: list, counts: dict, *, where: str,
                     what: str = "") -> tuple[dict, list[dict]]:
    """Evaluate every run on ``env_of(run)`` (cached or computed, :func:`evaluation_rows`)
    and pool the episode rows per training seed: ``({seed: [row, ...]}, [env per run
    evaluated])``. A run whose env cannot be made or evaluated is skipped with a note
    starting with ``where``; ``counts`` counts the cached and the evaluated runs."""
    by_seed, envs = {}, []
    for run in runs:
        try:
            env = env_of(run)
        except (ValueError, KeyError) as exc:
            notes.append(f"{where}: {exc}")
            continue
        got, why, source = evaluation_rows(run, env, episodes=args.episodes, seed=args.seed,
                                           evaluate=args.evaluate, num_envs=args.num_envs)
        if got is None:
            notes.append(f"{where}: {what} seed {run.seed} skipped: {why}" if what
                         else f"{where} seed {run.seed} skipped: {why}")
            continue
        counts[source] += 1
        envs.append(env)
        by_seed.setdefault(run.seed, []).extend(got)
    return by_seed, envs


# --------------------------------------------------------------------------- parts


def ood(runs, args, notes):
    methods = [parse_method(m) for m in args.methods]
    runs = [r for r in runs if r.method in methods]
    by_train = group_runs(runs, lambda r: r.family)
    trains = args.train_families or order_families(by_train)
    rows, panels, sections, counts = [], [], [], {"cached": 0, "evaluated": 0}
    for tf in trains:
        if tf not in by_train:
            notes.append(f"OOD: no runs of {methods} trained on {tf!r}, skipped")
            continue
        for target in args.targets:
            if target == tf:
                continue
            by_method = group_runs(by_train[tf], lambda r: r.method)
            aggs = {}
            for m in methods:
                if m not in by_method:
                    notes.append(f"OOD {tf} -> {target}: method {m!r} has no runs, left out")
                    continue
                by_seed, _ = evaluate_by_seed(
                    by_method[m], functools.partial(ood_env, target=target), args, notes, counts,
                    where=f"OOD {tf} -> {target}", what=m)
                if by_seed:
                    aggs[m] = aggregate_rows(by_seed, RADAR_METRICS)
            if not aggs:
                notes.append(f"OOD {tf} -> {target}: nothing evaluated, skipped")
                continue
            metrics = RADAR_METRICS
            means = {m: {k: a[k].mean for k in metrics} for m, a in aggs.items()}
            scores = radar_scores(means, metrics)
            caption = seeds_episodes_caption(x for a in aggs.values() for x in a.values())
            labels = {m: f"{method_label(m)} (n={aggs[m][metrics[0]].n_seeds})" for m in aggs}
            panels.append(dict(
                title=f"trained on {tf}, evaluated on {target} ({caption})",
                axis_labels=radar_axis_labels(means, metrics),
                series={labels[m]: [scores[m][k] for k in metrics] for m in aggs},
                styles={labels[m]: style(m) for m in aggs}))
            for m, a in aggs.items():
                for k in metrics:
                    rows.append(dict(train_family=tf, eval_family=target, method=m,
                                     label=method_label(m), metric=k, mean=a[k].mean,
                                     low=a[k].low, high=a[k].high, n_seeds=a[k].n_seeds,
                                     episodes_per_seed=a[k].episodes_per_seed,
                                     radar_score=scores[m][k]))
            table = md_table(
                ["method", *(metric_label(k) + (" ↑" if METRICS[k].higher_is_better
                                                  else " ↓") for k in metrics), "n", "ep/seed"],
                [[method_label(m), *(fmt_agg(a[k]) for k in metrics),
                  a[metrics[0]].n_seeds, a[metrics[0]].episodes_per_seed]
                 for m, a in aggs.items()])
            sections.append(f"### trained on {tf}, evaluated on {target}\n\n({caption})\n\n"
                            f"{table}\n")
    return rows, panels, sections, counts


def scaling(runs, args, notes):
    methods = [parse_method(m) for m in args.scaling_methods]
    chosen = [r for r in runs if r.method in methods and r.num_agents == args.train_agents]
    if not chosen:
        notes.append(f"scaling: no runs of {methods} trained with {args.train_agents} agents")
    groups = group_runs(chosen, lambda r: (r.family, r.method))
    rows, sections, curves, counts = [], [], {}, {"cached": 0, "evaluated": 0}
    fam_order = order_families(f for f, _ in groups)
    for (fam, m) in sorted(groups, key=lambda k: (fam_order.index(k[0]), k[1])):
        table_rows = []
        for n in args.agents:
            by_seed, envs = evaluate_by_seed(
                groups[fam, m], functools.partial(scaled_env, num_agents=n, mode=args.scale_env), args, notes,
                counts, where=f"scaling {fam} {m} N={n}")
            if not by_seed:
                continue
            a = aggregate_rows(by_seed, SCALING_METRICS)
            curves.setdefault((fam, m), []).append((n, a))
            env = envs[0]
            geometry = _geometry(env)
            for k in SCALING_METRICS:
                rows.append(dict(family=fam, method=m, num_agents=n,
                                 zero_shot=n != args.train_agents, map=geometry,
                                 max_steps=env["max_steps"], metric=k, mean=a[k].mean,
                                 low=a[k].low, high=a[k].high, n_seeds=a[k].n_seeds,
                                 episodes_per_seed=a[k].episodes_per_seed))
            table_rows.append([n, "no (trained)" if n == args.train_agents else "yes", geometry,
                               env["max_steps"],
                               *(fmt_agg(a[k]) for k in ("success_rate", "episode_success",
                                                          "gate_rate")),
                               a["success_rate"].n_seeds, a["success_rate"].episodes_per_seed])
        if table_rows:
            sections.append(f"### {fam}: {method_label(m)} trained with {args.train_agents} "
                            "agents\n\n" + md_table(
                                ["agents", "zero-shot", "map", "max_steps", "SR ↑", "ES ↑",
                                 "gate rate", "n", "ep/seed"], table_rows) + "\n")
    return rows, sections, curves, counts


def _geometry(env: dict) -> str:
    if env["family"] == "warehouse" and env["size"] is None:
        o = env["map_options"]
        keys = ("num_shelf_rows", "num_shelf_cols", "side_margin")
        if any(k in o for k in keys):
            return f"warehouse {o.get('preset', 'default')} " + " ".join(
                f"{k}={o[k]}" for k in keys if k in o)
        return f"warehouse {o.get('preset', 'default')}"
    return f"{env['family']} {env['size']}x{env['size']}" if env["size"] else env["family"]


def _plot_scaling(curves, out_png: Path, train_agents: int) -> Path:
    fams = order_families({f for f, _ in curves})
    fig, axes = plt.subplots(1, len(fams), figsize=(max(4.8 * len(fams), 7.0), 4.2),
                             squeeze=False)
    for ax, fam in zip(axes[0], fams):
        captions = []
        for (f, m), pts in curves.items():
            if f != fam:
                continue
            st = style(m)
            ns = [n for n, _ in pts]
            sr = [a["success_rate"] for _, a in pts]
            ax.errorbar(ns, [a.mean for a in sr],
                        yerr=[[a.mean - a.low for a in sr], [a.high - a.mean for a in sr]],
                        color=st["color"], ls=st["ls"], marker=st["marker"], capsize=3,
                        label=f"{method_label(m)} (n={max(a.n_seeds for a in sr)})")
            captions.append(seeds_episodes_caption(sr))
        ax.axvline(train_agents, color="gray", lw=0.8, ls=":")
        ax.set_xscale("log", base=2)
        ax.set_xticks(sorted({n for (f, _), pts in curves.items() if f == fam
                              for n, _ in pts}))
        ax.get_xaxis().set_major_formatter(ScalarFormatter())
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("agents (dotted: trained)")
        ax.set_ylabel("success rate")
        ax.set_title(f"{fam} ({'; '.join(dict.fromkeys(captions))})", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, frameon=False)
    fig.suptitle(f"Table 1: zero-shot scaling, trained with {train_agents} agents\n"
                 "success rate: mean over seeds, 95% intervals across seeds", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    return save_figure(fig, out_png)


def main(argv=None):
    p = make_parser(NAME, __doc__)
    p.add_argument("--parts", type=csv_list, default=["ood", "scaling"])
    p.add_argument("--methods", type=csv_list, default=list(DEFAULT_METHODS),
                   help="methods of the OOD radar")
    p.add_argument("--train_families", type=csv_list, default=None)
    p.add_argument("--targets", type=csv_list, default=list(FAMILIES))
    p.add_argument("--scaling_methods", type=csv_list, default=["ucmar"])
    p.add_argument("--train_agents", type=int, default=8)
    p.add_argument("--agents", type=int_list, default=[8, 16, 32, 64])
    p.add_argument("--scale_env", default="auto", choices=("auto", "keep"))
    p.add_argument("--episodes", type=int, default=32)
    p.add_argument("--seed", type=int, default=None, help="eval seed (default: each run's)")
    p.add_argument("--evaluate", type=boolean, default=True,
                   help="compute missing evaluations (false: read cached ones only)")
    p.add_argument("--num_envs", type=int, default=8)
    p.add_argument("--num_threads", type=int, default=None)
    args = parse_args(p, argv)
    unknown = sorted(set(args.parts) - {"ood", "scaling"})
    if unknown:
        p.error(f"parts: unknown {unknown}; expected some of ood, scaling")
    if args.num_threads:
        import torch

        torch.set_num_threads(args.num_threads)
    out = Path(args.out)
    runs = find_runs(args.runs)
    notes = [] if runs else [f"no run directories (folders holding results.json) under "
                             f"{args.runs}"]
    sections, result = [], {"notes": notes, "md": out / f"{NAME}.md"}
    seed_text = "each run's eval.seed" if args.seed is None else f"eval seed {args.seed}"
    intro = (f"Evaluations: {args.episodes} held-out episodes per run and setting "
             f"({seed_text}), decentralised (actor only, hard gate), via "
             "`ucmar.checkpoint_evaluation.evaluate_checkpoint`, cached in `<run>/eval/`.\n\n"
             + AGGREGATION_NOTE)
    if "ood" in args.parts:
        rows, panels, secs, counts = ood(runs, args, notes)
        write_csv(out / f"{NAME}_ood.csv", rows)
        png = None
        if panels:
            png = radar_figure(panels, out / f"{NAME}_ood.png",
                               suptitle="Fig. 7: out-of-distribution map families (trained on "
                                        "one, evaluated on another); larger = better on every "
                                        "axis (labels: worst -> best mean)",
                               caption="per-seed means, then mean over seeds; radar position "
                                       f"= {RADAR_FLOOR} + {1 - RADAR_FLOOR:g} x (v - worst)"
                                       " / (best - worst) among the methods shown")
        sections.append("## Fig. 7: out-of-distribution map families\n\n"
                        "Targets: each family's preset (conf/env) with the trained run's "
                        f"{', '.join(OWN_ENV_FIELDS)}. Evaluations read from cache: "
                        f"{counts['cached']}, computed: "
                        f"{counts['evaluated']}."
                        + (f"\n\n![ood]({png.name})" if png else "\n\nNothing to show.")
                        + "\n\n" + "\n".join(secs))
        result.update(ood_rows=rows, ood_png=png, ood_csv=out / f"{NAME}_ood.csv")
    if "scaling" in args.parts:
        rows, secs, curves, counts = scaling(runs, args, notes)
        write_csv(out / f"{NAME}_scaling.csv", rows)
        png = _plot_scaling(curves, out / f"{NAME}_scaling.png", args.train_agents) \
            if curves else None
        how = ("map side (or warehouse shelf rows, columns and side margin) and max_steps "
               "scaled by sqrt(N / N_train), so the agent density stays that of training"
               if args.scale_env == "auto" else "the trained map and horizon kept")
        sections.append(f"## Table 1: zero-shot scaling\n\nTrained with {args.train_agents} "
                        f"agents, evaluated with {', '.join(map(str, args.agents))}; {how}. "
                        f"Evaluations read from cache: {counts['cached']}, computed: "
                        f"{counts['evaluated']}."
                        + (f"\n\n![scaling]({png.name})" if png else "\n\nNothing to show.")
                        + "\n\n" + "\n".join(secs))
        result.update(scaling_rows=rows, scaling_png=png,
                      scaling_csv=out / f"{NAME}_scaling.csv")
    write_markdown(out / f"{NAME}.md", "Fig. 7 and Table 1: generalization",
                     [intro, *sections], notes, command_line(NAME, argv))
    return result


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
