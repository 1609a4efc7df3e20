"""Sweeps end to end: tables, bitwise reproducibility across chunk sizes and
devices, SIGKILL and resume, directory refusals, the lock of a running sweep,
lane counts, dry run, replay, statistics.

One small spec (12 cells in 2 static groups, 36 episodes of up to 75 s) is run
once per module at chunk size 8; the other tests reuse its compiled functions.
Its horizon is long enough for the escorts to reach the safe area, so the tables
compared bit for bit hold successes, breaches, contacts and timeouts.
"""

import fcntl
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from pandas.testing import assert_frame_equal

from jaxherd import cli, faults, sweep
from jaxherd.batch import run_batch, simulate
from jaxherd.design import design_report
from jaxherd.spec import load_spec, parse_spec, to_toml
from jaxherd.types import OUTCOMES, STRATEGIES, Config

SPEC = """\
[sweep]
name = "tiny"
episodes_per_cell = 3
seed = 7
horizon = 1500
[axes]
alpha_hat = [0.4, 0.65, 0.8]
N = [3, 4]
beacon_speed = [1.0, 4.0]
[fixed]
eps_P = 0.5
"""
CHUNK = 8
HORIZON = 1500
# Every outcome the spec produces (alpha_hat = 0.4 = alpha_V: V_B = 0, the fence never moves and
# the episodes time out; 4 x the beacon bound: contacts and breaches; otherwise success).
OUTCOMES_SEEN = {"success", "breach", "contact", "timeout"}
REQUIRED = ["cell", "episode", "seed", "alpha_hat", "N", "beacon_speed", "eps_P", "eps_D", "eps_B", "V_B",
            "outcome", "success", "steps", "capture_time", "escort_time", "min_J", "min_J_hat", "breaches",
            "pc_events", "min_clearance", "strategy"]
ROOT = Path(__file__).resolve().parents[1]


def sweep_argv(spec, out, chunk=CHUNK, *extra):
    return ["sweep", str(spec), "--out", str(out), "--chunk-size", str(chunk), "--quiet", *extra]


def cli_subprocess(argv, devices=1, env=None, **kwargs):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}", **(env or {}))
    return subprocess.Popen([sys.executable, "-m", "jaxherd.cli", *argv], env=env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


def wait_for_lock(out, proc, timeout=120.0):
    """What ``out``'s lock file names once the sweep ``proc`` holds it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            return json.loads((out / sweep.LOCK_NAME).read_text())
        except (FileNotFoundError, json.JSONDecodeError):  # not there yet, or not written yet
            time.sleep(0.05)
    raise AssertionError(f"no lock in {out} while the sweep ran: {proc.communicate()[1]}")


def tables(out):
    """(episodes sorted by cell and episode, cells) of a sweep directory."""
    episodes = pd.read_parquet(out / "episodes").sort_values(["cell", "episode"], ignore_index=True)
    return episodes, pd.read_parquet(out / "cells.parquet")


def assert_same_tables(a, b):
    for x, y in zip(tables(a), tables(b), strict=True):
        assert_frame_equal(x, y, check_exact=True)
    assert set(tables(b)[0]["outcome"]) == OUTCOMES_SEEN


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("spec") / "tiny.toml"
    path.write_text(SPEC)
    return path


@pytest.fixture(scope="module")
def base(spec_path, tmp_path_factory):
    """The reference run: chunk size 8, one device, in process; one compile per static group (the
    module's first sweep: conftest.HEAVY_FIRST runs it before test_ray's and test_adaptive's)."""
    out = tmp_path_factory.mktemp("base") / "run"
    before = run_batch._cache_size()
    report = sweep.run_sweep(spec_path, out, chunk_size=CHUNK)
    assert report.chunks_run == report.chunks_total == 6 and report.compiles == 2
    assert run_batch._cache_size() - before == 2
    return out


@pytest.mark.slow
def test_episodes_table(base):
    episodes, _ = tables(base)
    spec = load_spec(base / "spec.toml")
    cells = spec.values
    assert set(REQUIRED) <= set(episodes.columns)
    assert len(episodes) == 36
    assert list(episodes["cell"]) == [c for c in range(12) for _ in range(3)]
    assert list(episodes["episode"]) == [0, 1, 2] * 12
    assert (episodes["seed"] == 7).all() and (episodes["strategy"] == "paper").all()
    assert (episodes["horizon"] == HORIZON).all() and (episodes["controller"] == "corrected").all()
    for name in ("alpha_hat", "N", "beacon_speed", "eps_P"):
        assert list(episodes[name]) == [cells[c][name] for c in episodes["cell"]]
    assert set(episodes["outcome"]) == OUTCOMES_SEEN
    assert (episodes["success"] == (episodes["outcome"] == "success")).all()
    assert (episodes["steps"] <= HORIZON).all() and (episodes["steps"] > 0).all()
    timeout = episodes["outcome"] == "timeout"
    assert (episodes.loc[timeout, "steps"] == HORIZON).all()
    assert (episodes.loc[~timeout, "steps"] < HORIZON).all()
    assert (episodes.loc[episodes["success"], "escort_time"] > 20.0).all()
    row = episodes[episodes["cell"] == 7].iloc[0]  # alpha_hat 0.65, N 4
    expect = design_report(4, alpha_hat=0.65, K_p=2.0, eps_P=0.5)
    for name in ("eps_D", "eps_B", "V_B"):
        assert row[name] == pytest.approx(expect[name], rel=1e-5)
    # The design depends on alpha_hat and N, not on the beacon speed.
    assert (episodes.groupby(["alpha_hat", "N"])[["eps_D", "eps_B", "V_B"]].nunique() == 1).all().all()
    assert episodes["eps_B"].nunique() == 6


def test_cells_table(base):
    episodes, cells = tables(base)
    assert list(cells["cell"]) == list(range(12))
    assert (cells["n"] == 3).all()
    assert list(cells["successes"]) == list(episodes.groupby("cell")["success"].sum())
    assert np.array_equal(cells["success_rate"], cells["successes"] / 3)
    # Wilson 95 % for k of n = 3, z = 1.959964, z^2/n = 1.280486: centre (k/n + z^2/(2n)) / (1 + z^2/n),
    # half-width z sqrt(p (1 - p)/n + z^2/(4 n^2)) / (1 + z^2/n), clipped into [0, 1]:
    # k = 0: centre 0.280749, half 0.280749; k = 3: centre 0.719251, half 0.280749.
    hand = {0: (0.0, 0.561497), 3: (0.438503, 1.0)}
    assert set(cells["successes"]) == {0, 3}  # the spec's cells succeed always or never
    for k, low, high in zip(cells["successes"], cells["ci_low"], cells["ci_high"], strict=True):
        assert (low, high) == pytest.approx(hand[k], abs=1e-6), k
    rates = cells[["success_rate"] + [f"{o}_rate" for o in OUTCOMES[1:]]]
    assert np.allclose(rates.sum(axis=1), 1.0)
    timeout = episodes.groupby("cell")["outcome"].apply(lambda s: (s == "timeout").mean())
    assert np.array_equal(cells["timeout_rate"], timeout)
    captured = episodes[np.isfinite(episodes["capture_time"])].groupby("cell")["capture_time"].median()
    assert np.allclose(cells["median_capture_time"], captured.reindex(range(12)), equal_nan=True)
    # alpha_hat = 0.4 = alpha_V and beacon speed 2.5 x the bound are outside the theory.
    expect = (cells["alpha_hat"] > 0.4) & (cells["beacon_speed"] <= 1.0)
    assert list(cells["theory_guarantee"]) == list(expect) and expect.sum() == 4


def test_outputs_spec_copy_and_manifest(base, spec_path):
    assert (base / "spec.toml").read_bytes() == spec_path.read_bytes()
    manifest = json.loads((base / "manifest.json").read_text())
    assert manifest["spec_hash"] == load_spec(spec_path).hash
    assert manifest["chunks_done"] == manifest["chunks_total"] == 6 and manifest["chunk_size"] == CHUNK
    assert manifest["lanes"] == 64  # the CPU default (jaxherd.batch.default_lanes)
    assert manifest["devices"] == 1 and manifest["platform"] == "cpu" and manifest["jax"]
    assert manifest["started"] <= manifest["ended"]
    assert manifest["axes"] == ["alpha_hat", "N", "beacon_speed"]  # the spec's order, not the table's
    assert sorted(p.name for p in (base / "episodes").iterdir()) == [
        f"part-{g:04d}-{k:06d}.parquet" for g in range(2) for k in range(3)]


NO_JAX_HEATMAP = """
import sys
from jaxherd import cli
sys.argv = ["jaxherd", "heatmap", *sys.argv[1:]]
try:
    cli.entry()
except SystemExit as done:
    print("exit", done.code, "loaded", *(m for m in ("jax", "optax", "jaxherd.spec") if m in sys.modules))
"""


def test_a_heatmap_of_a_finished_sweep_imports_neither_jax_nor_optax(base, tmp_path):
    # The console script's path: the axes come from the manifest, the names from jaxherd.constants.
    out = tmp_path / "map.png"
    argv = [str(base), "--x", "alpha_hat", "--y", "beacon_speed", "--metric", "escort_time",
            "--out", str(out)]
    proc = subprocess.run([sys.executable, "-c", NO_JAX_HEATMAP, *argv], cwd=ROOT, capture_output=True,
                          text=True)
    assert proc.stdout.split()[-3:] == ["exit", "0", "loaded"], proc.stdout + proc.stderr
    assert out.stat().st_size > 10_000


@pytest.mark.slow
def test_bitwise_equal_across_chunk_sizes_and_on_two_devices(base, spec_path, tmp_path):
    # Chunk size 5 is rounded up to 6 (a multiple of 2 devices): another chunk size, another shape
    # (3 episodes a device), another device count, the same bits.
    proc = cli_subprocess(sweep_argv(spec_path, tmp_path / "d2", 5), devices=2)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert "note: chunk size rounded up from 5 to 6, a multiple of the 2 devices" in out
    assert "6 chunks of 6 on 2 x cpu" in out
    manifest = json.loads((tmp_path / "d2" / "manifest.json").read_text())
    assert manifest["devices"] == 2 and manifest["chunk_size"] == 6
    assert_same_tables(base, tmp_path / "d2")


@pytest.mark.slow
def test_a_chunk_write_killed_mid_file_then_rerun_gives_the_same_tables(base, spec_path, tmp_path, capsys):
    # The fault hook of jaxherd.io: the write of group 0's second chunk file stops half-way and the
    # sweep SIGKILLs itself, with the first chunk file whole on disk.
    out, marker = tmp_path / "killed", tmp_path / "killed-once"
    fault = {faults.KILL_MID_WRITE_ENV: str(marker), faults.KILL_MATCH_ENV: "part-0000-000001.parquet"}
    proc = cli_subprocess(sweep_argv(spec_path, out), env=fault)
    # While it runs (it takes the lock before it compiles), a second sweep there is refused.
    holder = wait_for_lock(out, proc)
    assert holder == {"pid": proc.pid, "host": socket.gethostname()}
    assert cli.main(sweep_argv(spec_path, out)) == 2
    err = capsys.readouterr().err
    assert err == (f"jaxherd: error: --out {out}: another sweep (pid {proc.pid} on {socket.gethostname()}) "
                   "is running there; wait for it to end or choose another directory\n")
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == -signal.SIGKILL, err
    assert marker.exists() and not (out / "cells.parquet").exists()
    assert [p.name for p in (out / "episodes").glob("part-*.parquet")] == ["part-0000-000000.parquet"]
    (torn,) = (out / "episodes").glob(".part-0000-000001.parquet.*.tmp")  # the torn bytes, hidden
    assert torn.stat().st_size > 0
    assert json.loads((out / sweep.LOCK_NAME).read_text())["pid"] == proc.pid  # left by the killed run

    assert cli.main(sweep_argv(spec_path, out)) == 0
    text = capsys.readouterr().out
    assert f"resume: 1 of 6 chunks already in {out}" in text
    assert f"note: took over the lock left by a killed sweep (pid {proc.pid} on " in text
    assert not (out / sweep.LOCK_NAME).exists()
    assert_same_tables(base, out)
    manifest = json.loads((out / "manifest.json").read_text())
    killed, resumed = manifest["runs"]
    assert killed["ended"] is None and resumed["chunks_run"] == 5
    assert manifest["chunks_done"] == 6 and not list(out.rglob("*.tmp"))

    # A finished directory reruns nothing and keeps its tables.
    report = sweep.run_sweep(spec_path, out, chunk_size=CHUNK)
    assert report.chunks_run == 0 and report.chunks_done == 6
    assert_same_tables(base, out)


def test_a_different_spec_is_refused_unless_overwrite(base, spec_path, tmp_path, capsys):
    out = tmp_path / "copy"
    shutil.copytree(base, out)
    other = tmp_path / "other.toml"
    other.write_text(SPEC.replace("seed = 7", "seed = 8"))
    snapshot = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert cli.main(sweep_argv(other, out)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds a different sweep ('tiny', another spec); pass --overwrite" in err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == snapshot

    assert cli.main(sweep_argv(other, out, CHUNK, "--overwrite")) == 0
    episodes, _ = tables(out)
    assert (episodes["seed"] == 8).all() and len(episodes) == 36
    assert (out / "spec.toml").read_bytes() == other.read_bytes()


def test_a_different_chunk_size_is_refused(base, spec_path, capsys):
    assert cli.main(sweep_argv(spec_path, base, 4)) == 2
    err = capsys.readouterr().err
    assert "was run with chunk size 8, this run uses 4; resume with --chunk-size 8" in err


def test_a_held_lock_refuses_a_sweep_and_a_dead_runs_lock_is_taken_over(base, spec_path, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(base, out)
    snapshot = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    lock = out / sweep.LOCK_NAME
    lock.write_text(json.dumps({"pid": 4242, "host": "elsewhere"}))
    with open(lock) as held:
        fcntl.flock(held, fcntl.LOCK_EX)  # another live sweep holds it
        with pytest.raises(sweep.SweepLockError, match=r"another sweep \(pid 4242 on elsewhere\) is running"):
            sweep.run_sweep(spec_path, out, chunk_size=CHUNK)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p != lock} == snapshot

    # Unlocked, it is what a killed run leaves: its pid is no longer alive, and the lock is taken over.
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock.write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname()}))
    report = sweep.run_sweep(spec_path, out, chunk_size=CHUNK)
    assert report.chunks_run == 0 and report.chunks_done == 6
    who = f"pid {dead.pid} on {socket.gethostname()}"
    assert f"took over the lock left by a killed sweep ({who})" in report.notes
    assert not lock.exists()
    assert_same_tables(base, out)


def test_a_foreign_directory_is_refused_even_with_overwrite(spec_path, tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("keep me")
    for extra in ((), ("--overwrite",)):
        assert cli.main(sweep_argv(spec_path, tmp_path, CHUNK, *extra)) == 2
        assert "is not a jaxherd sweep directory" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


# Specialised to paper and vertex in chunks of 12 as the specialised sweep below: one program for both.
LANES_SPEC = {"sweep": {"name": "lanes", "episodes_per_cell": 3, "seed": 7, "horizon": 300, "lanes": 8},
              "axes": {"alpha_hat": [0.65, 0.8], "beacon_speed": [1.0, 4.0]},
              "fixed": {"eps_P": 0.5, "w_vertex": 1.0}}


@pytest.mark.slow
def test_lanes_are_recorded_bit_identical_and_a_resume_must_use_them(tmp_path, capsys):
    # 12 episodes in one chunk through 8 lanes: a lane takes the next episode of the queue as its own ends.
    with_lanes, without = tmp_path / "lanes.toml", tmp_path / "plain.toml"
    with_lanes.write_text(to_toml(LANES_SPEC))
    without.write_text(to_toml({**LANES_SPEC, "sweep": {k: v for k, v in LANES_SPEC["sweep"].items()
                                                         if k != "lanes"}}))
    report = sweep.run_sweep(with_lanes, tmp_path / "a", chunk_size=12, specialise=True)
    assert report.lanes == 8 and report.lines()[1].endswith("1 chunks of 12 on 1 x cpu, 8 lanes per device, "
                                                            "specialised step")
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert manifest["lanes"] == 8 and manifest["spec_hash"] == load_spec(without).hash  # how, not what

    # The same lane count from the command line: the same program (no compile) and the same bits.
    before = run_batch._cache_size()
    assert cli.main(sweep_argv(without, tmp_path / "b", 12, "--lanes", "8", "--specialise")) == 0
    assert run_batch._cache_size() == before
    assert json.loads((tmp_path / "b" / "manifest.json").read_text())["lanes"] == 8
    for x, y in zip(tables(tmp_path / "a"), tables(tmp_path / "b"), strict=True):
        assert_frame_equal(x, y, check_exact=True)
    assert set(tables(tmp_path / "b")[0]["outcome"]) >= {"breach", "timeout"}

    # Resuming with another lane count (here the default, 64) would mix two programs' bits: refused.
    capsys.readouterr()
    assert cli.main(sweep_argv(without, tmp_path / "a", 12, "--specialise")) == 2
    err = capsys.readouterr().err
    assert err == (f"jaxherd: error: --out {tmp_path / 'a'}: was run with 8 lanes, this run uses 64; "
                   "resume with --lanes 8 or pass --overwrite\n")


SPECIALISED_SPEC = {"sweep": {"name": "special", "episodes_per_cell": 6, "seed": 3, "horizon": 300,
                              "lanes": 8},
                   "axes": {"alpha_hat": [0.65, 0.8]}, "fixed": {"w_vertex": 1.0}}  # with w_paper = 1


@pytest.mark.slow
def test_a_specialised_sweep_splits_groups_records_it_and_replays_bitwise(tmp_path, capsys, monkeypatch):
    # The planner specialises each cell to its own strategies (a strategy axis: one group each)
    # and its world's obstacle kinds, when asked.
    mixed = parse_spec({**SPECIALISED_SPEC, "axes": {"strategy": ["paper", "vertex"]}, "fixed": {}})
    assert [g.config for g in sweep.plan_sweep(mixed, specialise=False).groups] == [Config(horizon=300)]
    groups = sweep.plan_sweep(mixed, specialise=True).groups
    assert [(g.config.strategies, g.config.obstacle_kinds, list(g.cells)) for g in groups] == [
        (("paper",), ("static", "sine"), [0]), (("vertex",), ("static", "sine"), [1])]

    path = tmp_path / "special.toml"
    path.write_text(to_toml(SPECIALISED_SPEC))
    report = sweep.run_sweep(path, tmp_path / "a", chunk_size=12, specialise=True)  # the lanes test's program
    assert report.lines()[1].endswith("8 lanes per device, specialised step")
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert manifest["specialised"] is True and manifest["spec_hash"] == load_spec(path).hash  # how, not what
    episodes, _ = tables(tmp_path / "a")
    assert set(episodes["strategies"]) == {"paper,vertex"}
    assert set(episodes["obstacle_kinds"]) == {"static,sine"}
    assert set(episodes["strategy"]) == {"paper", "vertex"}  # both drawn

    # Every row replays bit for bit, with the program its cell compiled (not the drawn strategy's alone).
    compiled, real = [], sweep.reproduce.run_batch

    def spy(keys, config, *args, **kwargs):
        compiled.append(config)
        return real(keys, config, *args, **kwargs)
    monkeypatch.setattr(sweep.reproduce, "run_batch", spy)
    for _, row in episodes.iterrows():
        again = sweep.replay(row, lanes=8)
        assert again["strategy"] == row["strategy"]
        for name in sweep.SUMMARY_COLUMNS:
            assert again[name] == row[name], name
    assert set(compiled) == {Config(horizon=300, strategies=("paper", "vertex"),
                                    obstacle_kinds=("static", "sine"))}
    with pytest.raises(ValueError, match="strategies: jaxherd run cannot set it"):
        sweep.replay_command(episodes.iloc[0])

    # Resuming with the general step would mix two programs' bits: refused.
    capsys.readouterr()
    assert cli.main(sweep_argv(path, tmp_path / "a", 12, "--no-specialise")) == 2
    assert capsys.readouterr().err == (
        f"jaxherd: error: --out {tmp_path / 'a'}: was run with the specialised step, "
        "this run uses the other; resume with --specialise or pass --overwrite\n")


def test_dry_run_plans_and_writes_nothing(base, spec_path, tmp_path, capsys, monkeypatch):
    # The calibration's own compile is left to test_adaptive's dry run, which runs it for real.
    from jaxherd.sweep import estimate

    monkeypatch.setattr(estimate, "calibrate", lambda plan, group: (10.0, 1e-3))
    argv = ["sweep", str(spec_path), "--dry-run", "--chunk-size", "8", "--out", str(tmp_path / "n")]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "sweep tiny: 12 cells x 3 episodes = 36 episodes" in out
    assert "2 static group(s) (one compile each), 6 chunks of 8 on 1 x cpu" in out
    assert "estimated time: 29 s" in out  # 2 groups' compiles of 10 s + 6 chunks x 1,500 periods x 1 ms
    assert not (tmp_path / "n").exists()
    report = sweep.run_sweep(spec_path, base, chunk_size=CHUNK, dry_run=True)
    assert report.chunks_done == 6 and report.estimate_s == 0.0


@pytest.mark.slow
def test_rows_replay_bitwise(base):
    episodes, _ = tables(base)
    for cell, episode in ((9, 2), (8, 0), (0, 1)):  # N = 3
        row = episodes[(episodes["cell"] == cell) & (episodes["episode"] == episode)].iloc[0]
        again = sweep.replay(row)
        assert again["outcome"] == row["outcome"]
        for name in sweep.SUMMARY_COLUMNS:
            assert again[name] == row[name] and again[name].dtype == row[name].dtype, name


@pytest.mark.slow
def test_simulate_replays_the_same_episode(base):
    # simulate() runs the episode in the sweep's lane shape: the same bits.
    episodes, _ = tables(base)
    row = episodes[(episodes["cell"] == 9) & (episodes["episode"] == 2)].iloc[0]
    config = Config(N=int(row["N"]), horizon=int(row["horizon"]), dt=float(row["dt"]))
    res = simulate(row["scenario"], int(row["seed"]), int(row["cell"]), int(row["episode"]), config,
                   alpha_hat=row["alpha_hat"], beacon_speed=row["beacon_speed"], eps_P=row["eps_P"])
    assert res.summary["outcome_name"] == row["outcome"]
    for name in sweep.SUMMARY_COLUMNS:
        assert res.summary[name] == row[name], name


def test_replay_command():
    row = dict(scenario="paper", seed=3, cell=5, episode=11, N=4, controller="printed", horizon=4000,
               dt=0.05, alpha_hat=0.55, x_P=np.array([5.0, 21.0]), strategy="paper")
    command = sweep.replay_command(row)
    assert command == ("jaxherd run --scenario paper --seed 3 --cell 5 --episode 11 --N 4 "
                       "--controller printed --set alpha_hat=0.55 --set x_P=[5.0,21.0]")
    args = cli.build_parser().parse_args(command.split()[1:])
    assert (args.seed, args.cell, args.episode, args.N, args.controller) == (3, 5, 11, 4, "printed")
    assert cli._parse_set(args.set) == {"alpha_hat": 0.55, "x_P": [5.0, 21.0]}
    short = sweep.replay_command({**row, "horizon": 200, "dt": 0.1})
    assert short.endswith("--controller printed --horizon 200 --dt 0.1 "
                          "--set alpha_hat=0.55 --set x_P=[5.0,21.0]")
    args = cli.build_parser().parse_args(short.split()[1:])
    assert (args.horizon, args.dt) == (200, 0.1)
    # A row whose strategy the scenario's weights would not draw for sure gets the one-hot weights
    # of its drawn strategy (the same draw from the same key): a strategy cell, or a random world's mix.
    for scenario, drawn in (("paper", "vertex"), ("random", "paper")):
        command = sweep.replay_command({**row, "scenario": scenario, "strategy": drawn})
        given = cli._parse_set(cli.build_parser().parse_args(command.split()[1:]).set)
        weights = {k: v for k, v in given.items() if k.startswith("w_")}
        assert weights == {f"w_{s}": float(s == drawn) for s in STRATEGIES}


def test_plan_theory_guarantee_and_derived_design():
    spec = parse_spec({"sweep": {"episodes_per_cell": 1},
                       "axes": {"alpha_hat": [0.3, 0.4, 0.5], "beacon_speed": [1.0, 1.01]}})
    cells = sweep.plan_sweep(spec).cells
    assert list(cells["theory_guarantee"]) == [False, False, False, False, True, False]
    assert (cells.loc[cells["alpha_hat"] <= 0.4, "V_beacon"] < 1e-6).all()  # no bound, no beacon motion
    v_b = cells["V_B"].to_numpy()
    assert v_b[4] == pytest.approx((0.5 * 3.0 - 1.2) / 1.5)
    assert np.allclose(cells["V_beacon"][4:], [v_b[4], 1.01 * v_b[4]])

    spec = parse_spec({"sweep": {"episodes_per_cell": 1},
                       "axes": {"beacon_speed_abs": [0.0, 0.3, 0.5]}, "fixed": {"beacon_speed": 2.0}})
    cells = sweep.plan_sweep(spec).cells
    # 0 m/s falls back to twice the bound; 0.3 m/s is below V_B = 0.4545 m/s, 0.5 m/s above it.
    assert list(cells["theory_guarantee"]) == [False, True, False]
    assert np.allclose(cells["V_beacon"], [2 * cells["V_B"][0], 0.3, 0.5])


def test_plan_chunks_cover_every_episode_once():
    spec = parse_spec({"sweep": {"episodes_per_cell": 7, "horizon": 50},
                       "axes": {"N": [3, 5], "K_p": [1.5, 2.0, 2.5]}})
    plan = sweep.plan_sweep(spec, chunk_size=4)
    seen = []
    for group, k in plan.tasks():
        cells, episodes, valid = plan.chunk(group, k)
        assert len(cells) == len(episodes) == 4
        assert {spec.values[c]["N"] for c in cells} == {group.config.N}
        seen += list(zip(cells[:valid].tolist(), episodes[:valid].tolist(), strict=True))
    assert sorted(seen) == [(c, e) for c in range(6) for e in range(7)]
    assert len(plan.tasks()) == 2 * 6  # 21 episodes per group in chunks of 4
    assert sweep.plan_sweep(spec, chunk_size=10_000).chunk_size == 21  # capped at the largest group


def test_wilson_interval_hand_values():
    low, high = sweep.wilson_interval([8, 0, 10], [10, 10, 10])
    # 8/10: centre 0.99207/1.38415 = 0.716735, half-width 0.313616/1.38415 = 0.226577.
    assert np.allclose(low, [0.490158, 0.0, 0.722467], atol=1e-6)
    assert np.allclose(high, [0.943312, 0.277533, 1.0], atol=1e-6)
    low, high = sweep.wilson_interval(0, 0)
    assert np.isnan(low) and np.isnan(high)


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_plain_lines_every_interval():
    clock, stream = _Clock(), io.StringIO()
    bar = sweep.Progress(100, done=20, stream=stream, label="s", interval=10.0, clock=clock)
    for t in (4.0, 8.0, 12.0, 16.0):
        clock.t = t
        bar.update(10)
    clock.t = 20.0
    bar.update(40)
    bar.close()
    lines = stream.getvalue().splitlines()
    assert lines == [
        "s [###############               ] 50/100 episodes (50%), 2.5 episodes/s, ETA 20 s",
        "s [##############################] 100/100 episodes (100%), 4.0 episodes/s, ETA 0 s",
    ]
    # When the last update already printed the final count, close adds nothing.
    clock, stream = _Clock(), io.StringIO()
    bar = sweep.Progress(10, stream=stream, label="s", interval=10.0, clock=clock)
    clock.t = 10.0
    bar.update(10)
    bar.close()
    assert stream.getvalue() == f"s [{'#' * 30}] 10/10 episodes (100%), 1.0 episodes/s, ETA 0 s\n"


def test_progress_redraws_one_line_on_a_terminal():
    clock, stream = _Clock(), _Terminal()
    bar = sweep.Progress(10, stream=stream, label="s", clock=clock)
    for t in (1.0, 2.0):
        clock.t = t
        bar.update(5)
    bar.close()
    text = stream.getvalue()
    assert text.count("\r") == 3 and text.count("\n") == 1 and text.endswith("ETA 0 s\n")
    assert "\rs [###############               ] 5/10 episodes (50%), 5.0 episodes/s, ETA 1 s\r" in text


def test_progress_pads_a_shorter_redraw():
    clock, stream = _Clock(), _Terminal()
    bar = sweep.Progress(1000, stream=stream, label="s", clock=clock)
    clock.t = 1.0
    bar.update(1)  # ETA 16 min 39 s
    clock.t = 2.0
    bar.update(997)  # ETA 0 s: shorter, padded to the same width
    first, second = stream.getvalue().split("\r")[1:]
    assert len(first) == len(second) and second.rstrip().endswith("ETA 0 s")
