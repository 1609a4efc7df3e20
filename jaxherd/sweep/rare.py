"""``[sweep] rare = {event = "breach", particles = ..., repeats = ...}``: every cell's rare-event
probability by splitting (:mod:`jaxherd.splitting`; ``method = "subset"``: by subset simulation),
as cells-table columns.

After the sweep's chunks, every cell is one :class:`jaxherd.splitting.run.RareCell`
(its scenario, config and parameters; its episode keys ``(seed, key cell, i)``
as the sweep's), in ``DIR/rare/cell-NNNNNN/`` (``jaxherd rare``'s directory:
``run.json``, checkpoints per level, ``summary.json``, ``failures.json``, which
``jaxherd rare --replay`` draws). Its units (every repeat of every split stratum,
every Monte-Carlo stratum) are independent, so all the cells' units run through
the sweep's executor at once: in this process a cell's units together (the repeats
of a stratum in lockstep, their levels in one lane batch), or one Ray task each. A sweep
killed at any point resumes from each repeat's last level, with the same bits.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxherd import executors
from jaxherd.splitting import run as rare_run
from jaxherd.splitting.run import RareSettings
from jaxherd.types import pack_params
from jaxherd.validate import ConfigError

RARE_COLUMNS = ("p_hat", "p_low", "p_high", "rare_env_steps", "levels")
"""Cells-table columns of a spec with ``rare``: the cell's estimate and 95 % interval, the
env-steps splitting and its Monte-Carlo strata spent, and the mean levels of a repeat."""


def cell_jobs(plan, settings: RareSettings, rare_dir: Path | None) -> list:
    """``(cell, RareCell)`` of every cell in order (:class:`jaxherd.splitting.run.RareCell`;
    ``rare_dir`` None: no directories).

    Raises:
      ConfigError: a cell with no stratum to split (one line, naming the cell).
    """
    jobs = []
    for g in plan.groups:
        for c in g.cells:
            c = int(c)
            values = {f: np.asarray(v[c]) for f, v in plan.params.items()}
            try:
                jobs.append((c, rare_run.rare_cell(
                    plan.spec.scenario, g.config, pack_params(values), settings.event,
                    particles=settings.particles, quantile=settings.quantile, repeats=settings.repeats,
                    max_levels=settings.max_levels, floor=settings.floor, stop_below=settings.stop_below,
                    mc_episodes=settings.mc_episodes, seed=plan.spec.seed, cell=int(plan.key_cells[c]),
                    lanes=plan.lanes, score=settings.score, method=settings.method, accept=settings.accept,
                    moves=settings.moves, key_moves=settings.key_moves, first=settings.first,
                    min_lineages=settings.min_lineages, others=settings.others,
                    latent_noise=settings.latent_noise,
                    latent_layout=settings.latent_layout,
                    out=None if rare_dir is None else Path(rare_dir) / f"cell-{c:06d}",
                    overrides={f: v.tolist() for f, v in values.items()})))
            except ConfigError as err:
                raise ConfigError(f"rare: cell {c}: {err}") from None
    return sorted(jobs, key=lambda cj: cj[0])


def _units(item) -> dict:
    job, units, progress = item
    return job.run_units(units, progress)


def rare_columns(plan, table, settings: RareSettings, rare_dir: Path, runner, message=None):
    """Every cell's splitting estimate, as :data:`RARE_COLUMNS` of ``table`` (the cells table).

    In this process a cell's units run together (the repeats of a stratum in lockstep,
    :meth:`jaxherd.splitting.run.RareCell.run_units`); on Ray each unit is a task.
    ``message``: called with one line per level (a local run) or per finished repeat
    (Ray), e.g. the progress bar's.
    """
    rare_dir.mkdir(exist_ok=True)
    jobs = cell_jobs(plan, settings, rare_dir)
    for _, job in jobs:
        job.claim()
    local = isinstance(runner, executors.LocalExecutor)
    if local:
        items = [(c, job, tuple(job.units())) for c, job in jobs]
    else:
        items = [(c, job, (unit,)) for c, job in jobs for unit in job.units()]
    # In this process a unit reports every level; a Ray task its end (the callable stays here).
    args = [(job, units, _prefixed(message, c) if local else None) for c, job, units in items]
    results = {}
    for i, result in runner.map(_units, args):
        c, _, units = items[i]
        results[i] = result
        if message and not local:
            message(f"rare: cell {c} {units[0].strategy} repeat {units[0].repeat} done")
    rows = {}
    for c, job in jobs:
        mine = {u: r for i, item in enumerate(items) if item[0] == c for u, r in results[i].items()}
        s = job.report(mine).summary
        rows[c] = dict(p_hat=s["p_hat"], p_low=s["p_low"], p_high=s["p_high"], rare_env_steps=s["env_steps"],
                       levels=s["levels"])
    out = table.copy()
    for name in RARE_COLUMNS:
        out[name] = [rows[int(c)][name] for c in table["cell"]]
    return out


def _prefixed(message, c: int):
    return None if message is None else (lambda line: message(f"rare: cell {c} {line}"))
