"""Fig. 5: episode success against communication cost, per map family.

    python -m ucmar.analysis.cost_utility runs=multirun/reduced [out=docs/results/cost_utility]
        [methods=none,always,random@0.25,random@0.5,random@0.75,ucmar] [families=...]
        [y=episode_success] [jitter=0.04] [num_agents=8]

Two measures of cost, in two columns of panels, since they differ (``ucmar.metrics``):

- **gate rate** (the paper's CommCost, Eq. 44): the fraction of active agent-steps whose
  hard gate was open, in ``[0, 1]``;
- **messages per agent-step**: ``sum g_i |N_i| / (N L)``, the messages actually fused; it
  exceeds 1 for always-on communication (as the paper's CommCost axis does).

Small markers: one per held-out episode (all seeds), jittered vertically by up to
``jitter`` (ES is 0 or 1) and horizontally by 1% of the axis; large markers: the mean over
seeds of per-seed means, with 95% intervals across seeds on both axes. Random gates at
each rate are separate methods (``random@p``); default methods: all found. A method whose
messenger has no neighbour list (IC3Net and TarMAC reach all agents) writes 0 messages per
agent-step although its gate opens: that value is not measured and is left out, with a
note. Writes ``cost_utility.png``, ``cost_utility.csv`` (means), ``cost_utility_points.csv``
(the episodes) and ``cost_utility.md``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ucmar.analysis.aggregate import aggregate_rows, finite
from ucmar.analysis.cli import command_line, csv_list, make_parser, parse_args
from ucmar.analysis.methods import method_label, order_methods, parse_method, style
from ucmar.analysis.plots import plt, save_figure
from ucmar.analysis.report import (
    AGGREGATION_NOTE,
    fmt_agg,
    md_table,
    metric_label,
    seeds_episodes_caption,
    write_csv,
    write_markdown,
)
from ucmar.analysis.runs import find_runs, group_runs, order_families

NAME = "cost_utility"
COSTS = (("gate_rate", "gate rate (CommCost, Eq. 44)"),
         ("messages_per_agent_step", "messages per agent-step"))


def _messages_measured(run) -> bool:
    rows = run.eval_rows()
    msgs = [r.get("messages_per_agent_step") for r in rows]
    gates = [r.get("gate_rate") for r in rows]
    opened = any(finite(g) and g > 0 for g in gates)
    return not (opened and all((not finite(m)) or m == 0 for m in msgs))


def collect(runs, methods=None, families=None, y="episode_success", num_agents=None):
    """Per (family, method): points, aggregates and notes."""
    notes = []
    if num_agents is not None:
        runs = [r for r in runs if r.num_agents == num_agents]
    by_family = group_runs(runs, lambda r: r.family)
    fams = families or order_families(by_family)
    data = {}
    for fam in fams:
        if fam not in by_family:
            notes.append(f"family {fam!r}: no runs found, skipped")
            continue
        by_method = group_runs(by_family[fam], lambda r: r.method)
        wanted = [parse_method(m) for m in methods] if methods else \
            order_methods(by_method)
        data[fam] = {}
        for m in wanted:
            if m not in by_method:
                notes.append(f"family {fam!r}: method {m!r} has no runs, left out")
                continue
            rows_by_seed, points = {}, []
            for run in by_method[m]:
                measured = _messages_measured(run)
                if not measured:
                    notes.append(f"{m}: messages_per_agent_step is not measured (its messenger "
                                 "has no neighbour list, the metric writes 0 although the gate "
                                 "opens); left out of the messages panel")
                for r in run.eval_rows():
                    r = dict(r)
                    if not measured:
                        r["messages_per_agent_step"] = math.nan
                    rows_by_seed.setdefault(run.seed, []).append(r)
                    points.append(dict(family=fam, method=m, seed=run.seed,
                                       episode=r.get("episode"), **{
                                           k: r.get(k, math.nan)
                                           for k in (y, "gate_rate", "messages_per_agent_step")}))
            aggs = aggregate_rows(rows_by_seed, [y, "gate_rate", "messages_per_agent_step"])
            if not aggs[y].n_seeds:
                notes.append(f"family {fam!r}: method {m!r} has no held-out episodes, left out")
                continue
            for k, _ in COSTS:
                if not aggs[k].n_seeds:
                    notes.append(f"family {fam!r}: method {m!r} has no {k} values, left out of "
                                 "that panel")
            data[fam][m] = dict(points=points, aggs=aggs)
        if not data[fam]:
            del data[fam]
    return data, notes


def plot(data, out_png: Path, y: str, jitter: float, title: str) -> Path:
    fams = list(data)
    fig, axes = plt.subplots(len(fams), 2, figsize=(10.5, 3.8 * len(fams)), squeeze=False)
    rng = np.random.default_rng(0)
    ylabel = metric_label(y)
    for i, fam in enumerate(fams):
        caption = seeds_episodes_caption(d["aggs"][y] for d in data[fam].values())
        for j, (cost, cost_label) in enumerate(COSTS):
            ax = axes[i, j]
            xs_all = [p[cost] for d in data[fam].values() for p in d["points"]
                      if finite(p[cost])]
            span = (max(xs_all) - min(xs_all)) if xs_all else 1.0
            for m, d in data[fam].items():
                st = style(m)
                pts = [(p[cost], p[y]) for p in d["points"] if finite(p[cost])
                       and finite(p[y])]
                if not pts:
                    continue
                px, py = np.array(pts, dtype=float).T
                px = px + rng.uniform(-0.01, 0.01, px.shape) * (span or 1.0)
                py = py + rng.uniform(-jitter, jitter, py.shape)
                ax.scatter(px, py, s=8, alpha=0.25, color=st["color"], marker=st["marker"],
                           linewidths=0)
                ax_, ay = d["aggs"][cost], d["aggs"][y]
                if ax_.n_seeds and ay.n_seeds:
                    ax.errorbar(ax_.mean, ay.mean,
                                xerr=[[ax_.mean - ax_.low], [ax_.high - ax_.mean]],
                                yerr=[[ay.mean - ay.low], [ay.high - ay.mean]],
                                fmt=st["marker"], ms=11, color=st["color"], mec="black",
                                capsize=3, label=f"{method_label(m)} (n={ay.n_seeds})")
            ax.set_xlabel(cost_label)
            ax.set_ylabel(f"{ylabel} (per episode, jittered)")
            ax.set_title(f"{fam}: {ylabel} vs {cost_label}\n({caption})", fontsize=9)
            ax.set_ylim(-0.12, 1.12)
            ax.grid(alpha=0.3)
        handles = {}  # every method of the row, also those with one panel only
        for a in axes[i]:
            for h, lab in zip(*a.get_legend_handles_labels()):
                handles.setdefault(lab, h)
        axes[i, 1].legend(handles.values(), handles.keys(), fontsize=7, loc="center left",
                          bbox_to_anchor=(1.02, 0.5), frameon=False)
    import textwrap

    fig.suptitle("\n".join(textwrap.wrap(title, 120)), fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.08 / len(fams)))
    return save_figure(fig, out_png)


def main(argv=None):
    p = make_parser(NAME, __doc__)
    p.add_argument("--methods", type=csv_list, default=None, help="default: all found")
    p.add_argument("--families", type=csv_list, default=None)
    p.add_argument("--y", default="episode_success", choices=("episode_success", "success_rate"))
    p.add_argument("--jitter", type=float, default=0.04)
    p.add_argument("--num_agents", type=int, default=None)
    args = parse_args(p, argv)
    out = Path(args.out)
    runs = find_runs(args.runs)
    data, notes = collect(runs, args.methods, args.families, args.y, args.num_agents)
    if not runs:
        notes.append(f"no run directories (folders holding results.json) under {args.runs}")
    rows, points, sections = [], [], []
    metrics = (args.y, "gate_rate", "messages_per_agent_step")
    for fam, methods in data.items():
        caption = seeds_episodes_caption(d["aggs"][args.y] for d in methods.values())
        table_rows = []
        for m, d in methods.items():
            points.extend(d["points"])
            for k in metrics:
                a = d["aggs"][k]
                rows.append(dict(family=fam, method=m, label=method_label(m), metric=k,
                                 mean=a.mean, low=a.low, high=a.high, n_seeds=a.n_seeds,
                                 episodes=a.episodes, episodes_per_seed=a.episodes_per_seed))
            a = d["aggs"]
            table_rows.append([method_label(m), *(fmt_agg(a[k]) for k in metrics),
                               a[args.y].n_seeds, a[args.y].episodes_per_seed])
        sections.append(f"## {fam}\n\n{metric_label(args.y)} against communication cost on "
                        f"{fam} ({caption}).\n\n" + md_table(
                            ["method", metric_label(args.y) + " ↑", "gate rate (CommCost) ↓",
                             "messages / agent-step ↓", "n", "ep/seed"], table_rows) + "\n")
    png = None
    if data:
        png = plot(data, out / f"{NAME}.png", args.y, args.jitter,
                   f"Fig. 5: {metric_label(args.y)} vs communication cost; left: gate rate "
                   "(CommCost, Eq. 44), right: messages per agent-step; large markers: mean "
                   "over seeds with 95% intervals")
    else:
        notes.append("nothing to plot")
    write_csv(out / f"{NAME}.csv", rows)
    write_csv(out / f"{NAME}_points.csv", points)
    intro = ("Fig. 5. Cost measures: **gate rate** = the paper's CommCost (Eq. 44), the "
             "fraction of active agent-steps with the hard gate open (at most 1); **messages "
             "per agent-step** = `sum g_i |N_i| / (N L)`, messages actually fused (above 1 for "
             "always-on communication). Small markers: held-out episodes of all seeds "
             f"(jittered by up to ±{args.jitter:g} vertically, 1% of the axis horizontally); "
             "large markers: the mean over seeds, bars: 95% intervals across seeds.\n\n"
             + AGGREGATION_NOTE + (f"\n\n![{NAME}]({png.name})" if png else ""))
    md = write_markdown(out / f"{NAME}.md", "Fig. 5: communication cost against utility",
                          [intro, *sections], notes, command_line(NAME, argv))
    return dict(png=png, csv=out / f"{NAME}.csv", md=md, rows=rows, notes=notes)


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
