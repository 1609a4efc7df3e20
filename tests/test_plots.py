"""Heatmaps (aggregation, theory lines, image, CLI) and the one-episode figures.

The heatmaps are drawn from small synthetic cells tables; the episode figures
from one recorded paper episode, simulated once per module with the same
static config as ``jaxherd run`` (so the compiled function is shared).
"""

import json
import subprocess
import sys

import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.collections import QuadMesh
from matplotlib.patches import Rectangle
from PIL import Image

from jaxherd import cli, figures, geometry, plots, stats
from jaxherd.batch import simulate
from jaxherd.types import Config
from jaxherd.validate import ConfigError


def hand_table() -> pd.DataFrame:
    """Eight cells: alpha_hat x K_p x beacon_speed, with the sweep's column spellings."""
    rows = []
    # (alpha_hat, K_p, beacon_speed, n, successes, breaches, timeouts, median escort, median capture)
    for a, k, b, n, s, br, to, esc, cap in [
        (0.5, 1.0, 1.0, 100, 90, 10, 0, 60.0, 6.0),
        (0.5, 1.0, 2.0, 300, 150, 90, 60, 80.0, 7.0),
        (0.6, 1.0, 1.0, 50, 50, 0, 0, 50.0, 5.0),
        (0.6, 1.0, 2.0, 50, 0, 20, 30, np.nan, 5.0),
        (0.5, 2.0, 1.0, 1000, 990, 10, 0, 70.0, 6.0),
        (0.5, 2.0, 2.0, 1000, 980, 20, 0, 40.0, 6.0),
        (0.6, 2.0, 1.0, 1000, 1000, 0, 0, 65.0, 6.0),
        (0.6, 2.0, 2.0, 20, 19, 1, 0, 35.0, 6.0),
    ]:
        rows.append(dict(alpha_hat=a, K_p=k, beacon_speed=b, eps_P=0.5, strategy="paper", n=n, successes=s,
                         success_rate=s / n, rate_success=s / n, rate_breach=br / n, rate_timeout=to / n,
                         median_escort_time=esc, median_capture_time=cap, alpha_V=0.4,
                         theory_guarantee=b <= 1.0))
    return pd.DataFrame(rows)


@pytest.fixture(autouse=True)
def close_figures():
    yield
    plt.close("all")


def test_aggregate_cells_pools_counts_not_rates():
    agg = stats.aggregate_cells(hand_table(), ["alpha_hat", "K_p"]).set_index(["alpha_hat", "K_p"])
    # Hand-computed: (0.5, 1.0) pools 90/100 and 150/300 into 240/400 = 0.6 (a mean of rates gives 0.7);
    # breaches (10 + 90) / 400, timeouts 60 / 400; Wilson 95 % of 240/400 is [0.551259, 0.646838].
    row = agg.loc[(0.5, 1.0)]
    assert (row["cells"], row["n"], row["successes"]) == (2, 400, 240)
    assert row["success_rate"] == pytest.approx(0.6)
    assert row["breach_rate"] == pytest.approx(0.25)
    assert row["timeout_rate"] == pytest.approx(0.15)
    assert (row["ci_low"], row["ci_high"]) == pytest.approx((0.551259, 0.646838), abs=1e-6)
    # Medians without the episodes: escort weighted by successes (90*60 + 150*80)/240, capture by n.
    assert row["escort_time"] == pytest.approx(72.5)
    assert row["capture_time"] == pytest.approx(6.75)
    assert not row["theory_guarantee"]
    # (0.6, 1.0): 50/50 and 0/50 -> 50/100; Wilson [0.403832, 0.596168]; the NaN median has no weight.
    row = agg.loc[(0.6, 1.0)]
    assert (row["n"], row["successes"]) == (100, 50)
    assert (row["breach_rate"], row["timeout_rate"]) == pytest.approx((0.2, 0.3))
    assert (row["ci_low"], row["ci_high"]) == pytest.approx((0.403832, 0.596168), abs=1e-6)
    assert row["escort_time"] == pytest.approx(50.0)
    assert agg.loc[(0.6, 2.0), "successes"] == 1019 and agg.loc[(0.6, 2.0), "n"] == 1020
    assert agg.attrs["pooled_medians"] == "weighted mean of cell medians"


def test_aggregate_cells_exact_medians_from_episodes_and_identity_without_pooling():
    cells = hand_table()
    episodes = pd.DataFrame({
        "alpha_hat": [0.5, 0.5, 0.5, 0.5, 0.6, 0.6],
        "K_p": [1.0] * 6,
        "outcome": ["success", "success", "success", "breach", "success", "timeout"],
        "escort_time": [10.0, 30.0, 20.0, 99.0, 5.0, 200.0],
        "capture_time": [6.0, 7.0, np.inf, 8.0, 6.0, np.inf],
    })
    agg = stats.aggregate_cells(cells[cells["K_p"] == 1.0], ["alpha_hat", "K_p"], episodes)
    assert agg.attrs["pooled_medians"] == "exact"
    assert agg["escort_time"].tolist() == [20.0, 5.0]  # successes only
    assert agg["capture_time"].tolist() == [7.0, 6.0]  # captured (finite) only
    assert list(stats.canonical_columns(cells).columns).count("success_rate") == 1
    same = stats.aggregate_cells(cells, ["alpha_hat", "K_p", "beacon_speed"])
    assert (same["cells"] == 1).all()
    np.testing.assert_allclose(same["success_rate"], cells["success_rate"])
    np.testing.assert_allclose(same["escort_time"], cells["median_escort_time"])


def test_heatmap_writes_image_of_expected_size(tmp_path):
    out = tmp_path / "map.png"
    fig = plots.heatmap(hand_table(), "alpha_hat", "K_p", out=out)
    w, h = fig.get_size_inches()
    assert w >= plots.COLUMN_WIDTH
    img = mpimg.imread(out)
    assert img.shape[:2] == (round(h * 200), round(w * 200))
    with Image.open(out) as im:
        assert im.size == (round(w * 200), round(h * 200))
    assert "pooled over beacon_speed (n-weighted)" in fig.texts[0].get_text()


def test_annotations_ci_marks_and_contours():
    fig = plots.heatmap(hand_table(), "alpha_hat", "K_p")
    ax = fig.axes[0]
    texts = {t.get_text() for t in ax.texts}
    assert {"0.60\n400", "0.50\n100", "0.98\n2000", "1.00\n1020"} <= texts
    hatched = [p for p in ax.patches if isinstance(p, Rectangle) and p.get_hatch()]
    # Wilson half-widths: 50/100 0.096 (marked); 240/400 0.048, 1970/2000 and 1019/1020 less (not).
    assert [(p.get_x(), p.get_y()) for p in hatched] == [pytest.approx((0.55, 0.5))]
    assert len(ax.collections) > 1  # mesh and contour set


def test_alpha_line_at_alpha_V():
    df = hand_table()
    fig = plots.heatmap(df, "alpha_hat", "K_p")
    ax = fig.axes[0]
    (line,) = [ln for ln in ax.lines if ln.get_label() == plots.ALPHA_LABEL]
    np.testing.assert_allclose(line.get_xdata(), 1.2 / 3.0)  # V_A / V_D by hand
    assert tuple(line.get_ydata()) == pytest.approx(ax.get_ylim())
    assert ax.get_xlim()[0] < 0.4  # widened to show the line
    df["V_A"] = 1.5
    ax = plots.heatmap(df, "alpha_hat", "K_p").axes[0]
    (line,) = [ln for ln in ax.lines if ln.get_label() == plots.ALPHA_LABEL]
    np.testing.assert_allclose(line.get_xdata(), 0.5)


def test_beacon_fraction_line_at_one_and_legend():
    fig = plots.heatmap(hand_table(), "alpha_hat", "beacon_speed")
    ax = fig.axes[0]
    (line,) = [ln for ln in ax.lines if ln.get_label() == plots.BOUND_LABEL]
    np.testing.assert_allclose(line.get_ydata(), 1.0)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert plots.ALPHA_LABEL in labels and plots.BOUND_LABEL in labels
    assert "pooled over K_p" in fig.texts[0].get_text()


def test_absolute_beacon_bound_is_a_curve_over_alpha_hat():
    rows = [dict(alpha_hat=a, beacon_speed_abs=b, n=100, successes=50)
            for a in (0.45, 0.55, 0.65, 0.8) for b in (0.1, 0.3, 0.5)]
    ax = plots.heatmap(pd.DataFrame(rows), "beacon_speed_abs", "alpha_hat").axes[0]
    (bound,) = [ln for ln in ax.lines if ln.get_label() == plots.BOUND_LABEL]
    x, y = np.asarray(bound.get_xdata()), np.asarray(bound.get_ydata())
    ok = np.isfinite(x)
    # Theorem 3 by hand with V_A = 1.2, V_D = 3: V_B = min((3 a - 1.2) / (1 + a), 1.2).
    np.testing.assert_allclose(x[ok], np.minimum((3 * y[ok] - 1.2) / (1 + y[ok]), 1.2), rtol=1e-6)
    assert np.interp(0.65, y[ok], x[ok]) == pytest.approx(0.45 / 0.99 * 1.0, rel=1e-3)  # 0.4545 m/s
    assert np.all(y[~ok] <= 0.4 + 1e-9)  # no bound where alpha_hat <= alpha_V
    (alpha,) = [ln for ln in ax.lines if ln.get_label() == plots.ALPHA_LABEL]
    np.testing.assert_allclose(alpha.get_ydata(), 0.4)


def test_facets_share_one_colour_scale():
    vertex = hand_table().assign(strategy="vertex", median_escort_time=lambda d: d.median_escort_time * 3)
    df = pd.concat([hand_table(), vertex])
    fig = plots.heatmap(df, "alpha_hat", "K_p", metric="median_escort_time", facet="strategy")
    meshes = [c for ax in fig.axes[:2] for c in ax.collections if isinstance(c, QuadMesh)]
    assert len(meshes) == 2
    # Pooled over beacon_speed: the smallest median is paper's (0.6, 1.0) 50 s, the largest vertex's
    # (0.5, 1.0) 3 x 72.5 s; both panels use that one range.
    assert meshes[0].get_clim() == meshes[1].get_clim() == pytest.approx((50.0, 3 * 72.5))
    assert [ax.get_title() for ax in fig.axes[:2]] == ["strategy = paper", "strategy = vertex"]


def test_categorical_axis_and_outcome_table():
    rows = [dict(alpha_hat=a, strategy=s, n=100, successes=60 + 10 * i)
            for a in (0.45, 0.65) for i, s in enumerate(["paper", "vertex", "otp"])]
    ax = plots.heatmap(pd.DataFrame(rows), "alpha_hat", "strategy").axes[0]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["paper", "vertex", "otp"]  # spec order
    table = stats.outcome_table(hand_table(), ["beacon_speed"]).splitlines()
    # beacon_speed 1.0 pools 90+990+50+1000 of 2150; breaches 10+10 of 2150.
    assert table[0] == "| beacon_speed | n | success [95 % CI] | breach | timeout |"
    assert table[2].startswith(f"| 1 | 2150 | {2130 / 2150:.3f} [")
    assert table[2].endswith(f"| {20 / 2150:.3f} | 0.000 |")


def test_the_statistics_import_no_matplotlib():
    # The sweep and its statistics run where matplotlib is not installed (a cluster worker).
    code = ("import sys, jaxherd.stats, jaxherd.sweep; "
            "print(sorted(m for m in sys.modules if 'matplotlib' in m))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "[]"


def test_bad_fields_and_metrics():
    # The library names heatmap's arguments (jaxherd heatmap says --y, --metric: tests/test_cli.py).
    with pytest.raises(ConfigError, match="^y: no field 'nope'") as err:
        plots.heatmap(hand_table(), "alpha_hat", "nope")
    assert err.value.arguments == ("y",)
    with pytest.raises(ConfigError, match="^metric: must be one of") as err:
        plots.heatmap(hand_table(), "alpha_hat", "K_p", metric="fun_rate")
    assert err.value.arguments == ("metric",)
    with pytest.raises(ConfigError, match="^x, y and facet must be different fields$"):
        plots.heatmap(hand_table(), "alpha_hat", "alpha_hat")


@pytest.fixture
def sweep_dir(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    hand_table().to_parquet(d / "cells.parquet")
    (d / "manifest.json").write_text(json.dumps({"axes": ["alpha_hat", "K_p", "beacon_speed"]}))
    return d


def test_load_cells_takes_the_axes_from_the_manifest(sweep_dir):
    # Not from the columns: eps_P and strategy are one value each (an axis of one value stays an axis).
    (sweep_dir / "manifest.json").write_text(json.dumps({"axes": ["K_p", "eps_P", "alpha_hat"]}))
    assert stats.load_cells(sweep_dir)[1] == ["K_p", "eps_P", "alpha_hat"]
    (sweep_dir / "manifest.json").write_text(json.dumps({"spec_name": "written before the axes"}))
    assert stats.load_cells(sweep_dir)[1] == ["alpha_hat", "K_p", "beacon_speed"]  # the columns that vary


def test_heatmap_cli(sweep_dir, tmp_path, capsys):
    out = tmp_path / "map.svg"
    assert cli.main(["heatmap", str(sweep_dir), "--x", "K_p", "--y", "alpha_hat", "--out", str(out)]) == 0
    assert out.read_text().lstrip().startswith("<?xml")
    assert cli.main(["heatmap", str(sweep_dir), "--x", "alpha_hat", "--y", "K_p",
                     "--metric", "rate_breach", "--facet", "beacon_speed"]) == 0
    assert (sweep_dir / "heatmap_breach_rate_alpha_hat_K_p.png").is_file()
    capsys.readouterr()
    for argv in (["--x", "alpha_hat", "--y", "bogus"], ["--x", "alpha_hat", "--y", "K_p", "--metric", "x"],
                 ["--x", "alpha_hat", "--y", "K_p", "--out", str(tmp_path / "a.jpg")]):
        assert cli.main(["heatmap", str(sweep_dir), *argv]) == 2
        err = capsys.readouterr().err
        assert err.startswith("jaxherd: error: ") and len(err.strip().splitlines()) == 1
    assert cli.main(["heatmap", str(tmp_path / "missing"), "--x", "a", "--y", "b"]) == 2
    assert "no cells.parquet" in capsys.readouterr().err


@pytest.fixture(scope="module")
def episode():
    config = Config()
    return config, simulate("paper", 0, config=config, record=True)


def test_reachable_set_is_the_intersection_of_the_apollonius_discs(episode):
    config, res = episode
    tr = figures.episode_track(res.frames, res.obstacles, res.params, config)
    k = figures.snapshot_instants(tr)[1]
    g = np.linspace(-4, 4, 81)
    X, Y = np.meshgrid(tr.c_F[k, 0] + g, tr.c_F[k, 1] + g)
    inside = figures.reachable_set(tr.x_A[k], tr.x_D[k], tr.alpha_V, X, Y)
    centre, radius = (np.asarray(a) for a in geometry.apollonius(tr.x_A[k], tr.x_D[k], tr.alpha_V))
    p = np.stack([X, Y], -1)[..., None, :]
    discs = np.all(np.linalg.norm(p - centre, axis=-1) <= radius * (1 + 1e-4), axis=-1)
    assert inside.any() and np.mean(inside != discs) < 1e-3  # only float rounding at the rims
    # With every J > 0 the reachable set lies inside the fence (the paper's R_A within E_N).
    assert tr.risk_margin[k].min() > 0
    _, n_out = (np.asarray(a) for a in geometry.edge_frames(tr.N))
    B = tr.fence(k)
    pts = np.stack([X[inside], Y[inside]], -1)
    assert np.all(np.min(-np.einsum("pnd,nd->pn", pts[:, None] - B, n_out), axis=1) > 0)


def test_snapshot_instants_span_the_escort(episode):
    config, res = episode
    tr = figures.episode_track(res.frames, res.obstacles, res.params, config)
    ks = figures.snapshot_instants(tr)
    esc = tr.escort
    assert len(ks) == 4 and ks[0] == esc[0] and ks[-1] == esc[-1] and np.all(np.diff(ks) > 0)
    assert np.all(tr.stage[ks] == 1)


def test_the_trajectory_dots_the_measured_positions_under_noise(episode, tmp_path, monkeypatch):
    """``jaxherd run --plot`` under noise: one dotted line per agent and panel beside the true
    paths, and a legend entry; none without noise (the episode's frames, measured positions
    put beside them by hand: no noisy episode is compiled)."""
    config, res = episode
    drawn = []
    monkeypatch.setattr(figures.plt, "close", drawn.append)  # keep the figure; close_figures closes it
    offset = np.float32(0.05)
    noisy = res.frames._replace(x_A_measured=res.frames.x_A + offset, x_D_measured=res.frames.x_D - offset)
    for frames in (res.frames, noisy):
        figures.plot_trajectory(frames, res.obstacles, res.params, config, tmp_path / "ep.png")

    def dots(ax):  # dotted lines (the escort panel also dots its formation snapshots, after the paths)
        return [ln for ln in ax.lines if ln.get_marker() == "." and ln.get_linestyle() == "None"]

    measured = np.concatenate([np.asarray(noisy.x_A_measured)[:, None], np.asarray(noisy.x_D_measured)], 1)
    clean, dotted = drawn
    for ax, ax_noisy in zip(clean.axes, dotted.axes, strict=True):  # the capture and the escort panel
        assert len(dots(ax_noisy)) - len(dots(ax)) == config.N + 1
        added = np.stack([ln.get_xydata() for ln in dots(ax_noisy)[:config.N + 1]], axis=1)  # [k, N + 1, 2]
        start = int(np.argmin(np.linalg.norm(measured[:, 0] - added[0, 0], axis=-1)))
        assert len(added) > 1
        np.testing.assert_allclose(added, measured[start:start + len(added)], atol=1e-6)
    for fig, want in ((clean, False), (dotted, True)):
        assert ("measured positions" in [t.get_text() for t in fig.legends[0].get_texts()]) == want


@pytest.mark.slow
def test_paper_figures_writes_six_files(episode, tmp_path):
    config, res = episode
    paths = figures.paper_figures(res, config, tmp_path / "figs", gif_frames=8)
    assert [p.name for p in paths] == list(figures.FIGURE_FILES)
    for p in paths[:5]:
        with Image.open(p) as im:
            assert im.format == "PNG" and im.size[0] >= plots.COLUMN_WIDTH * 200 * 0.99
        assert p.stat().st_size < 300_000
    with Image.open(paths[5]) as im:
        assert im.format == "GIF" and im.n_frames == 8


@pytest.mark.slow
def test_figure_cli_writes_six_files(tmp_path, capsys):
    out = tmp_path / "figs"
    assert cli.main(["figure", "--scenario", "paper", "--seed", "0", "--out", str(out), "--frames", "4"]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(figures.FIGURE_FILES)
    assert "outcome success" in capsys.readouterr().out
    assert cli.main(["figure", "--frames", "1", "--out", str(out)]) == 2


def adaptive_table() -> pd.DataFrame:
    """A 3 x 2 adaptive grid over alpha_hat x K_p and the two cells one level of refinement adds."""
    rows = []
    for a, k, level, n, s, decision in [
        (0.5, 1.0, 0, 64, 0, "below"), (0.5, 2.0, 0, 64, 0, "below"),
        (0.6, 1.0, 0, 64, 0, "below"), (0.6, 2.0, 0, 512, 480, "undecided"),
        (0.7, 1.0, 0, 128, 128, "above"), (0.7, 2.0, 0, 128, 128, "above"),
        (0.65, 1.0, 1, 192, 190, "above"), (0.65, 2.0, 1, 128, 127, "above"),
    ]:
        rows.append(dict(alpha_hat=a, K_p=k, level=level, n=n, successes=s, success_rate=s / n,
                         decision=decision, valid_low=0.0, valid_high=1.0))
    return pd.DataFrame(rows)


def test_adaptive_heatmap_draws_each_cell_at_its_resolution_and_the_decision_contour():
    df = adaptive_table()
    ax = plots.heatmap(df, "alpha_hat", "K_p").axes[0]
    (mesh,) = [c for c in ax.collections if isinstance(c, QuadMesh)]
    Z = mesh.get_array().reshape(3, 5)  # K_p 1, 1.5, 2 x alpha_hat 0.5 ... 0.7 in half steps
    # Each raster square shows its nearest cell: the refined 0.65 columns their own rates; K_p 1.5
    # is equally near both K_p rows and takes the first nearest (K_p = 1.0).
    np.testing.assert_allclose(Z[0], [0, 0, 0, 190 / 192, 1])
    np.testing.assert_allclose(Z[2], [0, 0, 480 / 512, 127 / 128, 1])
    np.testing.assert_allclose(Z[1], Z[0])
    np.testing.assert_allclose(mesh.get_coordinates()[0, :, 0], [0.475, 0.525, 0.575, 0.625, 0.675, 0.725])
    offsets = {c.get_label(): c.get_offsets().tolist() for c in ax.collections if c.get_label() in
               ("undecided", "refined cell")}
    assert offsets == {"undecided": [[0.6, 2.0]], "refined cell": [[0.65, 1.0], [0.65, 2.0]]}
    assert len(ax.collections) >= 4  # mesh, contour, the two marker sets
    assert {t.get_text() for t in ax.texts} == {"0.00\n64", "0.94\n512", "1.00\n128"}
    df["beacon_speed"] = [1.0, 2.0] * 4
    with pytest.raises(ConfigError, match="adaptive sweep's cells are decided one by one"):
        plots.heatmap(df, "alpha_hat", "K_p")
