"""The settings of a worst-case search: :class:`AttackConfig`, its static and traced fields."""

from __future__ import annotations

import dataclasses
import difflib

import jax

from jaxherd.adversary.laws import LAWS
from jaxherd.validate import ConfigError

METHODS = ("adam", "cem", "random")
OBJECTIVES = ("fence", "J")

TRACED = ("temperature", "learning_rate", "clearance", "contact_weight")
"""The float fields of :class:`AttackConfig`: traced leaves, so a new value reuses the compiled search."""


@dataclasses.dataclass(frozen=True)
class AttackConfig:
    """Settings of a worst-case search, checked when built.

    An ``AttackConfig`` is a pytree: the float fields (:data:`TRACED`) are
    its leaves, traced by the compiled search, and the others are static
    (each value compiles its own search), like the ``pytree_node=False``
    fields of hj_reachability's settings.

    Attributes:
      method: ``"adam"``, ``"cem"`` or ``"random"`` (see :mod:`jaxherd.adversary`).
      restarts: random starts (Adam), population (CEM) or samples per step (random).
      steps: optimiser steps, CEM generations or random rounds; every method
        runs ``restarts * steps`` rollouts.
      segments: K, the heading segments of the open-loop attack (``law="headings"``).
      window: escort control periods searched from the formed formation.
      objective: ``"fence"`` or ``"J"``.
      temperature: soft-min temperature tau [m] (traced).
      learning_rate: Adam's peak learning rate [rad per step] (traced).
      clearance: contact barrier range [m]: the surrogate is penalised while
        the attacker is within this of touching a defender (traced).
      contact_weight: weight of that barrier [1/s] (0: none); the barrier is
        the time integral of the intrusion into the clearance [m s] (traced).
      evade: the attacker evades defenders within R_e (the risk-averse
        attacker of Section V) instead of driving its headings regardless.
      no_contact: the attacker's velocity passes through the no-contact
        safety filter (:mod:`jaxherd.adversary.safety`): it never closes on a
        defender; the surrogate then has no contact barrier
        (``clearance`` and ``contact_weight`` are unused).
      law: the attack parametrisation searched (:data:`jaxherd.adversary.LAWS`):
        ``"headings"`` (open loop: K headings) or a closed-loop feedback law
        whose gains are searched (``"farthest"``, ``"shadow"``, ``"feint"``).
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
    no_contact: bool = False
    law: str = "headings"

    def canonical(self) -> dict:
        """The settings as plain data for a sweep spec's hash: the fields added after the hash
        was first taken (:data:`LATER`) only where they differ from their defaults, so an
        earlier spec keeps its hash."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k not in LATER or v != LATER[k]}

    def __post_init__(self):
        if self.method not in METHODS:
            raise ConfigError(f"method: must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.law not in LAWS:
            raise ConfigError(f"law: must be one of {', '.join(LAWS)}, got {self.law!r}")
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
        for name in ("evade", "no_contact"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{name}: must be true or false, got {getattr(self, name)!r}")


LATER = dict(no_contact=False, law="headings")
"""Fields added to :class:`AttackConfig` after sweep specs were first hashed, with their defaults."""

ATTACK_KEYS = tuple(f.name for f in dataclasses.fields(AttackConfig))
"""Keys of an ``adversary`` table in a sweep spec (and of :class:`AttackConfig`)."""

STATIC = tuple(k for k in ATTACK_KEYS if k not in TRACED)
"""The static fields of :class:`AttackConfig`: the pytree's auxiliary data."""


def _leaf(value):
    """A traced field as a leaf: an integer value is traced as a float (one program for 1 and 1.5)."""
    return float(value) if type(value) is int else value


def _flatten(attack_config: AttackConfig):
    return (tuple(_leaf(getattr(attack_config, k)) for k in TRACED),
            tuple(getattr(attack_config, k) for k in STATIC))


def _unflatten(statics, leaves) -> AttackConfig:
    # Leaves may be tracers (or JAX's placeholders): bypass __init__, whose checks need numbers.
    attack_config = object.__new__(AttackConfig)
    for name, value in (*zip(STATIC, statics, strict=True), *zip(TRACED, leaves, strict=True)):
        object.__setattr__(attack_config, name, value)
    return attack_config


jax.tree_util.register_pytree_node(AttackConfig, _flatten, _unflatten)


def from_table(table) -> AttackConfig:
    """The ``adversary`` table of a sweep spec (``[sweep] adversary``) as an :class:`AttackConfig`.

    Raises:
      jaxherd.validate.ConfigError: one line naming the table (``adversary: ...``) or its
        key (``adversary.restarts: ...``), an unknown key with the closest known one.
    """
    if not isinstance(table, dict):
        text = repr(table)
        raise ConfigError('adversary: must be a table such as {method = "adam", restarts = 64, '
                          f"steps = 200}}, got {text if len(text) <= 60 else text[:57] + '...'}")
    for key in table:
        if key not in ATTACK_KEYS:
            close = difflib.get_close_matches(key, ATTACK_KEYS, n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise ConfigError(f"adversary.{key}: unknown key{hint}; allowed: {', '.join(ATTACK_KEYS)}")
    try:
        return AttackConfig(**table)
    except ConfigError as err:
        raise ConfigError(f"adversary.{err}") from None
