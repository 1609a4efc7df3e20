"""A second look at a saved attack: resample its last periods in plain NumPy.

    jaxherd attack --method random --restarts 64 --steps 200 --segments 16 --window 200 --out DIR
    python analysis/audit_attack.py DIR/attack.json [--periods 4] [--samples 10001]

Replays the attack (``jaxherd.adversary.load_attack``: the judged step), then,
independently of ``jaxherd.events``, samples each of the last ``--periods``
periods at ``--samples`` points on the straight lines between its recorded
positions and prints, per period, the attacker-defender distance at both
samples, its minimum, where the contact disc is first entered and where the
fence is first left. Use it before believing a breach (or a contact).
"""

import argparse

import numpy as np

from jaxherd import adversary, design, geometry


def audit(path, periods: int = 4, samples: int = 10001) -> list[str]:
    """Lines describing the replayed outcome and the last ``periods`` periods of the attack at ``path``."""
    res, config = adversary.load_attack(path)
    f, p = res.frames, res.params
    alive = np.asarray(f.alive)
    x_A, x_D, c_F = np.asarray(f.x_A), np.asarray(f.x_D), np.asarray(f.c_F)
    n = x_D.shape[1]
    eps_B = float(design.design(p.alpha_hat, p.K_p, p.eps_P, p.V_A, p.V_D, n).eps_B)
    n_out = np.asarray(geometry.edge_frames(n)[1])
    ring = eps_B * np.stack([np.cos(np.arange(n) * 2 * np.pi / n), np.sin(np.arange(n) * 2 * np.pi / n)], -1)
    radius = float(p.agent_radius)
    lines = [f"replayed: {res.summary['outcome_name']}, worst margin {res.summary['worst_margin']:+.4f} m"]
    last = int(np.nonzero(alive)[0][-1])  # the period in which the attack ended (or the window's last)
    s = np.linspace(0.0, 1.0, samples)[:, None]
    for k in range(max(0, last - periods + 1), min(last + 1, len(x_A) - 1)):
        a = x_A[k] + s * (x_A[k + 1] - x_A[k])
        gap = np.min([np.linalg.norm(a - (x_D[k, i] + s * (x_D[k + 1, i] - x_D[k, i])), axis=1)
                      for i in range(n)], axis=0)
        centre = c_F[k] + s * (c_F[k + 1] - c_F[k])
        inside = np.min(-np.sum((a[:, None, :] - centre[:, None, :] - ring[None]) * n_out[None], -1), axis=1)
        contact = f"{s[np.argmax(gap < radius), 0]:.4f}" if (gap < radius).any() else "never"
        exit_ = f"{s[np.argmax(inside < 0), 0]:.4f}" if (inside < 0).any() else "never"
        lines.append(f"period {k}: attacker-defender {gap[0]:.4f} -> {gap[-1]:.4f} m at the samples, "
                     f"min {gap.min():.4f} m at s = {s[np.argmin(gap), 0]:.3f}; contact from s = {contact}, "
                     f"fence left at s = {exit_}")
    return lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("attack", help="an attack.json written by jaxherd attack --out")
    parser.add_argument("--periods", type=int, default=4)
    parser.add_argument("--samples", type=int, default=10001)
    args = parser.parse_args(argv)
    print("\n".join(audit(args.attack, args.periods, args.samples)))


if __name__ == "__main__":
    main()
