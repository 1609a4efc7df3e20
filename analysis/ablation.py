"""Ablation of the corrected controller: each correction removed alone.

    python analysis/ablation.py --episodes 1000 [--json docs/ablation.json]

For the corrected controller and each variant of ``Config.ablate``
(:data:`jaxherd.types.ABLATIONS`), three measurements on the paper scenario
(Table I design):

- **Random attackers**: ``--episodes`` randomised paper episodes through
  :func:`jaxherd.batch.run_cell` in chunks of ``--chunk`` (one compile per
  variant). Every variant plays the same episodes: keys ``episode_key(seed, 0, e)``.
  Success with its 95 % Wilson interval, breach, contact and the other
  outcomes' rates, and the 5 %, 50 % and 95 % quantiles of min_J over the
  episodes whose escort started.
- **Edge tracking**: the first ``--track-episodes`` of those episodes recorded
  (:func:`jaxherd.batch.record_episode`). In every escort period each defender
  is measured against the point the escort game steers it to on its fence
  edge: the foot of the attacker on the edge line (e_h = 0), moved out by l_D
  (e_v = l_d - l_D = 0), with the corrected controller's definitions whatever
  the variant. The tracking error is the distance to that point,
  sqrt(e_h^2 + e_v^2) (its mean and 95 % quantile over an episode's escort,
  the median over the episodes); "outside the funnel" is the fraction of defender-periods
  with |e_h| >= g~ rho(t) or |e_v| >= f~ rho(t), the bounds the
  prescribed-performance law promises to keep.
- **Worst case**: :func:`jaxherd.adversary.attack_design` from the formation of
  episode ``(seed, 0, 0)``, the README's worst-case setting by default (CEM,
  64 x 200 rollouts, 16 heading segments over a 10 s window): the replayed
  worst attack's outcome, its fence margin and min J, and how many of the
  search's rollouts breached.

Prints two markdown tables (random attackers with the tracking columns; the
worst case).
"""

import argparse
import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxherd import adversary, batch, design, escort, geometry, numerics
from jaxherd.scenarios import Scenario
from jaxherd.stats import wilson_interval
from jaxherd.types import ABLATIONS, ESCORT, OUTCOMES, Config

QUANTILES = (0.05, 0.5, 0.95)


def run(ablate: str, episodes: int, chunk: int, seed: int) -> dict:
    """Summaries of ``episodes`` paper episodes with one correction removed, as NumPy arrays."""
    paper = Scenario.resolve("paper")
    return batch.run_cell(paper.name, Config(ablate=ablate), paper.params(), episodes, seed=seed, chunk=chunk)


def row(ablate: str, out: dict) -> dict:
    n = len(out["outcome"])
    rates = {name: float(np.mean(out["outcome"] == i)) for i, name in enumerate(OUTCOMES)}
    lo, hi = (float(b) for b in wilson_interval(int(np.sum(out["outcome"] == 0)), n))
    escorted = out["escort_time"] > 0
    q = np.quantile(out["min_J"][escorted], QUANTILES) if escorted.any() else [float("nan")] * 3
    quantiles = {f"min_J_q{round(100 * a):02d}": float(v) for a, v in zip(QUANTILES, q, strict=True)}
    return dict(ablate=ablate or "none (corrected)", n=n, **rates, ci_low=lo, ci_high=hi,
                escorted=int(escorted.sum()), **quantiles)


def edge_errors(frame, tau, config: Config, params):
    """Each defender's offset from its prescribed point on its edge in one recorded period.

    Returns:
      ``(error [N], outside [N])``: the distance sqrt(e_h^2 + e_v^2) and whether
      either error is outside its funnel (|e_h| >= g~ rho, |e_v| >= f~ rho).
    """
    p, n = params, config.N
    dsn = design.design(p.alpha_hat, p.K_p, p.eps_P, p.V_A, p.V_D, n)
    B = geometry.beacons(frame.c_F, dsn.eps_B, n)
    t_all, n_all = geometry.edge_frames(n, frame.x_D.dtype)
    ev = geometry.edge_variables(frame.x_A, frame.x_D, B[frame.slot], t_all[frame.slot], n_all[frame.slot])
    l_a = jnp.maximum(ev["l_a"], escort.FLOOR)
    l_d = jnp.maximum(ev["l_d"], escort.FLOOR)
    cos_e = jnp.clip(numerics.safe_div(l_a + l_d, ev["rho"], fallback=1.0), 0.0, 1.0)
    ell_D, f_t, g_t = escort.tolerances(l_a, l_d, cos_e, p.alpha_hat, p.K_delta)
    rho, _ = escort.funnel(tau, p)
    e_h, e_v = ev["e_h"], ev["l_d"] - ell_D
    error = numerics.safe_norm(jnp.stack([e_h, e_v], axis=-1))
    return error, (jnp.abs(e_h) >= g_t * rho) | (jnp.abs(e_v) >= f_t * rho)


def tracking(ablate: str, episodes: int, seed: int) -> dict:
    """Edge-tracking error over the escort periods of the first ``episodes`` recorded episodes.

    Returns:
      ``track_mean`` and ``track_q95`` (medians over the episodes of the mean
      and of the 95 % quantile of the error over its escort periods and
      defenders: the quantile leaves out the first periods' transient),
      ``track_outside`` (fraction of all escort defender-periods outside the
      funnel) and ``track_episodes`` (episodes with at least one escort period).
    """
    config = Config(ablate=ablate)
    params = Scenario.resolve("paper").params()
    keys = batch.episode_keys(seed, 0, np.arange(episodes))
    frames = jax.vmap(lambda k: batch.record_episode(k, config, params, lanes=1)[2])(keys)
    escorting = (frames.stage == ESCORT) & frames.alive  # [E, T]
    tau = (jnp.cumsum(escorting, axis=1) - 1) * config.dt
    per_frame = jax.vmap(jax.vmap(lambda f, t: edge_errors(f, t, config, params)))
    error, outside = (np.asarray(a) for a in per_frame(frames, tau))  # [E, T, N]
    mask = np.asarray(escorting)
    seen = mask.any(axis=1)
    means = [error[e][mask[e]].mean() for e in range(episodes) if seen[e]]
    q95 = [np.quantile(error[e][mask[e]], 0.95) for e in range(episodes) if seen[e]]
    return dict(track_mean=float(np.median(means)), track_q95=float(np.median(q95)),
                track_outside=float(outside[mask].mean()), track_episodes=int(seen.sum()))


def worst_case(ablate: str, acfg: adversary.AttackConfig, seed: int) -> dict:
    """The worst-case search on the formation of episode ``(seed, 0, 0)`` (its summary's numbers)."""
    report = adversary.attack_design("paper", Scenario.resolve("paper").params(), acfg,
                                     Config(ablate=ablate), seed=seed, cell=0,
                                     search_key=jax.random.key(seed))
    s = report.summary
    return dict(attack_outcome=s["outcome"], attack_breach=bool(s["breach_found"]),
                attack_margin=s["worst_margin"], attack_min_J=s["worst_min_J"],
                attack_breaching=s["breach_rollouts"], attack_rollouts=s["rollouts"])


def print_tables(rows: list, acfg: adversary.AttackConfig):
    others = [o for o in OUTCOMES if o not in ("success", "breach", "contact") and any(r[o] for r in rows)]
    print("| correction removed | n | success [95 % CI] | breach | contact | " + " | ".join(others)
          + " | min J q05 / q50 / q95 [m] | tracking error mean / q95 [m] | outside the funnel |")
    print("|---|---|---|---|---|" + "---|" * len(others) + "---|---|---|")
    for r in rows:
        cols = " | ".join(f"{r[o]:.3f}" for o in others)
        print(f"| {r['ablate']} | {r['n']} | {r['success']:.3f} [{r['ci_low']:.3f}, {r['ci_high']:.3f}] | "
              f"{r['breach']:.3f} | {r['contact']:.3f} | {cols}{' | ' if others else ''}"
              f"{r['min_J_q05']:.3f} / {r['min_J_q50']:.3f} / {r['min_J_q95']:.3f} | "
              f"{r['track_mean']:.3f} / {r['track_q95']:.3f} | {r['track_outside']:.3f} |")
    print()
    print(f"| correction removed | worst attack ({acfg.method}, {acfg.restarts} x {acfg.steps} rollouts) "
          "| breaching rollouts | worst fence margin [m] | worst min J [m] |")
    print("|---|---|---|---|---|")
    for r in rows:
        found = "breach" if r["attack_breach"] else f"no breach ({r['attack_outcome']})"
        print(f"| {r['ablate']} | {found} | {r['attack_breaching']:,} | {r['attack_margin']:+.3f} | "
              f"{r['attack_min_J']:+.3f} |")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000, help="episodes per variant")
    parser.add_argument("--chunk", type=int, default=500, help="episodes per compiled batch")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--track-episodes", type=int, default=16, help="recorded episodes per variant")
    parser.add_argument("--method", default="cem", choices=adversary.METHODS, help="worst-case search")
    parser.add_argument("--restarts", type=int, default=64, help="worst-case restarts / population")
    parser.add_argument("--steps", type=int, default=200, help="worst-case steps / generations")
    parser.add_argument("--segments", type=int, default=16, help="worst-case heading segments")
    parser.add_argument("--window", type=int, default=200, help="worst-case window [periods]")
    parser.add_argument("--json", help="also write the rows here")
    args = parser.parse_args(argv)
    acfg = adversary.AttackConfig(method=args.method, restarts=args.restarts, steps=args.steps,
                                  segments=args.segments, window=args.window)

    rows = []
    for ablate in ("", *ABLATIONS):
        t0 = time.perf_counter()
        r = row(ablate, run(ablate, args.episodes, min(args.chunk, args.episodes), args.seed))
        r.update(tracking(ablate, args.track_episodes, args.seed))
        r.update(worst_case(ablate, acfg, args.seed))
        rows.append(r)
        print(f"{r['ablate']}: success {r['success']:.3f}, tracking {r['track_mean']:.3f} m, worst case "
              f"{r['attack_outcome']} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    print_tables(rows, acfg)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(episodes=args.episodes, seed=args.seed, track_episodes=args.track_episodes,
                           attack=dict(method=acfg.method, restarts=acfg.restarts, steps=acfg.steps,
                                       segments=acfg.segments, window=acfg.window), rows=rows), f, indent=2)
            f.write("\n")


if __name__ == "__main__":
    main()
