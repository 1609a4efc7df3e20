"""Parameter sweeps: a spec becomes chunked, device-sharded, resumable Monte-Carlo
runs and two parquet tables.

The cells (the Cartesian product of the spec's axes) are grouped by static
:class:`jaxherd.types.Config`; each group's ``cells x episodes`` are flattened
(cell-major) into chunks of one fixed size, the last one padded, so each group
compiles :func:`jaxherd.batch.run_batch` once. Every episode's key comes from
``(seed, cell, episode)`` alone (:func:`jaxherd.batch.episode_key`), so the
tables are bit-identical whatever the chunk size or the number of devices.

Output directory::

    DIR/manifest.json             versions, devices, spec hash, chunk size, chunks done
    DIR/spec.toml                 the spec, byte for byte
    DIR/episodes/part-GGGG-CCCCCC.parquet   one file per (static group, chunk)
    DIR/cells.parquet             one row per cell, rebuilt from every chunk file
    DIR/adversary/cell-CCCCCC.json   the worst-case search of each cell (spec ``adversary`` only)

Chunk files are written atomically, and a rerun skips those that exist: an
interrupted sweep is finished by running the same command again. ``DIR`` may be
a URL (``s3://...``, ``file:///...``; see :mod:`jaxherd.io`), and the chunks
may run as Ray tasks (:mod:`jaxherd.executors`): the same files, the same bits.
"""

from __future__ import annotations

import collections
import dataclasses
import datetime
import math
import platform
import re
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import jaxlib
import numpy as np
import pandas as pd
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

import jaxherd
from jaxherd import adversary, executors, io, scenarios, sim, validate
from jaxherd.batch import broadcast_params, episode_key, run_batch
from jaxherd.design import design
from jaxherd.spec import DEFAULT_CHUNK_SIZE, STATIC_KEYS, Spec, load_spec, parse_spec, traced_overrides
from jaxherd.types import (
    OUTCOMES,
    PARAM_DEFAULTS,
    STRATEGIES,
    SUCCESS,
    Config,
    Params,
    Summary,
    make_params,
)

CALIBRATION_HORIZON = 200
WEEK_S = 7 * 24 * 3600.0
"""A dry run's estimate above this is printed with a warning."""
Z95 = 1.959964
"""Two-sided 95 % standard-normal quantile of the Wilson interval."""

REPLAY_STATICS = ("N", "controller", "horizon", "dt")
"""Static settings written in every row, so any row can be replayed."""

DERIVED = ("eps_D", "eps_B", "V_B")
CELL_ONLY = ("alpha_V", "V_beacon", "theory_guarantee")
SUMMARY_COLUMNS = tuple(f for f in Summary._fields[1:] if f != "strategy")
"""Summary fields written as they are; ``outcome`` and ``strategy`` are written as names."""


class SweepDirError(ValueError):
    """The output directory cannot take this sweep (one-line message)."""


def strategy_label(values: dict) -> str:
    """The ``strategy`` column of a cell, from its spec values."""
    return values.get("strategy", "paper")


def wilson_interval(successes, n, z: float = Z95):
    """Wilson score interval of a binomial proportion.

    Args:
      successes: ``[...]`` success counts.
      n: ``[...]`` trial counts (NaN where 0).
      z: standard-normal quantile (1.959964 for 95 %).

    Returns:
      ``(low, high)``, arrays of the broadcast shape.
    """
    k = np.asarray(successes, np.float64)
    n = np.asarray(n, np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k / n
        z2n = z * z / n
        centre = (p + z2n / 2) / (1 + z2n)
        half = z * np.sqrt(p * (1 - p) / n + z2n / (4 * n)) / (1 + z2n)
    return np.clip(centre - half, 0.0, 1.0), np.clip(centre + half, 0.0, 1.0)


@dataclasses.dataclass(frozen=True)
class Group:
    """Cells sharing one static :class:`Config` (one compile)."""

    index: int
    config: Config
    cells: np.ndarray  # [n_cells] int64 cell indices, ascending


@dataclasses.dataclass
class Plan:
    """How a spec is executed: groups, chunking and the per-cell tables.

    Attributes:
      spec: the checked spec.
      groups: static groups in order of their first cell.
      chunk_size: episodes per chunk (a multiple of ``num_devices``).
      num_devices: devices the batch axis is sharded over.
      cells: one row per cell: the spec values, the replay statics, the
        derived design and the theory flags (see the README, "Parameter sweeps").
      params: ``Params`` field -> ``[n_cells, ...]`` float32 values.
      notes: remarks for the user (e.g. a rounded chunk size).
    """

    spec: Spec
    groups: list
    chunk_size: int
    num_devices: int
    cells: pd.DataFrame
    params: dict
    notes: list

    def num_chunks(self, group: Group) -> int:
        return -(-len(group.cells) * self.spec.episodes_per_cell // self.chunk_size)

    def num_tasks(self) -> int:
        """``len(tasks())``, without listing them."""
        return sum(self.num_chunks(g) for g in self.groups)

    def tasks(self) -> list:
        """Every ``(group, chunk index)`` in execution order."""
        return [(g, k) for g in self.groups for k in range(self.num_chunks(g))]

    def chunk(self, group: Group, k: int):
        """Cell and episode indices of chunk ``k``, padded with the last row.

        Returns:
          ``(cells [chunk_size] int32, episodes [chunk_size] int32, valid)``;
          rows ``valid:`` are padding.
        """
        per_cell = self.spec.episodes_per_cell
        flat = np.arange(k * self.chunk_size, min((k + 1) * self.chunk_size, len(group.cells) * per_cell))
        valid = len(flat)
        flat = np.concatenate([flat, np.full(self.chunk_size - valid, flat[-1])])
        return group.cells[flat // per_cell].astype(np.int32), (flat % per_cell).astype(np.int32), valid


def chunk_name(group: int, chunk: int) -> str:
    return f"part-{group:04d}-{chunk:06d}.parquet"


def _parse_chunk_name(plan: Plan, name: str):
    """``(group, chunk index)`` of a chunk file name of this plan, or None."""
    m = re.fullmatch(r"part-(\d+)-(\d+)\.parquet", name)
    if not m or chunk_name(int(m[1]), int(m[2])) != name or int(m[1]) >= len(plan.groups):
        return None
    group = plan.groups[int(m[1])]
    return (group, int(m[2])) if int(m[2]) < plan.num_chunks(group) else None


def plan_sweep(spec: Spec, chunk_size: int = DEFAULT_CHUNK_SIZE) -> Plan:
    """Group a spec's cells by static config and fix the chunk size.

    The chunk size is capped at the largest group (so a small sweep does not
    simulate padding) and rounded up to a multiple of the local device count.
    """
    validate.check_int("chunk_size", chunk_size)
    cells = spec.cells()
    by_config = {}
    for c, values in enumerate(cells):
        by_config.setdefault(spec.config(values), []).append(c)
    groups = [Group(i, cfg, np.asarray(idx, np.int64)) for i, (cfg, idx) in enumerate(by_config.items())]

    notes = []
    largest = max(len(g.cells) for g in groups) * spec.episodes_per_cell
    size = min(chunk_size, largest)
    devices = jax.device_count()
    rounded = -(-size // devices) * devices
    if rounded != size:
        notes.append(f"chunk size rounded up from {size} to {rounded}, a multiple of the {devices} devices")

    fixed = scenarios.load_scenario(spec.scenario)[1]
    overrides = [traced_overrides(v, fixed=fixed) for v in cells]
    params = {f: np.asarray([o.get(f, PARAM_DEFAULTS[f]) for o in overrides], np.float64)
              for f in Params._fields}
    table = _cell_table(spec, cells, groups, params)
    return Plan(spec, groups, rounded, devices, table,
                {f: v.astype(np.float32) for f, v in params.items()}, notes)


def _cell_table(spec: Spec, cells: list, groups: list, params: dict) -> pd.DataFrame:
    """Per-cell parameters by spec name, the replay statics, derived design and theory flags."""
    names = list(dict.fromkeys([*spec.axis_names, *spec.fixed]))
    table = pd.DataFrame({"cell": np.arange(len(cells), dtype=np.int64)})
    table["scenario"] = spec.scenario
    table["strategy"] = [strategy_label(v) for v in cells]
    configs = [None] * len(cells)
    for g in groups:
        for c in g.cells:
            configs[c] = g.config
    for name in names:
        table[name] = [v[name] for v in cells]
    for name in REPLAY_STATICS:
        if name not in names:
            table[name] = [getattr(cfg, name) for cfg in configs]
    derived = {k: np.zeros(len(cells), np.float32) for k in (*DERIVED, "V_beacon")}
    for g in groups:
        p = Params(**{f: jnp.asarray(v[g.cells], jnp.float32) for f, v in params.items()})
        d = design(p.alpha_hat, p.K_p, p.eps_P, p.V_A, p.V_D, g.config.N)
        for k in DERIVED:
            derived[k][g.cells] = np.asarray(getattr(d, k))
        derived["V_beacon"][g.cells] = np.asarray(sim.beacon_speed(p, d.V_B))
    for k in DERIVED:
        table[k] = derived[k]
    alpha_V = params["V_A"] / params["V_D"]
    # alpha_hat = alpha_V is no guarantee even where rounding puts 1.2 / 3.0 just below 0.4.
    above = (params["alpha_hat"] > alpha_V) & ~np.isclose(params["alpha_hat"], alpha_V, rtol=1e-9, atol=0.0)
    absolute = params["beacon_speed_abs"] > 0
    slow_enough = np.where(absolute, params["beacon_speed_abs"] <= derived["V_B"],
                           params["beacon_speed"] <= 1.0)
    table["alpha_V"] = alpha_V
    table["V_beacon"] = derived["V_beacon"]
    table["theory_guarantee"] = above & slow_enough
    return table


@dataclasses.dataclass
class SweepReport:
    """What :func:`run_sweep` did (or, for a dry run, would do).

    Attributes:
      name, out_dir: the sweep and its directory (None for a dry run without one).
      cells, episodes, compiles, chunk_size, chunks_total: the plan.
      chunks_done: chunks already on disk when the run started (resume).
      chunks_run: chunks simulated by this call (0 for a dry run).
      devices: e.g. ``"2 x cpu"``, or ``"Ray tasks (local cluster)"``.
      notes: remarks such as a rounded chunk size.
      estimate_s: estimated run time (local dry run only).
      tasks: Ray tasks the run submits (Ray dry run only).
      wall_s: time this call took (real run only).
      table: the cells table (real run only).
    """

    name: str
    out_dir: Path | io.FsPath | None
    cells: int
    episodes: int
    compiles: int
    chunk_size: int
    chunks_total: int
    chunks_done: int
    chunks_run: int
    devices: str
    notes: list
    estimate_s: float | None = None
    tasks: int | None = None
    wall_s: float | None = None
    table: pd.DataFrame | None = None

    def lines(self) -> list:
        """The report as the lines ``jaxherd sweep`` prints."""
        out = [f"sweep {self.name}: {self.cells} cells x {self.episodes // max(self.cells, 1)} episodes "
               f"= {self.episodes} episodes",
               f"{self.compiles} static group(s) (one compile each), {self.chunks_total} chunks of "
               f"{self.chunk_size} on {self.devices}"]
        out += [f"note: {n}" for n in self.notes]
        if self.chunks_done:
            out.append(f"resume: {self.chunks_done} of {self.chunks_total} chunks already in {self.out_dir}")
        if self.estimate_s is not None:
            out.append(f"estimated time: {_duration(self.estimate_s)} "
                       "(calibrated on one chunk; nothing written)")
            if self.estimate_s > WEEK_S:
                out.append("warning: the estimate exceeds a week; fewer episodes per cell or cells, "
                           "or --executor ray on a cluster")
        if self.tasks is not None:
            out.append(f"ray: would submit {self.tasks} tasks (one per chunk not yet written); "
                       "nothing written")
        if self.table is not None:
            t = self.table
            out.append(f"ran {self.chunks_run} chunks in {_duration(self.wall_s)}; overall success rate "
                       f"{t.successes.sum() / t.n.sum():.3f}")
            out.append(f"wrote {self.out_dir}/episodes/ and {self.out_dir}/cells.parquet")
        return out


def run_sweep(spec, out_dir=None, *, chunk_size: int = DEFAULT_CHUNK_SIZE, overwrite: bool = False,
              dry_run: bool = False, progress=False, executor="local", address: str | None = None
              ) -> SweepReport:
    """Run (or resume) a sweep and write its tables.

    Args:
      spec: a TOML path, a spec dict (see :func:`jaxherd.spec.parse_spec`) or a
        :class:`jaxherd.spec.Spec`.
      out_dir: output directory, a local path or a URL that pyarrow understands
        (``s3://bucket/dir``, ``file:///dir``); created if missing, resumed if it
        holds the same spec. Optional for a dry run.
      chunk_size: episodes per compiled batch (capped at the largest static
        group, rounded up to a multiple of the device count).
      overwrite: replace a sweep directory that holds a different spec.
      dry_run: plan and time one calibration chunk (Ray: count the tasks); write nothing.
      progress: False, True (stderr) or a text stream.
      executor: ``"local"`` (this process, every local device), ``"ray"`` (one
        Ray task per chunk) or a :class:`jaxherd.executors.RayExecutor`.
      address: the Ray cluster for ``executor="ray"`` (default: ``RAY_ADDRESS``
        or a new local cluster).

    Returns:
      A :class:`SweepReport`; after a real run its ``table`` is the cells table.

    Raises:
      jaxherd.spec.SpecError: a bad spec (nothing is written).
      SweepDirError: ``out_dir`` holds something else (nothing is written).
      jaxherd.executors.ExecutorError: an unknown executor, or Ray is not installed.
    """
    t_start = time.perf_counter()
    if isinstance(spec, (str, Path)):
        spec = load_spec(spec)
    elif isinstance(spec, dict):
        spec = parse_spec(spec)
    out = io.location(out_dir) if out_dir is not None else None
    if out is None and not dry_run:
        raise ValueError("out_dir: required unless dry_run")
    if isinstance(out, Path):
        try:
            io.probe_directory(out)
        except OSError as err:
            raise SweepDirError(f"--out {out}: cannot create a directory there ({err.strerror})") from None
    runner = executors.resolve(executor, address)
    plan = plan_sweep(spec, chunk_size)
    done = _existing_chunks(out, plan, overwrite) if out is not None else set()
    report = SweepReport(spec.name, out, spec.num_cells, spec.num_episodes, len(plan.groups),
                         plan.chunk_size, plan.num_tasks(), len(done), 0,
                         runner.describe() if runner else f"{plan.num_devices} x {jax.devices()[0].platform}",
                         plan.notes)
    if dry_run:  # counts only: a dry run never lists the chunks
        if runner:
            report.tasks = plan.num_tasks() - len(done)
        else:
            report.estimate_s = _estimate(plan, done)
        return report
    if runner:
        runner.check_address()  # a cluster that does not answer is refused before anything is written
    todo = [(g, k) for g, k in plan.tasks() if chunk_name(g.index, k) not in done]

    stream = sys.stderr if progress is True else progress or None
    bar = Progress(spec.num_episodes, _episodes_in(plan, done), stream, spec.name) if stream else None
    if bar:
        for line in report.lines():
            bar.message(line)
    if overwrite:
        _clear(out)
    # The manifest comes first: a directory holding anything else is never mistaken for a sweep.
    out.mkdir(parents=True, exist_ok=True)
    io.remove_temporaries(out)
    manifest = _manifest(out, plan, len(done), runner.name if runner else "local")
    io.write_bytes(out / "spec.toml", spec.source)
    episodes_dir = out / "episodes"
    episodes_dir.mkdir(exist_ok=True)
    io.remove_temporaries(episodes_dir)

    if runner:
        chunks = runner.run(plan, todo, episodes_dir, write_chunk)
    else:
        chunks = _run_local(plan, todo, episodes_dir)
    for n in chunks:
        report.chunks_run += 1
        manifest["chunks_done"] += 1
        manifest["runs"][-1]["chunks_run"] = report.chunks_run
        io.write_json(out / "manifest.json", manifest)
        if bar:
            bar.update(n)
    if bar:
        bar.close()

    report.table = cells_table(plan, episodes_dir)
    if spec.adversary is not None:
        report.table = adversary_columns(plan, report.table, out / "adversary", bar)
    io.write_parquet(out / "cells.parquet", report.table)
    manifest["ended"] = manifest["runs"][-1]["ended"] = _now()
    io.write_json(out / "manifest.json", manifest)
    report.wall_s = time.perf_counter() - t_start
    return report


def _run_local(plan: Plan, todo: list, episodes_dir):
    """Run ``todo`` on the local devices, the next chunk dispatched before the last one is
    written; yields each chunk's episode count as its file lands."""
    sharding = NamedSharding(Mesh(np.asarray(jax.devices()), ("batch",)), P("batch"))
    pending = None
    for task in [*todo, None]:
        launched = _launch(plan, *task, sharding) if task is not None else None
        if pending is not None:
            yield _finish(plan, pending, episodes_dir)
        pending = launched


def write_chunk(plan: Plan, group: Group, k: int, episodes_dir, devices=None) -> int:
    """Simulate chunk ``k`` of ``group`` and write its file (what one Ray task does).

    Args:
      plan: from :func:`plan_sweep`.
      group, k: the chunk, one of ``plan.tasks()``.
      episodes_dir: ``DIR/episodes``, a :class:`pathlib.Path` or a :class:`jaxherd.io.FsPath`.
      devices: devices to shard the chunk over (default: all); their count must
        divide ``plan.chunk_size``.

    Returns:
      The number of episodes written.
    """
    devices = jax.devices() if devices is None else devices
    sharding = NamedSharding(Mesh(np.asarray(devices), ("batch",)), P("batch"))
    return _finish(plan, _launch(plan, group, k, sharding), episodes_dir)


_keys = jax.jit(jax.vmap(episode_key, in_axes=(None, 0, 0)))


def _run_chunk(plan: Plan, config: Config, cells, episodes, sharding) -> Summary:
    """Dispatch one chunk (asynchronously) on the sharded batch axis."""
    keys = jax.device_put(_keys(np.uint32(plan.spec.seed), cells, episodes), sharding)
    params = jax.device_put(Params(**{f: v[cells] for f, v in plan.params.items()}), sharding)
    return run_batch(keys, config, params, plan.spec.scenario)


def _launch(plan: Plan, group: Group, k: int, sharding):
    cells, episodes, valid = plan.chunk(group, k)
    summary = _run_chunk(plan, group.config, cells, episodes, sharding)
    return group, k, cells[:valid], episodes[:valid], summary


def _finish(plan: Plan, pending, episodes_dir) -> int:
    """Wait for a launched chunk, write its rows; returns the number of episodes."""
    group, k, cells, episodes, summary = pending
    valid = len(cells)
    values = {f: np.asarray(getattr(summary, f))[:valid] for f in Summary._fields}
    rows = plan.cells.drop(columns=list(CELL_ONLY)).iloc[cells].reset_index(drop=True)
    rows.insert(1, "episode", episodes.astype(np.int64))
    rows.insert(2, "seed", np.int64(plan.spec.seed))
    rows["outcome"] = np.asarray(OUTCOMES)[values["outcome"]]
    rows["success"] = values["outcome"] == SUCCESS
    for f in SUMMARY_COLUMNS:
        rows[f] = values[f]
    rows["strategy"] = np.asarray(STRATEGIES)[values["strategy"]]  # the strategy the episode drew
    io.write_parquet(episodes_dir / chunk_name(group.index, k), rows)
    return valid


def cells_table(plan: Plan, episodes_dir) -> pd.DataFrame:
    """The cells table, aggregated from every chunk file under ``episodes_dir``.

    Returns:
      One row per cell: :attr:`Plan.cells` plus ``n``, ``successes``,
      ``success_rate``, ``ci_low``, ``ci_high``, ``<outcome>_rate`` for every
      other outcome, ``median_capture_time`` (over captured episodes) and
      ``median_escort_time`` (over successful episodes).
    """
    ep = io.read_parquet(episodes_dir, columns=["cell", "outcome", "capture_time", "escort_time"])
    cells = plan.cells["cell"]
    counts = pd.crosstab(ep["cell"], ep["outcome"]).reindex(index=cells, columns=list(OUTCOMES), fill_value=0)
    n = counts.sum(axis=1).to_numpy()
    successes = counts["success"].to_numpy()
    table = plan.cells.copy()
    table["n"] = n
    table["successes"] = successes
    with np.errstate(invalid="ignore", divide="ignore"):
        table["success_rate"] = successes / n
        table["ci_low"], table["ci_high"] = wilson_interval(successes, n)
        for name in OUTCOMES[1:]:  # success_rate is above
            table[f"{name}_rate"] = counts[name].to_numpy() / n
    captured = ep[np.isfinite(ep["capture_time"])]
    table["median_capture_time"] = captured.groupby("cell")["capture_time"].median().reindex(cells).to_numpy()
    succeeded = ep[ep["outcome"] == OUTCOMES[SUCCESS]]
    table["median_escort_time"] = succeeded.groupby("cell")["escort_time"].median().reindex(cells).to_numpy()
    return table


ADVERSARY_COLUMNS = ("worst_min_J", "worst_margin", "breach_found", "worst_case_held", "attack_outcome")
"""Cells-table columns of a spec with an ``adversary``."""


def adversary_columns(plan: Plan, table: pd.DataFrame, attack_dir: Path, bar=None) -> pd.DataFrame:
    """Search every cell's worst-case attacker and add its columns to ``table``.

    Each cell runs :func:`jaxherd.adversary.attack_design` from the formation of
    its episode ``(seed, cell, 0)``, the search keyed by that episode's key; the
    result is written to ``attack_dir/cell-CCCCCC.json`` and a rerun reads it
    back (resumable like the chunks). A cell whose episode never reached the
    escort gets NaN margins, ``breach_found`` False and its capture outcome.

    Returns:
      ``table`` with :data:`ADVERSARY_COLUMNS`: ``worst_min_J`` and
      ``worst_margin`` (the worst attack's minimum J and objective margin),
      ``breach_found``, ``worst_case_held`` (the escort started and no breach
      was found: 1 - breach_found where defined) and ``attack_outcome``.
    """
    attack_dir.mkdir(exist_ok=True)
    io.remove_temporaries(attack_dir)
    rows = []
    for g in plan.groups:
        for c in g.cells:
            path = attack_dir / f"cell-{c:06d}.json"
            if not path.exists():
                params = Params(**{f: jnp.asarray(v[c]) for f, v in plan.params.items()})
                try:
                    s = adversary.attack_design(plan.spec.scenario, params, plan.spec.adversary, g.config,
                                                plan.spec.seed, int(c)).summary
                    row = dict(worst_min_J=s["worst_min_J"], worst_margin=s["worst_margin"],
                               breach_found=s["breach_found"], attack_outcome=s["outcome"])
                except ValueError as err:
                    row = dict(worst_min_J=math.nan, worst_margin=math.nan, breach_found=False,
                               attack_outcome=f"no escort: {err}")
                io.write_json(path, row)
                if bar:
                    bar.message(f"cell {c}: worst-case attack {row['attack_outcome']}")
            rows.append((int(c), io.read_json(path)))
    found = pd.DataFrame([r for _, r in rows], index=[c for c, _ in rows]).reindex(table["cell"])
    out = table.copy()
    out["worst_min_J"] = found["worst_min_J"].to_numpy(np.float64)
    out["worst_margin"] = found["worst_margin"].to_numpy(np.float64)
    out["breach_found"] = found["breach_found"].to_numpy(bool)
    escorted = np.isfinite(out["worst_margin"].to_numpy())
    out["worst_case_held"] = np.where(escorted, (~out["breach_found"]).astype(np.float64), np.nan)
    out["attack_outcome"] = found["attack_outcome"].to_numpy()
    return out


def _episodes_in(plan: Plan, names) -> int:
    return sum(plan.chunk(*_parse_chunk_name(plan, name))[2] for name in names)


def _existing_chunks(out, plan: Plan, overwrite: bool) -> set:
    """The chunk files ``out`` already holds for this plan; refuses a foreign directory."""
    if not out.exists():
        return set()
    if not out.is_dir():
        raise SweepDirError(f"--out {out}: exists and is not a directory")
    manifest_path = out / "manifest.json"
    if not manifest_path.exists():
        if any(out.iterdir()):
            raise SweepDirError(f"--out {out}: exists and is not a jaxherd sweep directory "
                                "(no manifest.json); choose another directory")
        return set()
    if overwrite:
        return set()
    old = io.read_json(manifest_path)
    if old.get("spec_hash") != plan.spec.hash:
        raise SweepDirError(f"--out {out}: holds a different sweep ({old.get('spec_name')!r}, another spec); "
                            "pass --overwrite (overwrite=True) to replace it or choose another directory")
    if old.get("chunk_size") != plan.chunk_size:
        size = old.get("chunk_size")
        raise SweepDirError(f"--out {out}: was run with chunk size {size}, this run uses {plan.chunk_size}; "
                            f"resume with --chunk-size {size} or pass --overwrite")
    return {p.name for p in (out / "episodes").glob("part-*.parquet") if _parse_chunk_name(plan, p.name)}


def _clear(out) -> None:
    """Remove what a previous sweep wrote in ``out`` (only jaxherd's own entries)."""
    io.remove_tree(out / "episodes")
    io.remove_tree(out / "adversary")
    for name in ("cells.parquet", "spec.toml", "manifest.json"):
        (out / name).unlink(missing_ok=True)


def _manifest(out, plan: Plan, chunks_done: int, executor: str) -> dict:
    """Start (or continue) ``manifest.json``: versions, devices, spec hash, chunks."""
    path = out / "manifest.json"
    old = io.read_json(path) if path.exists() else {}
    dev = jax.devices()[0]
    run = dict(started=_now(), ended=None, chunks_run=0, executor=executor, devices=jax.device_count(),
               platform=dev.platform,
               device_kind=dev.device_kind, platform_version=dev.client.platform_version,
               jaxherd=jaxherd.__version__, jax=jax.__version__, python=platform.python_version())
    manifest = dict(
        spec_name=plan.spec.name, spec_hash=plan.spec.hash, jaxherd=jaxherd.__version__, jax=jax.__version__,
        jaxlib=jaxlib.__version__,
        platform=dev.platform, device_kind=dev.device_kind, platform_version=dev.client.platform_version,
        devices=jax.device_count(), chunk_size=plan.chunk_size, cells=plan.spec.num_cells,
        episodes=plan.spec.num_episodes, chunks_total=plan.num_tasks(), chunks_done=chunks_done,
        started=old.get("started", run["started"]), ended=None, runs=[*old.get("runs", []), run],
    )
    io.write_json(path, manifest)
    return manifest


def _estimate(plan: Plan, done: set) -> float:
    """Seconds to run every chunk not in ``done``: one compile per group plus
    chunks scaled from a short-horizon calibration of the first chunk to run.
    O(groups + done), whatever the number of chunks."""
    done_in = collections.Counter(_parse_chunk_name(plan, name)[0].index for name in done)
    left = {g.index: plan.num_chunks(g) - done_in[g.index] for g in plan.groups}
    groups = [g for g in plan.groups if left[g.index]]
    if not groups:
        return 0.0
    compile_s, per_period = _calibrate(plan, groups[0])
    return len(groups) * compile_s + sum(per_period * g.config.horizon * left[g.index] for g in groups)


def _calibrate(plan: Plan, group: Group) -> tuple[float, float]:
    """``(compile seconds, seconds per control period of one chunk)``: chunk 0 of
    ``group`` run twice at a horizon of at most :data:`CALIBRATION_HORIZON`."""
    cal = dataclasses.replace(group.config, horizon=min(group.config.horizon, CALIBRATION_HORIZON))
    cells, episodes, _ = plan.chunk(group, 0)
    sharding = NamedSharding(Mesh(np.asarray(jax.devices()), ("batch",)), P("batch"))
    t0 = time.perf_counter()
    jax.block_until_ready(_run_chunk(plan, cal, cells, episodes, sharding))
    t1 = time.perf_counter()
    jax.block_until_ready(_run_chunk(plan, cal, cells, episodes, sharding))
    t2 = time.perf_counter()
    return max(t1 - t0 - (t2 - t1), 0.0), (t2 - t1) / cal.horizon


def replay(row) -> dict:
    """Simulate one episodes-table row again, bit for bit.

    The row's episode (its key from ``seed``, ``cell`` and ``episode`` alone)
    runs through :func:`jaxherd.batch.run_batch`, as in the sweep.

    Args:
      row: a mapping (e.g. a pandas row) with ``seed``, ``cell``, ``episode``,
        ``scenario``, the static settings (``N``, ``controller``, ``horizon``,
        ``dt``, ...) and the traced parameters by name.

    Returns:
      ``{summary field: numpy scalar}`` with ``outcome`` and ``strategy`` as names.
    """
    config = Config(**{k: getattr(row[k], "item", lambda v=row[k]: v)() for k in STATIC_KEYS if k in row})
    values = {k: row[k] for k in Params._fields if k in row}
    if not any(k.startswith("w_") for k in values):  # the drawn strategy, one-hot: the same draw
        values["strategy"] = row["strategy"]
    params = make_params(**traced_overrides(values, row["scenario"]))
    key = episode_key(int(row["seed"]), int(row["cell"]), int(row["episode"]))
    summary = run_batch(key[None], config, broadcast_params(params, 1), row["scenario"])
    out = {f: np.asarray(getattr(summary, f))[0] for f in Summary._fields}
    out["outcome"] = OUTCOMES[int(out["outcome"])]
    out["strategy"] = STRATEGIES[int(out["strategy"])]
    return out


def replay_command(row) -> str:
    """The ``jaxherd run`` command that replays one episodes-table row.

    ``jaxherd run`` computes the episode in the same lane shape as the sweep
    (:func:`jaxherd.batch.record_episode`), so it reproduces the row exactly.

    Args:
      row: a mapping (e.g. a pandas row) with ``seed``, ``cell``, ``episode``,
        ``scenario``, the replay statics and the traced parameters.

    Raises:
      ValueError: the row has a static setting ``jaxherd run`` cannot set.
    """
    default = Config()
    extra = [k for k in STATIC_KEYS if k in row and k not in ("N", "controller", "horizon", "dt")]
    if extra:
        raise ValueError(f"{extra[0]}: jaxherd run cannot set it; "
                         "replay with jaxherd.batch.simulate(config=...)")
    parts = ["jaxherd run", f"--scenario {row['scenario']}", f"--seed {row['seed']}", f"--cell {row['cell']}",
             f"--episode {row['episode']}", f"--N {row['N']}", f"--controller {row['controller']}"]
    if row["horizon"] != default.horizon:
        parts.append(f"--horizon {row['horizon']}")
    if row["dt"] != default.dt:
        parts.append(f"--dt {row['dt']!r}")
    for name in Params._fields:
        if name in row:
            value = row[name]
            if np.ndim(value):
                text = "[" + ",".join(repr(float(v)) for v in value) + "]"
            else:
                text = repr(float(value))
            parts.append(f"--set {name}={text}")
    return " ".join(parts)


class Progress:
    """Episodes done, rate and ETA on a text stream.

    On a terminal one line redrawn with ``\\r``; otherwise a plain line every
    ``interval`` seconds and at the end.
    """

    def __init__(self, total: int, done: int = 0, stream=None, label: str = "sweep",
                 interval: float = 10.0, clock=time.monotonic):
        self.total, self.done, self.start_done = total, done, done
        self.stream = sys.stderr if stream is None else stream
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.label, self.interval, self.clock = label, interval, clock
        self.t0 = self.last = clock()
        self.width = 0  # longest line drawn: a shorter redraw pads over it
        self.shown = None  # episodes done in the last plain line

    def message(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def update(self, n: int) -> None:
        self.done += n
        now = self.clock()
        if self.tty:
            self.redraw(self.line(now))
        elif now - self.last >= self.interval:
            self.plain(now)

    def close(self) -> None:
        if self.tty:
            self.redraw(self.line(self.clock()))
            self.stream.write("\n")
        elif self.shown != self.done:
            self.plain(self.clock())

    def plain(self, now: float) -> None:
        self.message(self.line(now))
        self.last, self.shown = now, self.done

    def redraw(self, line: str) -> None:
        self.width = max(self.width, len(line))
        self.stream.write("\r" + line.ljust(self.width))
        self.stream.flush()

    def line(self, now: float) -> str:
        """``label [bar] done/total episodes, rate, ETA`` at clock time ``now``."""
        elapsed = now - self.t0
        rate = (self.done - self.start_done) / elapsed if elapsed > 0 else 0.0
        left = self.total - self.done
        eta = _duration(left / rate) if rate > 0 else "?"
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * round(30 * frac)
        return (f"{self.label} [{bar:<30}] {self.done}/{self.total} episodes ({100 * frac:.0f}%), "
                f"{rate:.1f} episodes/s, ETA {eta}")


def _duration(seconds: float) -> str:
    seconds = round(seconds)
    if seconds < 60:
        return f"{seconds} s"
    minutes, s = divmod(seconds, 60)
    if minutes < 60:
        return f"{minutes} min {s:02d} s"
    hours = minutes // 60
    if hours < 48:
        return f"{hours} h {minutes % 60:02d} min"
    return f"{hours // 24} d {hours % 24:02d} h"


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
