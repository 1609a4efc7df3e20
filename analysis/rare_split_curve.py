"""The breach probability against the beacon speed by splitting (docs/rare.md): a sweep with
``[sweep] rare`` per line of the curve.

    jaxherd sweep sweeps/rare_breach.toml --out runs/rare_breach     # and the others
    python analysis/rare_split_curve.py runs/rare_breach runs/rare_breach_fine \\
        --plot docs/figures/rare_split_curve.png

Reads each sweep's ``cells.parquet`` and every cell's ``rare/cell-CCCCCC/summary.json``
(or a ``jaxherd rare --out DIR`` directory's ``run.json`` and ``summary.json``: one cell, its
beacon speed from its ``--set beacon_speed``, its line named by its particles and level 0,
no plain episodes of its own; a run with ``min_lineages`` set is named by it, and its repeats'
level 0s, read from their checkpoints, are its plain sample: ``level 0`` in the table, and
with ``--plot`` their Wilson 95 % interval of a score at or below 0 in grey beside the
estimate) and prints one row per cell and split stratum: the plain
episodes' breach, contact and success shares, the splitting estimate with its 95 % interval,
how the repeats stopped (their estimates, and the repeats the pooled level 0 refutes: subset
simulation), the env-steps splitting spent and the mean levels of a repeat.
``--plot`` draws log p with its interval against the beacon speed, one line per sweep
(a stratum of its own where a cell has several, the lines side by side); a cell whose
estimate is 0 (every repeat extinct or below ``stop_below``) is drawn as its 95 % upper
bound (a down-triangle), one with an estimate as a dot with its t-interval (a low end of
0 runs to the foot of the axis) and its repeats' estimates as crosses; the dotted line
is 1e-7.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from jaxherd.splitting import ams
from jaxherd.stats import wilson_interval


def _stratum(st: dict) -> dict:
    return dict(strategy=st["strategy"], weight=st["weight"], method=st["method"], p_hat=st["p_hat"],
                p_low=st["p_low"], p_high=st["p_high"], stops=st.get("stops", []),
                p_hats=st.get("p_hats", []), env_steps=st["env_steps"], levels=st.get("levels", 0.0),
                below=st.get("below", False), refuted=st.get("refuted_pooled", []))


def rows_of_run(out: Path) -> list[dict]:
    """The rows of one ``jaxherd rare`` directory (its cell's beacon speed must be set)."""
    run = json.loads((out / "run.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    if "beacon_speed" not in run["overrides"]:
        raise SystemExit(f"{out}: a run without --set beacon_speed has no place on the curve")
    settings = run["settings"]
    first = settings.get("first", 0) or settings["particles"]
    line = f"rare N = {settings['particles']}, first = {first}"
    if "min_lineages" in settings:
        line = f"rare N = {settings['particles']}, min_lineages = {settings['min_lineages']}"
    rows = []
    for st in summary["strata"]:
        runs = ams.load_runs(sorted((out / "checkpoints").glob(f"{st['strategy']}_repeat*.pkl")))
        plain = [getattr(run, "plain", None) for run in runs]
        plain = None if not plain or any(x is None for x in plain) else np.concatenate(plain)
        rows.append(dict(sweep=line, dt=float(run["config"]["dt"]), scenario=run["scenario"],
                         beacon_speed=float(run["overrides"]["beacon_speed"]), n=0, breach=np.nan,
                         contact=np.nan, success=np.nan, first=first,
                         n0=0 if plain is None else len(plain),
                         hits0=0 if plain is None else int(np.sum(plain <= 0)), **_stratum(st)))
    return rows


def rows_of(sweep: Path) -> list[dict]:
    if not (sweep / "cells.parquet").exists():
        return rows_of_run(sweep)
    table = pd.read_parquet(sweep / "cells.parquet")
    spec = json.loads((sweep / "manifest.json").read_text())["spec_name"]
    out = []
    for _, cell in table.iterrows():
        summary = json.loads((sweep / "rare" / f"cell-{int(cell['cell']):06d}" / "summary.json").read_text())
        for st in summary["strata"]:
            out.append(dict(
                sweep=spec, dt=float(cell["dt"]), scenario=cell["scenario"],
                beacon_speed=float(cell["beacon_speed"]), n=int(cell["n"]), breach=float(cell["breach_rate"]),
                contact=float(cell["contact_rate"]),
                success=float(cell["success_rate"]), **_stratum(st)))
    return out


def _level0(row: dict) -> str:
    """A run's level 0s as plain Monte-Carlo: scores at or below 0 of their samples, with the
    Wilson 95 % interval ("–" for a sweep's cell or a run from before the plain scores were kept)."""
    if not row.get("n0"):
        return "–"
    low, high = wilson_interval(row["hits0"], row["n0"])
    return f"{row['hits0']} of {row['n0']:,} ({float(low):.1g} .. {float(high):.1g})"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("sweeps", nargs="+")
    ap.add_argument("--plot", default=None)
    args = ap.parse_args()
    rows = [r for s in args.sweeps for r in rows_of(Path(s))]
    print("| sweep | dt [s] | beacon speed / bound | stratum | plain (n): breach, contact, success | p "
          "| 95 % | repeats: how they stopped (their p) | env-steps | levels (mean) | level 0: score <= 0 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        reps = ", ".join(f"{p:.2g}" for p in r["p_hats"])
        pooled = f"; pooled level 0 refutes {', '.join(map(str, r['refuted']))}" if r["refuted"] else ""
        plain = f"({r['n']}) {r['breach']:.0%}, {r['contact']:.0%}, {r['success']:.0%}" if r["n"] else "–"
        print(f"| {r['sweep']} | {r['dt']:g} | {r['beacon_speed']:g} | {r['strategy']} ({r['weight']:.2g}) "
              f"| {plain} | {r['p_hat']:.2g} "
              f"| {r['p_low']:.2g} .. {r['p_high']:.2g} | {', '.join(r['stops'])} ({reps}){pooled} "
              f"| {r['env_steps']:,} | {r['levels']:.1f} | {_level0(r)} |")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        floor = min([1e-8, *(0.3 * r["p_hat"] for r in rows if r["p_hat"] > 0)])  # below every dot
        lines = list(dict.fromkeys((r["sweep"], r["dt"], r["scenario"], r["strategy"]) for r in rows))
        for i, (sweep, dt, scenario, strategy) in enumerate(lines):
            mine = sorted((r for r in rows if (r["sweep"], r["dt"], r["scenario"], r["strategy"]) ==
                           (sweep, dt, scenario, strategy)), key=lambda r: r["beacon_speed"])
            v, p, low, high = (np.array([r[k] for r in mine])
                               for k in ("beacon_speed", "p_hat", "p_low", "p_high"))
            seen = (p > 0) & ~np.array([r["below"] for r in mine])
            label = f"{sweep}: {scenario}, {strategy}, dt = {dt:g} s"
            color = f"C{i}"
            shift = 0.02 * (i - (len(lines) - 1) / 2)  # the lines side by side
            if np.any(seen):
                ax.errorbar(v[seen] + shift, p[seen], yerr=[p[seen] - np.maximum(low[seen], floor),
                                                            high[seen] - p[seen]],
                            fmt="o", color=color, capsize=3, label=f"{label}: p, 95 % (t)")
                for r in mine:
                    if r["p_hat"] > 0:
                        reps = [q for q in r["p_hats"] if q > 0]
                        ax.plot([r["beacon_speed"] + shift] * len(reps), reps, "x", color=color, ms=4)
            if not np.all(seen):
                ax.plot(v[~seen] + shift, high[~seen], "v", color=color, markerfacecolor="none",
                        label=f"{label}: 0, 95 % bound of its reach")
            plain = [r for r in mine if r.get("n0")]
            if plain:
                lo, hi = np.array([wilson_interval(r["hits0"], r["n0"]) for r in plain], np.float64).T
                ax.vlines([r["beacon_speed"] + shift + 0.04 for r in plain], np.maximum(lo, floor), hi,
                          color="0.55", lw=3, label=f"{sweep}: its level 0s as plain Monte-Carlo, 95 %")
        ax.axhline(1e-7, color="0.6", lw=0.8, ls=":")
        ax.set_ylim(floor, 1.0)
        ax.set_yscale("log")
        ax.set_xlabel("beacon speed / Theorem-3 bound")
        ax.set_ylabel("P(breach)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)


if __name__ == "__main__":
    main()
