""":func:`rare`: a cell's rare-failure probability by splitting (or subset simulation),
stratified by strategy, with its output directory (checkpoints per level, summary,
failing particles or samples)."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

from jaxherd import batch, scenarios
from jaxherd.splitting import ams, episodes, subset
from jaxherd.types import NOISE_LAWS, Config
from jaxherd.validate import ConfigError


class RareReport(NamedTuple):
    """What :func:`rare` returns."""

    summary: dict  # the cell: p_hat, p_low, p_high, env_steps, levels, below, ...
    strata: list  # one dict per drawn strategy: its method, weight and estimate
    failures: list  # failing particles in replayable form (:func:`jaxherd.splitting.episodes.replay`)
    run: dict  # what identifies the run (scenario, overrides, config, event, settings, seed, cell, lanes)

    def lines(self) -> list[str]:
        """The report as printed by ``jaxherd rare``."""
        s = self.summary
        out = [f"{'strategy':<9} {'weight':>6} {'method':<11} {'p_hat':>10} {'p_low':>10} {'p_high':>10} "
               f"{'env-steps':>12} {'levels':>6}"]
        for r in self.strata:
            out.append(f"{r['strategy']:<9} {r['weight']:>6.3f} {r['method']:<11} {r['p_hat']:>10.3g} "
                       f"{r['p_low']:>10.3g} {r['p_high']:>10.3g} {r['env_steps']:>12d} "
                       f"{r.get('levels', 0):>6.1f}")
        below = f"; below {self.run['settings']['stop_below']:g} at 95 % where split" if s["below"] else ""
        out.append(f"{self.run['event']} probability {s['p_hat']:.3g} (95 %: {s['p_low']:.3g} .. "
                   f"{s['p_high']:.3g}), {s['env_steps']} env-steps{below}")
        for r in self.strata:
            if r.get("refuted_pooled"):
                which = ", ".join(map(str, r["refuted_pooled"]))
                out.append(f"{r['strategy']}: repeats {which} refuted by every repeat's level 0 pooled "
                           f"(no below; their bound from those plain scores)")
        for r in self.strata:
            if "stuck" in r.get("stops", ()):
                last = ", ".join(str(lin[-1]) for lin in r.get("lineages", []) if lin)
                seen = f" (the repeats' last levels descend from {last} of level 0's samples)" if last else ""
                out.append(f"{r['strategy']}: a repeat stopped stuck{seen}: no below; the high end is at "
                           f"least its bound of reaching the level it stopped at")
        if s["monte_carlo_strata"]:
            names = ", ".join(s["monte_carlo_strata"])
            why = "z moves nothing" if self.run.get("method") == "subset" else "no randomness after the reset"
            out.append(f"plain Monte-Carlo ({why}): {names}")
        return out


def _identity(scenario: str, overrides, config: Config, event, score, settings, mc_episodes, seed, cell,
              lanes, others: str = "keep"):
    config_dict = dataclasses.asdict(config)
    for field in dataclasses.fields(Config):  # at their defaults, the runs before they existed resume
        new = field.name.startswith(("latent_noise_", "latent_layout"))
        if new and config_dict[field.name] == field.default:
            del config_dict[field.name]
    run = dict(scenario=scenario, overrides=overrides, config=config_dict,
               event=event, settings=dataclasses.asdict(settings), mc_episodes=mc_episodes, seed=seed,
               cell=cell, lanes=lanes)
    if score != "distance":  # the runs before the option existed stay resumable
        run["score"] = score
    if others != "keep":  # so do those before this one
        run["others"] = others
    if isinstance(settings, subset.SubsetSettings):  # so do the splitting runs before subset simulation
        run["method"] = "subset"
        if settings.moves == "global":  # and those before local moves
            del run["settings"]["moves"]
        if settings.min_lineages == subset.MIN_ROOTS:  # and those before min_lineages
            del run["settings"]["min_lineages"]
        if settings.key_moves:  # the runs whose grouped gamma counted roots under key moves are not
            run["groups"] = "lineage"  # resumed under lineages (without key moves they are its roots)
        if config.noise:  # the runs before the sensing noise was in z are not resumed
            run["noise"] = "latent"
    # The runs before a last segment ending otherwise scored +inf are not resumed under it.
    run["last_segment"] = "inf"
    return run


def _claim(out: Path, run: dict) -> None:
    """Start or resume ``out``: refused where it holds a run of other settings."""
    path = out / "run.json"
    text = json.dumps(run, sort_keys=True, default=list)
    if path.exists():
        if json.loads(path.read_text()) != json.loads(text):
            raise ConfigError(f"--out: {out} holds a rare run with other settings (see {path})")
        return
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def _split_row(combined: dict, settings) -> dict:
    keys = ("p_hat", "p_low", "p_high", "asym_low", "asym_high", "env_steps", "resim_env_steps", "levels",
            "below", "stops", "repeats", "p_hats", "accept_min", "accept", "rho", "free", "distinct", "roots",
            "lineages", "saved_env_steps", "key_accept", "refuted_pooled")
    row = {k: combined[k] for k in keys if k in combined}
    if combined["below"]:
        row["p_high"] = max(row["p_high"], settings.stop_below)
    return row


@dataclasses.dataclass(frozen=True)
class RareSettings:
    """The settings of :func:`rare` as a sweep gives them (``[sweep] rare``, :mod:`jaxherd.sweep.rare`).

    ``method``: ``"ams"`` (generalised adaptive multilevel splitting,
    :class:`jaxherd.splitting.ams.AMSSettings`) or ``"subset"`` (subset simulation
    over the episodes' latent vector, :class:`jaxherd.splitting.subset.SubsetSettings`:
    ``particles`` is then the samples per level N, ``quantile`` the share p0 of a
    level that seeds the next, ``accept`` the acceptance rate its proposal is
    adapted toward, ``moves`` its moves: ``"global"``, or ``"local"``, ``"local_own"``,
    ``"local_closest"`` or ``"local_near"`` in time, :data:`jaxherd.splitting.subset.MOVES`;
    ``key_moves`` the share of moves that propose a fresh key; ``first`` level 0's samples N0
    (0: N; more puts every mode of prior mass above about 1 / N0 among the seeds and checks
    every level against them); ``min_lineages`` the fewest of level 0's samples a level's samples
    may descend from before a repeat stops as stuck; ``others`` how a sample that ends by another
    failure scores
    (``"keep"`` its running minimum, ``"inf"`` outside every level:
    :data:`jaxherd.splitting.episodes.OTHERS`); ``latent_noise`` how the sensing noise is drawn
    from z, ``Config.latent_noise_law``: ``"hash"``, ``"rotation"`` or ``"normal"``;
    ``latent_layout`` the paper world's layout in z, ``Config.latent_layout``).

    Raises:
      ConfigError: an unknown event, score or method, particles < 2, a quantile
        outside (0, 1), repeats < 1, a budget that cannot reach the event, subset's
        N p0 not an integer >= 1, accept outside (0, 1), first neither 0 nor >= particles,
        min_lineages below 1, accept, moves, key_moves, first, min_lineages, others, latent_noise or
        latent_layout given for ams, unknown
        moves or noise law (one line, naming the key).
    """

    event: str = "breach"
    particles: int = 100
    quantile: float = 0.1
    repeats: int = 10
    max_levels: int = 2000
    floor: float = 1e-9
    stop_below: float = 0.0
    mc_episodes: int = 10_000
    score: str = "distance"
    method: str = "ams"
    accept: float = 0.4
    moves: str = "global"
    key_moves: float = 0.0
    first: int = 0
    min_lineages: int = subset.MIN_ROOTS
    others: str = "keep"
    latent_noise: str = "hash"
    latent_layout: bool = False

    def __post_init__(self):
        if self.event not in episodes.EVENTS:
            raise ConfigError(f"event: must be one of {', '.join(episodes.EVENTS)}, got {self.event!r}")
        if self.score not in episodes.SCORES or (self.score != "distance" and self.event != "breach"):
            raise ConfigError(f"score: must be one of {', '.join(episodes.SCORES)} (judgment: breach only), "
                              f"got {self.score!r} for {self.event}")
        if type(self.mc_episodes) is not int or self.mc_episodes < 1:
            raise ConfigError(f"mc_episodes: must be an integer >= 1, got {self.mc_episodes!r}")
        if self.method not in METHODS:
            raise ConfigError(f"method: must be one of {', '.join(METHODS)}, got {self.method!r}")
        for name in SUBSET_ONLY[1:]:
            if self.method == "ams" and getattr(self, name) != getattr(RareSettings, name):
                raise ConfigError(f"{name}: only with method = 'subset' (a setting of its moves or latent "
                                  f"vector), got {getattr(self, name)!r} with ams")
        episodes.check_others(self.others)
        if self.latent_noise not in NOISE_LAWS:
            raise ConfigError(f"latent_noise: must be one of {', '.join(NOISE_LAWS)}, "
                              f"got {self.latent_noise!r}")
        if not isinstance(self.latent_layout, bool):
            raise ConfigError(f"latent_layout: must be true or false, got {self.latent_layout!r}")
        self.estimator()

    def estimator(self, seed: int = 0):
        """The settings of each repeat of :attr:`method`: :meth:`ams` or :meth:`subset`."""
        return self.ams(seed) if self.method == "ams" else self.subset(seed)

    def subset(self, seed: int = 0) -> subset.SubsetSettings:
        """The subset-simulation settings of each repeat (checked:
        :class:`jaxherd.splitting.subset.SubsetSettings`)."""
        return subset.SubsetSettings(particles=self.particles, quantile=self.quantile, repeats=self.repeats,
                                     max_levels=self.max_levels, floor=self.floor, stop_below=self.stop_below,
                                     accept=self.accept, moves=self.moves, key_moves=self.key_moves,
                                     first=self.first, min_lineages=self.min_lineages, seed=seed)

    def ams(self, seed: int = 0) -> ams.AMSSettings:
        """The splitting settings of each repeat (checked: :class:`jaxherd.splitting.ams.AMSSettings`)."""
        return ams.AMSSettings(particles=self.particles, quantile=self.quantile, repeats=self.repeats,
                               max_levels=self.max_levels, floor=self.floor, stop_below=self.stop_below,
                               seed=seed)

    @classmethod
    def from_table(cls, table) -> RareSettings:
        """The settings of a ``rare`` table (a dict).

        Raises:
          ConfigError: not a table, an unknown key, or a bad value (one line).
        """
        if not isinstance(table, dict):
            raise ConfigError(f"must be a table such as {{event = 'breach', particles = 100}}, got {table!r}")
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(table) - set(names))
        if unknown:
            raise ConfigError(f"{unknown[0]}: unknown key (allowed: {', '.join(names)})")
        return cls(**table)

    def canonical(self) -> dict:
        """Everything that decides the results (the spec hash's part; without ``method`` and
        ``accept`` for ams, so the specs from before subset simulation keep their hashes, and
        without ``moves``, ``key_moves``, ``first``, ``min_lineages``, ``others``, ``latent_noise``
        and ``latent_layout`` at their defaults, so do those from before them)."""
        out = dataclasses.asdict(self)
        if self.method == "ams":
            del out["method"], out["accept"]
        for name in SUBSET_ONLY[2:]:
            if out[name] == getattr(RareSettings, name):
                del out[name]
        return out

    def latent_config(self, config: Config) -> Config:
        """``config`` with the latent vector's options (subset simulation: ``latent_noise``,
        ``latent_layout``; ams: unchanged)."""
        if self.method != "subset":
            return config
        return dataclasses.replace(config, latent_noise_law=self.latent_noise,
                                   latent_layout=self.latent_layout)


SUBSET_ONLY = ("method", "accept", "moves", "key_moves", "first", "min_lineages", "others", "latent_noise",
               "latent_layout")
""":class:`RareSettings` keys of subset simulation (past the first two: dropped from the spec hash at
their defaults)."""

METHODS = ("ams", "subset")
"""The estimators :func:`rare` runs: generalised adaptive multilevel splitting, subset simulation."""

SPLIT = ("splitting", "subset")
"""The stratum methods estimated by repeats (the others by plain Monte-Carlo)."""


class Unit(NamedTuple):
    """One independent piece of a cell's estimate: a repeat of a split stratum, or a
    stratum's plain Monte-Carlo (``repeat`` -1). Units run in any order and anywhere."""

    strategy: str
    repeat: int


@dataclasses.dataclass(frozen=True)
class RareCell:
    """One cell's rare-event estimate, as :class:`Unit` pieces (:func:`rare`; in a sweep,
    :mod:`jaxherd.sweep.rare` runs every cell's units, on Ray where asked).

    Attributes:
      scenario: the scenario's name; config, params: the cell's.
      event, score, mc_episodes, seed, cell, lanes: as :func:`rare`.
      settings: each repeat's: :class:`jaxherd.splitting.ams.AMSSettings` (splitting) or
        :class:`jaxherd.splitting.subset.SubsetSettings` (subset simulation).
      out: the cell's directory (checkpoints per level; None: none).
      run: what identifies the run (``run.json``).
    """

    scenario: str
    config: Config
    params: object
    event: str
    settings: ams.AMSSettings | subset.SubsetSettings
    mc_episodes: int
    seed: int
    cell: int
    lanes: int
    score: str
    out: Path | None
    run: dict

    @property
    def method(self) -> str:
        """``"ams"`` or ``"subset"`` (:data:`METHODS`), by :attr:`settings`."""
        return "subset" if isinstance(self.settings, subset.SubsetSettings) else "ams"

    @property
    def _estimator(self):
        return subset if self.method == "subset" else ams

    @property
    def strata(self) -> list:
        if self.method == "subset":
            return episodes.latent_strata(self.params, self.config)
        return episodes.strata(self.params, self.config)

    def units(self) -> list[Unit]:
        """Every repeat of every split stratum, then every Monte-Carlo stratum."""
        split = [Unit(st.strategy, r) for st in self.strata if st.method in SPLIT
                 for r in range(self.settings.repeats)]
        return split + [Unit(st.strategy, -1) for st in self.strata if st.method == "monte_carlo"]

    def claim(self) -> None:
        """Start or resume :attr:`out`: refused where it holds a run of other settings."""
        if self.out is not None:
            _claim(self.out, self.run)

    def _system(self, strategy: str):
        args = (self.scenario, self.config, episodes.stratum_params(self.params, strategy), self.event,
                self.seed, self.cell, self.lanes, self.score)
        if self.method == "subset":
            return episodes.LatentEpisodes(*args, others=self.run.get("others", "keep"))
        return episodes.Episodes(*args)

    def run_unit(self, unit: Unit, progress: Callable[[str], None] | None = None) -> dict:
        """One unit, resumed from its checkpoint where there is one (the same bits either way)."""
        sp = episodes.stratum_params(self.params, unit.strategy)
        if unit.repeat < 0:
            return _monte_carlo(self.out, self.scenario, self.config, sp, self.event, self.mc_episodes,
                                self.seed, self.cell, unit.strategy)
        system = self._system(unit.strategy)
        checkpoint = None if self.out is None else self.out / "checkpoints" / _checkpoint_name(unit)
        say = None if progress is None else (lambda line, s=unit.strategy: progress(f"{s}: {line}"))
        return self._estimator.run_repeat(system, self.settings, unit.repeat, checkpoint, say)

    def run_units(self, units, progress: Callable[[str], None] | None = None) -> dict:
        """``{unit: result}`` of ``units``: the repeats of each split stratum in lockstep
        (:func:`jaxherd.splitting.ams.run_repeats`, :func:`jaxherd.splitting.subset.run_repeats`:
        their levels extended in one lane batch, each repeat's bits those of :meth:`run_unit`),
        the Monte-Carlo strata one by one."""
        units = list(units)
        out = {u: self.run_unit(u, progress) for u in units if u.repeat < 0}
        for strategy in dict.fromkeys(u.strategy for u in units if u.repeat >= 0):
            mine = [u for u in units if u.strategy == strategy and u.repeat >= 0]
            system = self._system(strategy)
            checkpoints = [None if self.out is None else self.out / "checkpoints" / _checkpoint_name(u)
                           for u in mine]
            say = None if progress is None else (lambda line, s=strategy: progress(f"{s}: {line}"))
            repeats = [u.repeat for u in mine]
            results = self._estimator.run_repeats(system, self.settings, repeats, checkpoints, say)
            out.update(zip(mine, results, strict=True))
        return {u: out[u] for u in units}

    def report(self, results: dict) -> RareReport:
        """The cell's report from every unit's result (``{unit: result}``), written to :attr:`out`."""
        rows, failures = [], []
        for st in self.strata:
            row = dict(strategy=st.strategy, weight=st.weight, method=st.method)
            if st.method in SPLIT:
                reps = [results[Unit(st.strategy, r)] for r in range(self.settings.repeats)]
                row.update(_split_row(self._estimator.combine(reps, self.settings), self.settings))
                for r, rep in enumerate(reps):
                    failures += [dict(strategy=st.strategy, repeat=r, **f) for f in rep["failures"]]
            else:
                row.update(results[Unit(st.strategy, -1)])
            rows.append(row)
        summary = dict(
            p_hat=sum(r["weight"] * r["p_hat"] for r in rows),
            p_low=sum(r["weight"] * r["p_low"] for r in rows),
            p_high=sum(r["weight"] * r["p_high"] for r in rows),
            env_steps=sum(r["env_steps"] for r in rows),
            levels=max((r["levels"] for r in rows if r["method"] in SPLIT), default=0.0),
            below=all(r["below"] for r in rows if r["method"] in SPLIT),
            monte_carlo_strata=[r["strategy"] for r in rows if r["method"] == "monte_carlo"],
        )
        report = RareReport(summary, rows, failures, self.run)
        if self.out is not None:
            _write(self.out / "summary.json", dict(run=self.run, summary=summary, strata=rows))
            _write(self.out / "failures.json", dict(run=self.run, particles=failures))
        return report


def _checkpoint_name(unit: Unit) -> str:
    return f"{unit.strategy}_repeat{unit.repeat:04d}.pkl"


def rare_cell(scenario: str, config: Config, params, event: str = "breach", *, particles: int = 100,
              quantile: float = 0.1, repeats: int = 10, max_levels: int = 2000, floor: float = 1e-9,
              stop_below: float = 0.0, mc_episodes: int = 10_000, seed: int = 0, cell: int = 0,
              lanes: int | None = None, score: str = "distance", method: str = "ams", accept: float = 0.4,
              moves: str = "global", key_moves: float = 0.0, first: int = 0,
              min_lineages: int = subset.MIN_ROOTS, others: str = "keep", latent_noise: str = "hash",
              latent_layout: bool = False, out=None, overrides=None) -> RareCell:
    """The :class:`RareCell` of a cell given by its scenario name, config and params.

    Raises:
      ConfigError: a bad setting, event, score or method, a budget that cannot reach
        the event, breach with a controller that declares no containment set, a cell
        with no stratum to split (one line each).
    """
    rare_settings = RareSettings(event=event, particles=particles, quantile=quantile, repeats=repeats,
                                 max_levels=max_levels, floor=floor, stop_below=stop_below,
                                 mc_episodes=mc_episodes, score=score, method=method, accept=accept,
                                 moves=moves, key_moves=key_moves, first=first, min_lineages=min_lineages,
                                 others=others, latent_noise=latent_noise, latent_layout=latent_layout)
    settings = rare_settings.estimator(seed)
    config = rare_settings.latent_config(config)
    episodes.check_event(event, config)
    episodes.check_layout(scenario, config.latent_layout)
    (episodes.latent_strata if method == "subset" else episodes.strata)(params, config)
    lanes = batch.resolve_lanes(lanes)
    run = _identity(scenario, overrides, config, event, score, settings, mc_episodes, seed, cell, lanes,
                    others)
    return RareCell(scenario, config, params, event, settings, mc_episodes, seed, cell, lanes, score,
                    None if out is None else Path(out), run)


def rare(scenario="paper", event: str = "breach", *, config: Config | None = None, particles: int = 100,
         quantile: float = 0.1, repeats: int = 10, max_levels: int = 2000, floor: float = 1e-9,
         stop_below: float = 0.0, mc_episodes: int = 10_000, seed: int = 0, cell: int = 0,
         lanes: int | None = None, score: str = "distance", method: str = "ams", accept: float = 0.4,
         moves: str = "global", key_moves: float = 0.0, first: int = 0,
         min_lineages: int = subset.MIN_ROOTS, others: str = "keep", latent_noise: str = "hash",
         latent_layout: bool = False, out=None, progress: Callable[[str], None] | None = None,
         **overrides) -> RareReport:
    """The probability that an episode of a cell ends by ``event``, by splitting or subset simulation.

    The cell is stratified by its drawn strategy (weights known): ``paper``,
    ``feint`` and ``wander`` (randomness after the reset; every strategy under
    sensing noise, ``config.noise`` with ``sense_sigma > 0``) by generalised adaptive
    multilevel splitting (:mod:`jaxherd.splitting.ams`), ``repeats`` independent
    repeats of ``particles`` particles; the others by ``mc_episodes`` plain
    Monte-Carlo episodes (their floor is plain Monte-Carlo's). The cell's
    estimate is the weighted sum; its interval the weighted sum of the
    strata's 95 % intervals (conservative).

    With ``method="subset"`` the strata a latent vector moves
    (:func:`jaxherd.splitting.episodes.latent_strata`) are estimated by subset
    simulation (:mod:`jaxherd.splitting.subset`) over their episodes as functions
    of ``(key, z)`` (:class:`jaxherd.splitting.episodes.LatentEpisodes`):
    ``repeats`` repeats of ``particles`` samples a level, ``quantile`` the share
    p0 of a level that seeds the next, ``accept`` the target acceptance rate,
    ``moves`` one of :data:`jaxherd.splitting.subset.MOVES` (in time: :mod:`jaxherd.splitting.subset`),
    ``key_moves`` the share of moves that draw a fresh key, ``first`` level 0's samples (0: as many
    as a level's), ``min_lineages`` the fewest of level 0's samples a level may descend from
    before a repeat stops as stuck, ``others`` how a sample ended by another failure scores,
    ``latent_noise`` and
    ``latent_layout`` what of the sensing noise and the paper world's layout z holds
    (:class:`RareSettings`).

    Args:
      scenario: scenario name, spec path or :class:`jaxherd.scenarios.Scenario`.
      event: one of :data:`jaxherd.splitting.episodes.EVENTS`.
      config: static configuration (default ``Config()``; its dt, horizon and
        controller: any registered or import-path one; breach reads the
        containment set it declares).
      particles, quantile, repeats, max_levels, floor, stop_below, seed:
        :class:`jaxherd.splitting.ams.AMSSettings` (method ams) or
        :class:`jaxherd.splitting.subset.SubsetSettings` (method subset, with ``accept`` and ``moves``).
      method: ``"ams"`` (default) or ``"subset"``.
      mc_episodes: episodes of each plain Monte-Carlo stratum.
      seed, cell: root particle ``i`` is episode ``(seed, cell, i)``
        (:func:`jaxherd.batch.episode_key`).
      lanes: episodes stepped together (None: :func:`jaxherd.batch.default_lanes`).
      score: the breach score, one of :data:`jaxherd.splitting.episodes.SCORES`.
      out: a directory: checkpoints after every level, ``summary.json`` and
        ``failures.json`` (subset: the failing samples, ``root``, ``key``, ``z``); a
        rerun with the same settings resumes (finished repeats are read back) and
        gives the same bits.
      progress: called with one line per level (None: silent).
      **overrides: parameter values by name.

    Raises:
      ConfigError: a bad setting, event or override, a budget that cannot
        reach the event, breach with a controller that declares no containment
        set, a cell with no stratum to split, an ``out`` holding another run
        (one line each).
    """
    config = Config() if config is None else config
    resolved = scenarios.Scenario.resolve(scenario, overrides, config.dt, config)
    job = rare_cell(resolved.name, config, resolved.params(), event, particles=particles, quantile=quantile,
                    repeats=repeats, max_levels=max_levels, floor=floor, stop_below=stop_below,
                    mc_episodes=mc_episodes, seed=seed, cell=cell, lanes=lanes, score=score, method=method,
                    accept=accept, moves=moves, key_moves=key_moves, first=first,
                    min_lineages=min_lineages, others=others, latent_noise=latent_noise,
                    latent_layout=latent_layout, out=out, overrides=resolved.overrides)
    job.claim()
    return job.report(job.run_units(job.units(), progress))


def _monte_carlo(out, name, config, params, event, episodes_n, seed, cell, strategy) -> dict:
    path = None if out is None else out / "checkpoints" / f"{strategy}_mc.json"
    if path is not None and path.exists():
        return json.loads(path.read_text())
    row = episodes.monte_carlo(name, config, params, event, episodes_n, seed, cell)
    row = dict(row, levels=0.0, below=False)
    if path is not None:
        _write(path, row)
    return row


def _write(path: Path, data: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1, default=_plain))
    tmp.replace(path)


def _plain(value):
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    raise TypeError(f"not JSON: {type(value).__name__}")


def stderr_progress(line: str) -> None:
    """The CLI's progress: one line per level on stderr."""
    print(line, file=sys.stderr, flush=True)
