"""Subset simulation over any :class:`LatentSystem`: a whole episode as a function of a latent vector.

The estimator of Au & Beck (2001, *Estimation of small failure probabilities in
high dimensions by subset simulation*, Probab. Eng. Mech. 16(4)), with the
preconditioned Crank-Nicolson proposal and the per-level adaptation of its
spread of Papaioannou, Betz, Zwirglmaier & Straub (2015, *MCMC algorithms for
subset simulation*, Probab. Eng. Mech. 41). A sample is ``(key, z)``: a key
(``uint32 [2]``) and a standard-normal vector ``z [dim]``; the system maps it to
its episode's final score, ``<= 0`` exactly when the event happened. Nothing is
branched: every move re-simulates the whole episode, so an early draw can change
and the score moves with ``z``.

One repeat, with ``N`` samples a level and ``p0`` (``quantile``), ``Ns = N p0`` seeds:

1. Level 0: ``N0`` samples (``N`` unless :attr:`SubsetSettings.first`), keys of root ids
   ``repeat * N0 .. (repeat + 1) * N0 - 1`` (:meth:`LatentSystem.keys`), ``z`` i.i.d. standard
   normal. Where ``N0 > N`` they are drawn ``N`` at a time and only the lowest ``Ns`` (with
   ties) kept: its threshold is their ``Ns``-th lowest score and its share ``Ns / N0``.
2. The threshold ``b`` is the ``Ns``-th smallest score of the level. If
   ``b <= 0`` the repeat ends: ``P = prod_k c_k * (share of the level's samples
   with score <= 0)``. Otherwise the level's conditional probability is
   ``c = share of its samples with score <= b``: ``p0``, or more where scores tie
   at ``b`` (the estimator uses the share). The ``Ns`` seeds are drawn uniformly
   from the samples with score ``<= b`` (the ``Ns`` lowest where no score ties at
   ``b``), so the samples at ``b`` are not under-represented. The repeat ends as
   ``stalled`` where the threshold is not below the last one: at least
   ``N - Ns + 1`` samples tie at the last threshold.
3. Each seed starts a chain; the chains' lengths (the seed counted) add up to
   ``N`` (``N / Ns`` each where that divides, else the first ``N mod Ns`` chains
   one longer). A move keeps the chain's key and proposes
   ``z' = rho z + sqrt(1 - rho^2) xi``, ``xi`` standard normal, accepted iff
   ``score(key, z') <= b`` (else the chain repeats its sample). The proposal is
   reversible for the standard normal, so the chain leaves the law of ``z``
   given the key and ``score <= b`` invariant; whatever the key alone drives
   stays fixed along a chain and is fresh across level 0's samples. All chains
   of a level (of every repeat running in lockstep) move in one
   :meth:`LatentSystem.evaluate` call per move.
4. The spread ``sigma = sqrt(1 - rho^2)`` of level ``k + 1`` is level ``k``'s
   times ``exp(GAIN (a_k - accept))`` (GAIN = 1), ``a_k`` its acceptance
   rate (of the local moves that can change the score: below), at most 1 (0.6 at the first level):
   toward the target acceptance ``accept`` (0.4), fixed within a level so
   each level's kernel is one Metropolis kernel.

**Local moves** (``moves = "local"``, where the system's :class:`Evaluation`
gives ``first_use``, the period each coordinate of ``z`` is first read at):
move ``m`` of a chain draws a cut period ``tau`` uniform on ``{0, ..., T - 1}``,
``T`` one more than the latest period at which any of the level's seeds first
reads a coordinate, and proposes the pCN move above on ``A = {j : first_use_j
>= tau}`` only, every other coordinate kept. So the proposal's episode is the
sample's up to ``tau``, and from ``tau`` on it is a fresh path (``sigma = 1``)
or a perturbed one (``sigma < 1``), the way a branching in splitting redraws a
future, where a global move redraws every heading of a chaotic path at once.
*Why it is reversible* for the standard normal restricted to ``score <= b``:
(i) the law of ``tau`` is fixed within the level (``T`` is a function of the
level's seeds, the same for every sample of it), so the kernel is a mixture
over ``tau`` of fixed kernels, reversible where each is; (ii) for one ``tau``,
the proposal keeps every coordinate read before ``tau``, so by
:class:`Evaluation`'s prefix property its episode reads the same coordinates
before ``tau`` and none of ``A`` there: ``A`` seen from ``z'`` is ``A`` seen from
``z``; (iii) with ``A`` the same both ways, the move is pCN on the
coordinates ``A`` times the identity on the rest, reversible for ``N(0, I)``,
and the acceptance ``score(z') <= b`` keeps it reversible for the conditional
law (the symmetric-proposal Metropolis rule). A proposal whose ``A`` holds no
coordinate its sample reads (``first_use`` finite) has the sample's episode,
so its score: it is accepted without simulating (``free``; what simulating it
would have cost is ``saved_env_steps``), and it still moves the coordinates
never read, whose law stays the prior's. A move cut after the period at which
the sample's score was reached (:class:`Evaluation` ``closest``, where given)
keeps that score, so it is accepted whatever ``sigma``: the acceptance rate
that adapts ``sigma``, is reported and stops a repeat as stuck counts only the
moves simulated and cut at or before it (else the rate would say the chains
move where their scores are copies; ``moved`` is the share of all moves
accepted with a new score).

``moves = "local_own"`` draws the cut from a law that depends on the sample:
uniform on ``{0, ..., L(z)}``, ``L(z)`` the last period at which the sample
first reads a coordinate, so no move is spent on a cut past the sample's own
draws (a short episode beside a long seed's wastes most of ``"local"``'s). The
cut's law then enters the acceptance: the move is Metropolis-Hastings on
``(z, tau)``, accepted iff ``score(z') <= b`` and a uniform is below
``q(tau | z') / q(tau | z) = (L(z) + 1) / (L(z') + 1)`` (0 where ``tau > L(z')``:
the reverse move could not draw this cut); (ii) and (iii) hold for each
``tau`` as above. ``moves = "local_closest"`` is the same construction with
``t*(z)``, the period at which the sample's score was reached
(:class:`Evaluation` ``closest``), in place of ``L(z)``: every cut is at or
before it, where a change can move the score; the ratio is ``(t*(z) + 1) /
(t*(z') + 1)``, ``t*(z')`` from the proposal's episode. ``moves = "local_near"`` draws, per
move from the level's stream, half its cuts as ``local_closest`` does and half uniform on the last
tenth of the way to the closest approach, ``{lo(z), ..., t*(z)}`` with ``lo(z) = floor(0.9
t*(z))`` (:data:`NEAR`), where a change keeps most of the path and perturbs the approach itself;
its ``q(tau | z) = 1/2 (t*(z) + 1)^-1 + 1/2 [lo(z) <= tau <= t*(z)] (t*(z) - lo(z) + 1)^-1`` enters
the same ratio (:func:`_near_density`).

**Key moves** (``key_moves`` > 0): that share of a level's moves, drawn per move from the
level's stream (so fixed within the level, not a function of the sample), proposes a fresh key,
that of a root id uniform on :data:`FRESH_IDS`, with the sample's ``z``, accepted iff its score is
``<= b``: an independence proposal from the key's prior, so reversible for the law given the
level, and the mixture with the pCN moves is too. An accepted key move gives the sample that
root id, so ``root`` is then the id of a sample's key; a sample's **lineage** (the level-0
sample its chain's seed descends from) is kept through key moves, and the grouped ``gamma`` and
the stuck rule below count lineages (a fresh key is not a fresh ancestry in ``z``: chains of one
lineage share their seed's past, so they cluster whatever their keys; without key moves a
sample's lineage is its root). Their acceptance is reported per level (``key_accept``) and kept
out of the rate that adapts ``sigma``.

**Its coefficient of variation** (Au & Beck, eqs. 19-25): each share ``c`` of
a level has ``delta^2 = (1 - c) / (N c) (1 + gamma)``. Au & Beck's ``gamma =
2 sum_l (pairs(l) / N) rho_I(l)``, ``rho_I(l)`` the lag-``l`` autocorrelation of
the indicator ``score <= b`` along the level's chains and ``pairs(l)`` the lag-``l``
pairs within chains (``N (1 - l Ns / N)`` for equal chains), counts the
correlation within a chain only; but chains whose seeds descend from one root
sample share its key (everything the key drives) and an ancestry in ``z``, and
a level's samples come from fewer and fewer roots (about half as many a level
on the toy). So ``gamma`` here is the larger of Au & Beck's and the
grouped one, ``sum_g (S_g - n_g c)^2 / (N c (1 - c)) - 1`` over the groups
``g`` of samples with one lineage (``n_g`` samples, ``S_g`` of them ``<= b``: the
cluster-robust variance of the share, 0 for level 0's i.i.d. samples; the lineage is the root
without key moves, and a run resumed from before lineages groups by root)
(:func:`share_delta2`). The correlation between levels is not included (the
estimate's ``delta^2`` is the sum over levels, which Au & Beck note understates
it where levels are correlated). The interval a report leads with is the
Student-t interval across independent repeats (:func:`combine`).

**Stuck.** A level whose chains accepted no move (simulated), that holds fewer than ``Ns``
distinct samples (episodes: samples equal wherever ``z`` is read), or whose samples come from fewer than
:attr:`SubsetSettings.min_roots` root samples (``min(Ns, MIN_ROOTS)``, 5) or descend from fewer
than :attr:`SubsetSettings.least_lineages` level-0 samples (``min(Ns, min_lineages)``, 5 unless set)
ends its repeat as ``stuck``: its shares and their ``delta`` would rest on copies of a few seeds,
or on a few keys or ancestries (a grouped variance of fewer than 5 groups is no estimate). Where
the law given a level has several wells that no move travels between, a level's share averages
over the wells its lineages follow and misses those none does, which no variance of its samples
shows: a larger ``min_lineages`` stops a repeat before its shares rest on so few of level 0's
samples (docs/rare.md measures where that began on episodes).

**Checked against level 0.** Level 0's ``N0`` scores are plain Monte-Carlo of the score's
law. Chains that never reach a region of the latent space the level holds (a second well: a
mode no seed lies in and no move travels to) still report ``p0`` a level, each threshold their
own quantile, so nothing inside them shows it; but level 0 sees every mode of prior mass above
about ``1 / N0``. So at every threshold ``b`` the repeat counts level 0's scores ``<= b``
(``plain_hits``) and stops as ``refuted`` where the 95 % upper bound of its probability of
reaching ``b`` (below) is under the low end of that plain share's Wilson 99.9 % interval
(:data:`REFUTE_Z`): its later levels would rest on chains that missed mass plain sampling
sees. A refuted repeat claims no "below"; its ``reach_upper95`` is the larger of that bound
and the plain share's Wilson high end (the event lies below ``b``). A larger ``N0``
(``first``) puts more modes among the seeds and makes the check sharper, at ``N0`` episodes.
:func:`combine` checks every repeat against all the repeats' level 0s, pooled, too.

**Below P at 95 %.** Before level ``k`` is run, the probability of reaching
it, ``P_k = prod c`` (its last share from the samples of level ``k - 1``,
which passed the stuck check), has the one-sided 95 % upper bound
``P_k exp(1.645 delta_k)``, ``delta_k^2`` the sum of its shares' ``delta^2`` (a
log-normal approximation of ``P_k``'s law); a repeat with ``stop_below > 0``
stops there (``below``, level ``k``'s episodes not spent) once that is below
it. A stuck repeat never claims "below".

The driver is NumPy on the host: a toy with an exact answer
(:class:`GaussianTail`) and the episodes run through the same code.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple, Protocol

import numpy as np

from jaxherd.constants import BREACH, TIMEOUT
from jaxherd.splitting.ams import load_runs, save_run
from jaxherd.stats import wilson_interval
from jaxherd.validate import ConfigError

SIGMA0 = 0.6
"""The proposal's spread ``sqrt(1 - rho^2)`` at the first level."""

GAIN = 1.0
"""The adaptation's gain: ``sigma`` of a level is the last one's times ``exp(GAIN (a - accept))``."""

SIGMA_MIN = 1e-3
"""The least spread the adaptation goes to."""

MIN_ROOTS = 5
"""The fewest distinct root samples a level's samples may come from (``Ns`` where that is
fewer) before its repeat stops as ``stuck``; :attr:`SubsetSettings.min_lineages`' default."""

MOVES = ("global", "local", "local_own", "local_closest", "local_near")
"""The moves of a chain: pCN on all of z, or on the coordinates first read at or after a cut
period (:class:`Evaluation` ``first_use``) uniform up to the level's seeds' last read, up to the
sample's own, or up to the period of its score (:class:`Evaluation` ``closest``; these two with
their Hastings ratio), or half so and half on the last tenth of the way to it (``local_near``)."""

NEAR = 0.9
"""``local_near``'s near cuts lie on ``{floor(NEAR t*), ..., t*}``, ``t*`` the period of the
sample's score."""

FRESH_IDS = (2**30, 2**31)
"""The root ids a key move draws its fresh key from, uniformly (:meth:`LatentSystem.keys`; level 0's
ids are below them)."""

REFUTE_Z = 3.29
"""The normal quantile of the Wilson interval a level's plain share is checked with (two-sided
99.9 %: its low end lies above the true probability in about 0.05 % of level 0s, so a repeat is
refuted, but for that, only where its own 95 % bound is below the truth)."""

PLAIN_KEPT = 200
"""The lowest of level 0's plain scores a repeat's result keeps, for :func:`combine`'s check of
every repeat against all their level 0s (exact below the lowest repeat's 200th score)."""

FAILURES_KEPT = 20
"""The failing samples a repeat's result keeps (the lowest scores, each once): a sample
carries its whole ``z``."""


class Evaluation(NamedTuple):
    """What :meth:`LatentSystem.evaluate` returns for ``n`` samples.

    ``first_use`` (optional: None gives global moves) is what local moves cut at; it must have
    the prefix property: coordinates first read at a period ``< tau`` decide the episode up to
    ``tau`` (every coordinate read before ``tau`` is one of them), so two samples equal there
    have the same ``first_use`` below ``tau`` and both ``>= tau`` on the rest.
    """

    score: np.ndarray  # float64 [n]: the episode's final score; <= 0 exactly when the event happened
    env_steps: np.ndarray  # int64 [n]: periods simulated for that sample
    outcome: np.ndarray  # int32 [n]: the episode's outcome code (jaxherd.types), for the report
    first_use: np.ndarray | None = None  # float64 [n, dim]: the period z[j] is first read at (inf: never)
    closest: np.ndarray | None = None  # int64 [n]: the period the score was reached at (local_closest)


class LatentSystem(Protocol):
    """What the estimator needs of a simulation: episodes as functions of ``(key, z)``.

    Attributes:
      dim: the length of ``z``.
    """

    dim: int

    def keys(self, ids: np.ndarray) -> np.ndarray:
        """``uint32 [n, 2]``: the key words of root samples ``ids`` (int64 ``[n]``)."""

    def evaluate(self, keys: np.ndarray, z: np.ndarray) -> Evaluation:
        """The samples ``(keys [n, 2], z [n, dim])``, any ``n``. Pure: the same inputs, the same bits,
        whichever samples are evaluated beside them."""


@dataclasses.dataclass(frozen=True)
class SubsetSettings:
    """Settings of one subset-simulation estimate (the names are those of
    :class:`jaxherd.splitting.run.RareSettings`).

    Attributes:
      particles: ``N``, the samples of a level, >= 2.
      quantile: ``p0``, the share of a level that seeds the next, in (0, 1);
        ``N p0`` must be an integer >= 1.
      repeats: independent repeats (the interval comes from their spread), >= 1.
      max_levels: the most conditional levels a repeat runs, >= 1.
      floor: the smallest probability the run must be able to resolve: refused
        when ``p0 ** max_levels`` is above it.
      stop_below: stop a repeat once the 95 % upper bound of the probability of
        reaching its current level is below this (0: never).
      accept: the acceptance rate the proposal's spread is adapted toward, in (0, 1).
      moves: ``"global"`` (pCN on all of z), ``"local"`` (pCN on the coordinates first read
        at or after a cut period drawn per move, uniform up to the level's seeds' last read),
        ``"local_own"`` (the cut uniform up to the sample's own last read, with its Hastings ratio)
        or ``"local_closest"`` (up to the period of its score, ditto), or ``"local_near"`` (half
        of them so, half on the last tenth of the way to it, ditto); global where the system
        gives no ``first_use`` (``local_closest``, ``local_near``: or no ``closest``).
      key_moves: the share of moves that propose a fresh key, ``z`` kept (a key move, accepted
        iff the level holds), in [0, 1); 0: none (every chain keeps its seed's key).
      first: level 0's samples ``N0`` (0: ``N``), an integer 0 or >= ``N``: drawn and evaluated
        ``N`` at a time, only the ``Ns`` lowest (ties at the threshold too) kept as level 1's
        seeds, so the first share is ``Ns / N0`` (plain Monte-Carlo) and every mode of prior
        mass above about ``1 / N0`` is among the seeds; every level is checked against these
        ``N0`` plain scores (the module's "Checked against level 0").
      min_lineages: the fewest level-0 samples a level's samples may descend from before its
        repeat stops as ``stuck`` (``Ns`` where that is fewer), an integer >= 1.
      seed: root of every draw (level 0's ``z``, the moves, the ties).
    """

    particles: int = 1000
    quantile: float = 0.1
    repeats: int = 10
    max_levels: int = 50
    floor: float = 1e-9
    stop_below: float = 0.0
    accept: float = 0.4
    moves: str = "global"
    key_moves: float = 0.0
    first: int = 0
    min_lineages: int = MIN_ROOTS
    seed: int = 0

    def __post_init__(self):
        if type(self.particles) is not int or self.particles < 2:
            raise ConfigError(f"particles: the samples per level N must be an integer >= 2, "
                              f"got {self.particles!r}")
        if not 0.0 < self.quantile < 1.0:
            raise ConfigError(f"quantile: p0 must be in (0, 1), got {self.quantile!r}")
        seeds = self.particles * self.quantile
        if abs(seeds - round(seeds)) > 1e-9 or round(seeds) < 1:
            raise ConfigError(f"quantile: particles * quantile (N p0, the seeds of a level) must be an "
                              f"integer >= 1, got {self.particles} * {self.quantile!r} = {seeds:g}")
        if type(self.repeats) is not int or self.repeats < 1:
            raise ConfigError(f"repeats: must be an integer >= 1, got {self.repeats!r}")
        if type(self.max_levels) is not int or self.max_levels < 1:
            raise ConfigError(f"max_levels: must be an integer >= 1, got {self.max_levels!r}")
        if not 0.0 < self.floor < 1.0:
            raise ConfigError(f"floor: must be in (0, 1), got {self.floor!r}")
        if not 0.0 <= self.stop_below < 1.0:
            raise ConfigError(f"stop_below: must be in [0, 1), got {self.stop_below!r}")
        if not 0.0 < self.accept < 1.0:
            raise ConfigError(f"accept: must be in (0, 1), got {self.accept!r}")
        if self.moves not in MOVES:
            raise ConfigError(f"moves: must be one of {', '.join(MOVES)}, got {self.moves!r}")
        if not 0.0 <= self.key_moves < 1.0:
            raise ConfigError(f"key_moves: the share of moves that draw a fresh key must be in [0, 1), "
                              f"got {self.key_moves!r}")
        if type(self.first) is not int or not (self.first == 0 or self.first >= self.particles):
            raise ConfigError(f"first: level 0's samples must be 0 (as many as a level's, "
                              f"{self.particles}) or an integer >= particles, got {self.first!r}")
        if type(self.min_lineages) is not int or self.min_lineages < 1:
            raise ConfigError(f"min_lineages: the fewest level-0 samples a level may descend from must be "
                              f"an integer >= 1, got {self.min_lineages!r}")
        if self.key_moves and self.level0 * self.repeats > FRESH_IDS[0]:
            raise ConfigError(f"key_moves: level 0's root ids (first or particles, times repeats = "
                              f"{self.level0 * self.repeats}) must stay below the fresh keys' "
                              f"{FRESH_IDS[0]}")
        reach = self.quantile ** self.max_levels
        if reach > self.floor:
            raise ConfigError(f"max_levels: {self.max_levels} levels of p0 = {self.quantile:g} reach at most "
                              f"{reach:.3g}, above floor {self.floor:g}: the budget cannot reach the event")

    @property
    def level0(self) -> int:
        """``N0``: level 0's samples (:attr:`first`, or ``N`` where 0)."""
        return self.first or self.particles

    @property
    def seeds(self) -> int:
        """``Ns = N p0``: the seeds (chains) of a level."""
        return int(round(self.particles * self.quantile))

    def lengths(self) -> np.ndarray:
        """``[Ns]``: each chain's samples, its seed counted (they add up to ``N``)."""
        n, ns = self.particles, self.seeds
        return n // ns + (np.arange(ns) < n % ns).astype(np.int64)

    @property
    def min_roots(self) -> int:
        """The fewest distinct root samples a level's samples may come from: ``min(Ns, MIN_ROOTS)``."""
        return min(self.seeds, MIN_ROOTS)

    @property
    def least_lineages(self) -> int:
        """The fewest level-0 samples a level's samples may descend from: ``min(Ns, min_lineages)``."""
        return min(self.seeds, self.min_lineages)


def chain_gamma(indicator: np.ndarray, lengths: np.ndarray) -> float:
    """Au & Beck's ``gamma``: ``2 sum_l (pairs(l) / N) rho(l)``, ``rho(l)`` the lag-``l``
    autocorrelation of ``indicator [N]`` (0/1, chain after chain, ``lengths [Nc]`` samples each)
    over the pairs within a chain; 0 for chains of one sample or an indicator without variance."""
    ind = np.asarray(indicator, np.float64)
    n, top = len(ind), int(np.max(lengths))
    p = float(ind.mean())
    var = p * (1 - p)
    if top < 2 or var <= 0:
        return 0.0
    grid = np.zeros((len(lengths), top))
    mask = np.arange(top)[None] < np.asarray(lengths)[:, None]
    grid[mask] = ind
    gamma = 0.0
    for lag in range(1, top):
        pairs = mask[:, :-lag] & mask[:, lag:]
        count = int(pairs.sum())
        if count == 0:
            break
        r = float((grid[:, :-lag] * grid[:, lag:])[pairs].sum()) / count - p * p
        gamma += 2.0 * count / n * r / var
    return gamma


def root_gamma(indicator: np.ndarray, roots: np.ndarray) -> float:
    """``gamma`` of ``indicator [N]`` (0/1) with the samples grouped by ``roots [N]`` (their root
    ids): ``sum_g (S_g - n_g c)^2 / (N c (1 - c)) - 1``, ``n_g`` the samples of root ``g`` and
    ``S_g`` their sum (the cluster-robust variance of the share ``c`` over its binomial one);
    0 for an indicator without variance."""
    ind = np.asarray(indicator, np.float64)
    c = float(ind.mean())
    var = c * (1 - c)
    if var <= 0:
        return 0.0
    _, group = np.unique(np.asarray(roots), return_inverse=True)
    resid = np.bincount(group, weights=ind - c)
    return float(np.sum(resid**2)) / (len(ind) * var) - 1.0


def share_delta2(indicator: np.ndarray, lengths: np.ndarray, roots: np.ndarray | None = None) -> float:
    """``delta^2 = (1 - c) / (N c) (1 + gamma)`` of the share ``c`` of ``indicator [N]``,
    ``gamma`` the larger of :func:`chain_gamma` and (given ``roots [N]``, each sample's group:
    its lineage, or its root id) :func:`root_gamma`; inf where ``c = 0``."""
    c = float(np.mean(indicator))
    if c <= 0:
        return math.inf
    gamma = chain_gamma(indicator, lengths)
    if roots is not None:
        gamma = max(gamma, root_gamma(indicator, roots))
    return (1 - c) / (len(indicator) * c) * (1 + gamma)


@dataclasses.dataclass
class _Run:
    """One repeat between levels (what a checkpoint holds): level ``level``'s samples."""

    level: int  # conditional levels done (0: level 0's samples)
    root: np.ndarray  # [N] the root id whose key each sample has
    keys: np.ndarray  # [N, 2]
    z: np.ndarray  # [N, dim]
    score: np.ndarray  # [N]
    outcome: np.ndarray  # [N]
    lengths: np.ndarray  # the level's chain lengths, chain after chain (level 0: N chains of 1)
    sigma: float  # the next level's proposal spread
    thresholds: list
    shares: list
    delta2: list  # each share's Au-Beck delta^2
    rho: list  # each level's rho
    accept: list  # each level's acceptance rate
    roots: list  # level 0's distinct root samples (N), then each level's
    level_env_steps: list  # level 0's, then each level's
    env_steps: int
    steps: np.ndarray  # [N] each sample's env-steps (what re-simulating it costs)
    first_use: np.ndarray | None  # [N, dim] (Evaluation.first_use) or None
    closest: np.ndarray | None  # [N] (Evaluation.closest) or None
    free: list  # each level's share of moves accepted without simulating (they changed no read coordinate)
    moved: list  # each level's share of moves accepted with a new score
    distinct: list  # level 0's distinct episodes (N), then each level's (:func:`_distinct`)
    saved_env_steps: int  # what the moves accepted without simulating would have cost
    key_accept: list = dataclasses.field(default_factory=list)  # per level: key moves' acceptance or None
    stop: str = ""
    plain: np.ndarray | None = None  # [N0] level 0's scores, all of them (None: a checkpoint from before)
    lineage: np.ndarray | None = None  # [N] the level-0 sample each descends from (None: from before)
    lineages: list = dataclasses.field(default_factory=list)  # level 0's N0, then each level's distinct


def _log_reach(shares) -> float:
    """The log of the probability of reaching the level that ``shares`` lead to (their product)."""
    return float(sum(math.log(c) for c in shares))


def _bound95(shares, delta2) -> float:
    """One-sided 95 % upper bound of the probability of reaching the level that ``shares`` lead to
    (log-normal, their Au-Beck ``delta2`` summed)."""
    return min(1.0, math.exp(_log_reach(shares) + 1.645 * math.sqrt(sum(delta2))))


def _upper95(run: _Run) -> float:
    """:func:`_bound95` of the repeat's current level."""
    return _bound95(run.shares, run.delta2)


class _Level:
    """One level's chains of one repeat, moved in lockstep with the others'."""

    def __init__(self, settings: SubsetSettings, repeat: int, run: _Run, threshold: float,
                 keys_of: Callable[[np.ndarray], np.ndarray] | None = None):
        rng = np.random.default_rng([settings.seed, repeat, run.level + 1])
        u = rng.random(len(run.score))
        pick = np.lexsort((u, run.score > threshold))[:settings.seeds]  # uniform among score <= b
        seeds = pick[np.lexsort((u[pick], run.score[pick]))]  # laid out by score
        self.threshold = threshold
        self.lengths = settings.lengths()
        self.sigma = run.sigma
        self.rho = math.sqrt(1.0 - run.sigma**2)
        self.xi = rng.standard_normal((int(self.lengths.max()) - 1, settings.seeds, run.z.shape[1]))
        self._active = [np.flatnonzero(self.lengths - 1 > m) for m in range(len(self.xi))]
        self.root, self.keys = [run.root[seeds]], [run.keys[seeds]]
        self.lineage = None if run.lineage is None else run.lineage[seeds]  # a chain's: its seed's
        z, score, outcome = run.z[seeds], run.score[seeds], run.outcome[seeds]
        self.z, self.score, self.outcome, self.steps = [z], [score], [outcome], [run.steps[seeds]]
        self.first_use = [None if run.first_use is None else run.first_use[seeds]]
        self.closest = [None if run.closest is None else run.closest[seeds]]
        self.law = settings.moves
        if run.first_use is None or (self.law in ("local_closest", "local_near") and run.closest is None):
            self.law = "global"
        if self.law == "local":  # the cut's law: uniform on the periods up to the seeds' last read
            read = self.first_use[0][np.isfinite(self.first_use[0])]
            self.span = int(read.max()) + 1 if read.size else 1
            self.tau = rng.integers(0, self.span, (len(self.xi), settings.seeds))
        elif self.law != "global":  # uniform up to the sample's own reach: its quantile, and the
            self.cut_u, self.accept_u = rng.random((2, len(self.xi), settings.seeds))  # Hastings test's
            if self.law == "local_near":  # which cuts are near ones
                self.near = rng.random((len(self.xi), settings.seeds)) < 0.5
        self.refresh = np.zeros((len(self.xi), settings.seeds), bool)
        if settings.key_moves and len(self.xi):  # which moves draw a fresh key, and its root id
            self.refresh = rng.random(self.refresh.shape) < settings.key_moves
            self.fresh_root = rng.integers(*FRESH_IDS, self.refresh.shape)
            fresh_keys = np.asarray(keys_of(self.fresh_root.ravel()), np.uint32)
            self.fresh_keys = fresh_keys.reshape(*self.refresh.shape, 2)
        self.accepted = self.proposed = self.env_steps = self.key_accepted = self.key_proposed = 0
        self.free = self.moved = self.saved_env_steps = self.simulated = 0
        self._pending = None

    @property
    def moves(self) -> int:
        return len(self.xi)

    def active(self, m: int) -> np.ndarray:
        """The chains that move at move ``m``."""
        return self._active[m]

    def proposal(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        """Move ``m``'s ``(keys, z')`` of the chains still moving that need simulating (local
        moves: those that change a coordinate their episode reads; the others are taken as they are;
        a key move: the fresh key with the sample's ``z``)."""
        on = self.active(m)
        z, keys, fresh = self.z[-1][on], self.keys[-1][on], self.refresh[m, on]
        prop = self.rho * z + self.sigma * self.xi[m, on]
        simulate, tau = np.ones(len(on), bool), None
        if self.law != "global":
            first_use = self.first_use[-1][on]
            if self.law == "local":
                tau = self.tau[m, on]
            else:
                reach = self._reach(first_use, None if self.closest[-1] is None else self.closest[-1][on])
                tau = np.floor(self.cut_u[m, on] * (reach + 1)).astype(np.int64)
                if self.law == "local_near":
                    lo = np.floor(NEAR * reach).astype(np.int64)
                    near = lo + np.floor(self.cut_u[m, on] * (reach - lo + 1)).astype(np.int64)
                    tau = np.where(self.near[m, on], near, tau)
            cut = first_use >= tau[:, None]
            prop = np.where(cut, prop, z)
            simulate = np.any(cut & np.isfinite(first_use), axis=1)
        if fresh.any():
            prop = np.where(fresh[:, None], z, prop)
            keys = np.where(fresh[:, None], self.fresh_keys[m, on], keys)
            simulate = simulate | fresh
        self._pending = (prop, keys, simulate, tau)
        return keys[simulate], prop[simulate]

    def take(self, m: int, ev: Evaluation) -> None:
        """Accept or reject move ``m``'s proposals with the evaluation ``ev`` of those simulated
        (a proposal not simulated has its sample's episode, so its score: accepted; a key move is
        accepted iff the level holds)."""
        on = self.active(m)
        prop, keys, simulate, tau = self._pending
        fresh = self.refresh[m, on]
        score, outcome, steps = (a[on].copy() for a in (self.score[-1], self.outcome[-1], self.steps[-1]))
        first_use = None if self.first_use[-1] is None else self.first_use[-1][on].copy()
        old_closest = None if self.closest[-1] is None else self.closest[-1][on]  # the current samples'
        closest = None if old_closest is None else old_closest.copy()
        old = score.copy()
        self.saved_env_steps += int(np.sum(steps[~simulate]))
        score[simulate], outcome[simulate] = np.asarray(ev.score), np.asarray(ev.outcome)
        steps[simulate] = np.asarray(ev.env_steps)
        if first_use is not None and ev.first_use is not None:
            first_use[simulate] = np.asarray(ev.first_use)
        if closest is not None and ev.closest is not None:
            closest[simulate] = np.asarray(ev.closest)
        ok = score <= self.threshold
        if self.law in ("local_own", "local_closest", "local_near"):  # Hastings: q(tau | z') / q(tau | z)
            reach = self._reach(self.first_use[-1][on], old_closest)
            new_reach = self._reach(first_use, closest)
            if self.law == "local_near":
                ratio = _near_density(tau, new_reach) / _near_density(tau, reach)
            else:
                ratio = np.where(tau <= new_reach, (reach + 1) / (new_reach + 1), 0.0)  # 0: no reverse cut
            ok &= fresh | (self.accept_u[m, on] < ratio)
        taken = on[ok]
        nz, ns, no, nt = (a.copy() for a in (self.z[-1], self.score[-1], self.outcome[-1], self.steps[-1]))
        nz[taken], ns[taken], no[taken], nt[taken] = prop[ok], score[ok], outcome[ok], steps[ok]
        self.z.append(nz)
        self.score.append(ns)
        self.outcome.append(no)
        self.steps.append(nt)
        root = self.root[-1][on]
        if fresh.any():
            root = np.where(fresh, self.fresh_root[m, on], root)
        for rows, new in ((self.first_use, first_use), (self.closest, closest), (self.keys, keys),
                          (self.root, root)):
            if new is None:
                rows.append(None)
            else:
                rows.append(rows[-1].copy())
                rows[-1][taken] = new[ok]
        relevant = simulate & ~fresh  # the pCN moves that could change the score: cut at or before
        if tau is not None and old_closest is not None:  # the period of the sample's score
            relevant &= tau <= old_closest
        self.accepted += int(np.sum(ok & relevant))
        self.proposed += int(relevant.sum())
        self.key_accepted += int(np.sum(ok & fresh))
        self.key_proposed += int(fresh.sum())
        self.simulated += int(simulate.sum())
        self.free += int(np.sum(~simulate))
        self.moved += int(np.sum(ok & (score != old)))
        self.env_steps += int(np.sum(ev.env_steps))
        self._pending = None

    def _reach(self, first_use, closest) -> np.ndarray:
        """``[n]``: the latest cut of each sample's law: its last read (``local_own``) or the period
        of its score (``local_closest``, ``local_near``)."""
        return _last_read(first_use) if self.law == "local_own" else np.asarray(closest, np.int64)

    def samples(self):
        """The level's samples, chain after chain (each from its seed on)."""
        mask = np.arange(self.moves + 1)[None] < self.lengths[:, None]  # [Ns, moves + 1]

        def flat(rows):
            return np.swapaxes(np.stack(rows), 0, 1)[mask]
        first_use = None if self.first_use[0] is None else flat(self.first_use)
        closest = None if self.closest[0] is None else flat(self.closest)
        return (flat(self.root), flat(self.keys), flat(self.z), flat(self.score), flat(self.outcome),
                flat(self.steps), first_use, closest)


def _upgrade(run: _Run) -> _Run:
    """A checkpoint from before local moves, given what they added: its levels' free, moved and
    distinct unknown (empty), no ``first_use`` or ``closest`` (its moves stay global)."""
    for name, value in dict(steps=np.zeros(len(run.score), np.int64), first_use=None, closest=None, free=[],
                            moved=[], distinct=[], saved_env_steps=0, key_accept=[], plain=None,
                            lineage=None, lineages=[]).items():
        if not hasattr(run, name):
            setattr(run, name, value)
    return run


def _near_density(tau: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """``local_near``'s ``q(tau | z)`` for samples whose score was reached at period ``reach``: half
    uniform on ``{0, ..., reach}``, half on ``{floor(NEAR reach), ..., reach}`` (0 past ``reach``)."""
    lo = np.floor(NEAR * reach).astype(np.int64)
    return np.where(tau <= reach, 0.5 / (reach + 1) + np.where(tau >= lo, 0.5 / (reach - lo + 1), 0.0), 0.0)


def _plain_hits(run: _Run) -> list:
    """How many of level 0's plain scores lie at or below each of the repeat's thresholds (none
    without them: a checkpoint from before)."""
    return [] if run.plain is None else [int(np.sum(run.plain <= b)) for b in run.thresholds]


def _last_read(first_use: np.ndarray) -> np.ndarray:
    """``[n]``: the latest period each row of ``first_use [n, dim]`` reads a coordinate first (0: none)."""
    return np.max(np.where(np.isfinite(first_use), first_use, 0.0), axis=1).astype(np.int64)


def _plan(settings: SubsetSettings, repeat: int, run: _Run,
          keys_of: Callable[[np.ndarray], np.ndarray] | None = None) -> _Level | None:
    """The next level's chains, or None once the repeat is done (``run.stop`` says why); ``keys_of``
    (:meth:`LatentSystem.keys`) gives key moves their fresh keys."""
    threshold = float(np.sort(run.score)[settings.seeds - 1])
    if threshold <= 0:
        run.stop = "event"
    elif run.level >= settings.max_levels:
        run.stop = "max_levels"
    elif run.thresholds and threshold >= run.thresholds[-1]:
        run.stop = "stalled"  # at least N - Ns + 1 samples tie at the last threshold: no progress
    if run.stop:
        return None
    if run.level == 0 and run.plain is not None and len(run.plain) > len(run.score):
        indicator = run.plain <= threshold  # level 0 kept its lowest samples only: its share is N0's
        run.shares.append(float(indicator.mean()))
        run.delta2.append(share_delta2(indicator, np.ones(len(indicator), np.int64)))
    else:
        indicator = run.score <= threshold
        run.shares.append(float(indicator.mean()))
        run.delta2.append(share_delta2(indicator, run.lengths, _groups(run)))
    run.thresholds.append(threshold)
    if run.plain is not None:
        hits = int(np.sum(run.plain <= threshold))
        if _upper95(run) < float(wilson_interval(hits, len(run.plain), REFUTE_Z)[0]):
            run.stop = "refuted"  # level 0's plain samples put more below b than the chains found
            return None
    if settings.stop_below > 0 and _upper95(run) < settings.stop_below:
        run.stop = "below"  # the share rests on samples that passed the stuck check: no level spent
        return None
    return _Level(settings, repeat, run, threshold, keys_of)


def _apply(settings: SubsetSettings, run: _Run, level: _Level) -> None:
    """Level ``level``'s samples become the repeat's; ``run.stop`` is set where it stops there."""
    run.root, run.keys, run.z, run.score, run.outcome, run.steps, run.first_use, run.closest = level.samples()
    run.lineage = None if level.lineage is None else np.repeat(level.lineage, level.lengths)
    run.lengths = level.lengths
    acc = level.accepted / max(level.proposed, 1)  # of the moves simulated
    run.rho.append(level.rho)
    run.accept.append(acc)
    moves = level.simulated + level.free
    run.free.append(level.free / max(moves, 1))
    run.moved.append(level.moved / max(moves, 1))
    run.saved_env_steps += level.saved_env_steps
    run.key_accept.append(level.key_accepted / level.key_proposed if level.key_proposed else None)
    run.sigma = float(np.clip(level.sigma * math.exp(GAIN * (acc - settings.accept)), SIGMA_MIN, 1.0))
    run.level_env_steps.append(level.env_steps)
    run.env_steps += level.env_steps
    run.level += 1
    run.roots.append(len(np.unique(run.root)))
    if run.lineage is not None:
        run.lineages.append(len(np.unique(run.lineage)))
    run.distinct.append(_distinct(run))
    thin = run.lineage is not None and run.lineages[-1] < settings.least_lineages
    if acc == 0 or run.distinct[-1] < settings.seeds or run.roots[-1] < settings.min_roots or thin:
        run.stop = "stuck"  # copies of a few seeds, keys or ancestries: the level's shares mean nothing


def _groups(run: _Run) -> np.ndarray:
    """``[N]``: what a level's samples cluster by in the grouped ``gamma``: their lineages (their
    roots in a run resumed from before lineages)."""
    return run.root if run.lineage is None else run.lineage


def _distinct(run: _Run) -> int:
    """The distinct episodes of the repeat's level: samples of distinct roots or ``z`` where read
    (a rejected move repeats its sample; a local move may change only coordinates never read)."""
    z = run.z if run.first_use is None else np.where(np.isfinite(run.first_use), run.z, 0.0)
    return len({(int(r), x.tobytes()) for r, x in zip(run.root, z, strict=True)})


def _evaluate_together(system: LatentSystem, parts: list) -> list[Evaluation]:
    """:meth:`LatentSystem.evaluate` of several ``(keys, z)`` parts in one call (none where every
    part is empty), split back."""
    bounds = np.cumsum([0] + [len(k) for k, _ in parts])
    if bounds[-1] == 0:
        empty = Evaluation(np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int32))
        return [empty] * len(parts)
    ev = system.evaluate(np.concatenate([k for k, _ in parts]), np.concatenate([x for _, x in parts]))
    return [Evaluation(*(None if a is None else np.asarray(a)[lo:hi] for a in ev))
            for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]


class Sample(NamedTuple):
    """A failing sample in replayable form: its root's key and its latent vector."""

    root: int
    key: list  # [k0, k1]
    z: list
    score: float
    outcome: int


def _result(run: _Run, settings: SubsetSettings) -> dict:
    hit = run.score <= 0
    share = float(hit.mean())
    done = run.level  # "below": the share of a level not run follows (its bound, not the estimate's)
    p_hat = math.exp(_log_reach(run.shares[:done])) * share
    delta2 = sum(run.delta2[:done]) + share_delta2(hit, run.lengths, _groups(run))
    seen, failures = set(), []
    for i in np.flatnonzero(hit)[np.argsort(run.score[hit], kind="stable")]:  # the lowest scores first
        ident = (int(run.root[i]), run.z[i].tobytes())  # a rejected move repeats its sample: once each
        if ident not in seen and len(failures) < FAILURES_KEPT:
            seen.add(ident)
            failures.append(Sample(int(run.root[i]), [int(k) for k in run.keys[i]], run.z[i].tolist(),
                                   float(run.score[i]), int(run.outcome[i]))._asdict())
    reach = _upper95(run)
    if run.stop == "refuted":  # P(event) <= P(score <= b), which level 0's plain samples bound
        reach = max(reach, float(wilson_interval(_plain_hits(run)[-1], len(run.plain))[1]))
    return dict(p_hat=p_hat, levels=run.level, stop=run.stop, final_share=share,
                reach_upper95=reach, cov=math.sqrt(delta2), rel_var=delta2,
                env_steps=run.env_steps, resim_env_steps=run.env_steps, thresholds=run.thresholds,
                shares=run.shares, delta2=run.delta2, rho=run.rho, accept=run.accept, roots=run.roots,
                lineages=run.lineages,
                level_env_steps=run.level_env_steps, failures=failures,
                moves=settings.moves if run.first_use is not None else "global", free=run.free,
                moved=run.moved, distinct=run.distinct, saved_env_steps=run.saved_env_steps,
                key_accept=run.key_accept, plain=None if run.plain is None else len(run.plain),
                plain_hits=_plain_hits(run),
                plain_low=None if run.plain is None else np.sort(run.plain)[:PLAIN_KEPT].tolist())


_POOL = ("root", "keys", "z", "score", "outcome", "steps", "first_use", "closest")
"""The per-sample arrays of level 0 that :func:`_level0` keeps, in :class:`_Run`'s names."""


def _pool(ids, keys, z, ev: Evaluation) -> dict:
    """A batch of level-0 samples as :data:`_POOL` arrays."""
    return dict(root=np.array(ids, np.int64), keys=np.array(keys, np.uint32), z=z,
                score=np.asarray(ev.score, np.float64), outcome=np.asarray(ev.outcome, np.int32),
                steps=np.asarray(ev.env_steps, np.int64),
                first_use=None if ev.first_use is None else np.asarray(ev.first_use, np.float64),
                closest=None if ev.closest is None else np.asarray(ev.closest, np.int64))


@dataclasses.dataclass
class _Start:
    """A repeat's level 0 part-way (what its checkpoint holds until level 0 is done, where ``N0 > N``):
    the samples kept (:data:`_POOL` arrays; None before the first batch), every score so far, their
    env-steps, the next sample's index and the state of the ``z`` stream."""

    pool: dict | None
    scores: list
    env_steps: int
    next: int
    rng: dict


def _level0(system: LatentSystem, settings: SubsetSettings, repeats: list, starts: list, checkpoints: list,
            progress: Callable[[str], None] | None = None) -> list[_Run]:
    """Level 0 of the fresh ``repeats``: ``N0`` samples each (keys of root ids ``repeat * N0 ..
    (repeat + 1) * N0 - 1``, ``z`` from the stream ``(seed, repeat, 0)``), ``N`` at a time, every
    repeat's batch in one evaluation. Where ``N0 > N`` a repeat keeps, after each batch, only its
    samples at or below the ``Ns``-th lowest score so far (every one that can seed level 1), and
    every score (:attr:`_Run.plain`), and writes a :class:`_Start` to its checkpoint (``starts``:
    those read back, None where a repeat starts afresh); ``progress`` gets a line per batch there."""
    n, n0, ns = settings.particles, settings.level0, settings.seeds
    states, rngs = [], []
    for r, st in zip(repeats, starts, strict=True):
        rng = np.random.default_rng([settings.seed, r, 0])
        if st is None:
            st = _Start(None, [], 0, 0, rng.bit_generator.state)
        rng.bit_generator.state = st.rng
        states.append(st)
        rngs.append(rng)
    while any(st.next < n0 for st in states):
        todo = [j for j, st in enumerate(states) if st.next < n0]
        ids = [repeats[j] * n0 + np.arange(states[j].next, min(states[j].next + n, n0)) for j in todo]
        parts = [(np.asarray(system.keys(x), np.uint32), rngs[j].standard_normal((len(x), system.dim)))
                 for j, x in zip(todo, ids, strict=True)]
        for j, x, (k, z), ev in zip(todo, ids, parts, _evaluate_together(system, parts), strict=True):
            st, batch = states[j], _pool(x, k, z, ev)
            st.scores.append(batch["score"])
            st.env_steps += int(np.sum(batch["steps"]))
            if st.pool is not None:
                batch = {f: None if batch[f] is None else np.concatenate([st.pool[f], batch[f]])
                         for f in _POOL}
            if n0 > n:
                keep = batch["score"] <= np.sort(batch["score"])[min(ns, len(batch["score"])) - 1]
                batch = {f: None if a is None else a[keep] for f, a in batch.items()}
            st.pool, st.next, st.rng = batch, st.next + len(x), rngs[j].bit_generator.state
            if st.next < n0:
                save_run(checkpoints[j], st)
                if progress is not None:
                    progress(f"repeat {repeats[j]} level 0: {st.next} of {n0} samples, "
                             f"lowest score {batch['score'].min():.4g}")
    return [_run0(st.pool, np.concatenate(st.scores), st.env_steps) for st in states]


def _run0(pool: dict, plain: np.ndarray, steps: int) -> _Run:
    """Level 0 of a repeat: its kept samples (:data:`_POOL` arrays), every score ``plain`` and the
    env-steps they took."""
    n0 = len(plain)
    return _Run(level=0, lengths=np.ones(len(pool["score"]), np.int64), sigma=SIGMA0, thresholds=[],
                shares=[], delta2=[], rho=[], accept=[], roots=[n0], level_env_steps=[steps],
                env_steps=steps, free=[], moved=[], distinct=[n0], saved_env_steps=0, plain=plain,
                lineage=pool["root"].copy(), lineages=[n0], **pool)


def _start(settings: SubsetSettings, ids, keys, z, ev: Evaluation) -> _Run:
    """Level 0 of one evaluated batch of samples, every one kept."""
    pool = _pool(ids, keys, z, ev)
    return _run0(pool, pool["score"].copy(), int(np.sum(pool["steps"])))


def run_repeat(system: LatentSystem, settings: SubsetSettings, repeat: int, checkpoint: Path | None = None,
               progress: Callable[[str], None] | None = None) -> dict:
    """One repeat of subset simulation, checkpointed after each level.

    Args:
      system: the samples (:class:`LatentSystem`).
      settings: :class:`SubsetSettings`.
      repeat: the repeat's index (its level-0 keys are those of root ids
        ``repeat * N .. (repeat + 1) * N - 1``; every draw is seeded by
        ``(seed, repeat, level)``, so a repeat is the same whether run alone,
        resumed or beside others).
      checkpoint: a file to resume from and write after each level (None: none).
      progress: called with one line per level.

    Returns:
      ``{p_hat, levels, stop, final_share, reach_upper95, cov, rel_var, env_steps,
      resim_env_steps, thresholds, shares, delta2, rho, accept, roots, lineages, level_env_steps, failures,
      moves, free, moved, distinct, saved_env_steps, key_accept, plain, plain_hits}``: ``moves``
      those run (``"global"`` where the system gives no ``first_use``), per level ``accept`` the
      acceptance rate of the moves simulated,
      ``free`` the share of moves accepted without simulating, ``moved`` the share accepted with
      a new score, ``distinct`` the distinct episodes (level 0's ``N0`` first), ``plain`` level 0's
      samples ``N0`` and ``plain_hits`` how many of them score at or below each threshold;
      ``cov`` the Au-Beck coefficient of variation (``rel_var`` its square; ``delta2`` each
      share's ``delta^2``), ``roots`` the distinct root samples of level 0 (``N``) and of each level,
      ``lineages`` the distinct level-0 samples that each level's samples descend from (level 0's
      ``N0`` first; a key move gives a sample a new root but keeps its lineage, so this counts the
      wells of level 0 a level still follows; empty for a repeat resumed from before it),
      ``resim_env_steps`` equal to ``env_steps`` (every move re-simulates its whole
      episode), ``failures`` the distinct samples of the last level at the event
      (:class:`Sample`; the :data:`FAILURES_KEPT` lowest scores); ``stop`` is ``event``
      (the threshold reached the event), ``max_levels``, ``below`` (:attr:`SubsetSettings.stop_below` held
      for the next level before it was run: ``thresholds``, ``shares`` and ``delta2`` then have one
      entry more than ``levels``, the level whose bound ``reach_upper95`` is, while ``p_hat`` and
      ``cov`` are those of the last level run), ``stalled`` (at least ``N - Ns + 1``
      samples tied at the last threshold), ``refuted`` (level 0's plain scores put more below a
      threshold than the repeat's bound: "Checked against level 0") or ``stuck`` (a level's chains accepted no
      move, it holds fewer than ``Ns`` distinct samples, or they come from fewer than
      :attr:`SubsetSettings.min_roots` root samples or descend from fewer than
      :attr:`SubsetSettings.least_lineages` level-0 samples: its conditional shares and their
      c.o.v. are not to be trusted, so no "below" is claimed past it).
    """
    return run_repeats(system, settings, [repeat], [checkpoint], progress)[0]


def run_repeats(system: LatentSystem, settings: SubsetSettings, repeats, checkpoints=None,
                progress: Callable[[str], None] | None = None) -> list[dict]:
    """Several repeats of one system in lockstep: :func:`run_repeat` of each, with the same bits.

    Each move of every running repeat's chains is one :meth:`LatentSystem.evaluate`
    call (and level 0 of the fresh repeats one), so a level's few chains share a
    lane batch with the other repeats'. A sample's evaluation does not depend on
    the samples beside it (on episodes: where the lane count is a multiple of the
    CPU's vector width, :meth:`jaxherd.splitting.episodes.LatentEpisodes.queued`),
    and each repeat draws from ``(seed, repeat, level)`` alone, so a repeat's bits
    stay a function of its index.

    Args:
      repeats: the repeats' indices.
      checkpoints: a file per repeat (None: none), as :func:`run_repeat`'s.
    """
    repeats = list(repeats)
    checkpoints = [None] * len(repeats) if checkpoints is None else list(checkpoints)
    runs = [run if run is None or isinstance(run, _Start) else _upgrade(run)
            for run in load_runs(checkpoints)]
    fresh = [i for i, run in enumerate(runs) if run is None or isinstance(run, _Start)]
    if fresh:
        started = _level0(system, settings, [repeats[i] for i in fresh], [runs[i] for i in fresh],
                          [checkpoints[i] for i in fresh], progress)
        for i, run in zip(fresh, started, strict=True):
            runs[i] = run
            save_run(checkpoints[i], run)
    while True:
        levels = [(i, _plan(settings, repeats[i], run, system.keys))
                  for i, run in enumerate(runs) if not run.stop]
        levels = [(i, lv) for i, lv in levels if lv is not None]
        if not levels:
            break
        for m in range(max(lv.moves for _, lv in levels)):
            moving = [(i, lv) for i, lv in levels if m < lv.moves and len(lv.active(m))]
            parts = [lv.proposal(m) for _, lv in moving]
            for (_, lv), ev in zip(moving, _evaluate_together(system, parts), strict=True):
                lv.take(m, ev)
        for i, lv in levels:
            run = runs[i]
            _apply(settings, run, lv)
            if not run.stop:
                save_run(checkpoints[i], run)
            if progress is not None:
                free = f" (+{run.free[-1]:.2f} free)" if run.free[-1] else ""
                if run.key_accept[-1] is not None:
                    free += f", key moves accepted {run.key_accept[-1]:.2f}"
                lineages = f" (lineages {run.lineages[-1]})" if run.lineages else ""
                progress(f"repeat {repeats[i]} level {run.level}: b = {run.thresholds[-1]:.4g}, "
                         f"share {run.shares[-1]:.3g}, rho {run.rho[-1]:.3f}, accepted {run.accept[-1]:.2f}"
                         f"{free}, roots {run.roots[-1]}{lineages}, "
                         f"P(reach) = {math.exp(_log_reach(run.shares)):.3g}, "
                         f"env-steps {run.env_steps}")
    for run, checkpoint in zip(runs, checkpoints, strict=True):
        save_run(checkpoint, run)
    return [_result(run, settings) for run in runs]


def combine(results: list[dict], settings: SubsetSettings) -> dict:
    """The estimate of independent repeats, with two 95 % intervals (the keys of
    :func:`jaxherd.splitting.ams.combine` where they mean the same).

    ``p_low, p_high``: the mean of the repeats plus or minus Student's t at
    ``R - 1`` degrees of freedom times their standard error (needs ``R >= 2``;
    the low end floored at 0), the high end at least ``stalled_reach``: the
    largest 95 % upper bound of the probability of the level a stalled, stuck or refuted
    repeat reached (its shares come from the levels before the stuck one), and of the bound of a
    repeat that every repeat's level 0, pooled, refutes (``refuted_pooled``, their indices:
    :func:`_pooled_refutations`; ``below`` is then false).
    ``asym_low, asym_high``: the mean times ``exp(-+ 1.96 delta)``,
    ``delta^2`` the repeats' mean Au-Beck ``cov^2`` over ``R`` (0, 0 where the mean is 0; 0, None
    where the mean is above 0 and some repeat's ``cov`` is infinite, its last share 0: no upper
    bound, written null in JSON). ``below``:
    every repeat stopped by :attr:`SubsetSettings.stop_below`. ``accept_min``:
    the least acceptance rate of any level (0: some level's chains never moved; None: no level);
    ``accept``, ``rho``, ``free``, ``distinct``, ``roots``, ``lineages``: each repeat's per level
    (:func:`run_repeat`);
    ``saved_env_steps``: the repeats' sum.
    """
    from scipy import stats

    p = np.array([r["p_hat"] for r in results])
    mean = float(p.mean())
    if len(p) >= 2:
        half = float(stats.t.ppf(0.975, len(p) - 1) * p.std(ddof=1) / math.sqrt(len(p)))
        low, high = max(0.0, mean - half), mean + half
    else:
        low, high = math.nan, math.nan
    stalled = max((r["reach_upper95"] for r in results if r["stop"] in ("stalled", "stuck", "refuted")),
                  default=0.0)
    pooled = _pooled_refutations(results)
    stalled = max([stalled, *pooled.values()])
    high = max(high, stalled)
    rel = float(np.mean([r["rel_var"] for r in results])) / len(p)
    if mean <= 0:
        asym = (0.0, 0.0)
    elif math.isfinite(rel):
        asym = (mean * math.exp(-1.96 * math.sqrt(rel)), mean * math.exp(1.96 * math.sqrt(rel)))
    else:
        asym = (0.0, None)
    return dict(p_hat=mean, p_low=low, p_high=high, asym_low=asym[0], asym_high=asym[1],
                repeats=len(p), particles=settings.particles, seeds=settings.seeds,
                levels=float(np.mean([r["levels"] for r in results])),
                env_steps=int(sum(r["env_steps"] for r in results)),
                resim_env_steps=int(sum(r["resim_env_steps"] for r in results)),
                below=not pooled and all(r["stop"] == "below" for r in results), stalled_reach=stalled,
                refuted_pooled=sorted(pooled),
                accept_min=min((a for r in results for a in r["accept"]), default=None),
                accept=[r["accept"] for r in results], rho=[r["rho"] for r in results],
                free=[r["free"] for r in results], distinct=[r["distinct"] for r in results],
                roots=[r["roots"] for r in results], lineages=[r.get("lineages", []) for r in results],
                key_accept=[r.get("key_accept", []) for r in results],
                saved_env_steps=int(sum(r["saved_env_steps"] for r in results)),
                stops=sorted({r["stop"] for r in results}), p_hats=p.tolist())


def _pooled_refutations(results: list[dict]) -> dict:
    """``{repeat index: bound}`` of the repeats that every repeat's level 0, pooled, refutes: at some
    threshold ``b`` their 95 % bound of reaching it is below the low end of the Wilson 95 %
    interval of the pooled plain share at ``b`` (stricter than a repeat's own stop,
    :data:`REFUTE_Z`: a false alarm here costs only a looser bound, no level); the bound is that
    share's Wilson 95 % high end (the event lies below ``b``). Empty where a result has no plain
    scores (a run from before them)."""
    if not results or any(r.get("plain_low") is None for r in results):
        return {}
    plain = np.concatenate([np.asarray(r["plain_low"], np.float64) for r in results])
    n = sum(r["plain"] for r in results)
    out = {}
    for i, r in enumerate(results):
        for k, b in enumerate(r["thresholds"]):
            hits = int(np.sum(plain <= b))
            low, high = wilson_interval(hits, n)
            if _bound95(r["shares"][:k + 1], r["delta2"][:k + 1]) < float(low):
                out[i] = float(high)
                break
    return out


def estimate(system: LatentSystem, settings: SubsetSettings, out: Path | None = None,
             progress: Callable[[str], None] | None = None, tag: str = "") -> tuple[dict, list[dict]]:
    """Every repeat of ``settings`` in lockstep (resumed from ``out`` where checkpointed) and
    their combination.

    Returns:
      ``(combined, repeats)``: :func:`combine` and each repeat's :func:`run_repeat`.
    """
    reps = range(settings.repeats)
    checkpoints = None if out is None else [Path(out) / f"{tag}repeat{r:04d}.pkl" for r in reps]
    results = run_repeats(system, settings, reps, checkpoints, progress)
    return combine(results, settings), results


def exact_tail(a, t: float) -> float:
    """``P(a . z >= t)`` for ``z`` standard normal: ``Phi(-t / |a|)``."""
    from scipy import stats

    return float(stats.norm.sf(t / float(np.linalg.norm(a))))


class GaussianTail:
    """A toy :class:`LatentSystem` with an exact answer: the event ``a . z >= t``.

    The score is ``t - a . z`` (``<= 0`` exactly at the event,
    :func:`exact_tail`), pure NumPy, the same bits per sample whichever samples
    beside it (the product summed coordinate by coordinate). The key is unused
    (the event is a function of ``z`` alone); each sample counts one env-step.
    """

    def __init__(self, a, t: float, seed: int = 0):
        self.a = np.asarray(a, np.float64)
        self.t, self.seed = float(t), seed
        self.dim = len(self.a)

    def keys(self, ids) -> np.ndarray:
        ids = np.asarray(ids, np.int64)
        return np.stack([np.full(ids.shape, self.seed, np.uint32), ids.astype(np.uint32)], axis=-1)

    def evaluate(self, keys, z) -> Evaluation:
        z = np.asarray(z, np.float64)
        dot = np.zeros(len(z))
        for j in range(self.dim):
            dot = dot + z[:, j] * self.a[j]
        score = self.t - dot
        return Evaluation(score, np.ones(len(z), np.int64),
                          np.where(score <= 0, BREACH, TIMEOUT).astype(np.int32))
