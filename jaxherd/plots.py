"""Success-region heatmaps of a sweep, and the house plotting style (matplotlib, Agg).

:func:`heatmap` draws one metric of a sweep's cells table over two fields,
pooling the other axes n-weighted (:func:`jaxherd.stats.aggregate_cells`), with
the theory on top (:func:`theory_curves`); an adaptive sweep's table (with a
``decision`` column) is drawn cell by cell at each cell's own resolution, with
the threshold contour from the decisions. The statistics (pooling, rates,
Wilson intervals, outcome tables) are :mod:`jaxherd.stats`, without matplotlib;
the one-episode figures of the paper are in :mod:`jaxherd.figures`.
"""

from __future__ import annotations

import dataclasses
import warnings

import matplotlib

matplotlib.use("Agg")
import matplotlib.patheffects as pe  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch, Rectangle  # noqa: E402

from jaxherd import validate  # noqa: E402
from jaxherd.constants import CONTROLLER_KEYS, PARAM_DEFAULTS, PARAMETERS, beacon_speed_bound  # noqa: E402
from jaxherd.stats import (  # noqa: E402
    MARGIN_METRICS,
    RATE_METRICS,
    SHARE_METRICS,
    TIME_METRICS,
    aggregate_cells,
    load_cells,
    metric_name,
    paired_table,
    wilson_interval,
)
from jaxherd.validate import ConfigError  # noqa: E402

COLUMN_WIDTH = 3.5
"""Width of one column of a two-column paper [in]."""
TEXT_WIDTH = 7.16
"""Width of the full text of a two-column paper [in]."""
PAPER_RC = {
    "font.size": 7, "axes.titlesize": 8, "axes.labelsize": 7, "xtick.labelsize": 7,
    "ytick.labelsize": 7, "legend.fontsize": 7, "figure.titlesize": 8, "axes.linewidth": 0.6,
    "xtick.major.width": 0.6, "ytick.major.width": 0.6, "legend.frameon": False,
    "font.family": "DejaVu Sans", "mathtext.fontset": "dejavusans",
}
"""Matplotlib settings readable at paper-column width (no font below 7 pt)."""
DEFENDER_COLOURS = ("#0072B2", "#E69F00", "#CC79A7", "#56B4E9", "#882255", "#117733", "#999933", "#332288")
"""Colour-blind-safe defender colours (Okabe-Ito, then Tol), cycled beyond 8."""

DECISION_CODES = {"above": 1.0, "below": -1.0, "undecided": 0.0}
"""An adaptive sweep's decisions as numbers: its threshold contour is their level 0."""
UNDECIDED_MARK = dict(marker="x", s=28, linewidths=1.4, color="#D55E00", zorder=5)
REFINED_MARK = dict(marker="o", s=5, color="w", edgecolors="k", linewidths=0.4, zorder=4)
CI_HALF_WIDTH = 0.05
"""Cells whose 95 % interval is wider than +- this are marked."""
CONTOUR_LEVELS = (0.5, 0.95)
CMAP = "cividis"
MARGIN_CMAP = "RdBu"
ALPHA_LINE = dict(color="#D55E00", lw=1.6, ls="-")
BEACON_LINE = dict(color="#CC79A7", lw=1.6, ls="--")
ALPHA_LABEL = r"$\hat\alpha_V = \alpha_V$: no guarantee below"
BOUND_LABEL = r"Theorem-3 bound $\bar V_B$: no guarantee above"
LABELS = {
    **{p.name: p.label for p in PARAMETERS if p.label},  # the parameters' rows
    "success_rate": "success rate", "capture_time": "median capture time [s]",
    "escort_time": "median escort time of successes [s]",
    "worst_case_held": "worst case held (no breach found)", "breach_found": "breach found by the search",
    "worst_min_J": r"worst-case min $J$ [m]", "worst_margin": "worst-case fence margin [m]",
    "success_diff": "paired success difference",
}
DIFF = "success_diff"
"""The metric of :func:`diff_heatmap`."""


def defender_colour(i: int) -> str:
    """Colour of defender ``i``."""
    return DEFENDER_COLOURS[i % len(DEFENDER_COLOURS)]


@dataclasses.dataclass(frozen=True)
class TheoryCurve:
    """A theory boundary in the data coordinates of a heatmap."""

    label: str
    x: np.ndarray
    y: np.ndarray
    style: dict
    bounded: str  # "x" or "y": the axis whose value the theory fixes


def theory_curves(x: str, y: str, x_range, y_range, values: dict, points: int = 200) -> list:
    """The theory boundaries of a heatmap over fields ``x`` and ``y``.

    * ``alpha_hat`` on an axis: the line alpha_hat = alpha_V = V_A / V_D (a
      curve if the other axis is ``V_A`` or ``V_D``); Theorem 3 guarantees
      nothing below it.
    * ``beacon_speed`` (a fraction of the bound) on an axis: the line 1.0.
    * ``beacon_speed_abs`` [m/s] on an axis: the Theorem-3 bound
      V_B = min((alpha_hat V_D - V_A) / (1 + alpha_hat), V_A), a curve if the
      other axis is ``alpha_hat``, ``V_A`` or ``V_D``; drawn where V_B > 0.

    Args:
      x, y: the heatmap's fields.
      x_range, y_range: ``(low, high)`` extent of each axis in data units.
      values: ``alpha_hat``, ``V_A``, ``V_D`` where they are fixed (None
        where they vary within the data: a line needing them is skipped
        with a warning).
      points: samples along a curve.

    Returns:
      A list of :class:`TheoryCurve`.
    """
    out = []
    for bounded, other, other_range in ((x, y, y_range), (y, x, x_range)):
        if bounded not in ("alpha_hat", "beacon_speed", "beacon_speed_abs"):
            continue
        varying = other in ("alpha_hat", "V_A", "V_D")
        o = np.linspace(*other_range, points) if varying else np.asarray(other_range, np.float64)
        env = {k: values.get(k) for k in ("alpha_hat", "V_A", "V_D")}
        if varying:
            env[other] = o
        label, style = BOUND_LABEL, BEACON_LINE
        if bounded == "alpha_hat":
            needs, label, style = ("V_A", "V_D"), ALPHA_LABEL, ALPHA_LINE
        elif bounded == "beacon_speed":
            needs = ()
        else:
            needs = ("alpha_hat", "V_A", "V_D")
        missing = [k for k in needs if env[k] is None]
        if missing:
            warnings.warn(f"theory line for {bounded} skipped: {', '.join(missing)} varies within the "
                          "pooled cells", stacklevel=2)
            continue
        if bounded == "alpha_hat":
            b = np.broadcast_to(np.asarray(env["V_A"]) / np.asarray(env["V_D"]), o.shape)
        elif bounded == "beacon_speed":
            b = np.ones_like(o)
        else:
            b = np.asarray(beacon_speed_bound(np.asarray(env["alpha_hat"], np.float64),
                                              np.asarray(env["V_A"], np.float64),
                                              np.asarray(env["V_D"], np.float64)), np.float64)
            b = np.where(np.broadcast_to(b, o.shape) > 0, np.broadcast_to(b, o.shape), np.nan)
        b = b.astype(np.float64)
        if bounded == x:
            out.append(TheoryCurve(label, b, o, style, "x"))
        else:
            out.append(TheoryCurve(label, o, b, style, "y"))
    return out


def _levels(series: pd.Series) -> list:
    """An axis's values: sorted if numeric, else in order of first appearance."""
    vals = list(dict.fromkeys(series.tolist()))
    if pd.api.types.is_numeric_dtype(series) and not pd.api.types.is_bool_dtype(series):
        return sorted(vals)
    return vals


def _numeric(series: pd.Series) -> bool:
    return pd.api.types.is_numeric_dtype(series) and not pd.api.types.is_bool_dtype(series)


def _edges(centres: np.ndarray) -> np.ndarray:
    """Cell edges halfway between the values (half a spacing beyond the ends)."""
    if len(centres) == 1:
        h = 0.5 * abs(centres[0]) if centres[0] else 0.5
        return np.array([centres[0] - h, centres[0] + h])
    mid = (centres[1:] + centres[:-1]) / 2
    return np.concatenate([[2 * centres[0] - mid[0]], mid, [2 * centres[-1] - mid[-1]]])


def _fixed(df: pd.DataFrame, name: str):
    """A parameter's value if it is one value in ``df`` (its default if absent), else None."""
    if name not in df.columns:
        return float(PARAM_DEFAULTS[name])
    vals = df[name].dropna().unique()
    return float(vals[0]) if len(vals) == 1 else None


def _label(name: str) -> str:
    return LABELS.get(name, name.replace("_", " "))


def heatmap(cells, x: str, y: str, metric: str = "success_rate", facet: str | None = None, out=None):
    """Heatmap of one metric of a sweep over two fields, with the theory on top.

    Colour is the metric of each (x, y) cell, pooled n-weighted over every
    other axis (:func:`jaxherd.stats.aggregate_cells`; the title names them). Each square
    is annotated with its value and n; rate squares whose 95 % Wilson interval
    is wider than +-5 % are hatched; rate maps get contours at 50 % and 95 %;
    :func:`theory_curves` are drawn with a legend. ``facet`` draws one panel
    per value of a third field, all on one colour scale.

    Args:
      cells: a sweep directory or a cells DataFrame.
      x, y: fields for the horizontal and vertical axes.
      metric: ``success_rate``, ``<outcome>_rate``, ``capture_time``, ``escort_time``
        or a worst-case column (:data:`jaxherd.stats.SHARE_METRICS`, :data:`~jaxherd.stats.MARGIN_METRICS`).
      facet: a field with one panel per value (optional).
      out: file to save (``.png``, ``.pdf``, ``.svg``), optional.

    Returns:
      The :class:`matplotlib.figure.Figure` (close it when done).

    Raises:
      jaxherd.validate.ConfigError: on an unknown field or metric, or an ``out``
        that cannot be written (checked before drawing).
    """
    df, axes, episodes_dir = load_cells(cells)
    metric = metric_name(metric)
    fields = [("x", x), ("y", y)] + ([("facet", facet)] if facet else [])
    for argument, name in fields:
        if name not in df.columns:
            raise ConfigError(f"{argument}: no field {name!r} in the cells table; axes: {', '.join(axes)}",
                              (argument,))
    if len({name for _, name in fields}) < len(fields):
        raise ConfigError("x, y and facet must be different fields", ("x", "y", "facet"))
    for name in ("n", "successes", *([] if metric == "success_rate" else [metric])):
        if name not in df.columns:
            raise ConfigError(f"cells: the cells table has no {name!r} column", ("cells",))
    if out is not None:
        validate.check_output_file(out, "out")
    if "decision" in df.columns:
        return _adaptive_heatmap(df, axes, x, y, metric, facet, out)
    keys = [x, y] + ([facet] if facet else [])
    pooled = [a for a in axes if a not in keys]
    episodes = None
    if metric in TIME_METRICS and pooled and episodes_dir is not None:
        episodes = pd.read_parquet(episodes_dir, columns=[*keys, "outcome", *TIME_METRICS])
    agg = aggregate_cells(df, keys, episodes)
    rate = metric in RATE_METRICS
    if rate or metric in SHARE_METRICS:
        vmin, vmax = 0.0, 1.0
    elif metric in MARGIN_METRICS:
        vmax = float(np.nanmax(np.abs(agg[metric]))) or 1.0
        vmin = -vmax
    else:
        vmin, vmax = float(np.nanmin(agg[metric])), float(np.nanmax(agg[metric]))
    title = _title(metric, pooled, agg.attrs["pooled_medians"])
    return _draw(df, agg, x, y, facet, metric, vmin, vmax, title, out)


def _draw(df, agg, x, y, facet, metric, vmin, vmax, title, out):
    """The panels of a heatmap (one per ``facet`` value) of ``agg[metric]``, ``df`` the cells."""
    facets = _levels(df[facet]) if facet else [None]
    xs, ys = _levels(df[x]), _levels(df[y])
    ncols = min(len(facets), 3)
    nrows = -(-len(facets) // ncols)
    width = max(4.0, max(2.4, 0.46 * len(xs) + 1.0) * ncols + 0.9)
    height = max(2.0, 0.34 * len(ys) + 1.0) * nrows + 1.2
    with plt.rc_context(PAPER_RC):
        fig, grid = plt.subplots(nrows, ncols, figsize=(width, height), constrained_layout=True,
                                 squeeze=False, sharex=True, sharey=True)
        handles = {}
        for ax, value in zip(grid.flat, facets, strict=False):
            sub = agg if value is None else agg[agg[facet] == value]
            src = df if value is None else df[df[facet] == value]
            mesh = _panel(ax, sub, src, x, y, xs, ys, metric, vmin, vmax, handles)
            if value is not None:
                ax.set_title(f"{facet} = {value}")
        for ax in grid.flat[len(facets):]:
            ax.set_axis_off()
        for ax in grid[-1]:
            ax.set_xlabel(_label(x))
        for ax in grid[:, 0]:
            ax.set_ylabel(_label(y))
        _finish(fig, grid, mesh, metric, handles, width, title, out)
    return fig


def diff_heatmap(cells, x: str, y: str, diff_from: str, facet: str | None = None, out=None,
                 episodes: pd.DataFrame | None = None):
    """Heatmap of each controller's success rate minus controller ``diff_from``'s, on paired episodes.

    Episode ``e`` of a cell is paired with episode ``e`` of ``diff_from`` at the same point
    (:func:`jaxherd.stats.paired_table`: the same world and attacker, the controllers of a
    point sharing their keys), and each square is ``(n10 - n01) / n`` pooled over the axes
    that are not drawn. The controller axis must be ``x``, ``y`` or ``facet``.

    Args:
      cells: a sweep directory, or a cells DataFrame with ``episodes``.
      x, y, facet: as :func:`heatmap`.
      diff_from: the reference controller: a value of the sweep's controller axis
        (:data:`jaxherd.constants.CONTROLLER_KEYS`).
      out: file to save, optional.
      episodes: the episodes table (read from the directory when None).

    Returns:
      The :class:`matplotlib.figure.Figure`.

    Raises:
      jaxherd.validate.ConfigError: no controller ``diff_from``, the controller axis not drawn,
        an unknown field, or no episodes.
    """
    df, axes, episodes_dir = load_cells(cells)
    controllers = [a for a in axes if a in CONTROLLER_KEYS]
    if not controllers:
        raise ConfigError("diff_from: the sweep has no controller axis; nothing to compare with",
                          ("diff_from",))
    axis = next((a for a in controllers if str(diff_from) in set(df[a].astype(str))), None)
    if axis is None:
        choices = ", ".join(str(v) for a in controllers for v in _levels(df[a]))
        raise ConfigError(f"diff_from: unknown controller {diff_from!r}; the sweep's controllers: {choices}",
                          ("diff_from",))
    fields = [("x", x), ("y", y)] + ([("facet", facet)] if facet else [])
    for argument, name in fields:
        if name not in df.columns:
            raise ConfigError(f"{argument}: no field {name!r} in the cells table; axes: {', '.join(axes)}",
                              (argument,))
    keys = [name for _, name in fields]
    if axis not in keys:
        raise ConfigError(f"diff_from: draw the controller axis {axis!r} as x, y or facet", ("diff_from",))
    if episodes is None:
        if episodes_dir is None:
            raise ConfigError("diff_from: needs the episodes table (a sweep directory, or episodes=)",
                              ("diff_from",))
        wanted = {*keys, *controllers, "key_cell", "episode", "success"}
        episodes = pd.read_parquet(episodes_dir, columns=sorted(wanted))
    if out is not None:
        validate.check_output_file(out, "out")
    agg = paired_table(episodes, axis, diff_from, keys)
    vmax = float(np.nanmax(np.abs(agg[DIFF]))) or 1.0
    pooled = [a for a in axes if a not in keys]
    title = f"success rate minus {diff_from}'s, paired episodes"
    title += f"\npooled over {', '.join(pooled)}" if pooled else "\none sweep cell per square"
    return _draw(df, agg, x, y, facet, DIFF, -vmax, vmax, title, out)


def _finish(fig, axes, mesh, metric, handles, width, title, out):
    """Colour bar, legend and title of a heatmap figure; saved to ``out`` when given."""
    fig.colorbar(mesh, ax=axes, label=_label(metric), shrink=0.9)
    fig.legend(handles=list(handles.values()), loc="outside lower center", ncols=2 if width >= 5.5 else 1)
    fig.suptitle(title)
    if out is not None:
        fig.savefig(out, dpi=200)


def _title(metric: str, pooled: list, medians) -> str:
    what = _label(metric)
    if not pooled:
        return f"{what}\none sweep cell per square"
    how = "median over episodes" if medians == "exact" else medians
    how = "n-weighted" if metric in RATE_METRICS else how
    if metric in SHARE_METRICS + MARGIN_METRICS:
        how = "mean of cells" if metric in SHARE_METRICS else "min of cells"
    return f"{what}\npooled over {', '.join(pooled)} ({how})"


def _positions(series: pd.Series, levels: list):
    """Centres and edges of an axis (data units if numeric, else 0..k-1)."""
    if _numeric(series):
        c = np.asarray(levels, np.float64)
        return c, _edges(c)
    c = np.arange(len(levels), dtype=np.float64)
    return c, np.arange(len(levels) + 1) - 0.5


def _panel(ax, agg, src, x, y, xs, ys, metric, vmin, vmax, handles):
    xc, xe = _positions(src[x], xs)
    yc, ye = _positions(src[y], ys)
    Z = np.full((len(ys), len(xs)), np.nan)
    n = np.zeros_like(Z, dtype=np.int64)
    ix = {v: i for i, v in enumerate(xs)}
    iy = {v: i for i, v in enumerate(ys)}
    for row in agg.itertuples(index=False):
        r = row._asdict()
        j, i = iy[r[y]], ix[r[x]]
        Z[j, i], n[j, i] = r[metric], r["n"]
    mesh, cmap = _colour_mesh(ax, xe, ye, Z, metric, vmin, vmax)
    rate = metric in RATE_METRICS
    digits = 3 if metric in MARGIN_METRICS else (2 if rate or metric in (*SHARE_METRICS, DIFF) else 0)
    if rate:
        lo, hi = wilson_interval(np.rint(np.nan_to_num(Z) * n), np.where(n > 0, n, np.nan))
    for j in range(len(ys)):
        for i in range(len(xs)):
            if n[j, i] == 0 or not np.isfinite(Z[j, i]):
                continue
            _cell_label(ax, xc[i], yc[j], Z[j, i], n[j, i], digits, cmap, vmin, vmax)
            if rate and (hi[j, i] - lo[j, i]) / 2 > CI_HALF_WIDTH:
                ax.add_patch(Rectangle((xe[i], ye[j]), xe[i + 1] - xe[i], ye[j + 1] - ye[j], fill=False,
                                       hatch="////", ec="0.35", lw=0))
                handles["ci"] = Patch(fc="none", ec="0.35", hatch="////", lw=0,
                                      label=f"95% CI wider than ±{CI_HALF_WIDTH:.0%}")
    if rate and len(xs) > 1 and len(ys) > 1:
        levels = [v for v in CONTOUR_LEVELS if np.nanmin(Z) < v < np.nanmax(Z)]
        styles = {0.5: "--", 0.95: "-"}
        if levels:
            cs = ax.contour(xc, yc, np.ma.masked_invalid(Z), levels=levels, colors="w", linewidths=1.0,
                            linestyles=[styles[v] for v in levels])
            cs.set(path_effects=[pe.withStroke(linewidth=2.0, foreground="k")])
        for v in levels:
            handles[f"c{v}"] = Line2D([], [], color="w", lw=1.0, ls=styles[v],
                                      path_effects=[pe.withStroke(linewidth=2.0, foreground="k")],
                                      label=f"{v:.0%} contour")
    _theory(ax, src, x, y, xe, ye, handles)
    _ticks(ax.set_xticks, src[x], xc, xs)
    _ticks(ax.set_yticks, src[y], yc, ys)
    return mesh


def _colour_mesh(ax, xe, ye, Z, metric, vmin, vmax):
    """A panel's coloured squares ``Z`` between the edges ``xe``, ``ye`` (grey where NaN).

    Returns:
      ``(mesh, cmap)``.
    """
    ax.set_facecolor("0.85")
    cmap = plt.get_cmap(MARGIN_CMAP if metric in (*MARGIN_METRICS, DIFF) else CMAP)
    mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(Z), cmap=cmap, vmin=vmin, vmax=vmax, shading="flat")
    return mesh, cmap


def _cell_label(ax, x, y, value, n, digits, cmap, vmin, vmax, fontsize=7):
    """A square's value and episode count at ``(x, y)``: black on light colours, white on dark ones."""
    shade = cmap((value - vmin) / (vmax - vmin) if vmax > vmin else 0.5)
    luminance = 0.2126 * shade[0] + 0.7152 * shade[1] + 0.0722 * shade[2]
    ax.text(x, y, f"{value:.{digits}f}\n{n}", ha="center", va="center", fontsize=fontsize,
            linespacing=1.0, color="k" if luminance > 0.45 else "w")


def _theory(ax, src, x, y, xe, ye, handles):
    """Draw :func:`theory_curves` over a panel with edges ``xe``, ``ye``, widening its limits to show them."""
    values = {k: _fixed(src, k) for k in ("alpha_hat", "V_A", "V_D")}
    lims = {"x": [xe[0], xe[-1]], "y": [ye[0], ye[-1]]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a skipped line is reported once, by the drawing call
        for curve in theory_curves(x, y, tuple(lims["x"]), tuple(lims["y"]), values):
            _include(lims[curve.bounded], curve.x if curve.bounded == "x" else curve.y)
    # Drawn over the widened limits, so that a line spans the whole panel.
    for curve in theory_curves(x, y, tuple(lims["x"]), tuple(lims["y"]), values):
        line, = ax.plot(curve.x, curve.y, label=curve.label, **curve.style,
                        path_effects=[pe.withStroke(linewidth=3.0, foreground="w")])
        handles.setdefault(curve.label, line)
    ax.set_xlim(*lims["x"])
    ax.set_ylim(*lims["y"])


def _adaptive_heatmap(df, axes, x, y, metric, facet, out):
    """The heatmap of an adaptive sweep: every cell at its own resolution, the threshold contour
    from the decisions, undecided cells marked (see :func:`heatmap`)."""
    others = [a for a in axes if a not in (x, y) and df[a].nunique(dropna=False) > 1]
    if facet or others:
        raise ConfigError(f"cells: an adaptive sweep's cells are decided one by one, not pooled; "
                          f"draw it over its two axes (it has {', '.join(axes)})")
    base = df[df["level"] == 0]
    fine = 2 ** int(df["level"].max())
    grids = []
    for name in (x, y):
        levels = _levels(base[name])
        where = _index(df[name], levels, _numeric(base[name]))
        steps = np.arange((len(levels) - 1) * fine + 1) / fine
        grids.append((levels, where, steps))
    (xs, u, gu), (ys, v, gv) = grids
    # Each raster square shows the nearest cell (in grid steps); a tie goes to the finer cell.
    order = np.argsort(-df["level"].to_numpy(), kind="stable")
    d2 = (gu[None, :, None] - u[order]) ** 2 + (gv[:, None, None] - v[order]) ** 2
    nearest = order[np.argmin(d2, axis=2)]
    Z = df[metric].to_numpy(np.float64)[nearest]
    D = df["decision"].map(DECISION_CODES).to_numpy(np.float64)[nearest]
    half = 0.5 / fine
    xe = _to_data(np.concatenate([gu - half, gu[-1:] + half]), xs, _numeric(base[x]))
    ye = _to_data(np.concatenate([gv - half, gv[-1:] + half]), ys, _numeric(base[y]))
    xc, yc = _to_data(gu, xs, _numeric(base[x])), _to_data(gv, ys, _numeric(base[y]))
    rate = metric in RATE_METRICS or metric in SHARE_METRICS
    vmin, vmax = (0.0, 1.0) if rate else (float(np.nanmin(Z)), float(np.nanmax(Z)))
    width = max(4.0, 0.46 * len(xs) + 1.9)
    height = max(2.0, 0.34 * len(ys) + 1.0) + 1.2
    with plt.rc_context(PAPER_RC):
        fig, ax = plt.subplots(figsize=(width, height), constrained_layout=True)
        handles = {}
        mesh, cmap = _colour_mesh(ax, xe, ye, Z, metric, vmin, vmax)
        if len(gu) > 1 and len(gv) > 1 and D.min() < 0 < D.max():
            cs = ax.contour(xc, yc, D, levels=[0.0], colors="w", linewidths=1.2)
            cs.set(path_effects=[pe.withStroke(linewidth=2.4, foreground="k")])
            handles["contour"] = Line2D([], [], color="w", lw=1.2, label="threshold contour (decisions)",
                                        path_effects=[pe.withStroke(linewidth=2.4, foreground="k")])
        cx = _to_data(u, xs, _numeric(base[x]))
        cy = _to_data(v, ys, _numeric(base[y]))
        refined = df["level"].to_numpy() > 0
        if refined.any():
            handles["refined"] = ax.scatter(cx[refined], cy[refined], label="refined cell", **REFINED_MARK)
        undecided = df["decision"].to_numpy() == "undecided"
        if undecided.any():
            handles["undecided"] = ax.scatter(cx[undecided], cy[undecided], label="undecided",
                                              **UNDECIDED_MARK)
        digits = 2 if rate else 1
        for i in np.flatnonzero(~refined):
            value = df[metric].iloc[i]
            if np.isfinite(value):
                _cell_label(ax, cx[i], cy[i], value, df["n"].iloc[i], digits, cmap, vmin, vmax, fontsize=6)
        _theory(ax, df, x, y, xe, ye, handles)
        _ticks(ax.set_xticks, base[x], _to_data(np.arange(len(xs), dtype=np.float64), xs, _numeric(base[x])),
               xs)
        _ticks(ax.set_yticks, base[y], _to_data(np.arange(len(ys), dtype=np.float64), ys, _numeric(base[y])),
               ys)
        ax.set_xlabel(_label(x))
        ax.set_ylabel(_label(y))
        _finish(fig, ax, mesh, metric, handles, width, f"{_label(metric)}\nadaptive sweep: {len(df)} cells "
                f"({int(refined.sum())} refined), each at its own resolution", out)
    return fig


def _index(values: pd.Series, levels: list, numeric: bool) -> np.ndarray:
    """Positions of ``values`` in grid steps of ``levels`` (a refined value falls between two)."""
    if not numeric or len(levels) == 1:
        where = {v: i for i, v in enumerate(levels)}
        return np.asarray([where[v] for v in values], np.float64)
    return np.interp(values.to_numpy(np.float64), np.asarray(levels, np.float64), np.arange(len(levels)))


def _to_data(steps: np.ndarray, levels: list, numeric: bool) -> np.ndarray:
    """Grid steps of ``levels`` back in data units, extended linearly past the ends."""
    if not numeric:
        return steps
    c = np.asarray(levels, np.float64)
    if len(c) == 1:
        return c[0] + steps * 2 * (_edges(c)[1] - c[0])
    inside = np.interp(steps, np.arange(len(c)), c)
    low = c[0] + steps * (c[1] - c[0])
    high = c[-1] + (steps - (len(c) - 1)) * (c[-1] - c[-2])
    return np.where(steps < 0, low, np.where(steps > len(c) - 1, high, inside))


def _include(lim: list, values: np.ndarray):
    """Widen ``lim`` (in place) to show ``values``, with a small margin."""
    finite = values[np.isfinite(values)]
    if len(finite) == 0:
        return
    pad = 0.04 * (lim[1] - lim[0])
    lim[0] = min(lim[0], finite.min() - pad)
    lim[1] = max(lim[1], finite.max() + pad)


def _ticks(setter, series, centres, levels):
    labels = [f"{v:g}" if _numeric(series) else str(v) for v in levels]
    setter(centres, labels)


