"""Worst-case attackers: search the attacker input that breaks a design.

Random attackers (:mod:`jaxherd.attackers`) say how often a design holds; the
paper claims a strategy that wins against *any* admissible attacker. This
module looks for the counterexample. The attacker of the escort stage is a
parametrised input: ``K`` piecewise-constant heading segments spread evenly
over the searched window, each driven at exactly the speed bound V_A (an
admissible attacker can be slower, but never faster), optionally overridden
by the evasion of :func:`jaxherd.attackers.evasion` within the episode's R_e.
The parameters are a ``[K]`` array of angles, so the escort rollout through
the real step (:func:`jaxherd.sim._step` with its ``u_A`` input, in its
escort-only form) is a differentiable function of them.

The search starts from the formed formation: the scenario's episode
``(seed, cell, 0)`` runs its capture stage, with its own attacker, until the
stage is ESCORT (:func:`escort_start`). From there it minimises a smooth
surrogate of the episode's worst margin over ``restarts`` random starts in
one vmapped batch: Adam with a cosine schedule (``method="adam"``), a
cross-entropy search over the same parameters (``"cem"``, no gradients), or
uniformly random parameters with the same number of rollouts (``"random"``,
the baseline).

Margins (``objective``):

- ``"fence"``: the attacker's signed distance inside the fence (negative
  outside: a breach is its zero crossing);
- ``"J"``: the judgment function J (with alpha_V) of every defender on its
  edge (J < 0: that defender no longer wins its edge).

Surrogate and what is not differentiable. The rollout itself is the exact
step; only the objective is smoothed. The minimum over time, edges and
defenders is a soft-min ``-tau logsumexp(-m / tau)`` (``temperature`` tau,
metres), which is smooth and lies below the minimum by at most
``tau log(count)``. Steps after the episode has ended are masked out; the
end itself (breach, contact, collision: an event) is a step function of the
parameters, so the surrogate treats the masks as constants, and the state
freezing of the step passes no gradient once an episode is over. Saturation
never arises in the parametrisation (a heading at full speed has no clip);
the controller's own clips and floors and the evasion switch give
subgradients. Every operation on the path is a safe one
(:mod:`jaxherd.numerics`), so the gradient is finite everywhere; where it is
uninformative (an attack ended by contact has zero gradient after contact),
the cross-entropy method searches the same parameters without it.

Judgement. The step judges every period in continuous time
(:mod:`jaxherd.events`): a rollout ends in BREACH only if the attacker left
the fence before any other event of its period (a contact first is a
defender win), so a breach found is a breach between the samples too. The
exact fence margin is taken at the ends of the periods; the attacker's
distance inside the translating fence is linear within a period, so its
minimum over continuous time is at a sample.

What a result means: a breach found is a counterexample (replay it with
:func:`replay_attack`); none found is evidence, not proof: the search is
local, over one family of attackers, one start and a finite window.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxherd import attackers, design, geometry, io, numerics, scenarios, sim
from jaxherd.batch import EpisodeResult, episode_key
from jaxherd.types import BREACH, ESCORT, OUTCOMES, RUNNING, Config, Params, State
from jaxherd.validate import ConfigError

METHODS = ("adam", "cem", "random")
OBJECTIVES = ("fence", "J")
MASKED = 1e3
"""Margin given to the steps after an episode has ended (finite: no inf in a soft-min)."""
CEM_ELITE = 0.125
"""Share of the population kept as elites by the cross-entropy method."""
CEM_MIN_STD = 0.05
"""Floor of the cross-entropy sampling spread [rad]: it keeps exploring."""


@dataclasses.dataclass(frozen=True)
class AttackConfig:
    """Static settings of a worst-case search (each value compiles its own search).

    Attributes:
      method: ``"adam"``, ``"cem"`` or ``"random"`` (see the module docstring).
      restarts: random starts (Adam), population (CEM) or samples per step (random).
      steps: optimiser steps, CEM generations or random rounds; every method
        runs ``restarts * steps`` rollouts.
      segments: K, the heading segments of the attack.
      window: escort control periods searched from the formed formation.
      objective: ``"fence"`` or ``"J"``.
      temperature: soft-min temperature tau [m].
      learning_rate: Adam's peak learning rate [rad per step].
      clearance: contact barrier range [m]: the surrogate is penalised while
        the attacker is within this of touching a defender.
      contact_weight: weight of that barrier [1/s] (0: none); the barrier is
        the time integral of the intrusion into the clearance [m s].
      evade: the attacker evades defenders within R_e (the risk-averse
        attacker of Section V) instead of driving its headings regardless.
    """

    method: str = "adam"
    restarts: int = 64
    steps: int = 200
    segments: int = 8
    window: int = 400
    objective: str = "fence"
    temperature: float = 0.05
    learning_rate: float = 0.2
    clearance: float = 0.3
    contact_weight: float = 1.0
    evade: bool = False

    def __post_init__(self):
        if self.method not in METHODS:
            raise ConfigError(f"method: must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.objective not in OBJECTIVES:
            raise ConfigError(f"objective: must be one of {', '.join(OBJECTIVES)}, got {self.objective!r}")
        for name in ("restarts", "steps", "segments", "window"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name}: must be an integer >= 1, got {value!r}")
        if self.method == "cem" and self.restarts < 2:
            raise ConfigError(f"restarts: the cross-entropy method needs a population >= 2, "
                             f"got {self.restarts}")
        for name in ("clearance", "contact_weight"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
                raise ConfigError(f"{name}: must be a number >= 0, got {value!r}")
        for name in ("temperature", "learning_rate"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise ConfigError(f"{name}: must be a number > 0, got {value!r}")
        if not isinstance(self.evade, bool):
            raise ConfigError(f"evade: must be true or false, got {self.evade!r}")


ATTACK_KEYS = tuple(f.name for f in dataclasses.fields(AttackConfig))
"""Keys of an ``adversary`` table in a sweep spec (and of :class:`AttackConfig`)."""


class Rollout(NamedTuple):
    """One attack from the formed formation, reduced."""

    surrogate: jax.Array  # the smooth objective (soft-min of the margins)
    margin: jax.Array  # exact min of the margin over the live steps
    min_J: jax.Array  # exact min of J (alpha_V) over the live steps and defenders
    outcome: jax.Array  # int32 outcome code at the end of the window (RUNNING: held)


def segment_of(k, segments: int, window: int):
    """Heading segment of escort period ``k``: K equal spans of the window."""
    return jnp.minimum((k * segments) // window, segments - 1)


def soft_min(m, tau, axis=None):
    """``-tau logsumexp(-m / tau)``: smooth, below ``min(m)`` by at most tau log(count)."""
    return -tau * jax.scipy.special.logsumexp(-m / tau, axis=axis)


def attack_velocity(theta, k, state: State, acfg: AttackConfig, params: Params):
    """The attacker's velocity ``[2]`` at escort period ``k`` of an attack ``theta [K]``.

    Heading segment ``segment_of(k)`` at exactly V_A; with ``acfg.evade`` the
    evasion direction instead whenever a defender is within R_e.
    """
    angle = theta[segment_of(k, acfg.segments, acfg.window)]
    drive = jnp.stack([jnp.cos(angle), jnp.sin(angle)])
    if acfg.evade:
        f_ev, evading = attackers.evasion(state.x_A, state.x_D, state.escape_range)
        drive = jnp.where(evading, numerics.unit_vector(f_ev), drive)
    return params.V_A * drive


def margins(state: State, config: Config, params: Params, tau):
    """Per-period margins of a state: the exact and soft fence distance and J.

    Returns:
      ``(fence, soft_fence, J_min, soft_J, gap)``: the attacker's signed
      distance inside the fence (min over edges) and its soft-min, the min
      over defenders of J on their own edges (alpha_V) and its soft-min, and
      the smallest attacker-defender distance less the contact distance.
    """
    n = config.N
    dsn = design.design(params.alpha_hat, params.K_p, params.eps_P, params.V_A, params.V_D, n)
    B = geometry.beacons(state.c_F, dsn.eps_B, n)
    t_all, n_all = geometry.edge_frames(n, state.x_A.dtype)
    inside = geometry.edge_inner_distances(state.x_A, B, n_all)  # [N]
    ev = geometry.edge_variables(state.x_A, state.x_D, B[state.slot], t_all[state.slot], n_all[state.slot])
    J = geometry.judgment_positions(ev["l_a"], ev["l_d"], ev["rho"], params.V_A / params.V_D)
    gap = jnp.min(ev["rho"]) - params.agent_radius
    return jnp.min(inside), soft_min(inside, tau), jnp.min(J), soft_min(J, tau), gap


def attack_rollout(theta, key, start: State, config: Config, params: Params, acfg: AttackConfig,
                   record: bool = False):
    """Run an attack ``theta [K]`` for ``acfg.window`` periods from ``start``.

    Args:
      theta: heading angles [rad].
      key: the episode key (the step's other random draws; none in the escort).
      start: a state in the escort stage (:func:`escort_start`).
      config, params: as for :func:`jaxherd.sim.step`; ``config.horizon``
        must exceed ``start.step + acfg.window`` for the window to end in
        RUNNING rather than TIMEOUT.
      acfg: the attack settings.
      record: also return the frames.

    Returns:
      ``(rollout, final_state, frames)``: a :class:`Rollout`, the state after
      the window, and the stacked :class:`jaxherd.sim.Frame` (None unless
      ``record``).
    """
    tau = acfg.temperature

    def body(s, k):
        u = attack_velocity(theta, k, s, acfg, params)
        s1, frame = sim._step(key, s, config, params, u_A=u, escort_only=True)
        m = margins(s1, config, params, tau)
        # A period counts if the episode goes on or breaches in it: the attacker
        # meeting a defender on the fence line (contact) is no breach margin.
        return s1, ((m, s.alive & (s1.alive | (s1.outcome == BREACH))), frame if record else None)

    final, (((fence, soft_fence, J, soft_J, gap), live), frames) = jax.lax.scan(
        body, start, jnp.arange(acfg.window))
    exact, soft = (fence, soft_fence) if acfg.objective == "fence" else (J, soft_J)
    barrier = config.dt * jnp.sum(jnp.where(live, jax.nn.relu(acfg.clearance - gap), 0.0))
    surrogate = soft_min(jnp.where(live, soft, MASKED), tau) + acfg.contact_weight * barrier
    return Rollout(surrogate, jnp.min(jnp.where(live, exact, jnp.inf)),
                   jnp.min(jnp.where(live, J, jnp.inf)), final.outcome), final, frames


def escort_start(scenario: str, key, config: Config, params: Params) -> State:
    """The formed formation: the scenario's episode stepped until its escort starts.

    The capture stage runs with the episode's own attacker (its strategy and
    traits from ``key``); the returned state is the first one in the ESCORT
    stage, or the final state if the episode ended first (check
    ``state.stage == ESCORT and state.alive``).
    """
    s0 = scenarios.scenario_state(scenario, key, config, params)

    def capturing(s):
        return (s.stage != ESCORT) & s.alive

    return jax.lax.while_loop(capturing, lambda s: sim.step(key, s, config, params), s0)


class Search(NamedTuple):
    """What a search returns (arrays; :func:`attack` turns them into a report)."""

    theta: jax.Array  # [K] the worst attack found
    rollout: Rollout  # its evaluation
    history: jax.Array  # [steps] best exact margin so far, after each step
    breaches: jax.Array  # int32 rollouts (of restarts * steps) that ended in BREACH


def _better(a: Rollout, b: Rollout):
    """Whether rollout ``a`` is a worse case for the defenders than ``b`` (breach first, then margin)."""
    a_breach, b_breach = a.outcome == BREACH, b.outcome == BREACH
    return (a_breach & ~b_breach) | ((a_breach == b_breach) & (a.margin < b.margin))


def _score(r: Rollout):
    """Rank of rollouts, worst case for the defenders lowest: breaches first, then the margin."""
    return jnp.where(r.outcome == BREACH, -MASKED, 0.0) + r.margin


def _best(theta, r: Rollout):
    """The worst case for the defenders of a population ``theta [R, K]``."""
    i = jnp.argmin(_score(r))
    return theta[i], jax.tree.map(lambda x: x[i], r)


def _track(theta, r: Rollout, best_t, best_r: Rollout, count):
    """Fold a population's rollouts into the worst case so far and the count of breaching rollouts."""
    t_i, r_i = _best(theta, r)
    keep = _better(r_i, best_r)
    best_r = jax.tree.map(lambda a, b: jnp.where(keep, a, b), r_i, best_r)
    return jnp.where(keep, t_i, best_t), best_r, count + jnp.sum(r.outcome == BREACH)


@partial(jax.jit, static_argnames=("config", "acfg"))
def search(key, start: State, config: Config, params: Params, acfg: AttackConfig,
           search_key=None) -> Search:
    """Search the worst attack from ``start`` (one compiled program per method).

    Args:
      key: the episode key (passed to the step).
      start: the formed formation (:func:`escort_start`).
      config, params: the design (params traced: one compile serves every value).
      acfg: method, budget and surrogate.
      search_key: PRNG key of the restarts and samples (default: ``key``).

    Returns:
      A :class:`Search`.
    """
    search_key = key if search_key is None else search_key
    R, K = acfg.restarts, acfg.segments
    dtype = start.x_A.dtype

    def evaluate(theta):
        return attack_rollout(theta, key, start, config, params, acfg)[0]

    k_init, k_loop = jax.random.split(search_key)
    theta0 = jax.random.uniform(k_init, (R, K), dtype, 0.0, 2 * jnp.pi)
    veval = jax.vmap(evaluate)

    if acfg.method == "adam":
        schedule = optax.cosine_decay_schedule(acfg.learning_rate, acfg.steps, alpha=0.05)
        opt = optax.adam(schedule)
        def loss(theta):
            r = evaluate(theta)
            return r.surrogate, r

        grad = jax.vmap(jax.grad(loss, has_aux=True))

        def adam_step(carry, _):
            theta, opt_state, best_t, best_r, count = carry
            g, r = grad(theta)
            updates, opt_state = opt.update(g, opt_state, theta)
            best_t, best_r, count = _track(theta, r, best_t, best_r, count)
            return (optax.apply_updates(theta, updates), opt_state, best_t, best_r, count), best_r.margin

        init = _initial(theta0, veval)
        carry = (theta0, opt.init(theta0), *init, jnp.zeros((), jnp.int32))
        (_, _, best_t, best_r, count), history = jax.lax.scan(adam_step, carry, None, length=acfg.steps)
        return Search(best_t, best_r, history, count)

    if acfg.method == "cem":
        n_elite = max(2, int(round(CEM_ELITE * R)))

        def cem_step(carry, k):
            mean, std, best_t, best_r, count = carry
            eps = jax.random.normal(jax.random.fold_in(k_loop, k), (R, K), dtype)
            theta = mean + std * eps
            theta = theta.at[0].set(mean)  # the mean itself is always evaluated
            r = veval(theta)
            elite = theta[jnp.argsort(_score(r))[:n_elite]]
            best_t, best_r, count = _track(theta, r, best_t, best_r, count)
            new_std = jnp.maximum(jnp.std(elite, axis=0), CEM_MIN_STD)
            return (jnp.mean(elite, axis=0), new_std, best_t, best_r, count), best_r.margin

        init = _initial(theta0, veval)
        mean = init[0]  # start around the best of a uniform population
        carry = (mean, jnp.full((K,), jnp.pi / 2, dtype), *init, jnp.zeros((), jnp.int32))
        (_, _, best_t, best_r, count), history = jax.lax.scan(cem_step, carry, jnp.arange(acfg.steps))
        return Search(best_t, best_r, history, count)

    def random_step(carry, k):
        best_t, best_r, count = carry
        theta = jax.random.uniform(jax.random.fold_in(k_loop, k), (R, K), dtype, 0.0, 2 * jnp.pi)
        best_t, best_r, count = _track(theta, veval(theta), best_t, best_r, count)
        return (best_t, best_r, count), best_r.margin

    worst = Rollout(jnp.asarray(MASKED, dtype), jnp.asarray(jnp.inf, dtype), jnp.asarray(jnp.inf, dtype),
                    jnp.asarray(RUNNING, jnp.int32))
    carry = (theta0[0], worst, jnp.zeros((), jnp.int32))
    (best_t, best_r, count), history = jax.lax.scan(random_step, carry, jnp.arange(acfg.steps))
    return Search(best_t, best_r, history, count)


def _initial(theta0, veval):
    """The best of the initial population: ``(theta [K], rollout)``."""
    return _best(theta0, veval(theta0))


@partial(jax.jit, static_argnames=("config", "acfg"))
def replay_attack(theta, key, start: State, config: Config, params: Params, acfg: AttackConfig):
    """Replay one attack in the real step and record it: ``(rollout, final_state, frames)``."""
    return attack_rollout(theta, key, start, config, params, acfg, record=True)


_escort_start = jax.jit(escort_start, static_argnames=("scenario", "config"))


class AttackReport(NamedTuple):
    """What :func:`attack` returns."""

    summary: dict  # plain numbers: worst margin, breach, replayed outcome, timings, ...
    theta: np.ndarray  # [K] the worst attack found [rad]
    history: np.ndarray  # [steps] best exact margin so far


def attack(scenario: str = "paper", acfg: AttackConfig | None = None, config: Config | None = None,
           seed: int = 0, cell: int = 0, search_seed: int = 0, **overrides) -> AttackReport:
    """Search the worst attack on one design, the way ``jaxherd attack`` does.

    Args:
      scenario: scenario name or spec path.
      acfg: the search (default ``AttackConfig()``).
      config: static configuration (default ``Config()``).
      seed, cell: the episode whose capture stage forms the formation.
      search_seed: seed of the restarts and samples.
      **overrides: :class:`jaxherd.types.Params` values on top of the scenario's.

    Returns:
      An :class:`AttackReport` (see :func:`attack_design`).

    Raises:
      jaxherd.validate.ConfigError: the episode never reached the escort stage, or the
        window does not fit in the episode horizon.
    """
    params = scenarios.scenario_params(scenario, **overrides)
    report = attack_design(scenario, params, acfg, config, seed, cell, jax.random.key(search_seed))
    report.summary["search_seed"] = search_seed
    return report


def attack_design(scenario: str, params: Params, acfg: AttackConfig | None = None,
                  config: Config | None = None, seed: int = 0, cell: int = 0,
                  search_key=None) -> AttackReport:
    """Search the worst attack on the design ``params`` (what a sweep cell runs).

    The formed formation is that of the scenario's episode ``(seed, cell, 0)``
    (:func:`escort_start`); the search runs :func:`search`, and the worst
    attack found is replayed once more through the real step
    (:func:`replay_attack`): ``breach_found`` is that replay's outcome.

    Args:
      scenario: scenario name or spec path (its world builds the episode).
      params: the design, with the scenario's values already in it.
      acfg, config: as for :func:`attack`.
      seed, cell: the episode whose capture stage forms the formation.
      search_key: PRNG key of the restarts and samples (None: the episode key).

    Returns:
      An :class:`AttackReport`. Its summary holds ``worst_margin`` (the exact
      min of the objective's margin under the worst attack), ``worst_min_J``,
      ``outcome`` (the replayed outcome; ``running``: the fence held through
      the window), ``breach_found``, ``breach_rollouts`` (rollouts of the
      search that breached), ``rollouts`` and the settings.

    Raises:
      jaxherd.validate.ConfigError: as for :func:`attack`.
    """
    acfg = AttackConfig() if acfg is None else acfg
    config = Config() if config is None else config
    key = episode_key(seed, cell, 0)
    start = _escort_start(scenario, key, config, params)
    if not (bool(start.alive) and int(start.stage) == ESCORT):
        raise ConfigError(f"the episode (seed {seed}, cell {cell}) ended in {OUTCOMES[int(start.outcome)]} "
                         "before its escort started: nothing to attack")
    if int(start.step) + acfg.window >= config.horizon:
        raise ConfigError(f"horizon: capture took {int(start.step)} periods; the attack window of "
                         f"{acfg.window} must end before the episode horizon {config.horizon}")
    found = search(key, start, config, params, acfg, key if search_key is None else search_key)
    replayed = replay_attack(found.theta, key, start, config, params, acfg)[0]
    summary = summary_of(replayed, found, acfg)
    summary.update(scenario=scenario, seed=seed, cell=cell, escort_start_step=int(start.step),
                   **dataclasses.asdict(acfg))
    return AttackReport(summary, np.asarray(found.theta), np.asarray(found.history))


def outcome_name(code: int) -> str:
    """An outcome code's name, ``running`` for an episode still going."""
    return "running" if code == RUNNING else OUTCOMES[code]


def summary_of(replayed: Rollout, found: Search, acfg: AttackConfig) -> dict:
    """The plain-number summary of a search and the replay of its worst attack."""
    code = int(replayed.outcome)
    return dict(worst_margin=float(replayed.margin), worst_min_J=float(replayed.min_J),
                surrogate=float(replayed.surrogate), outcome=outcome_name(code),
                breach_found=code == BREACH, breach_rollouts=int(found.breaches),
                rollouts=acfg.restarts * acfg.steps)


def save_attack(report: AttackReport, out_dir, config: Config, overrides: dict) -> Path:
    """Write ``DIR/attack.json``: everything :func:`load_attack` needs to replay it."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = dict(report.summary, theta=[float(t) for t in report.theta],
               history=[float(h) for h in report.history],
               config=dict(N=config.N, horizon=config.horizon, dt=config.dt, controller=config.controller),
               overrides=overrides)
    path = out / "attack.json"
    io.write_json(path, doc)
    return path


def load_attack(path):
    """Replay a saved attack (``attack.json``) and record it, for :func:`jaxherd.figures.paper_figures`.

    The capture stage is recorded with the episode's own attacker, then the
    attack from the formed formation (:func:`escort_start`) through the real step.

    Returns:
      ``(result, config)``: a :class:`jaxherd.batch.EpisodeResult` (frames
      from the episode's start to the end of the attack, params holding the
      areas and R_e the episode drew, a summary with ``outcome_name``,
      ``capture_time``, ``escort_time`` and ``worst_margin``) and the
      :class:`Config`.
    """
    doc = io.read_json(path)
    acfg = AttackConfig(**{k: doc[k] for k in ATTACK_KEYS})
    config = Config(**doc["config"])
    params = scenarios.scenario_params(doc["scenario"], **doc["overrides"])
    key = episode_key(doc["seed"], doc["cell"], 0)
    start = _escort_start(doc["scenario"], key, config, params)
    capture = _record_capture(doc["scenario"], key, dataclasses.replace(config, record=True), params,
                              int(start.step))
    rollout, final, frames = replay_attack(jnp.asarray(doc["theta"], params.V_A.dtype), key, start, config,
                                           params, acfg)
    frames = jax.tree.map(lambda a, b: np.concatenate([np.asarray(a), np.asarray(b)]), capture, frames)
    params = params._replace(x_P=start.x_P, r_P=start.r_P, x_T=start.x_T, r_T=start.r_T,
                             R_e=start.escape_range)
    summary = dict(outcome_name=outcome_name(int(rollout.outcome)), worst_margin=float(rollout.margin),
                   capture_time=float(start.capture_time),
                   escort_time=float(final.esc_steps) * config.dt)
    return EpisodeResult(summary, params, frames, start.obstacles), config


@partial(jax.jit, static_argnames=("scenario", "config", "steps"))
def _record_capture(scenario, key, config, params, steps: int):
    """The frames of the first ``steps`` periods of the scenario's episode (its capture stage)."""
    s0 = scenarios.scenario_state(scenario, key, config, params)
    return jax.lax.scan(lambda s, _: sim._step(key, s, config, params), s0, None, length=steps)[1]
