"""Fig. 4: radar charts of the communication strategies, one per map family.

    python -m ucmar.analysis.strategies runs=multirun/reduced [out=docs/results/strategies]
        [methods=none,always,random@0.5,ucmar] [families=random,mazes,warehouse]
        [num_agents=8]

Reads the held-out evaluation of every run (``eval_episodes.csv``), aggregates SR, ES, SOC,
makespan and collisions per (family, method) over seeds (per-seed means, then mean and 95%
interval across seeds) and draws one radar per family, every axis oriented so that larger
is better (:func:`ucmar.analysis.radar.radar_scores`). ``random@p`` names the random gate
at rate ``p`` (``comm.gate_p``). Writes ``strategies.png``, ``strategies.csv`` (one row per
family, method and metric: mean, interval, seeds, radar score) and ``strategies.md``.
"""

from __future__ import annotations

from pathlib import Path

from ucmar.analysis.aggregate import aggregate_eval
from ucmar.analysis.cli import command_line, csv_list, make_parser, parse_args
from ucmar.analysis.methods import method_label, parse_method, style
from ucmar.analysis.plots import radar_figure
from ucmar.analysis.radar import RADAR_FLOOR, RADAR_METRICS, radar_axis_labels, radar_scores
from ucmar.analysis.report import (
    AGGREGATION_NOTE,
    fmt,
    fmt_agg,
    md_table,
    metric_label,
    seeds_episodes_caption,
    write_csv,
    write_markdown,
)
from ucmar.analysis.runs import find_runs, group_runs, order_families
from ucmar.metrics import METRICS

NAME = "strategies"
DEFAULT_METHODS = ("none", "always", "random@0.5", "ucmar")
REFERENCES = ("astar", "uniform_random")


def compare_methods(runs, methods, families=None, metrics=RADAR_METRICS, *, mappo=False,
                    num_agents=None, what="Strategy comparison"):
    """Aggregate ``runs`` per family and method; returns ``(csv rows, markdown sections,
    notes, radar panels)``."""
    notes = []
    if num_agents is not None:
        runs = [r for r in runs if r.num_agents == num_agents]
    methods = [parse_method(m) for m in methods]
    by_family = group_runs(runs, lambda r: r.family)
    fams = families or order_families(by_family)
    rows, sections, panels = [], [], []
    for fam in fams:
        fam_runs = by_family.get(fam, [])
        if not fam_runs:
            notes.append(f"family {fam!r}: no runs found, skipped")
            continue
        agents = sorted({r.num_agents for r in fam_runs})
        if len(agents) > 1:
            notes.append(f"family {fam!r}: runs with different agent counts {agents} are "
                         "pooled (pass num_agents=N to keep one)")
        by_method = group_runs(fam_runs, lambda r: r.method)
        aggs = {}
        for m in methods:
            if m not in by_method:
                notes.append(f"family {fam!r}: method {m!r} has no runs, left out")
                continue
            aggs[m] = aggregate_eval(by_method[m], metrics)
            if not any(a.n_seeds for a in aggs[m].values()):
                notes.append(f"family {fam!r}: method {m!r} has no finite held-out values, "
                             "left out")
                del aggs[m]
        if not aggs:
            notes.append(f"family {fam!r}: none of the methods {methods} has results, skipped")
            continue
        for m, a in aggs.items():
            for k in metrics:
                if not a[k].n_seeds:
                    notes.append(f"family {fam!r}: {m} has no value for {k} (drawn at the "
                                 "centre)")
        means = {m: {k: a[k].mean for k in metrics} for m, a in aggs.items()}
        scores = radar_scores(means, metrics)
        for m, a in aggs.items():
            for k in metrics:
                rows.append(dict(family=fam, method=m, label=method_label(m, mappo),
                                 metric=k, higher_is_better=METRICS[k].higher_is_better,
                                 mean=a[k].mean, low=a[k].low, high=a[k].high,
                                 n_seeds=a[k].n_seeds, episodes=a[k].episodes,
                                 episodes_per_seed=a[k].episodes_per_seed,
                                 radar_score=scores[m][k]))
        caption = seeds_episodes_caption(x for a in aggs.values() for x in a.values())
        labels = {m: f"{method_label(m, mappo)} (n={aggs[m][metrics[0]].n_seeds})"
                  for m in aggs}
        panels.append(dict(
            title=f"{fam} ({caption})", axis_labels=radar_axis_labels(means, metrics),
            series={labels[m]: [scores[m][k] for k in metrics] for m in aggs},
            styles={labels[m]: style(m) for m in aggs}))
        refs = {}  # the same instances in every run: one run per seed
        ref_runs = list({r.seed: r for r in reversed(fam_runs)}.values())
        for ref in REFERENCES:
            ra = aggregate_eval(ref_runs, metrics, policy=ref)
            if any(x.n_seeds for x in ra.values()):
                refs[ref] = ra
        table = md_table(
            ["method", *(metric_label(k) + (" ↑" if METRICS[k].higher_is_better else " ↓")
                         for k in metrics), "n", "ep/seed"],
            [[method_label(m, mappo), *(fmt_agg(a[k]) for k in metrics),
              a[metrics[0]].n_seeds, a[metrics[0]].episodes_per_seed] for m, a in aggs.items()]
            + [[f"*{ref} (reference, not in the radar)*", *(fmt_agg(a[k]) for k in metrics),
                a[metrics[0]].n_seeds, a[metrics[0]].episodes_per_seed]
               for ref, a in refs.items()])
        score_table = md_table(
            ["method", *(metric_label(k) for k in metrics)],
            [[method_label(m, mappo), *(fmt(scores[m][k], 2) for k in metrics)]
             for m in aggs])
        sections.append(f"## {fam}\n\n{what} on {fam} ({caption}).\n\n{table}\n\n"
                        f"Radar positions (worst shown = {RADAR_FLOOR}, best = 1):\n\n"
                        f"{score_table}\n")
    return rows, sections, notes, panels


def run_radar(name, doc, default_methods, argv, *, mappo=False, what, figure):
    p = make_parser(name, doc)
    p.add_argument("--methods", type=csv_list, default=list(default_methods))
    p.add_argument("--families", type=csv_list, default=None)
    p.add_argument("--num_agents", type=int, default=None,
                   help="keep only runs trained with this many agents")
    args = parse_args(p, argv)
    out = Path(args.out)
    runs = find_runs(args.runs)
    rows, sections, notes, panels = compare_methods(
        runs, args.methods, args.families, mappo=mappo, num_agents=args.num_agents, what=what)
    if not runs:
        notes.append(f"no run directories (folders holding results.json) under {args.runs}")
    png = out / f"{name}.png"
    if panels:
        radar_figure(panels, png, suptitle=f"{figure}: held-out evaluation, larger = better "
                     "on every axis (axis labels: worst -> best mean)",
                     caption="per-seed means, then mean over seeds; radar position = "
                             f"{RADAR_FLOOR} + {1 - RADAR_FLOOR:g} x (v - worst) / "
                             "(best - worst) among the methods shown")
    else:
        png = None
        notes.append("nothing to plot")
    write_csv(out / f"{name}.csv", rows)
    intro = (f"{figure}. Runs: {len(runs)} run directories. Axes: "
             + ", ".join(f"{metric_label(k)} ({'higher' if METRICS[k].higher_is_better else 'lower'} is better)"
                         for k in RADAR_METRICS) + ".\n\n" + AGGREGATION_NOTE
             + (f"\n\n![{name}]({png.name})" if png else ""))
    md = write_markdown(out / f"{name}.md", f"{figure}: {what.lower()}", [intro, *sections],
                          notes, command_line(name, argv))
    return dict(png=png, csv=out / f"{name}.csv", md=md, rows=rows, notes=notes)


def main(argv=None):
    return run_radar(NAME, __doc__, DEFAULT_METHODS, argv, what="Strategy comparison",
                     figure="Fig. 4")


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
