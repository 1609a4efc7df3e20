"""The same dice: the controllers of one point meet the same episodes (common random numbers),
and ``[sweep] compare`` pairs them: key indices, the paired interval by hand, the paired
columns against the episodes, refusals, resume of a directory keyed the old way, replay and
the difference heatmap.
"""

import json
import math

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from jaxherd import cli, plots, sweep
from jaxherd.spec import SpecError, parse_spec
from jaxherd.stats import Z95, paired_difference, paired_table, wilson_interval

BASE = {"sweep": {"name": "dice", "episodes_per_cell": 4, "seed": 3, "horizon": 200, "scenario": "random"},
        "fixed": {"eps_P": 0.5}}


def spec(axes, **sweep_keys):
    return parse_spec({**BASE, "sweep": {**BASE["sweep"], **sweep_keys}, "axes": axes})


def test_key_index_is_the_position_over_the_non_controller_axes():
    # controller in the middle: cells (a, controller, K_p), key = position over (a, K_p).
    s = spec({"alpha_hat": [0.5, 0.65], "controller": ["corrected", "printed"], "K_p": [1.0, 2.0, 3.0]})
    plan = sweep.plan_sweep(s, chunk_size=8)
    want = [3 * a + k for a in range(2) for _ in range(2) for k in range(3)]
    assert list(plan.cells["key_cell"]) == want
    assert list(plan.cells["cell"]) == list(range(12))
    # ablate is a controller axis too; alpha_hat (a design parameter) stays a key axis.
    s = spec({"ablate": ["", "fence_ff", "gv_axis"], "alpha_hat": [0.5, 0.65]})
    assert list(sweep.plan_sweep(s, chunk_size=8).key_cells) == [0, 1] * 3
    # No controller axis: the key index is the cell index, as before.
    s = spec({"alpha_hat": [0.5, 0.65], "N": [3, 4]})
    assert list(sweep.plan_sweep(s, chunk_size=8).key_cells) == [0, 1, 2, 3]


def test_the_paired_interval_by_hand():
    # a = 1 (both succeeded), b = 1, c = 7, d = 12, n = 21: the Bentur et al. (2009) table.
    n, z = 21, Z95

    def wilson(k):  # closed form: (2k + z^2 +- z sqrt(z^2 + 4k(n-k)/n)) / 2(n + z^2)
        root = z * math.sqrt(z * z + 4 * k * (n - k) / n)
        return (2 * k + z * z - root) / (2 * (n + z * z)), (2 * k + z * z + root) / (2 * (n + z * z))

    p1, p2 = 2 / 21, 8 / 21
    (l1, u1), (l2, u2) = wilson(2), wilson(8)
    assert np.allclose(wilson_interval(np.array([2, 8]), n), [[l1, l2], [u1, u2]], rtol=0, atol=1e-12)
    # ad - bc = 12 - 7 = 5 <= n/2 = 10.5: phi = 0, and the interval is the plain square-and-add.
    low = p1 - p2 - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2)
    high = p1 - p2 + math.sqrt((p2 - l2) ** 2 + (u1 - p1) ** 2)
    d, lo, hi = paired_difference(1, 1, 7, 12)
    assert d == pytest.approx(-6 / 21)
    assert lo == pytest.approx(low, abs=1e-12) and hi == pytest.approx(high, abs=1e-12)
    assert (round(lo, 4), round(hi, 4)) == (-0.5069, -0.0256)
    # a = 30, b = 2, c = 5, d = 13: ad - bc = 380 > n/2 = 25: phi = (380 - 25) / sqrt(32 * 18 * 35 * 15).
    n = 50
    phi = 355 / math.sqrt(32 * 18 * 35 * 15)
    p1, p2 = 32 / 50, 35 / 50
    (l1, u1), (l2, u2) = wilson(32), wilson(35)
    low = p1 - p2 - math.sqrt((p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2)
    high = p1 - p2 + math.sqrt((p2 - l2) ** 2 - 2 * phi * (p2 - l2) * (u1 - p1) + (u1 - p1) ** 2)
    d, lo, hi = paired_difference(30, 2, 5, 13)
    assert d == pytest.approx(-0.06)
    assert lo == pytest.approx(low, abs=1e-12) and hi == pytest.approx(high, abs=1e-12)
    # The correlation narrows the interval against the unpaired square-and-add (phi = 0).
    assert hi - lo < (p2 - l2 + u1 - p1 + p1 - l1 + u2 - p2)
    # Swapping the two controllers negates the interval; an empty table has none.
    d2, lo2, hi2 = paired_difference(30, 5, 2, 13)
    assert (d2, lo2, hi2) == pytest.approx((-d, -hi, -lo), abs=1e-12)
    assert np.isnan(paired_difference(0, 0, 0, 0)).all()


@pytest.mark.parametrize("sweep_keys, axes, message", [
    ({"compare": "corrected"}, {"alpha_hat": [0.5, 0.65]},
     "[sweep] compare: the sweep has no controller axis"),
    ({"compare": "corected"}, {"controller": ["corrected", "printed"]},
     "[sweep] compare: unknown controller 'corected'; the sweep's controllers: corrected, printed"),
    ({"compare": 1}, {"controller": ["corrected", "printed"]}, "[sweep] compare: unknown controller 1"),
    ({"compare": "corrected", "adaptive": {"threshold": 0.9, "round": 2, "max_episodes": 4, "refine": 1}},
     {"controller": ["corrected", "printed"], "alpha_hat": [0.5, 0.65]},
     "[sweep] compare: not with adaptive"),
])
def test_bad_compare_is_one_line(sweep_keys, axes, message, tmp_path, capsys):
    with pytest.raises(SpecError) as err:
        spec(axes, **sweep_keys)
    assert str(err.value).startswith(f"<dict>: {message}") and "\n" not in str(err.value)
    path = tmp_path / "bad.toml"
    from jaxherd.spec import to_toml
    path.write_text(to_toml({**BASE, "sweep": {**BASE["sweep"], **sweep_keys}, "axes": axes}))
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert capsys.readouterr().err.count("\n") == 1 and not (tmp_path / "out").exists()


def test_a_directory_keyed_by_cell_index_is_refused_only_where_the_keys_moved(tmp_path):
    from jaxherd.sweep.directory import existing_chunks

    cases = (({"controller": ["corrected", "printed"]}, True), ({"alpha_hat": [0.5, 0.65]}, False))
    for axes, refused in cases:
        s = spec(axes)
        plan = sweep.plan_sweep(s, chunk_size=8)
        out = tmp_path / str(refused)
        (out / "episodes").mkdir(parents=True)
        old = dict(spec_hash=s.hash, chunk_size=plan.chunk_size, lanes=plan.lanes,
                   specialised=plan.specialised)
        (out / "manifest.json").write_text(json.dumps(old))  # written before the episode_keys field
        if refused:
            with pytest.raises(sweep.SweepDirError, match="keyed by cell index"):
                existing_chunks(out, plan, overwrite=False)
            assert existing_chunks(out, plan, overwrite=True) == set()
        else:
            assert existing_chunks(out, plan, overwrite=False) == set()
        (out / "manifest.json").write_text(json.dumps({**old, "episode_keys": "key_cell"}))
        assert existing_chunks(out, plan, overwrite=False) == set()


def hand_episodes():
    """Two controllers x two alpha_hat x three episodes, with hand-chosen successes."""
    rows = []
    success = {("corrected", 0.5): [1, 1, 0], ("printed", 0.5): [0, 1, 1],
               ("corrected", 0.8): [1, 1, 1], ("printed", 0.8): [0, 0, 1]}
    for (controller, a), outcomes in success.items():
        for e, s in enumerate(outcomes):
            rows.append(dict(controller=controller, alpha_hat=a, key_cell=int(a == 0.8), episode=e,
                             success=bool(s)))
    return pd.DataFrame(rows)


def test_paired_table_and_the_difference_heatmap(tmp_path):
    ep = hand_episodes()
    table = paired_table(ep, "controller", "corrected", ["controller", "alpha_hat"]).set_index(
        ["controller", "alpha_hat"])
    # printed at 0.5: pairs (0,1) (1,1) (1,0): n10 = 1, n01 = 1; at 0.8: (0,1) (0,1) (1,1): n01 = 2.
    assert table.loc[("printed", 0.5), ["n", "n10", "n01"]].tolist() == [3, 1, 1]
    assert table.loc[("printed", 0.8), ["n", "n10", "n01"]].tolist() == [3, 0, 2]
    assert table.loc[("printed", 0.8), "success_diff"] == pytest.approx(-2 / 3)
    assert table.loc[("corrected", 0.8), "success_diff"] == 0.0
    cells = ep.groupby(["controller", "alpha_hat"], as_index=False).agg(n=("success", "size"),
                                                                         successes=("success", "sum"))
    cells["success_rate"] = cells["successes"] / cells["n"]
    out = tmp_path / "diff.png"
    fig = plots.diff_heatmap(cells, "alpha_hat", "controller", "corrected", episodes=ep, out=out)
    labels = sorted(t.get_text() for t in fig.axes[0].texts)
    assert labels == sorted(["0.00\n3", "0.00\n3", "0.00\n3", "-0.67\n3"]) and out.stat().st_size > 0
    plt.close(fig)
    with pytest.raises(plots.ConfigError, match="unknown controller 'nope'; the sweep's controllers: corr"):
        plots.diff_heatmap(cells, "alpha_hat", "controller", "nope", episodes=ep)
    with pytest.raises(plots.ConfigError, match="draw the controller axis 'controller' as x, y or facet"):
        plots.diff_heatmap(cells.assign(K_p=[1.0, 2.0, 1.0, 2.0]), "alpha_hat", "K_p", "corrected",
                           episodes=ep)


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    """A sweep of two controllers x two alpha_hat in a random world, compared with corrected: one
    episode a chunk in one lane, so no chunk steps lanes padded with copies of its first episode."""
    out = tmp_path_factory.mktemp("dice") / "run"
    s = {**BASE, "sweep": {**BASE["sweep"], "compare": "corrected", "lanes": 1},
         "axes": {"controller": ["corrected", "printed"], "alpha_hat": [0.65, 0.8]}}
    sweep.run_sweep(s, out, chunk_size=1, progress=False)
    return out


@pytest.mark.slow
def test_controllers_meet_the_same_episodes_and_are_paired(compared, capsys):
    ep = pd.read_parquet(compared / "episodes").sort_values(["cell", "episode"], ignore_index=True)
    cells = pd.read_parquet(compared / "cells.parquet")
    assert list(cells["key_cell"]) == [0, 1, 0, 1] and list(cells["compare_cell"]) == [0, 1, 0, 1]
    corrected, printed = (ep[ep.controller == c].reset_index(drop=True) for c in ("corrected", "printed"))
    # The same world and attacker: the random world's mixed strategy drawn from the same key.
    assert corrected["strategy"].tolist() == printed["strategy"].tolist()
    assert corrected["strategy"].nunique() > 1
    assert (corrected["key_cell"] == printed["key_cell"]).all()
    for c in (2, 3):
        x = ep.loc[ep.cell == c, "success"].to_numpy()
        y = ep.loc[ep.cell == c - 2, "success"].to_numpy()
        row = cells.loc[c]
        assert (row["n10"], row["n01"]) == ((x & ~y).sum(), (~x & y).sum())
        assert row["success_diff"] == pytest.approx(row["success_rate"] - cells.loc[c - 2, "success_rate"])
        assert row["diff_ci_low"] <= row["success_diff"] <= row["diff_ci_high"]
    assert cells.loc[:1, ["diff_ci_low", "diff_ci_high"]].isna().all().all()
    # A printed row replays from its key index, in Python and as a command.
    row = ep[ep.controller == "printed"].iloc[-1]
    again = sweep.replay(row, lanes=1)
    assert again["outcome"] == row["outcome"] and again["steps"] == row["steps"]
    assert f"--cell {row['key_cell']} " in sweep.replay_command(row)
    # The CLI draws the difference.
    assert cli.main(["heatmap", str(compared), "--x", "alpha_hat", "--y", "controller",
                     "--diff-from", "corrected"]) == 0
    assert (compared / "heatmap_diff_corrected_alpha_hat_controller.png").is_file()
    argv = ["heatmap", str(compared), "--x", "alpha_hat", "--y", "controller", "--diff-from", "x"]
    assert cli.main(argv) == 2
    assert "unknown controller 'x'" in capsys.readouterr().err


def test_the_worst_case_search_of_each_controller_starts_from_the_same_episode(tmp_path, monkeypatch):
    from types import SimpleNamespace

    from jaxherd import adversary
    from jaxherd.sweep.tables import adversary_columns

    s = spec({"controller": ["corrected", "printed"], "alpha_hat": [0.5, 0.65]})
    plan = sweep.plan_sweep(s, chunk_size=8)
    seen = []

    def fake(scenario, params, attack_config, config, seed, cell):
        seen.append((config.controller, cell))
        return SimpleNamespace(summary=dict(worst_min_J=1.0, worst_margin=0.5, breach_found=False,
                                            outcome="running"))

    monkeypatch.setattr(adversary, "attack_design", fake)
    table = adversary_columns(plan, plan.cells, tmp_path / "adversary")
    assert seen == [("corrected", 0), ("corrected", 1), ("printed", 0), ("printed", 1)]
    written = sorted(p.name for p in (tmp_path / "adversary").iterdir())
    assert written == [f"cell-{c:06d}.json" for c in range(4)]  # results stay per cell
    assert (table["worst_case_held"] == 1.0).all()
