"""Generalised adaptive multilevel splitting (AMS), over any :class:`System`.

The estimator of Cérou & Guyader (2007) in the generalised, unbiased form of
Bréhier, Lelièvre & Rousset (2016), written for a *score* that is a running
minimum: a particle's score is the smallest per-period value along its path,
and the event is a score ``<= 0``.

One repeat, with ``N`` particles and ``k = max(1, floor(quantile * N))``:

1. Draw ``N`` root particles and run each to its end.
2. The level ``L`` is the ``k``-th largest score. If ``L <= 0`` the level has
   reached the event: stop. Otherwise every particle with score ``>= L`` is
   killed (``K >= k`` of them where scores tie: the generalised rule) and the
   estimate is multiplied by ``1 - K / N``; if all ``N`` are killed the
   estimate is 0 (extinction).
3. Each killed particle is replaced by a copy of a survivor (drawn uniformly)
   at the first branch point at or after the period at which the
   survivor's running score fell below ``L``, continued from there with a
   fresh key, and run to its end. A branch point (``Extension.fresh``) is
   a period after which the path draws anew: where a system draws only now
   and then (the attacker's heading segments), a copy branched between two
   draws would repeat its parent until the next one. Splitting the chain
   observed at its branch points, with the running score in its state, is
   the same algorithm on a coarser time: still unbiased, without the copies.

The estimate is ``prod_j (1 - K_j / N) * (share of the final particles with
score <= 0)``, unbiased for the event's probability (the product with the
final share is a martingale in the iterations, so stopping after
``max_levels`` keeps it unbiased; only its variance is then larger).

A :class:`System` gives the particles: its ``roots`` draws root states, its
``extend`` continues states from their period to the end. The driver here is
NumPy on the host and calls nothing else, so a toy with an exact answer
(:mod:`jaxherd.splitting.toy`) and the episodes (:mod:`jaxherd.splitting.episodes`)
run through the same code.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np

from jaxherd.validate import ConfigError


class Extension(NamedTuple):
    """What :meth:`System.extend` returns for ``n`` lanes."""

    branch: Any  # the states at period ``cut`` (a pytree of [n, ...] NumPy arrays)
    path: np.ndarray  # [n, horizon] per-period score, +inf where a lane did not step
    steps: np.ndarray  # [n] periods stepped (env-steps)
    final: Any  # the states at the end (a pytree of [n, ...] NumPy arrays)
    fresh: np.ndarray  # [n, horizon] bool: after period t the next draw is new (a branch point)


class System(Protocol):
    """What the estimator needs of a simulation. Keys are ``uint32 [2]`` words.

    Attributes:
      horizon: the number of periods of a path.
    """

    horizon: int

    def roots(self, ids: np.ndarray) -> tuple[Any, np.ndarray]:
        """Root particles ``ids [n]``: their states at period 0 and their keys ``[n, 2]``."""

    def extend(self, states, keys: np.ndarray, cut: np.ndarray, new_keys: np.ndarray) -> Extension:
        """Run ``states`` (each at its own period) to their end.

        A lane steps with ``keys`` while its period is below ``cut [n]``, and
        with ``new_keys`` from there; its state at period ``cut`` is the
        branch state. ``path[i, t]`` is the score of period ``t`` (the
        ``t + 1``-th), for every period the lane stepped; ``fresh[i, t]``
        says whether the state after it is a branch point: the next period
        draws from the key (where a key changed elsewhere, the path would be
        the same until the next branch point), or the path has ended.
        """


def in_lanes(fn, lanes: int, states, keys, cut, new_keys) -> Extension:
    """:meth:`System.extend` by a compiled ``fn`` of a fixed lane count.

    The ``n`` lanes asked for run in chunks of ``lanes`` (the last padded by
    repeating its first lane), so one program serves every ``n`` and a lane's
    result does not depend on how many others run beside it.

    Args:
      fn: ``(states, keys, cut, new_keys) -> (branch, path, steps, final, fresh)`` on ``lanes``
        lanes (JAX arrays in and out).
    """
    import jax
    import jax.numpy as jnp

    n = len(keys)
    parts = []
    for lo in range(0, n, lanes):
        idx = np.arange(lo, lo + lanes)
        idx = np.where(idx < n, idx, lo)
        args = jax.tree.map(lambda a, idx=idx: jnp.asarray(np.asarray(a)[idx]), (states, keys, cut, new_keys))
        out = jax.tree.map(np.asarray, fn(*args))
        m = min(lanes, n - lo)
        parts.append(jax.tree.map(lambda a, m=m: a[:m], out))
    return Extension(*jax.tree.map(lambda *a: np.concatenate(a), *parts))


@dataclasses.dataclass(frozen=True)
class AMSSettings:
    """Settings of one splitting estimate.

    Attributes:
      particles: particles per repeat, >= 2.
      quantile: the share of particles killed per level, in (0, 1).
      repeats: independent repeats (the interval comes from their spread), >= 1.
      max_levels: the most levels a repeat runs, >= 1.
      floor: the smallest probability the run must be able to resolve: refused
        when ``max_levels`` levels at ``quantile`` cannot reach it.
      stop_below: stop a repeat once the 95 % upper bound of the probability
        of reaching its current level is below this (0: never).
      seed: root of every draw (roots, parents, keys).
    """

    particles: int = 100
    quantile: float = 0.1
    repeats: int = 10
    max_levels: int = 2000
    floor: float = 1e-9
    stop_below: float = 0.0
    seed: int = 0

    def __post_init__(self):
        if not isinstance(self.particles, int) or self.particles < 2:
            raise ConfigError(f"particles: must be an integer >= 2, got {self.particles!r}")
        if not 0.0 < self.quantile < 1.0:
            raise ConfigError(f"quantile: must be in (0, 1), got {self.quantile!r}")
        if not isinstance(self.repeats, int) or self.repeats < 1:
            raise ConfigError(f"repeats: must be an integer >= 1, got {self.repeats!r}")
        if not isinstance(self.max_levels, int) or self.max_levels < 1:
            raise ConfigError(f"max_levels: must be an integer >= 1, got {self.max_levels!r}")
        if not 0.0 < self.floor < 1.0:
            raise ConfigError(f"floor: must be in (0, 1), got {self.floor!r}")
        if not 0.0 <= self.stop_below < 1.0:
            raise ConfigError(f"stop_below: must be in [0, 1), got {self.stop_below!r}")
        reach = (1.0 - self.kill / self.particles) ** self.max_levels
        if reach > self.floor:
            raise ConfigError(f"max_levels: {self.max_levels} levels killing {self.kill} of {self.particles} "
                              f"reach at most {reach:.3g}, above floor {self.floor:g}: the budget cannot "
                              f"reach the event")

    @property
    def kill(self) -> int:
        """``k``: the particles killed per level, ties aside."""
        return max(1, min(self.particles - 1, int(math.floor(self.quantile * self.particles))))


def branch_cut(path: np.ndarray, fresh: np.ndarray, level: float) -> np.ndarray:
    """``[n]``: the number of periods after which each row branches: the first branch
    point (``fresh [n, T]``) at or after the first period with a score ``< level``
    in ``path [n, T]`` (every row must get below it, and its last period is a branch point)."""
    t = np.arange(path.shape[1])[None]
    below = np.argmax(path < level, axis=1)[:, None]
    return np.argmax(fresh & (t >= below), axis=1) + 1


def relative_variance(levels: int, kill_share: float, final_share: float, particles: int) -> float:
    """Asymptotic relative variance ``Var(p_hat) / p^2`` of one repeat (Cérou, Del Moral,
    Furon & Guyader 2012): ``(J q / (1 - q) + (1 - r) / r) / N`` for ``J`` levels killing
    a share ``q`` and a final share ``r`` at the event; inf where ``r = 0``."""
    if final_share <= 0:
        return math.inf
    return (levels * kill_share / (1 - kill_share) + (1 - final_share) / final_share) / particles


@dataclasses.dataclass
class _Run:
    """The state of one repeat between levels (what a checkpoint holds)."""

    level: int
    log_weight: float
    killed: list
    thresholds: list
    root: np.ndarray  # [N] root id
    keys: np.ndarray  # [N, 2] the key each particle steps with from its base period
    base: np.ndarray  # [N] period of its stored state
    branches: list  # N lists of (period, [k0, k1])
    states: Any  # pytree of [N, ...]
    path: np.ndarray  # [N, T]
    fresh: np.ndarray  # [N, T] bool
    env_steps: int
    resim_steps: int
    stop: str = ""


def _take(tree, idx):
    import jax

    return jax.tree.map(lambda a: np.asarray(a)[idx], tree)


def _put(tree, idx, values):
    import jax

    def put(a, v):
        a = np.array(a)
        a[idx] = v
        return a
    return jax.tree.map(put, tree, values)


def _start(settings: AMSSettings, ids, keys, ext: Extension) -> _Run:
    """A repeat at level 0: its roots ``ids`` (keys ``keys``) extended to their end (``ext``)."""
    n = settings.particles
    steps = int(ext.steps.sum())
    return _Run(level=0, log_weight=0.0, killed=[], thresholds=[], root=np.array(ids),
                keys=np.array(keys, np.uint32), base=np.zeros(n, np.int64),
                branches=[[] for _ in range(n)], states=ext.branch,
                path=np.array(ext.path), fresh=np.array(ext.fresh), env_steps=steps, resim_steps=steps)


def _upper95(run: _Run, settings: AMSSettings) -> float:
    """One-sided 95 % upper bound of the probability of reaching the current level (the last
    level an extinct repeat reached: its weight before the extinction)."""
    if not run.killed:
        return 1.0
    q = float(np.mean(run.killed)) / settings.particles
    rel = math.sqrt(len(run.killed) * q / (1 - q) / settings.particles)
    log_weight = 0.0
    for k in run.killed:  # run.log_weight, summed in its order, but not -inf after an extinction
        log_weight += math.log1p(-k / settings.particles)
    return min(1.0, math.exp(log_weight + 1.645 * rel))


class _Request(NamedTuple):
    """One level's extension of a repeat: its killed particles re-drawn from survivors."""

    level: float
    dead: np.ndarray  # [K] the killed particles
    parents: np.ndarray  # [K] the survivor each copies
    cut: np.ndarray  # [K] the period each branches at
    new_keys: np.ndarray  # [K, 2] the key each continues with


def _plan(settings: AMSSettings, repeat: int, run: _Run) -> _Request | None:
    """The next level's request, or None once the repeat is done (``run.stop`` says why)."""
    n = settings.particles
    score = run.path.min(axis=1)
    level = float(np.sort(score)[::-1][settings.kill - 1])
    if level <= 0:
        run.stop = "event"
        return None
    dead = np.flatnonzero(score >= level)
    if dead.size == n:
        run.stop = "extinct"
        run.log_weight = -math.inf
        return None
    live = np.flatnonzero(score < level)
    rng = np.random.default_rng([settings.seed, repeat, run.level])
    parents = live[rng.integers(0, live.size, dead.size)]
    new_keys = rng.integers(0, 2**32, (dead.size, 2), dtype=np.uint64).astype(np.uint32)
    cut = branch_cut(run.path[parents], run.fresh[parents], level)
    return _Request(level, dead, parents, cut.astype(np.int32), new_keys)


def _apply(settings: AMSSettings, run: _Run, req: _Request, ext: Extension, horizon: int) -> None:
    """The level of ``req`` with its extension ``ext``; sets ``run.stop`` where the repeat ends there."""
    n = settings.particles
    dead, parents, cut, new_keys = req.dead, req.parents, req.cut, req.new_keys
    skipped = int(run.base[parents].sum())
    t = np.arange(horizon)
    prefix = t[None] < cut[:, None]
    path = np.where(prefix, run.path[parents], ext.path)
    run.fresh[dead] = np.where(prefix, run.fresh[parents], ext.fresh)
    run.states = _put(run.states, dead, ext.branch)
    run.path[dead] = path
    run.keys[dead] = new_keys
    run.root[dead] = run.root[parents]
    run.base[dead] = cut
    run.branches = list(run.branches)
    for i, p, c, k in zip(dead, parents, cut, new_keys, strict=True):
        run.branches[i] = [*run.branches[p], (int(c), [int(k[0]), int(k[1])])]
    run.env_steps += int(ext.steps.sum())
    # Re-simulating each clone from its root would also step the periods before its parent's state.
    run.resim_steps += int(ext.steps.sum()) + skipped
    run.log_weight += math.log1p(-dead.size / n)
    run.killed.append(int(dead.size))
    run.thresholds.append(req.level)
    run.level += 1
    if run.level >= settings.max_levels:
        run.stop = "max_levels"
    elif settings.stop_below > 0 and _upper95(run, settings) < settings.stop_below:
        run.stop = "below"


def _extend_together(system: System, parts: list, remaining=None) -> list[Extension]:
    """``System.extend`` of several ``(states, keys, cut, new_keys)`` parts in one call, split back.

    ``remaining`` (one ``[n]`` array per part, optional): each lane's expected periods to
    its end. The lanes then run longest first, so lanes of like length share a chunk of
    :func:`in_lanes` (a chunk runs until its longest lane ends); a lane's result does not
    depend on its place, so the order changes the time, not the bits.
    """
    joined = [_concat([p[i] for p in parts]) for i in range(4)]
    order = np.arange(len(joined[1])) if remaining is None else np.argsort(-np.concatenate(remaining),
                                                                           kind="stable")
    ext = system.extend(*_take(tuple(joined), order))
    ext = Extension(*_take(tuple(ext), np.argsort(order)))
    bounds = np.cumsum([0] + [len(p[1]) for p in parts])
    return [Extension(*_take(tuple(ext), slice(lo, hi)))
            for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]


def _ends(path: np.ndarray) -> np.ndarray:
    """``[n]``: one past the last period of each row of ``path [n, T]`` with a finite score."""
    finite = np.isfinite(path)
    return np.where(finite.any(axis=1), path.shape[1] - np.argmax(finite[:, ::-1], axis=1), 0)


def _concat(trees):
    import jax

    return jax.tree.map(lambda *a: np.concatenate([np.asarray(x) for x in a]), *trees)


class Particle(NamedTuple):
    """A particle in replayable form: its root and its branchings."""

    root: int
    branches: list  # [(period, [k0, k1]), ...]: from ``period`` on, the key is ``[k0, k1]``
    score: float


def _result(run: _Run, settings: AMSSettings) -> dict:
    score = run.path.min(axis=1)
    hit = score <= 0
    share = float(np.mean(hit))
    p_hat = math.exp(run.log_weight) * share if math.isfinite(run.log_weight) else 0.0
    q = float(np.mean(run.killed)) / settings.particles if run.killed else 0.0
    failures = [Particle(int(run.root[i]), run.branches[i], float(score[i]))._asdict()
                for i in np.flatnonzero(hit)]
    return dict(p_hat=p_hat, levels=run.level, stop=run.stop, final_share=share,
                reach_upper95=_upper95(run, settings),
                rel_var=relative_variance(run.level, q, share, settings.particles),
                env_steps=run.env_steps, resim_env_steps=run.resim_steps,
                thresholds=run.thresholds, killed=run.killed, failures=failures)


def run_repeat(system: System, settings: AMSSettings, repeat: int, checkpoint: Path | None = None,
               progress: Callable[[str], None] | None = None) -> dict:
    """One repeat of the estimator, checkpointed after each level.

    Args:
      system: the particles (:class:`System`).
      settings: :class:`AMSSettings`.
      repeat: the repeat's index (its roots are ``repeat * N .. (repeat + 1) * N - 1``
        and its draws are seeded by ``(seed, repeat, level)``, so a repeat is
        the same whether run alone, resumed or beside others).
      checkpoint: a file to resume from and write after each level (None: none).
      progress: called with one line per level.

    Returns:
      ``{p_hat, levels, stop, final_share, reach_upper95, rel_var, env_steps,
      resim_env_steps, thresholds, killed, failures}``; ``stop`` is ``event``
      (the level reached the event), ``extinct`` (every particle tied: 0),
      ``max_levels`` or ``below`` (:attr:`AMSSettings.stop_below` held).
    """
    return run_repeats(system, settings, [repeat], [checkpoint], progress)[0]


def run_repeats(system: System, settings: AMSSettings, repeats, checkpoints=None,
                progress: Callable[[str], None] | None = None) -> list[dict]:
    """Several repeats of one system in lockstep: :func:`run_repeat` of each, with the same bits.

    Every level, the killed particles of all the repeats still running are extended in
    one :meth:`System.extend` call (and their roots in one), so a level's few particles
    share a lane batch with the other repeats' instead of filling one alone. A lane's
    result does not depend on the lanes beside it (:func:`in_lanes`), and each repeat
    draws from ``(seed, repeat, level)`` alone, so a repeat's bits stay a function of
    its index, whichever repeats run beside it.

    Args:
      repeats: the repeats' indices.
      checkpoints: a file per repeat (None: none), as :func:`run_repeat`'s.

    Returns:
      :func:`run_repeat`'s result of each repeat, in order.
    """
    repeats = list(repeats)
    checkpoints = [None] * len(repeats) if checkpoints is None else list(checkpoints)
    runs = load_runs(checkpoints)
    fresh = [i for i, run in enumerate(runs) if run is None]
    if fresh:
        n = settings.particles
        ids = [repeats[i] * n + np.arange(n) for i in fresh]
        roots = [system.roots(x) for x in ids]
        exts = _extend_together(system, [(st, k, np.zeros(n, np.int32), k) for st, k in roots])
        for i, x, (_, k), ext in zip(fresh, ids, roots, exts, strict=True):
            runs[i] = _start(settings, x, k, ext)
            save_run(checkpoints[i], runs[i])
    while True:
        reqs = [(i, _plan(settings, repeats[i], run)) for i, run in enumerate(runs) if not run.stop]
        reqs = [(i, req) for i, req in reqs if req is not None]
        if not reqs:
            break
        parts = [(_take(runs[i].states, req.parents), runs[i].keys[req.parents], req.cut, req.new_keys)
                 for i, req in reqs]
        # A clone is expected to last about as long as its parent did after the branch.
        remaining = [_ends(runs[i].path[req.parents]) - req.cut for i, req in reqs]
        for (i, req), ext in zip(reqs, _extend_together(system, parts, remaining), strict=True):
            run = runs[i]
            _apply(settings, run, req, ext, system.horizon)
            if not run.stop:
                save_run(checkpoints[i], run)
                if progress is not None:
                    progress(f"repeat {repeats[i]} level {run.level}: L = {run.thresholds[-1]:.4g}, "
                             f"killed {run.killed[-1]}, P(reach) = {math.exp(run.log_weight):.3g}, "
                             f"env-steps {run.env_steps}")
    for run, checkpoint in zip(runs, checkpoints, strict=True):
        save_run(checkpoint, run)
    return [_result(run, settings) for run in runs]


def load_runs(checkpoints) -> list:
    """Each repeat's state from its checkpoint, None where there is none (no file, or no path)."""
    runs = []
    for checkpoint in checkpoints:
        run = None
        if checkpoint is not None and checkpoint.exists():
            with open(checkpoint, "rb") as f:
                run = pickle.load(f)
        runs.append(run)
    return runs


def save_run(path: Path | None, run) -> None:
    """Write a repeat's state (any picklable run) to its checkpoint ``path``, atomically; None: nothing."""
    if path is None:
        return
    from jaxherd import io

    io.write_bytes(path, pickle.dumps(run))  # atomic: a process killed mid-write leaves the last level


def combine(results: list[dict], settings: AMSSettings) -> dict:
    """The estimate of independent repeats, with two 95 % intervals.

    ``p_low, p_high``: the mean of the repeats plus or minus Student's t at
    ``R - 1`` degrees of freedom times their standard error (needs ``R >= 2``;
    the low end floored at 0), the high end at least ``extinct_reach``: the
    largest 95 % upper bound of the probability of the level an extinct repeat
    reached (an extinct repeat estimates 0, but it bounds the event only by
    the levels it passed). ``asym_low, asym_high``: the mean times
    ``exp(-+ 1.96 sigma)``, ``sigma^2`` the mean asymptotic relative variance
    of a repeat over ``R`` (:func:`relative_variance`). ``below``: every repeat
    stopped by :attr:`AMSSettings.stop_below`.
    """
    from scipy import stats

    p = np.array([r["p_hat"] for r in results])
    mean = float(p.mean())
    if len(p) >= 2:
        half = float(stats.t.ppf(0.975, len(p) - 1) * p.std(ddof=1) / math.sqrt(len(p)))
        low, high = max(0.0, mean - half), mean + half
    else:
        low, high = math.nan, math.nan
    extinct = max((r["reach_upper95"] for r in results if r["stop"] == "extinct"), default=0.0)
    high = max(high, extinct)
    rel = float(np.mean([r["rel_var"] for r in results])) / len(p)
    sigma = math.sqrt(rel) if math.isfinite(rel) else math.inf
    return dict(p_hat=mean, p_low=low, p_high=high,
                asym_low=mean * math.exp(-1.96 * sigma), asym_high=mean * math.exp(1.96 * sigma),
                repeats=len(p), particles=settings.particles, kill=settings.kill,
                levels=float(np.mean([r["levels"] for r in results])),
                env_steps=int(sum(r["env_steps"] for r in results)),
                resim_env_steps=int(sum(r["resim_env_steps"] for r in results)),
                below=all(r["stop"] == "below" for r in results), extinct_reach=extinct,
                stops=sorted({r["stop"] for r in results}), p_hats=p.tolist())


def estimate(system: System, settings: AMSSettings, out: Path | None = None,
             progress: Callable[[str], None] | None = None, tag: str = "") -> tuple[dict, list[dict]]:
    """Every repeat of ``settings`` (resumed from ``out`` where checkpointed) and their combination.

    Returns:
      ``(combined, repeats)``: :func:`combine` and each repeat's :func:`run_repeat`.
    """
    results = []
    for r in range(settings.repeats):
        checkpoint = None if out is None else Path(out) / f"{tag}repeat{r:04d}.pkl"
        results.append(run_repeat(system, settings, r, checkpoint, progress))
    return combine(results, settings), results
