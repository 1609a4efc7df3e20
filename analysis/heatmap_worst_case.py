"""docs/adversary.md figure: the worst case beside the random attackers over alpha_hat x
beacon speed, from a worst_case sweep (a spec with ``[sweep] adversary``).

    jaxherd sweep sweeps/worst_case.toml --out runs/worst_case
    python analysis/heatmap_worst_case.py runs/worst_case docs/figures/heatmap_worst_case.png

Left: the breach rate of the sweep's random-attacker episodes; right: whether
the search found a breach (replayed in the real step). Also prints the cells
table's random-attacker outcomes beside the worst-case columns.
"""

import argparse
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

from jaxherd.plots import PAPER_RC, heatmap
from jaxherd.stats import load_cells


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", help="a sweep directory of sweeps/worst_case.toml")
    parser.add_argument("out", help="output image (.png)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        panels = []
        for metric in ("breach_rate", "breach_found"):
            path = Path(tmp) / f"{metric}.png"
            plt.close(heatmap(args.run_dir, "alpha_hat", "beacon_speed", metric=metric, out=path))
            panels.append(plt.imread(path))
        with plt.rc_context(PAPER_RC):
            height = max(p.shape[0] for p in panels)
            width = sum(p.shape[1] for p in panels)
            fig = plt.figure(figsize=(width / 200, height / 200))
            left = 0.0
            for p in panels:
                ax = fig.add_axes((left, 1 - p.shape[0] / height, p.shape[1] / width, p.shape[0] / height))
                ax.imshow(p)
                ax.set_axis_off()
                left += p.shape[1] / width
            fig.savefig(args.out, dpi=200)
            plt.close(fig)
    cells, _, _ = load_cells(args.run_dir)
    cols = ["alpha_hat", "beacon_speed", "n", "success_rate", "breach_rate", "contact_rate", "timeout_rate",
            "worst_margin", "worst_min_J", "breach_found", "attack_outcome"]
    print(cells[cols].to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
