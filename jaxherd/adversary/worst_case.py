"""The worst-case search of one design, from its scenario's formed formation to the replayed report."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from jaxherd import scenarios
from jaxherd.adversary.optimise import search
from jaxherd.adversary.rollout import _escort_start, replay_attack
from jaxherd.adversary.saved import AttackReport, summary_of
from jaxherd.adversary.settings import AttackConfig
from jaxherd.batch import episode_key
from jaxherd.types import ESCORT, OUTCOMES, Config, Params
from jaxherd.validate import ConfigError


class NoEscort(ValueError):
    """The episode that should form the formation ended before its escort started: nothing to attack.

    A result, not a configuration error (a sweep records it for the cell); every
    other ``ValueError`` of :func:`attack_design` is a bad setting.
    """


def check_window(attack_config: AttackConfig, config: Config) -> None:
    """Raise unless the attack window fits in the episode horizon at all (whatever the capture takes).

    Raises:
      jaxherd.validate.ConfigError: ``window: ...``, one line.
    """
    if attack_config.window >= config.horizon:
        raise ConfigError(f"window: {attack_config.window} periods must end before the episode horizon "
                          f"{config.horizon} (and after the capture stage)")


def attack(scenario: str | scenarios.Scenario = "paper", attack_config: AttackConfig | None = None,
           config: Config | None = None, seed: int = 0, cell: int = 0, search_seed: int = 0,
           **overrides) -> AttackReport:
    """Search the worst attack on one design, the way ``jaxherd attack`` does.

    Args:
      scenario: scenario name, spec path or :class:`jaxherd.scenarios.Scenario`.
      attack_config: the search (default ``AttackConfig()``).
      config: static configuration (default ``Config()``).
      seed, cell: the episode whose capture stage forms the formation.
      search_seed: seed of the restarts and samples.
      **overrides: :class:`jaxherd.types.Params` values on top of the scenario's
        (:meth:`jaxherd.scenarios.Scenario.resolve`, checked like the CLI's).

    Returns:
      An :class:`AttackReport` (see :func:`attack_design`).

    Raises:
      NoEscort: the episode never reached the escort stage.
      jaxherd.validate.ConfigError: a bad override, or the window does not fit in the episode horizon.
    """
    config = Config() if config is None else config
    resolved = scenarios.Scenario.resolve(scenario, overrides, config.dt)
    report = attack_design(resolved.name, resolved.params(), attack_config, config, seed, cell,
                           jax.random.key(search_seed))
    report.summary["search_seed"] = search_seed
    return report


def attack_design(scenario: str, params: Params, attack_config: AttackConfig | None = None,
                  config: Config | None = None, seed: int = 0, cell: int = 0,
                  search_key=None) -> AttackReport:
    """Search the worst attack on the design ``params`` (what a sweep cell runs).

    The formed formation is that of the scenario's episode ``(seed, cell, 0)``
    (:func:`jaxherd.adversary.escort_start`); the search runs
    :func:`jaxherd.adversary.search`, and the worst attack found is replayed
    once more through the real step (:func:`jaxherd.adversary.replay_attack`):
    ``breach_found`` is that replay's outcome.

    Args:
      scenario: scenario name or spec path (its world builds the episode).
      params: the design, with the scenario's values already in it.
      attack_config, config: as for :func:`attack`.
      seed, cell: the episode whose capture stage forms the formation.
      search_key: PRNG key of the restarts and samples (None: the episode key).

    Returns:
      An :class:`AttackReport`. Its summary holds ``worst_margin`` (the exact
      min of the objective's margin under the worst attack), ``worst_min_J``,
      ``outcome`` (the replayed outcome; ``running``: the fence held through
      the window), ``breach_found``, ``breach_rollouts`` (rollouts of the
      search that breached), ``rollouts`` and the settings.

    Raises:
      NoEscort: the episode ended before its escort started (the one result
        that is not a report).
      jaxherd.validate.ConfigError: the window does not fit in the horizon: refused before
        anything runs when it cannot fit at all (:func:`check_window`,
        ``window: ...``), else once the capture's length is known (``horizon: ...``).
    """
    attack_config = AttackConfig() if attack_config is None else attack_config
    config = Config() if config is None else config
    check_window(attack_config, config)
    key = episode_key(seed, cell, 0)
    start = _escort_start(scenario, key, config, params)
    if not (bool(start.alive) and int(start.stage) == ESCORT):
        raise NoEscort(f"the episode (seed {seed}, cell {cell}) ended in {OUTCOMES[int(start.outcome)]} "
                       "before its escort started: nothing to attack")
    if int(start.step) + attack_config.window >= config.horizon:
        raise ConfigError(f"horizon: capture took {int(start.step)} periods; the attack window of "
                          f"{attack_config.window} must end before the episode horizon {config.horizon}")
    found = search(key, start, config, params, attack_config, key if search_key is None else search_key)
    replayed = replay_attack(found.theta, key, start, config, params, attack_config)[0]
    summary = summary_of(replayed, found, attack_config)
    summary.update(scenario=scenario, seed=seed, cell=cell, escort_start_step=int(start.step),
                   **dataclasses.asdict(attack_config))
    return AttackReport(summary, np.asarray(found.theta), np.asarray(found.history))
