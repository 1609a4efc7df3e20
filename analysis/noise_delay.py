"""docs/findings.md#why-noise-raises-success-under-delay: a second look at "noise raises success under delay".

    python analysis/noise_delay.py --episodes 400            # every experiment below, one table

At a delay of 3 periods (Table I: alpha_hat 0.65, K_p 2, the paper world, episodes
``(seed 0, cell 0, e)``), success rose with the sensing noise in sweeps/mismatch.toml. Each
row here is a cell of ``--episodes`` episodes, the same keys in every row, and asks one
question of what could produce the rise:

- ``sigma``: which outcome shrinks as sigma grows (and in which stage the episodes end);
- ``filter``: the alpha-beta filter on the attacker (alpha 0.5, beta 0.1) in place of the
  finite difference ``(x_A - xA_prev) / dt``, with and without noise;
- ``channel``: the noise on the attacker's position alone, or on the defenders' alone
  (:func:`jaxherd.mismatch.sensing_noise` replaced here, for this experiment only, by one
  that zeroes the other part of the same draw);
- ``dt``: the same delays in seconds at dt = 0.025 s (6, 8 and 10 periods: 0.15, 0.2 and
  0.25 s), with and without noise, over the same 200 s horizon;
- ``nodelay``: the same noise without delay (what noise does alone);
- ``feedforward``: the game layer's attacker-velocity feed-forward (the finite difference
  of the delayed attacker position) scaled by c = 0.5 or 0 (an experiment:
  :func:`jaxherd.escort.game_layer` replaced here by one handed ``c (x_A - xA_prev) / dt``):
  without noise at delay 3, c = 0 also at delay 0 and with sigma 0.05 at delay 3.

Each distinct program compiles once; the ``channel`` and ``feedforward`` rows each between
two ``jax.clear_caches()``, so a patched function is traced into its own rows alone.
"""

import argparse
from unittest import mock

import jax
import numpy as np

from jaxherd import batch, escort, mismatch, scenarios
from jaxherd.types import OUTCOMES, Config

POINT = dict(alpha_hat=0.65, K_p=2.0)


def channel_noise(part: str):
    """:func:`jaxherd.mismatch.sensing_noise` with the error on ``part`` ("attacker" or
    "defenders") alone: the same draw, the other part's error zeroed."""
    real = mismatch.sensing_noise

    def noise(key, step, sigma, seen):
        noisy = real(key, step, sigma, seen)
        if part == "attacker":
            return mismatch.Seen(noisy.x_A, seen.x_D)
        return mismatch.Seen(seen.x_A, noisy.x_D)

    return noise


def scaled_feedforward(c: float):
    """:func:`jaxherd.escort.game_layer` with the attacker-velocity feed-forward scaled by ``c``."""
    real = escort.game_layer

    def game_layer(config, ev, x_A, xA_prev, *args):
        *args, xA_dot = args  # the dual-stage controller passes the estimator's velocity last (None: none)
        xA_dot = (x_A - xA_prev) / config.dt if xA_dot is None else xA_dot
        return real(config, ev, x_A, xA_prev, *args, c * xA_dot)

    return game_layer


def cell(config: Config, episodes: int, **values) -> dict:
    """Outcome shares and stage statistics of one cell (episodes ``(0, 0, e)``)."""
    resolved = scenarios.Scenario.resolve("paper", {**POINT, **values}, config.dt, config)
    out = batch.run_cell("paper", config, resolved.params(), episodes, seed=0, cell=0, chunk=episodes)
    outcome = out["outcome"]
    escorted = out["escort_time"] > 0
    row = {name: float(np.mean(outcome == i)) for i, name in enumerate(OUTCOMES) if name != "numerical_fault"}
    failed = outcome != OUTCOMES.index("success")
    row["escorted"] = float(np.mean(escorted))
    row["fail_in_capture"] = float(np.mean(failed & ~escorted))
    row["median_capture_s"] = float(np.median(out["capture_time"]))
    row["median_failure_escort_s"] = float(np.median(out["escort_time"][failed])) if failed.any() else np.nan
    row["median_pc_events"] = float(np.median(out["pc_events"]))
    return row


def experiments(episodes: int, groups):
    """(label, row) for every experiment of the module docstring in ``groups``."""
    delayed = Config(noise=True, delay_max=3)
    if "sigma" in groups:
        for sigma in (0.0, 0.0125, 0.025, 0.05):
            yield f"delay 3, sigma {sigma:g}", cell(delayed, episodes, sense_sigma=sigma, delay=3.0)
    if "nodelay" in groups:
        for sigma in (0.0, 0.05):
            yield f"delay 0, sigma {sigma:g}", cell(delayed, episodes, sense_sigma=sigma, delay=0.0)
    if "filter" in groups:
        filtered = Config(noise=True, delay_max=3, estimator="alpha_beta")
        for sigma in (0.0, 0.05):
            yield f"delay 3, sigma {sigma:g}, alpha-beta", cell(filtered, episodes, sense_sigma=sigma,
                                                                delay=3.0)
    if "dt" in groups:
        fine = Config(noise=True, delay_max=10, dt=0.025, horizon=2 * Config().horizon)  # the same 200 s
        for d in (6, 8, 10):
            for sigma in (0.0, 0.05):
                yield f"dt 0.025, delay {d} ({d * 0.025:g} s), sigma {sigma:g}", cell(
                    fine, episodes, sense_sigma=sigma, delay=float(d))
    if "channel" in groups:
        for part in ("attacker", "defenders"):
            jax.clear_caches()
            with mock.patch.object(mismatch, "sensing_noise", channel_noise(part)):
                yield f"delay 3, sigma 0.05 on the {part} only", cell(delayed, episodes, sense_sigma=0.05,
                                                                     delay=3.0)
        jax.clear_caches()
    if "feedforward" in groups:
        for c, d, sigma in ((0.5, 3.0, 0.0), (0.0, 3.0, 0.0), (0.0, 0.0, 0.0), (0.0, 3.0, 0.05)):
            jax.clear_caches()
            with mock.patch.object(escort, "game_layer", scaled_feedforward(c)):
                yield f"delay {d:g}, sigma {sigma:g}, feed-forward x {c:g}", cell(
                    delayed, episodes, sense_sigma=sigma, delay=d)
        jax.clear_caches()


GROUPS = ("sigma", "nodelay", "filter", "dt", "channel", "feedforward")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=400, help="episodes a cell (even: two devices)")
    parser.add_argument("--only", nargs="*", choices=GROUPS, default=GROUPS, help="run these groups alone")
    args = parser.parse_args()
    header = None
    for label, row in experiments(args.episodes, args.only):
        if header is None:
            header = list(row)
            print("| cell | " + " | ".join(header) + " |\n" + "|---" * (len(header) + 1) + "|")
        print(f"| {label} | " + " | ".join(f"{row[k]:.3f}" for k in header) + " |", flush=True)


if __name__ == "__main__":
    main()
