"""Sweep specs: a TOML file (or a dict of the same shape) checked into a :class:`Spec`.

A spec has three tables::

    [sweep]                       # name, episodes_per_cell, seed, scenario, horizon, dt, duration,
                                  # adversary, lanes, specialise, adaptive, compare, rare
    [axes]                        # name = [values...] or {start, stop, num}
    [fixed]                       # name = value

Any :class:`jaxherd.types.Params` field, any static :class:`jaxherd.types.Config`
field but ``M`` and the derived ``strategies`` and ``obstacle_kinds``, and
``strategy`` may be an axis or fixed. Every check raises :class:`SpecError`:
one line naming the file, the key and what is allowed. Parsing touches no file but the spec itself
(and the scenario spec it names).

Parsing is the only pass through this module: :func:`parse_spec` returns a
plain :class:`Spec` that already holds every cell's values
(:attr:`Spec.values`), the axes an adaptive sweep refines and its worst-case
cells. The planner (:func:`jaxherd.sweep.plan_sweep`) turns each cell's
values into its Config and Params with :func:`jaxherd.scenarios.merge`, the
function that checked them here.

``[sweep] adversary = {method = "adam", restarts = 64, steps = 200}`` (any
field of :class:`jaxherd.adversary.AttackConfig`) also searches every cell's
worst-case attacker (``worst_min_J``, ``breach_found`` columns).

``[sweep] adaptive = {threshold = 0.95, confidence = 0.95, round = 64,
max_episodes = 4096, refine = 2}`` runs every cell in rounds until a
confidence interval valid under repeated looks decides it above or below the
threshold, then refines the grid where the decisions change
(:class:`Adaptive`, :mod:`jaxherd.sweep.adaptive`; docs/adaptive.md).

``[sweep] rare = {event = "breach", particles = 200, repeats = 10}`` (any field of
:class:`jaxherd.splitting.run.RareSettings`) also estimates every cell's probability of
the event by splitting (``p_hat``, ``p_low``, ``p_high``, ``rare_env_steps``, ``levels``
columns; :mod:`jaxherd.sweep.rare`); not with ``adaptive``.

``[sweep] compare = "corrected"`` (a value of the sweep's controller axis,
:data:`CONTROLLER_KEYS`) adds each cell's paired success difference to the cell
of that controller at the same point (:mod:`jaxherd.sweep.compare`). The
controllers of a point always meet the same episodes: a cell's key index is
its position over the axes that are not controller axes
(:func:`jaxherd.sweep.plan.key_cells`).

``[sweep] lanes = 4096`` sets the episodes stepped together on each device
(:func:`jaxherd.batch.run_batch`'s ``lanes``; default
:func:`jaxherd.batch.default_lanes` of the platform). Like the chunk size it
is how the sweep runs, not what it computes, so it is not part of
:attr:`Spec.hash`; the tables are bit-identical for one lane count on one
platform, and the manifest records it.

``[sweep] specialise = true`` runs each cell's step specialised to the
strategies it can draw and its world's obstacle kinds
(:func:`jaxherd.batch.specialised_config`; default
:func:`jaxherd.batch.default_specialise` of the platform: off on a CPU). It
too is how the sweep runs: the results round differently, the manifest
records it and a resume must use the same.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import itertools
import json
import math
import tomllib
import typing
from pathlib import Path

import numpy as np

from jaxherd import scenarios, types, validate
from jaxherd.adversary import AttackConfig, check_set, check_window, settings
from jaxherd.constants import CONTROLLER_KEYS
from jaxherd.scenarios import SCENARIOS
from jaxherd.splitting.run import RareSettings
from jaxherd.types import PARAM_NAMES, Config

# ``M`` is set by the scenario; the specialisation is derived (jaxherd.batch.specialised_config);
# ``latent_*`` are subset simulation's (jaxherd.splitting.episodes.LatentEpisodes).
STATIC_KEYS = tuple(f.name for f in dataclasses.fields(Config)
                    if f.name not in ("M", "strategies", "obstacle_kinds")
                    and not f.name.startswith("latent_"))
"""Config fields a spec may set (each distinct value compiles its own function)."""

STRATEGIES = types.STRATEGIES
"""Attacker strategies the ``strategy`` key may name (one-hot strategy weights)."""

PARAM_KEYS = (*PARAM_NAMES, *STATIC_KEYS, "strategy")
"""Every key allowed in ``[axes]`` and ``[fixed]``."""

SWEEP_KEYS = ("name", "episodes_per_cell", "seed", "scenario", "horizon", "dt", "duration", "adversary",
              "lanes", "specialise", "adaptive", "compare", "rare")
"""Keys allowed in ``[sweep]``."""

ADAPTIVE_KEYS = ("threshold", "confidence", "round", "max_episodes", "refine")
"""Keys of the ``[sweep] adaptive`` table (only ``threshold`` is required)."""

MAX_REFINE = 8
"""Most refinement levels: each level can double the cells along every refined axis."""

SECTIONS = ("sweep", "axes", "fixed")
RANGE_KEYS = ("start", "stop", "num")

_STATIC_TYPES = typing.get_type_hints(Config)


class SpecError(validate.ConfigError):
    """A bad sweep spec; the message is one line naming the key."""


@dataclasses.dataclass(frozen=True)
class Adaptive:
    """The ``[sweep] adaptive`` table: sequential cells and refinement.

    Attributes:
      threshold: the success rate a cell is decided against, in (0, 1).
      confidence: the probability that a cell's decision is right, in (0, 1).
      round: episodes a cell runs between two looks at its interval.
      max_episodes: episodes after which an undecided cell stops (default
        ``episodes_per_cell``).
      refine: refinement levels after the base grid is decided.
    """

    threshold: float
    confidence: float = 0.95
    round: int = 64
    max_episodes: int = 1
    refine: int = 0

    @property
    def looks(self) -> int:
        """The most rounds (looks at the interval) a cell can run."""
        return -(-self.max_episodes // self.round)


@dataclasses.dataclass(frozen=True)
class Spec:
    """A checked sweep spec: plain data, built by :func:`parse_spec` (or :func:`load_spec`), which
    fills the derived fields ``values``, ``refinable`` and ``worst_cells`` from the others.

    Attributes:
      name: sweep name.
      episodes_per_cell: episodes simulated in every cell.
      seed: base seed of every episode key (``jaxherd.batch.episode_key``).
      scenario: name in :data:`jaxherd.scenarios.SCENARIOS`.
      horizon, dt: the ``[sweep]`` overrides of ``Config.horizon`` / ``Config.dt``
        (None keeps the Config default).
      duration: simulated time [s] instead of a horizon: every cell's horizon
        is ``round(duration / dt)`` of its own dt (None: not given).
      axes: ``(name, values)`` pairs in spec order; the cells are their
        Cartesian product, the last axis varying fastest.
      fixed: ``name -> value`` overrides shared by every cell.
      source: the spec as bytes (the file itself, or TOML written from a dict).
      origin: where the spec came from (a path, or ``"<dict>"``), for messages.
      adversary: the worst-case search run in every cell, or None.
      lanes: the ``[sweep] lanes`` setting (None: the platform default).
      specialise: the ``[sweep] specialise`` setting (None: the platform default).
      adaptive: the sequential design (:class:`Adaptive`), or None for a uniform sweep.
      compare: the controller (a value of :attr:`compare_axis`) every cell is paired with, or None.
      rare: every cell's rare-event estimate by splitting (:mod:`jaxherd.sweep.rare`), or None.
      values: every cell's values by name (list index = cell index): the ``[sweep]``
        horizon, dt and duration given, then ``fixed``, then the cell's axis values;
        :func:`jaxherd.scenarios.merge` makes them its Config and Params.
      refinable: the axes an adaptive sweep refines (:func:`refinable_axes`).
      worst_cells: the most cells each level of an adaptive sweep can run
        (:func:`worst_case_cells`; ``(num_cells,)`` for a uniform sweep).
    """

    name: str
    episodes_per_cell: int
    seed: int
    scenario: str
    horizon: int | None
    dt: float | None
    axes: tuple[tuple[str, tuple], ...]
    fixed: dict
    source: bytes
    origin: str
    adversary: AttackConfig | None = None
    duration: float | None = None
    lanes: int | None = None
    specialise: bool | None = None
    adaptive: Adaptive | None = None
    compare: str | None = None
    rare: RareSettings | None = None
    values: tuple[dict, ...] = ()
    refinable: tuple[str, ...] = ()
    worst_cells: tuple[int, ...] = ()

    @property
    def axis_names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.axes)

    @property
    def controller_axes(self) -> tuple[str, ...]:
        """The axes that choose the controller (:data:`CONTROLLER_KEYS`), in spec order."""
        return tuple(name for name in self.axis_names if name in CONTROLLER_KEYS)

    @property
    def compare_axis(self) -> str | None:
        """The controller axis :attr:`compare` is a value of (None without ``compare``)."""
        if self.compare is None:
            return None
        return next(name for name, values in self.axes
                    if name in CONTROLLER_KEYS and self.compare in map(str, values))

    @property
    def num_cells(self) -> int:
        return math.prod(len(values) for _, values in self.axes)

    @property
    def num_episodes(self) -> int:
        return self.num_cells * self.episodes_per_cell

    def canonical(self) -> dict:
        """Everything that decides the results, as plain JSON-able data."""
        return dict(name=self.name, episodes_per_cell=self.episodes_per_cell, seed=self.seed,
                    scenario=self.scenario, horizon=self.horizon, dt=self.dt,
                    axes=[[n, list(v)] for n, v in self.axes], fixed=dict(sorted(self.fixed.items())),
                    **({} if self.adversary is None else {"adversary": self.adversary.canonical()}),
                    **({} if self.duration is None else {"duration": self.duration}),
                    **({} if self.adaptive is None else {"adaptive": dataclasses.asdict(self.adaptive)}),
                    **({} if self.compare is None else {"compare": self.compare}),
                    **({} if self.rare is None else {"rare": self.rare.canonical()}))

    @property
    def hash(self) -> str:
        """SHA-256 of :meth:`canonical`: equal for the same sweep whatever the comments or layout."""
        return hashlib.sha256(json.dumps(self.canonical()).encode()).hexdigest()


def refinable_axes(axes) -> tuple[str, ...]:
    """The axes an adaptive sweep refines (:attr:`Spec.refinable`): traced parameters whose
    values are numbers, of ``axes`` (``(name, values)`` pairs).

    Static settings (N, dt, horizon, ...: a value halfway would compile anew or
    not be an integer), ``strategy``, the obstacle counts (whole numbers) and
    vector values are never refined.
    """
    return tuple(name for name, values in axes
                 if name in PARAM_NAMES and name not in types.COUNT_PARAMS
                 and all(isinstance(v, float) for v in values))


def worst_case_cells(axes, refine: int) -> tuple[int, ...]:
    """The most cells each of ``refine`` levels of an adaptive sweep over ``axes`` can run,
    after the grid itself (level 0; :attr:`Spec.worst_cells`).

    Level ``L`` inserts cells halfway between neighbours one level-``(L-1)``
    step apart along a refined axis, and every cell lies on a line of the grid
    (all its axes but one at grid values), so level ``L`` adds at most
    ``(n_a - 1) 2^(L-1)`` cells on each line along each refined axis ``a``.
    """
    sizes = {name: len(values) for name, values in axes}
    cells = math.prod(sizes.values())
    out = [cells]
    for level in range(1, refine + 1):
        out.append(sum((sizes[a] - 1) * 2 ** (level - 1) * cells // sizes[a] for a in refinable_axes(axes)))
    return tuple(out)


def load_spec(path) -> Spec:
    """Read and check the TOML spec at ``path``.

    Raises:
      SpecError: unreadable file, TOML syntax or any check of :func:`parse_spec`.
    """
    path = Path(path)
    try:
        source = path.read_bytes()
    except OSError as err:
        raise SpecError(f"{path}: cannot read the spec ({err.strerror})") from None
    try:
        raw = tomllib.loads(source.decode("utf-8"))
    except UnicodeDecodeError:
        raise SpecError(f"{path}: invalid TOML: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as err:
        raise SpecError(f"{path}: invalid TOML: {' '.join(str(err).split())}") from None
    return parse_spec(raw, origin=str(path), source=source, default_name=path.stem)


def parse_spec(raw: dict, origin: str = "<dict>", source: bytes | None = None,
               default_name: str = "sweep") -> Spec:
    """Check a spec given as a dict (the parsed TOML) into a :class:`Spec`.

    Args:
      raw: ``{"sweep": {...}, "axes": {...}, "fixed": {...}}``.
      origin: named in error messages.
      source: the spec's bytes to copy into the output directory; None writes
        TOML from ``raw``.
      default_name: the sweep name when ``[sweep]`` has none.

    Raises:
      SpecError: one line naming the key and what is allowed.
    """
    def fail(msg):
        raise SpecError(f"{origin}: {msg}")

    if not isinstance(raw, dict):
        fail(f"a spec must be a table of tables, got {type(raw).__name__}")
    for key in raw:
        if key not in SECTIONS:
            fail(f"unknown section [{key}]; allowed: [sweep], [axes], [fixed]")
    tables = {}
    for section in SECTIONS:
        table = raw.get(section, {})
        if not isinstance(table, dict):
            fail(f"[{section}] must be a table, got {_show(table)}")
        tables[section] = table
    sweep, axes_raw, fixed_raw = tables["sweep"], tables["axes"], tables["fixed"]

    for key in sweep:
        if key not in SWEEP_KEYS:
            fail(f"[sweep] {key}: unknown key{_suggest(key, SWEEP_KEYS)}; allowed: {', '.join(SWEEP_KEYS)}")
    if "episodes_per_cell" not in sweep:
        fail("[sweep] episodes_per_cell: missing; give the number of episodes per cell (an integer >= 1)")
    episodes = sweep["episodes_per_cell"]
    seed = sweep.get("seed", 0)
    lanes = sweep.get("lanes")
    checked = {"episodes_per_cell": episodes, "seed": seed, **({"lanes": lanes} if "lanes" in sweep else {})}
    for key, value in checked.items():
        try:
            validate.check_int(key, value)
        except validate.ConfigError as err:
            fail(f"[sweep] {err}")
    specialise = sweep.get("specialise")
    if "specialise" in sweep and not isinstance(specialise, bool):
        fail(f"[sweep] specialise: must be true or false, got {_show(specialise)}")
    name = sweep.get("name", default_name)
    if not isinstance(name, str) or not name:
        fail(f"[sweep] name: must be a non-empty string, got {_show(name)}")
    scenario = _scenario(sweep.get("scenario", "paper"), fail)
    adversary = None
    if "adversary" in sweep:
        try:
            adversary = settings.from_table(sweep["adversary"])
        except validate.ConfigError as err:
            fail(f"[sweep] {err}")
    adaptive = _adaptive(sweep["adaptive"], episodes, fail) if "adaptive" in sweep else None
    rare = None
    if "rare" in sweep:
        if adaptive is not None:
            fail("[sweep] rare and adaptive: not in one spec (adaptive decides cells from plain episodes "
                 "in rounds; splitting has no such rounds)")
        try:
            rare = RareSettings.from_table(sweep["rare"])
        except validate.ConfigError as err:
            fail(f"[sweep] rare.{err}")

    for section, table in (("axes", axes_raw), ("fixed", fixed_raw)):
        for key in table:
            if key not in PARAM_KEYS and "." not in key:  # <controller>.<param>: checked with its value
                fail(f"[{section}] {key}: unknown parameter{_suggest(key, PARAM_KEYS)}; allowed: "
                     f"{', '.join(PARAM_KEYS)}")
            if section == "fixed" and key in axes_raw:
                fail(f"[fixed] {key}: also an axis; give it in [axes] or [fixed], not both")
            if key in ("horizon", "dt") and key in sweep:
                fail(f"[{section}] {key}: also set in [sweep]; give it once")
            if key == "horizon" and "duration" in sweep:
                fail(f"[{section}] horizon: [sweep] duration sets every cell's horizon; give one of them")

    statics = {}
    for key in ("horizon", "dt"):
        if key in sweep:
            statics[key] = _check_key("[sweep]", key, sweep[key], fail)
    duration = sweep.get("duration")
    if duration is not None:
        if "horizon" in sweep:
            fail("[sweep] duration: sets every cell's horizon; give duration or horizon, not both")
        if _is_int(duration) or isinstance(duration, float):
            duration = float(duration)
        if not isinstance(duration, float) or not math.isfinite(duration) or not duration > 0:
            fail(f"[sweep] duration: must be a number of seconds > 0, got {_show(sweep['duration'])}")

    _check_size(axes_raw, episodes if adaptive is None else adaptive.max_episodes, fail,
                "episodes_per_cell" if adaptive is None else "adaptive.max_episodes")
    # The controllers first: one named by its import path is imported and registered, so that its
    # parameters (<name>.<param>) are known wherever they stand.
    for section, table in (("[axes]", axes_raw), ("[fixed]", fixed_raw)):
        named = table.get("controller")
        for value in named if isinstance(named, list) else [named]:
            if isinstance(value, str):
                _check_key(section, "controller", value, fail)
    axes = []
    for key, spec_value in axes_raw.items():
        values = _axis_values(key, spec_value, fail)
        values = tuple(_check_key("[axes]", key, v, fail) for v in values)
        if len({json.dumps(v) for v in values}) != len(values):
            fail(f"[axes] {key}: repeated value in {_show(list(values))}; every value must differ")
        axes.append((key, values))
    fixed = {key: _check_key("[fixed]", key, v, fail) for key, v in fixed_raw.items()}
    compare = _compare(sweep, axes, adaptive, fail)
    worst = worst_case_cells(axes, 0 if adaptive is None else adaptive.refine)
    if adaptive is not None:
        most = sum(worst)
        if most > validate.MAX_CELLS:
            fail(f"[sweep] adaptive.refine: up to {most} cells after {adaptive.refine} levels; at most "
                 f"{validate.MAX_CELLS} (planning tabulates every cell): fewer levels or grid values")
        if most * adaptive.max_episodes > validate.MAX_EPISODES:
            fail(f"[sweep] adaptive.max_episodes: up to {most} cells x {adaptive.max_episodes} = "
                 f"{most * adaptive.max_episodes} episodes; at most {validate.MAX_EPISODES}")
    sections = {**{k: "[sweep]" for k in statics}, **{k: "[fixed]" for k in fixed},
                **{k: "[axes]" for k in axes_raw}}
    base = {**statics, **({} if duration is None else {"duration": duration}), **fixed}
    names = [key for key, _ in axes]
    source = source if source is not None else to_toml(raw).encode()
    cells = [{**base, **dict(zip(names, combo, strict=True))}
             for combo in itertools.product(*(values for _, values in axes))]
    world = scenarios.Scenario.load(scenario)

    def cell(index, values):
        return f"cell {index} ({', '.join(f'{k} = {values[k]}' for k in names)}):"

    for index, values in enumerate(cells):
        config_fields, overrides = scenarios.merge(world.fixed, values)
        try:
            config = Config(**config_fields)
        except ValueError as err:  # Config's checks of a combination, e.g. ablate with the printed controller
            fail(f"{cell(index, values)} {err}")
        try:
            world.check(overrides, config.dt, config)
            if duration is not None:
                validate.check_int("horizon", config.horizon, "horizon (duration / dt)")
        except validate.ConfigError as err:
            key = str(err).partition(":")[0]
            # A relation that fails in some cells only is named by its cell.
            where = sections.get(key) if len(cells) == 1 or key in axes_raw else None
            if where is None:
                where = cell(index, values)
            fail(f"{where} {err}")
        if adversary is not None:
            try:
                check_window(adversary, config)
            except validate.ConfigError as err:
                fail(f"[sweep] adversary.{err}")
            try:
                check_set(config)
            except validate.ConfigError as err:
                fail(f"[sweep] adversary: {err}")
    return Spec(name=name, episodes_per_cell=episodes, seed=seed, scenario=scenario,
                horizon=statics.get("horizon"), dt=statics.get("dt"), axes=tuple(axes), fixed=fixed,
                source=source, origin=origin, adversary=adversary, duration=duration, lanes=lanes,
                specialise=specialise, adaptive=adaptive, compare=compare, values=tuple(cells),
                refinable=refinable_axes(axes), worst_cells=worst, rare=rare)


def _compare(sweep: dict, axes: list, adaptive, fail) -> str | None:
    """The ``[sweep] compare`` controller: a value of one of the sweep's controller axes."""
    if "compare" not in sweep:
        return None
    value = sweep["compare"]
    choices = [str(v) for name, values in axes if name in CONTROLLER_KEYS for v in values]
    if not choices:
        fail(f"[sweep] compare: the sweep has no controller axis ({', '.join(CONTROLLER_KEYS)} in [axes]); "
             "nothing to compare with")
    if not isinstance(value, str) or value not in choices:
        fail(f"[sweep] compare: unknown controller {_show(value)}; the sweep's controllers: "
             f"{', '.join(choices)}")
    if adaptive is not None:
        fail("[sweep] compare: not with adaptive (its rounds and refinement decide each controller's cells "
             "apart, so the controllers of a point do not run the same episodes); compare in a uniform sweep")
    return value


def _scenario(value, fail) -> str:
    """The scenario (a name in SCENARIOS or a scenario spec path) passed to ``run_batch``."""
    if not isinstance(value, str):
        fail(f"[sweep] scenario: must be one of {', '.join(SCENARIOS)} or a scenario spec path, "
             f"got {_show(value)}")
    try:
        scenarios.load_scenario(value)
    except validate.ConfigError as err:
        fail(f"[sweep] scenario: {err}")
    return value


def _adaptive(value, episodes: int, fail) -> Adaptive:
    """The ``[sweep] adaptive`` table as an :class:`Adaptive` (``max_episodes`` defaults to ``episodes``)."""
    example = "{threshold = 0.95, confidence = 0.95, round = 64, max_episodes = 4096, refine = 0}"
    if not isinstance(value, dict):
        fail(f"[sweep] adaptive: must be a table such as {example}, got {_show(value)}")
    for key in value:
        if key not in ADAPTIVE_KEYS:
            fail(f"[sweep] adaptive.{key}: unknown key{_suggest(key, ADAPTIVE_KEYS)}; allowed: "
                 f"{', '.join(ADAPTIVE_KEYS)}")
    if "threshold" not in value:
        fail(f"[sweep] adaptive.threshold: missing; give the success rate to decide against, e.g. {example}")
    out = {}
    for key in ("threshold", "confidence"):
        v = value.get(key, Adaptive.confidence)
        if not _is_number(v) or not 0 < v < 1:
            fail(f"[sweep] adaptive.{key}: must be a number in (0, 1), got {_show(v)}")
        out[key] = float(v)
    limits = {"round": (1, validate.INTEGERS["episodes_per_cell"][1]),
              "max_episodes": (1, validate.INTEGERS["episodes_per_cell"][1]), "refine": (0, MAX_REFINE)}
    defaults = {"round": Adaptive.round, "max_episodes": episodes, "refine": Adaptive.refine}
    for key, (lo, hi) in limits.items():
        v = value.get(key, defaults[key])
        if not _is_int(v) or not lo <= v <= hi:
            fail(f"[sweep] adaptive.{key}: must be an integer in [{lo}, {hi}], got {_show(v)}")
        out[key] = v
    return Adaptive(**out)


def _check_size(axes_raw: dict, episodes: int, fail, key: str = "episodes_per_cell") -> None:
    """Refuse a grid too large to tabulate, or too many episodes, before any axis is expanded."""
    lengths = [len(v) if isinstance(v, (list, tuple)) else v.get("num") if isinstance(v, dict) else 1
               for v in axes_raw.values()]
    if not all(_is_int(n) for n in lengths):
        return  # a malformed range: _axis_values names it
    cells = math.prod(max(n, 1) for n in lengths)  # an empty axis is refused later, by name
    if cells > validate.MAX_CELLS:
        fail(f"[axes] {' x '.join(axes_raw)}: {' x '.join(map(str, lengths))} = {cells} cells; at most "
             f"{validate.MAX_CELLS} (planning tabulates every cell): split the sweep")
    if cells * episodes > validate.MAX_EPISODES:
        fail(f"[sweep] {key}: {cells} cells x {episodes} = {cells * episodes} episodes; at most "
             f"{validate.MAX_EPISODES}")


def _axis_values(key, value, fail) -> list:
    """An axis as a list: a non-empty list, or ``{start, stop, num}`` (``numpy.linspace``)."""
    if isinstance(value, (list, tuple)):
        if not value:
            fail(f"[axes] {key}: empty axis; give at least one value")
        return value
    if isinstance(value, dict):
        ok = (set(value) == set(RANGE_KEYS) and _is_number(value["start"]) and _is_number(value["stop"])
              and _is_int(value["num"]) and value["num"] >= 1)
        if not ok:
            fail(f"[axes] {key}: a range must be {{start = number, stop = number, num = integer >= 1}}, "
                 f"got {_show(value)}")
        return np.linspace(value["start"], value["stop"], value["num"]).tolist()
    fail(f"[axes] {key}: an axis must be a list of values or {{start, stop, num}}, got {_show(value)}")


def _check_key(where, key, value, fail):
    """Check one value of ``key``; returns it normalised (ints of float keys become floats)."""
    if key == "strategy":
        if not isinstance(value, str) or value not in STRATEGIES:
            fail(f"{where} strategy: attacker strategy {_show(value)} is not available; "
                 f"available: {', '.join(STRATEGIES)}")
        return value
    if key in STATIC_KEYS:
        return _check_static(where, key, value, fail)
    try:
        validate.check_value(key, value)
    except validate.ConfigError as err:
        fail(f"{where} {err}")
    return [float(v) for v in value] if isinstance(value, (list, tuple)) else float(value)


def _check_static(where, key, value, fail):
    hint = _STATIC_TYPES[key]
    types = tuple(t for t in (typing.get_args(hint) or (hint,)) if t is not type(None))
    if float in types and _is_number(value):
        value = float(value)
    elif not any(isinstance(value, t) and (t is bool or not isinstance(value, bool)) for t in types):
        allowed = " or ".join(t.__name__ for t in types)
        fail(f"{where} {key}: must be {'an' if allowed[0] in 'aeiou' else 'a'} {allowed}, got {_show(value)}")
    try:
        if key in validate.INTEGERS:
            validate.check_int(key, value)
        elif key == "dt":
            validate.check_dt(value)
    except validate.ConfigError as err:
        fail(f"{where} {err}")
    try:
        Config(**{key: value})
    except ValueError as err:
        fail(f"{where} {key}: {err}")
    return value


def to_toml(raw: dict) -> str:
    """TOML text of a checked spec dict (tables of numbers, strings, lists and
    ``{start, stop, num}`` tables)."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + "}"
        # A string: JSON's escapes are TOML's, but not its \\uD800 surrogate pairs (kept as
        # characters here) and TOML also escapes DEL.
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")

    lines = []
    for section, table in raw.items():
        lines.append(f"[{section}]")
        lines.extend(f"{k} = {value(v)}" for k, v in table.items())
        lines.append("")
    return "\n".join(lines)


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _show(v) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _suggest(key, allowed) -> str:
    close = difflib.get_close_matches(key, allowed, n=1)
    return f" (did you mean {close[0]}?)" if close else ""
