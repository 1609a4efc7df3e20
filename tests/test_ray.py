"""Sweeps as Ray tasks on a local cluster: the same tables as a local run, through a
``file://`` URL and a plain path, after a worker is SIGKILLed mid-sweep (with a controller
the workers import by its import path), on resume; and the command line's dry run and errors.

The cluster has one CPU: one task at a time, so a program the workers compile is compiled
once (by the first worker; the one that retries the killed task loads it from the cache).

The spec is test_sweep's without its N axis: 6 cells, 18 episodes, one static
group, run locally at chunk size 8 and on Ray at chunk size 4 (5 tasks).

The tests that need Ray are skipped where it is not installed (a development
environment without the ``ray`` extra); CI installs it (``.ci/run``), so they run there.
"""

import json
import sys

import pandas as pd
import pytest
from pandas.testing import assert_frame_equal
from test_sweep import SPEC, assert_same_tables, tables

from jaxherd import cli, executors, faults, sweep

RAY_SPEC = SPEC.replace("N = [3, 4]\n", "")
TASKS = 5  # 18 episodes in chunks of 4


def ray_argv(spec, out, *extra):
    return ["sweep", str(spec), "--out", str(out), "--chunk-size", "4", "--executor", "ray", *extra]


@pytest.fixture(scope="module")
def ray():
    return pytest.importorskip("ray")


@pytest.fixture(scope="module")
def cluster(ray):
    executors.init_local_ray(num_cpus=1, object_store_memory=100 * 2**20)
    yield
    ray.shutdown()


@pytest.mark.slow
def test_the_local_cluster_listens_on_the_loopback_address_only(cluster, ray):
    assert ray.get_runtime_context().gcs_address.startswith("127.0.0.1:")
    assert ray.nodes()[0]["NodeManagerAddress"] == "127.0.0.1"


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("spec") / "tiny_ray.toml"
    path.write_text(RAY_SPEC)
    return path


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    """The workers' compilation cache of the first Ray sweep and its resume."""
    return tmp_path_factory.mktemp("jax_cache")


@pytest.fixture(scope="module")
def local(spec_path, tmp_path_factory):
    """The reference: the local executor, chunk size 8, in this process."""
    out = tmp_path_factory.mktemp("local") / "run"
    report = sweep.run_sweep(spec_path, out, chunk_size=8)
    assert report.chunks_run == 3 and report.compiles == 1
    return out


MY_HERDER = """
import dataclasses
from jaxherd.controllers import dual_stage
MINE = dataclasses.replace(dual_stage.DUAL_STAGE, name="my_herder", source="")
"""
"""A user's controller (the dual-stage one under a name of its own) for a module outside the package."""


@pytest.mark.slow
def test_ray_tables_equal_local_ones_through_a_file_url_after_a_worker_is_killed(cluster, local, spec_path,
                                                                                 cache_dir, tmp_path,
                                                                                 monkeypatch, capsys):
    # One Ray sweep tries three things at once (one compile, the first worker's, into cache_dir):
    # - its controller is named by an import path into a module only this process can import
    #   (tmp_path joined its sys.path after the cluster started): the workers import it from the
    #   PYTHONPATH the executor gives them, and run it as the local run ran dual_stage;
    # - a worker is SIGKILLed after its first chunk, and its task is retried on a new worker;
    # - the tables are written through a file:// URL.
    (tmp_path / "my_herder.py").write_text(MY_HERDER)
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = tmp_path / "mine.toml"
    spec.write_text(spec_path.read_text().replace("[fixed]\n", '[fixed]\ncontroller = "my_herder:MINE"\n'))
    marker = tmp_path / "killed"
    executor = executors.RayExecutor(cache_dir=str(cache_dir), env={faults.KILL_TASK_ENV: str(marker)})
    out = tmp_path / "ray"
    report = sweep.run_sweep(spec, f"file://{out}", chunk_size=4, executor=executor)
    assert marker.exists(), "no worker was killed"
    assert report.chunks_run == TASKS and report.devices == "Ray tasks (local cluster)"
    for x, y in zip(tables(local), tables(out), strict=True):
        assert set(y["controller"]) == {"my_herder:MINE"}
        assert_frame_equal(x.drop(columns="controller", errors="ignore"), y.drop(columns="controller"),
                           check_exact=True)
    assert sorted(p.name for p in (out / "episodes").iterdir()) == [
        sweep.chunk_name(0, k) for k in range(TASKS)]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["chunks_done"] == manifest["chunks_total"] == TASKS
    assert manifest["runs"][-1]["executor"] == "ray"
    assert list(cache_dir.glob("jit_run_batch-*")), "the workers left no compiled run_batch in the cache"

    # Resume: a finished directory submits nothing, and its dry run says so.
    report = sweep.run_sweep(spec, f"file://{out}", chunk_size=4, executor="ray")
    assert report.chunks_run == 0 and report.chunks_done == TASKS
    assert cli.main(ray_argv(spec, out, "--dry-run")) == 0
    assert "ray: would submit 0 tasks" in capsys.readouterr().out


def test_dry_run_counts_the_tasks_and_writes_nothing(ray, spec_path, tmp_path, capsys):
    assert cli.main(ray_argv(spec_path, tmp_path / "n", "--dry-run")) == 0
    out = capsys.readouterr().out
    assert f"{TASKS} chunks of 4 on Ray tasks (local cluster)" in out
    assert f"ray: would submit {TASKS} tasks (one per chunk not yet written); nothing written" in out
    assert "estimated time" not in out and not (tmp_path / "n").exists()


def test_the_local_executor_writes_to_a_file_url(local, spec_path, tmp_path):
    out = tmp_path / "url"
    report = sweep.run_sweep(spec_path, f"file://{out}", chunk_size=8)
    assert report.chunks_run == 3 and str(report.out_dir) == f"file://{out}"
    assert_same_tables(local, out)
    assert tables(out)[0]["cell"].nunique() == 6


def test_ray_not_installed_or_address_without_ray_is_one_line_exit_2(spec_path, tmp_path, monkeypatch,
                                                                     capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    assert cli.main(ray_argv(spec_path, tmp_path / "a")) == 2
    err = capsys.readouterr().err
    assert err == "jaxherd: error: --executor ray: Ray is not installed; pip install 'jaxherd[ray]'\n"
    argv = ["sweep", str(spec_path), "--out", str(tmp_path / "b"), "--address", "auto"]
    assert cli.main(argv) == 2
    assert capsys.readouterr().err == "jaxherd: error: --address: only with --executor ray\n"
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


@pytest.mark.slow
def test_an_adaptive_sweep_runs_its_rounds_on_ray_with_the_local_tables(cluster, spec_path, tmp_path):
    # Cells that never succeed (alpha_hat = alpha_V, 4 x the beacon bound) are decided below 0.7
    # after one round of 2; the others run 4. Both runs in chunks of 8: the workers load from the
    # run's compilation cache (their default) the program this process compiled for the local run.
    path = tmp_path / "adaptive.toml"
    path.write_text(RAY_SPEC.replace("horizon = 1500\n", "horizon = 1500\nadaptive = {threshold = 0.7, "
                                     "confidence = 0.5, round = 2, max_episodes = 4}\n"))
    local = sweep.run_sweep(path, tmp_path / "local", chunk_size=8)
    report = sweep.run_sweep(path, tmp_path / "ray", chunk_size=8, executor=executors.RayExecutor())
    assert set(report.table["n"]) == {2, 4} and report.devices == "Ray tasks (local cluster)"
    for x, y in zip(tables(tmp_path / "local"), tables(tmp_path / "ray"), strict=True):
        assert_frame_equal(x, y, check_exact=True)
    again = int((report.table["n"] == 4).sum())  # 6 cells x 2 episodes, then these x 2, in chunks of 8
    assert sorted(p.name[:14] for p in (tmp_path / "ray" / "episodes").iterdir()) == [
        "part-L00-R0000"] * 2 + ["part-L00-R0001"] * -(-2 * again // 8)
    assert local.table["decision"].tolist() == report.table["decision"].tolist()


@pytest.mark.slow
def test_a_rare_sweep_on_ray_gives_the_local_columns(cluster, tmp_path, capsys):
    """[sweep] rare: every repeat one Ray task, the same cells table as in this process (the workers
    take the run's compilation cache from its environment variable, where the local sweep left the
    programs they run)."""
    from test_rare_sweep import SPEC as RARE_SPEC

    from jaxherd.sweep.rare import RARE_COLUMNS

    spec = tmp_path / "rare.toml"
    spec.write_text(RARE_SPEC)
    assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "local"), "--quiet"]) == 0
    assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "ray"), "--executor", "ray"]) == 0
    assert "rare: cell 0 paper repeat 1 done" in capsys.readouterr().err
    local, on_ray = (pd.read_parquet(tmp_path / d / "cells.parquet") for d in ("local", "ray"))
    assert_frame_equal(local[list(RARE_COLUMNS)], on_ray[list(RARE_COLUMNS)], check_exact=True)
