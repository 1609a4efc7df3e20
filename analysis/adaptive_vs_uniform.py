"""An adaptive sweep beside the uniform one of the same grid: episodes, decisions, contours.

    jaxherd sweep sweeps/paper_grid.toml --out runs/paper_grid
    jaxherd sweep sweeps/paper_grid_adaptive.toml --out runs/paper_grid_adaptive
    python analysis/adaptive_vs_uniform.py runs/paper_grid runs/paper_grid_adaptive \
        --out docs/figures/adaptive_vs_uniform.png

Prints the episodes each run used, and for every cell of the uniform grid that
the uniform run decides against the adaptive spec's threshold (one look, the
Clopper-Pearson interval at the spec's confidence; ``--threshold``,
``--confidence``, 0.95 both by default) whether the adaptive run
agrees; draws both heatmaps with their contours side by side (one PNG).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from jaxherd import plots, stats  # noqa: E402


def compare(uniform_dir, adaptive_dir, threshold: float = 0.95, confidence: float = 0.95,
            x: str = "alpha_hat", y: str = "K_p") -> dict:
    """Episodes and decisions of the two runs (see the module docstring)."""
    uni = pd.read_parquet(Path(uniform_dir) / "cells.parquet")
    ada = pd.read_parquet(Path(adaptive_dir) / "cells.parquet")
    base = ada[ada["level"] == 0].set_index([x, y])
    low, high = stats.sequential_interval(uni["successes"], uni["n"], confidence, 1)
    uniform = pd.Series(stats.decide(low, high, threshold), index=pd.MultiIndex.from_frame(uni[[x, y]]))
    adaptive = base["decision"].reindex(uniform.index)
    decided = uniform != "undecided"
    return dict(
        threshold=threshold, confidence=confidence,
        uniform_cells=len(uni), uniform_episodes=int(uni["n"].sum()),
        adaptive_grid_episodes=int(base["n"].sum()),
        adaptive_cells=len(ada), adaptive_episodes=int(ada["n"].sum()),
        uniform_decided=int(decided.sum()),
        agree=int((adaptive[decided] == uniform[decided]).sum()),
        undecided_there=int((adaptive[decided] == "undecided").sum()),
        contradict=int(((adaptive[decided] != "undecided") & (adaptive[decided] != uniform[decided])).sum()),
    )


def figure(uniform_dir, adaptive_dir, out, x: str = "alpha_hat", y: str = "K_p") -> Path:
    """Both heatmaps, uniform left and adaptive right, in one PNG."""
    with tempfile.TemporaryDirectory() as tmp:
        paths = (Path(tmp) / "uniform.png", Path(tmp) / "adaptive.png")
        for source, path in zip((uniform_dir, adaptive_dir), paths, strict=True):
            plt.close(plots.heatmap(source, x, y, out=path))
        images = [plt.imread(str(p)) for p in paths]
        height = max(im.shape[0] for im in images)
        fig, axes = plt.subplots(1, 2, figsize=(16, 0.6 + 16 * height / sum(im.shape[1] for im in images)),
                                 layout="constrained")
        for ax, im, title in zip(axes, images, ("uniform", "adaptive"), strict=True):
            ax.imshow(im)
            ax.set_title(title)
            ax.axis("off")
        fig.savefig(out, dpi=150)
        plt.close(fig)
    return Path(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("uniform")
    ap.add_argument("adaptive")
    ap.add_argument("--out", default="adaptive_vs_uniform.png")
    ap.add_argument("--threshold", type=float, default=0.95)
    ap.add_argument("--confidence", type=float, default=0.95)
    args = ap.parse_args()
    r = compare(args.uniform, args.adaptive, args.threshold, args.confidence)
    print(f"uniform: {r['uniform_cells']} cells, {r['uniform_episodes']} episodes")
    print(f"adaptive: {r['adaptive_grid_episodes']} episodes on the same cells "
          f"({r['uniform_episodes'] / r['adaptive_grid_episodes']:.1f} x fewer); with refinement "
          f"{r['adaptive_cells']} cells, {r['adaptive_episodes']} episodes")
    print(f"decided by the uniform run against {r['threshold']} at {r['confidence']} (one look): "
          f"{r['uniform_decided']} cells; the adaptive run agrees on {r['agree']}, leaves "
          f"{r['undecided_there']} undecided, contradicts {r['contradict']}")
    print(f"wrote {figure(args.uniform, args.adaptive, args.out)}")


if __name__ == "__main__":
    main()
