"""Fig. 3: uncertainty reduction, value uncertainty and gate rate over training.

    python -m ucmar.analysis.uncertainty runs=multirun/reduced [out=docs/results/uncertainty]
        [methods=ucmar] [families=random,mazes,warehouse] [smooth=1] [x=frames]

Reads ``metrics.csv`` of every run: ``entropy_reduction`` (mean dH of the teacher, ucmar
only), ``value_uncertainty`` (``z_K - z_1`` of the quantile critic) and ``gate_rate`` (the
fraction of active agent-steps with the gate open during collection), one row per training
iteration. One column of panels per map family, one row per quantity; one line per method
(default: every method that logs the column): the mean over seeds at each logged ``x``
(``frames`` = env steps summed over the env batch, or ``agent_steps``), with a band from
the lowest to the highest seed. ``smooth=W`` first takes a trailing moving average over W
iterations of each seed's curve. Non-finite entries are skipped.

Table: per family and method, each quantity at the end of training (per seed: the mean
over its last 10% of iterations, at least one; then mean and 95% interval across seeds)
and the peak of the seed-mean curve with the ``x`` at which it occurs.
Writes ``uncertainty.png``, ``uncertainty.csv`` (the curves: mean, min, max and 95%
interval across seeds at each ``x``), ``uncertainty_final.csv`` and ``uncertainty.md``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ucmar.analysis.aggregate import Agg, aggregate_seed_values, finite
from ucmar.analysis.cli import command_line, csv_list, make_parser, parse_args
from ucmar.analysis.methods import method_label, order_methods, parse_method, style
from ucmar.analysis.plots import plt, save_figure
from ucmar.analysis.report import fmt, fmt_agg, md_table, write_csv, write_markdown
from ucmar.analysis.runs import find_runs, group_runs, order_families
from ucmar.metrics import mean_and_interval

NAME = "uncertainty"
QUANTITIES = (("entropy_reduction", "uncertainty reduction dH (teacher)"),
              ("value_uncertainty", "value uncertainty (z_K - z_1)"),
              ("gate_rate", "gate rate (training)"))
FINAL_FRACTION = 0.1


def seed_curves(runs, column: str, x: str = "frames", smooth: int = 1) -> dict[int, dict]:
    """``{seed: {x value: y}}`` for the runs' finite entries of ``column`` (runs of the
    same seed averaged at each x), after a trailing moving average over ``smooth`` rows."""
    per_seed: dict[int, dict[float, list[float]]] = {}
    for run in runs:
        rows = [r for r in run.training_rows() if finite(r.get(x))]
        ys = [r.get(column) for r in rows]
        ys = [y if finite(y) else math.nan for y in ys]
        if not any(finite(y) for y in ys):
            continue
        ys = _smooth(ys, smooth)
        bucket = per_seed.setdefault(run.seed, {})
        for r, y in zip(rows, ys):
            if finite(y):
                bucket.setdefault(float(r[x]), []).append(y)
    return {s: {k: sum(v) / len(v) for k, v in sorted(c.items())} for s, c in per_seed.items()}


def _smooth(ys: list[float], w: int) -> list[float]:
    if w <= 1:
        return ys
    out = []
    for i in range(len(ys)):
        window = [y for y in ys[max(0, i - w + 1): i + 1] if finite(y)]
        out.append(sum(window) / len(window) if window else math.nan)
    return out


def across_seeds(curves: dict[int, dict]) -> list[dict]:
    """At each x that any seed logged: mean, min, max and 95% interval over the seeds
    that have it."""
    xs = sorted({x for c in curves.values() for x in c})
    out = []
    for x in xs:
        vals = [c[x] for c in curves.values() if x in c]
        mean, low, high = mean_and_interval(vals)
        out.append(dict(x=x, mean=mean, min=min(vals), max=max(vals), low=low, high=high,
                        n_seeds=len(vals)))
    return out


def final_values(curves: dict[int, dict], fraction: float = FINAL_FRACTION) -> dict[int, float]:
    out = {}
    for s, c in curves.items():
        ys = list(c.values())
        if ys:
            k = max(1, math.ceil(fraction * len(ys)))
            out[s] = sum(ys[-k:]) / k
    return out


def main(argv=None):
    p = make_parser(NAME, __doc__)
    p.add_argument("--methods", type=csv_list, default=None,
                   help="default: every method whose runs log the column")
    p.add_argument("--families", type=csv_list, default=None)
    p.add_argument("--smooth", type=int, default=1)
    p.add_argument("--x", default="frames", choices=("frames", "agent_steps"))
    args = parse_args(p, argv)
    out = Path(args.out)
    runs = find_runs(args.runs)
    notes = [] if runs else [f"no run directories (folders holding results.json) under "
                             f"{args.runs}"]
    runs = [r for r in runs if r.training_rows()] if runs else []
    by_family = group_runs(runs, lambda r: r.family)
    fams = [f for f in (args.families or order_families(by_family))]
    for f in fams:
        if f not in by_family:
            notes.append(f"family {f!r}: no runs with metrics.csv, skipped")
    fams = [f for f in fams if f in by_family]

    curve_rows, final_rows, data = [], [], {}
    for fam in fams:
        by_method = group_runs(by_family[fam], lambda r: r.method)
        wanted = [parse_method(m) for m in args.methods] if args.methods else \
            order_methods(by_method)
        for m in wanted:
            if m not in by_method:
                notes.append(f"family {fam!r}: method {m!r} has no runs, left out")
                continue
            for col, _ in QUANTITIES:
                curves = seed_curves(by_method[m], col, args.x, args.smooth)
                if not curves:
                    if args.methods:
                        notes.append(f"family {fam!r}: {m} logs no {col}, left out")
                    continue
                agg = across_seeds(curves)
                data.setdefault(fam, {}).setdefault(col, {})[m] = agg
                for a in agg:
                    curve_rows.append(dict(family=fam, method=m, quantity=col, x_name=args.x,
                                           **a))
                fin = aggregate_seed_values(final_values(curves), col)
                peak = max((a for a in agg if finite(a["mean"])), key=lambda a: a["mean"],
                           default=None)
                final_rows.append(dict(
                    family=fam, method=m, quantity=col, final_mean=fin.mean, final_low=fin.low,
                    final_high=fin.high, n_seeds=fin.n_seeds,
                    peak=peak["mean"] if peak else math.nan,
                    peak_at=peak["x"] if peak else math.nan,
                    last_x=max(a["x"] for a in agg)))
    png = _plot(data, fams, out / f"{NAME}.png", args) if data else None
    if png is None:
        notes.append("nothing to plot")
    write_csv(out / f"{NAME}.csv", curve_rows)
    write_csv(out / f"{NAME}_final.csv", final_rows)
    sections = []
    for fam in fams:
        rows = [r for r in final_rows if r["family"] == fam]
        if not rows:
            continue
        table = md_table(
            ["method", "quantity", "end of training: mean [95% CI]", "n",
             "peak of the mean curve", f"at {args.x}", f"last {args.x}"],
            [[method_label(r["method"]), r["quantity"],
              fmt_agg(Agg(r["final_mean"], r["final_low"], r["final_high"], r["n_seeds"],
                              0)), r["n_seeds"], fmt(r["peak"], 4), f"{r['peak_at']:.0f}",
              f"{r['last_x']:.0f}"] for r in rows])
        sections.append(f"## {fam}\n\n{table}\n")
    intro = ("Fig. 3. Curves: mean over seeds at each logged "
             f"{args.x} (frames = env steps summed over the env batch), band = min-max over "
             f"seeds; smoothing: trailing mean over {args.smooth} iteration(s). "
             f"End of training: per seed, the mean over its last {FINAL_FRACTION:.0%} of "
             "iterations; then the mean over seeds and a two-sided 95% Student-t interval "
             "across seeds (`ucmar.metrics.mean_and_interval`); `n` = seeds. The peak is that "
             "of the seed-mean curve." + (f"\n\n![{NAME}]({png.name})" if png else ""))
    md = write_markdown(out / f"{NAME}.md", "Fig. 3: uncertainty behaviour during training",
                          [intro, *sections], notes, command_line(NAME, argv))
    return dict(png=png, csv=out / f"{NAME}.csv", final_csv=out / f"{NAME}_final.csv", md=md,
                rows=final_rows, curves=curve_rows, notes=notes)


def _plot(data, fams, out_png: Path, args) -> Path:
    fams = [f for f in fams if f in data]
    nq = len(QUANTITIES)
    fig, axes = plt.subplots(nq, len(fams), figsize=(4.6 * len(fams), 2.9 * nq),
                             squeeze=False, sharex="col")
    for j, fam in enumerate(fams):
        n_seeds = sorted({a["n_seeds"] for col in data[fam].values() for agg in col.values()
                          for a in agg})
        seeds = f"{n_seeds[-1]}" if len(n_seeds) == 1 else f"{n_seeds[0]}-{n_seeds[-1]}"
        for i, (col, label) in enumerate(QUANTITIES):
            ax = axes[i, j]
            for m, agg in data[fam].get(col, {}).items():
                st = style(m)
                x = np.array([a["x"] for a in agg])
                ax.plot(x, [a["mean"] for a in agg], color=st["color"], ls=st["ls"], lw=1.6,
                        label=f"{method_label(m)} (n={max(a['n_seeds'] for a in agg)})")
                ax.fill_between(x, [a["min"] for a in agg], [a["max"] for a in agg],
                                color=st["color"], alpha=0.18, lw=0)
            if not data[fam].get(col):
                ax.text(0.5, 0.5, f"no run logs {col}", ha="center", va="center",
                        transform=ax.transAxes, fontsize=8, color="gray")
            ax.set_title(f"{fam}: {label}" + (f"\n(seeds: {seeds})" if i == 0 else ""),
                         fontsize=9)
            ax.grid(alpha=0.3)
            if i == nq - 1:
                ax.set_xlabel(args.x)
            if data[fam].get(col):
                ax.legend(fontsize=6, frameon=False)
    fig.suptitle("Fig. 3: mean over seeds, band = min-max over seeds"
                 + (f", trailing mean over {args.smooth} iterations" if args.smooth > 1 else ""),
                 fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return save_figure(fig, out_png)


if __name__ == "__main__":
    from ucmar.cli import command

    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
