"""docs/figures.md figures: the paper's Section V figures of one recorded episode.

    python analysis/paper_figures.py docs/figures

The same as ``jaxherd figure --scenario paper --seed 0 --out docs/figures``: the
scenario's values, and the areas and R_e the episode drew, as
:func:`jaxherd.batch.simulate` gives them.
"""

import argparse

from jaxherd.batch import simulate
from jaxherd.figures import paper_figures
from jaxherd.types import Config


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", help="output directory")
    parser.add_argument("--scenario", default="paper")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    config = Config()
    result = simulate(args.scenario, args.seed, config=config, record=True)
    print(f"outcome {result.summary['outcome_name']}, capture {result.summary['capture_time']:.2f} s, "
          f"escort {result.summary['escort_time']:.2f} s")
    for path in paper_figures(result, config, args.out_dir):
        print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB)")


if __name__ == "__main__":
    main()
