"""Scenarios: a world builder plus the parameter values it runs with.

A scenario is a TOML spec (the format of the sweep specs)::

    [scenario]
    world = "random"          # a builder in WORLDS: "paper" or "random"
    description = "..."       # optional
    [fixed]
    R_e = [0.4, 1.6]          # Params overrides: numbers, pairs, ranges

``paper`` and ``random`` ship with the package (``jaxherd/scenario_specs``);
wherever a name works, so does a path to a spec file. The builders:

- ``paper``: Table I and the Section V layout of docs/controller.md, randomised per
  episode (obstacle centres jittered by +- ``obstacle_jitter`` per axis,
  moving-obstacle phases drawn when ``random_phase`` is 1; with both 0 it is
  the paper's exact layout); the attacker's traits are drawn from the
  strategy weights and ranges like in any world.
- ``random``: :func:`jaxherd.worlds.sample_world`.

Every entry point (``jaxherd run``, ``attack``, ``figure``,
:func:`jaxherd.batch.simulate`, :func:`jaxherd.adversary.attack`, the
analysis scripts) resolves a scenario the same way, once:
:meth:`Scenario.resolve` reads the spec, puts the user's overrides on top of
its ``[fixed]`` values and checks the merged set (the same checks and
messages everywhere); :meth:`Scenario.params` is then the :class:`Params` of
the run and :meth:`Scenario.state` its world builder.

One function puts values on top of a scenario's: :func:`merge`. The
overrides of :meth:`Scenario.resolve`, each cell of a sweep spec (its checks
in :func:`jaxherd.spec.parse_spec`, its Config and Params in
:func:`jaxherd.sweep.plan_sweep`) and a replayed row
(:func:`jaxherd.sweep.replay`) all go through it.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxherd import attackers, numerics, sim, validate, world, worlds
from jaxherd.types import (
    OBSTACLE_KINDS,
    PARAM_DEFAULTS,
    STATIC_DEFAULTS,
    Config,
    Obstacles,
    Params,
    State,
    make_params,
    strategy_weights,
)

# (centre x, centre y, radius, amp x, amp y, omega, phase)
PAPER_OBSTACLES = np.array([
    [7.0, 11.5, 1.0, 0.0, 0.0, 0.0, 0.0],
    [12.0, 12.0, 1.2, 0.0, 0.0, 0.0, 0.0],
    [14.5, 18.5, 1.0, 0.0, 0.0, 0.0, 0.0],
    [17.5, 13.0, 1.3, 0.0, 0.0, 0.0, 0.0],
    [10.5, 15.0, 0.6, 2.0, -2.0, 0.12, 0.0],
    [15.5, 15.5, 0.5, -2.0, 0.0, 0.15, 1.0],
])
PAPER_ATTACKER_START = (0.0, 0.0)
PAPER_DEFENDER_RING = 4.0  # [m] from the protected-area centre
PAPER_DEFENDER_BEARINGS = (-90.0, 30.0, 150.0)  # [deg], N = 3


PAPER_LAYOUT_DRAWS = 3 * len(PAPER_OBSTACLES)
"""The uniforms that randomise the paper's obstacles: each one's two jitter coordinates, then the phases."""


def paper_obstacles(key, config: Config, params: Params, layout=None) -> Obstacles:
    """The paper's six obstacles in the first slots of ``config.M``, randomised by ``key``, or by
    ``layout`` (``[PAPER_LAYOUT_DRAWS]`` uniforms in [0, 1): the jitters, then the phases) where given."""
    k = len(PAPER_OBSTACLES)
    if config.M < k:
        raise ValueError(f"the paper scenario needs M >= {k} obstacle slots, got M={config.M}")
    dtype = params.V_A.dtype
    table = jnp.asarray(PAPER_OBSTACLES, dtype)
    if layout is None:  # uniform(k_jit, (k, 2), -1, 1) and uniform(k_phase, (k,), 0, 2 pi) in one draw
        u = numerics.uniform_rows(jax.random.split(key), 2 * k, dtype)
    else:
        layout = jnp.asarray(layout, dtype)
        u = jnp.stack([layout[:2 * k], jnp.concatenate([layout[2 * k:], jnp.zeros(k, dtype)])])
    jitter = (2.0 * u[0].reshape(k, 2) - 1.0) * params.obstacle_jitter
    moving = table[:, 5] > 0
    drawn = 2 * jnp.pi * u[1, :k]
    phase = jnp.where(moving & (params.random_phase > 0), drawn, table[:, 6])
    pad = config.M - k

    def slots(x, fill=0.0):
        return jnp.concatenate([x, jnp.full((pad,) + x.shape[1:], fill, x.dtype)])

    return world.obstacles(
        slots(table[:, :2] + jitter), slots(table[:, 2], 1.0),
        jnp.concatenate([jnp.ones(k, bool), jnp.zeros(pad, bool)]),
        amp=slots(table[:, 3:5]), omega=slots(table[:, 5]), phase=slots(phase))


def paper_defenders(config: Config, params: Params):
    """Defender starts on a 4 m ring around the protected area ``[N, 2]``.

    N = 3 uses the paper's bearings -90, 30, 150 deg; other N spread evenly from -90 deg.
    """
    if config.N == 3:
        bearings = np.deg2rad(np.array(PAPER_DEFENDER_BEARINGS))
    else:
        bearings = np.deg2rad(-90.0) + 2 * np.pi * np.arange(config.N) / config.N
    ring = jnp.asarray(np.stack([np.cos(bearings), np.sin(bearings)], -1), params.V_A.dtype)
    return params.x_P + PAPER_DEFENDER_RING * ring


def paper_state(key, config: Config, params: Params, layout=None) -> State:
    """Initial state of a (randomised) paper episode.

    The obstacles use ``key`` itself (as they always have), or ``layout``
    (:func:`paper_obstacles`); the attacker's traits and the area radii use keys
    folded from it, so the defaults (the paper strategy, fixed R_e and speed)
    leave the paper episodes unchanged.
    """
    dtype = params.V_A.dtype
    x_A = jnp.asarray(PAPER_ATTACKER_START, dtype)
    k_traits, k_areas = jax.vmap(lambda d: jax.random.fold_in(key, d))(jnp.arange(1, 3))  # one threefry
    traits = attackers.sample_traits(k_traits, params)
    u = jax.random.uniform(k_areas, (2,), dtype)
    areas = (params.x_P, numerics.from_range(u[0], params.r_P),
             params.x_T, numerics.from_range(u[1], params.r_T))
    defenders = paper_defenders(config, params)
    return sim.initial_state(x_A, defenders, paper_obstacles(key, config, params, layout), config, params,
                             traits, areas, key=key)


WORLDS = {"paper": paper_state, "random": worlds.sample_world}
"""World builders by name: ``fn(key, config, params) -> State``."""

WORLD_KINDS = {"paper": ("static", "sine"), "random": OBSTACLE_KINDS}
"""The obstacle kinds each world builder can place (what a specialised step
compiles: :func:`jaxherd.batch.specialised_config`)."""

SPEC_DIR = Path(__file__).parent / "scenario_specs"
SCENARIOS = {"paper": SPEC_DIR / "paper.toml", "random": SPEC_DIR / "random.toml"}
"""The scenario specs shipped with the package, by name."""

SCENARIO_KEYS = ("world", "description")
"""Keys allowed in a spec's ``[scenario]`` table."""


class ScenarioError(validate.ConfigError):
    """A bad scenario spec; the message is one line naming the file and the key."""


def scenario_path(name_or_path) -> Path:
    """The spec file of a shipped scenario name, or the given path.

    Raises:
      ScenarioError: if it is neither a known name nor an existing file.
    """
    if isinstance(name_or_path, str) and name_or_path in SCENARIOS:
        return SCENARIOS[name_or_path]
    path = Path(name_or_path)
    if not path.is_file():
        raise ScenarioError(f"unknown scenario {str(name_or_path)!r}: neither a name "
                            f"({', '.join(SCENARIOS)}) nor a spec file")
    return path


def load_scenario(name_or_path) -> tuple[str, dict]:
    """Read and check a scenario spec.

    Args:
      name_or_path: a name in :data:`SCENARIOS` or the path of a TOML spec.

    Returns:
      ``(world, overrides)``: the builder's name in :data:`WORLDS` and the
      ``[fixed]`` values by :class:`jaxherd.types.Params` field (floats, and
      lists of floats for pairs), ready for ``make_params(**overrides)``.

    Raises:
      ScenarioError: one line naming the file and the key.
    """
    path = scenario_path(name_or_path)

    def fail(msg):
        raise ScenarioError(f"{path}: {msg}")

    try:
        raw = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        fail(f"not a readable TOML file ({err})")
    for section in raw:
        if section not in ("scenario", "fixed"):
            fail(f"unknown section [{section}]; allowed: [scenario], [fixed]")
    head, fixed = raw.get("scenario", {}), raw.get("fixed", {})
    if not isinstance(head, dict) or not isinstance(fixed, dict):
        fail("[scenario] and [fixed] must be tables")
    for key in head:
        if key not in SCENARIO_KEYS:
            fail(f"[scenario] {key}: unknown key; allowed: {', '.join(SCENARIO_KEYS)}")
    name = head.get("world")
    if name not in WORLDS:
        fail(f"[scenario] world: must be one of {', '.join(WORLDS)}, got {name!r}")
    if not isinstance(head.get("description", ""), str):
        fail("[scenario] description: must be a string")
    overrides = {}
    for key, value in fixed.items():
        if key not in PARAM_DEFAULTS:
            fail(f"[fixed] {key}: unknown parameter")
        try:
            validate.check_value(key, value)
        except validate.ConfigError as err:
            fail(f"[fixed] {err}")
        overrides[key] = [float(v) for v in value] if isinstance(value, list) else float(value)
    try:
        validate.check_params(overrides)
        if name == "random":
            validate.check_random_world(overrides)
    except validate.ConfigError as err:
        fail(f"[fixed] {err}")
    return name, overrides


def merge(fixed: dict, values: dict) -> tuple[dict, dict]:
    """One run's values on top of a scenario's: its static settings and its :class:`Params` overrides.

    Args:
      fixed: the scenario's ``[fixed]`` values (:attr:`Scenario.fixed`).
      values: by name: :class:`Params` fields, a controller's ``<controller>.<param>``,
        static :class:`Config` fields (:data:`jaxherd.types.STATIC_DEFAULTS`), a
        ``strategy`` (its one-hot weights) and a ``duration`` [s] (the horizon
        ``round(duration / dt)`` of the values' dt, at least 1); other names are left out.

    Returns:
      ``(statics, overrides)``: the ``Config(**statics)`` fields given, and the
      ``make_params(**overrides)`` values: ``fixed``, then the strategy's
      weights, then the values' Params fields.
    """
    statics = {k: v for k, v in values.items() if k in STATIC_DEFAULTS}
    if "duration" in values:
        statics["horizon"] = max(1, round(values["duration"] / statics.get("dt", Config.dt)))
    overrides = dict(fixed)
    if "strategy" in values:
        overrides.update(strategy_weights(values["strategy"]))
    overrides.update({k: v for k, v in values.items() if k in PARAM_DEFAULTS or "." in k})
    return statics, overrides


def _plain(value):
    """A value as the checks read it: NumPy and JAX scalars and arrays become Python numbers and lists."""
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value.tolist() if hasattr(value, "tolist") else value


@dataclasses.dataclass(frozen=True, eq=False)
class Scenario:
    """A resolved scenario: its spec, the user's overrides and the checks they passed.

    Build it with :meth:`resolve` (or :meth:`load` for the spec alone); every
    entry point runs what :meth:`params` and :meth:`state` give.

    Attributes:
      name: the name or spec path as given: what :func:`jaxherd.batch.run_batch`
        and the result tables are given.
      world: the builder's name in :data:`WORLDS`.
      fixed: the spec's ``[fixed]`` values by :class:`Params` field.
      overrides: the user's values on top of them (Python numbers and lists).
    """

    name: str
    world: str
    fixed: dict
    overrides: dict = dataclasses.field(default_factory=dict)

    @classmethod
    def load(cls, name_or_path) -> Scenario:
        """The scenario of a spec, without overrides.

        Raises:
          ScenarioError: as :func:`load_scenario`.
        """
        world_name, fixed = load_scenario(name_or_path)
        return cls(str(name_or_path), world_name, fixed)

    @classmethod
    def resolve(cls, scenario, overrides: dict | None = None, dt: float | None = None,
                config: Config | None = None) -> Scenario:
        """The scenario ``scenario`` (a name, a spec path or a :class:`Scenario`) with ``overrides`` on top.

        Every override is checked (:func:`jaxherd.validate.check_value`), then
        the merged values (:meth:`check`).

        Args:
          scenario: a name in :data:`SCENARIOS`, a spec path, or a
            :class:`Scenario` (its overrides are kept, the new ones go on top).
          overrides: :class:`Params` values by field name (numbers, pairs,
            ranges; NumPy values are accepted).
          dt: the control period, checked against the pursuit circle when given.
          config: the run's static settings; the mismatch values are checked
            against its switches when given (:func:`jaxherd.validate.check_mismatch`).

        Raises:
          ScenarioError: the spec is unknown or bad (names the file).
          ValueError: a bad override or relation; one line naming the parameter
            (the message every entry point gives).
        """
        base = scenario if isinstance(scenario, Scenario) else cls.load(scenario)
        extra = {k: _plain(v) for k, v in (overrides or {}).items()}
        for key, value in extra.items():
            validate.check_value(key, value)
        resolved = dataclasses.replace(base, overrides={**base.overrides, **extra})
        resolved.check(resolved.values, dt, config)
        return resolved

    @property
    def values(self) -> dict:
        """The merged values: the spec's ``[fixed]``, then the overrides (:func:`merge`)."""
        return merge(self.fixed, self.overrides)[1]

    def check(self, values: dict, dt: float | None = None, config: Config | None = None) -> None:
        """Check the relations of merged ``values`` for this scenario's world.

        The relations every world needs (:func:`jaxherd.validate.check_relations`,
        with ``dt`` the control period), those of the random world
        (:func:`jaxherd.validate.check_random_world`) and, with ``config``, the
        mismatch values against its switches (:func:`jaxherd.validate.check_mismatch`).
        A sweep spec checks each cell's values with it.

        Raises:
          ValueError: one line naming the parameter.
        """
        validate.check_relations(values, dt)
        if self.world == "random":
            validate.check_random_world(values)
        if config is not None:
            validate.check_mismatch(values, config)

    def params(self, dtype=jnp.float32) -> Params:
        """The :class:`Params` of the run: defaults, the spec's values, the overrides."""
        return make_params(dtype, **self.values)

    def state(self, key, config: Config, params: Params) -> State:
        """Initial state of this scenario's world, drawn with ``key`` (``params`` from :meth:`params`)."""
        return WORLDS[self.world](key, config, params)


def episode_params(params: Params, state: State) -> Params:
    """``params`` with what one episode drew in place of the ranges: its areas, R_e and speed fraction.

    The figures (:mod:`jaxherd.figures`) draw the areas and R_e from the
    parameters; ``state`` is any state of the episode (these fields do not change).
    """
    return params._replace(x_P=state.x_P, r_P=state.r_P, x_T=state.x_T, r_T=state.r_T,
                           R_e=state.escape_range, att_speed=state.speed_fraction)


def scenario_params(name_or_path, dtype=jnp.float32, **overrides) -> Params:
    """:class:`Params` of a scenario: its ``[fixed]`` values, then ``overrides`` on top
    (``Scenario.resolve(name_or_path, overrides).params(dtype)``)."""
    return Scenario.resolve(name_or_path, overrides).params(dtype)


def scenario_state(name_or_path, key, config: Config, params: Params) -> State:
    """Initial state of a scenario's world, drawn with ``key``.

    ``params`` must already hold the scenario's values (:meth:`Scenario.params`):
    only the spec's world builder is taken from it here.
    """
    return Scenario.load(name_or_path).state(key, config, params)
