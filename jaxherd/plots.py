"""Figures (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402

from jaxherd import design  # noqa: E402
from jaxherd.types import CAPTURE, ESCORT, Config, Params  # noqa: E402

COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000")


def _fence(c_F, eps_B, n):
    ang = np.arange(n) * 2 * np.pi / n
    return c_F + eps_B * np.stack([np.cos(ang), np.sin(ang)], -1)


def _obstacles(ax, frames, obstacles, k):
    mask = np.asarray(obstacles.mask)
    for c, r in zip(np.asarray(frames.centres[k])[mask], np.asarray(obstacles.radius)[mask], strict=True):
        ax.add_patch(Circle(c, r, fc="0.6", ec="0.3", lw=0.6))


def plot_trajectory(frames, obstacles, params: Params, config: Config, path,
                    summary: dict | None = None, snapshots: int = 4):
    """Capture and escort paths, the fence at a few instants, obstacles and both areas.

    Args:
      frames: stacked :class:`jaxherd.sim.Frame` of a recorded episode.
      obstacles: the episode's :class:`jaxherd.types.Obstacles`.
      params: the episode's parameters.
      config: its static configuration.
      path: output file (png, pdf or svg).
      summary: the episode summary (its outcome goes into the title).
      snapshots: how many fence snapshots to draw in the escort stage.
    """
    alive = np.asarray(frames.alive)
    last = int(alive.sum())
    stage = np.asarray(frames.stage)[:last]
    t = np.asarray(frames.t)[:last]
    x_A = np.asarray(frames.x_A)[:last]
    x_D = np.asarray(frames.x_D)[:last]
    c_F = np.asarray(frames.c_F)[:last]
    n = config.N
    dsn = design.design_report(n, float(params.alpha_hat), float(params.K_p), float(params.eps_P),
                               float(params.V_A), float(params.V_D))
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6), constrained_layout=True)
    esc = np.nonzero(stage == ESCORT)[0]
    cap = np.nonzero(stage == CAPTURE)[0]
    for ax, idx, title in ((axes[0], cap, "capture stage"), (axes[1], esc, "escort stage")):
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.add_patch(Circle(np.asarray(params.x_P), float(params.r_P), fc="#D55E00", alpha=0.15,
                            ec="#D55E00", label="protected area"))
        ax.add_patch(Circle(np.asarray(params.x_T), float(params.r_T), fc="#009E73", alpha=0.15,
                            ec="#009E73", label="safe area"))
        if len(idx) == 0:
            ax.text(0.5, 0.5, "not reached", transform=ax.transAxes, ha="center")
            continue
        _obstacles(ax, frames, obstacles, idx[-1])
        ax.plot(x_A[idx, 0], x_A[idx, 1], "k-", lw=1.2, label="attacker")
        for i in range(n):
            ax.plot(x_D[idx, i, 0], x_D[idx, i, 1], "-", color=COLOURS[i % 8], lw=1, label=f"D{i}")
        ax.plot(x_A[idx[0], 0], x_A[idx[0], 1], "ko", ms=3)
        ax.plot(x_D[idx[0], :, 0], x_D[idx[0], :, 1], "s", color="0.3", ms=3)
    if len(esc):
        ax = axes[1]
        ax.plot(c_F[esc, 0], c_F[esc, 1], ":", color="0.4", lw=1, label="fence centre")
        picks = np.linspace(esc[0], esc[-1], snapshots).astype(int)
        for k in picks:
            ax.add_patch(Polygon(_fence(c_F[k], dsn["eps_B"], n), closed=True, fill=False,
                                 ec="0.2", lw=0.8, ls="--"))
            ax.annotate(f"{t[k] - t[esc[0]]:.1f}s", c_F[k] + dsn["eps_B"], fontsize=7)
    areas = np.stack([np.asarray(params.x_T), np.asarray(params.x_P)])
    pts = np.concatenate([x_A, x_D.reshape(-1, 2), areas])
    lo, hi = pts.min(0) - 3, pts.max(0) + 3
    for ax in axes:
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    axes[0].legend(fontsize=7, loc="upper left")
    if summary is not None:
        fig.suptitle(f"outcome: {summary['outcome_name']}  capture {summary['capture_time']:.1f} s, "
                     f"escort {summary['escort_time']:.1f} s")
    fig.savefig(path, dpi=120)
    plt.close(fig)
