"""Checks of user-supplied parameter values, shared by the CLI and sweep specs.

Each failure is a ``ValueError`` whose message is one line naming the
parameter and its allowed range.
"""

from __future__ import annotations

import math

from jaxherd.types import PARAM_DEFAULTS, VECTOR_PARAMS

INF = math.inf

# name: (low, high, low inclusive, high inclusive)
RANGES = {
    "V_A": (0.0, INF, False, False),
    "V_D": (0.0, INF, False, False),
    "alpha_hat": (0.0, 1.0, False, False),
    "K_p": (0.0, INF, False, False),
    "eps_P": (0.0, INF, False, False),
    "kappa": (0.0, INF, False, False),
    "K_inf": (0.0, 1.0, False, False),
    "K_delta": (0.0, 1.0, False, False),
    "K_a": (0.0, INF, False, False),
    "K_r": (0.0, INF, True, False),
    "Gamma_cap": (0.0, INF, False, False),
    "K_int": (0.0, INF, True, False),
    "Gamma_int": (0.0, INF, False, False),
    "capture_tol": (0.0, INF, False, False),
    "K_h": (0.0, INF, False, False),
    "K_v": (0.0, INF, False, False),
    "K_Ta": (0.0, INF, True, False),
    "K_Pr": (0.0, INF, True, False),
    "K_r_ect": (0.0, INF, True, False),
    "Gamma_ect": (0.0, INF, False, False),
    "agent_radius": (0.0, INF, False, False),
    "R_e": (0.0, INF, False, False),
    "att_speed": (0.0, 1.0, False, True),
    "hold_min": (0.0, INF, False, False),
    "hold_max": (0.0, INF, False, False),
    "vertex_prob": (0.0, 1.0, True, True),
    "att_avoid_range": (0.0, INF, False, False),
    "r_P": (0.0, INF, False, False),
    "r_T": (0.0, INF, False, False),
    "beacon_speed": (0.0, INF, True, False),
    "beacon_speed_abs": (0.0, INF, True, False),
    "obstacle_jitter": (0.0, INF, True, False),
    "random_phase": (0.0, 1.0, True, True),
}


def describe(name: str) -> str:
    """The allowed range of a scalar parameter, as interval notation."""
    lo, hi, lo_in, hi_in = RANGES[name]
    return f"{'[' if lo_in else '('}{lo:g}, {'inf' if hi == INF else f'{hi:g}'}{']' if hi_in else ')'}"


def check_value(name: str, value) -> None:
    """Raise ``ValueError`` unless ``value`` is allowed for parameter ``name``."""
    if name not in PARAM_DEFAULTS:
        raise ValueError(f"unknown parameter {name!r}")
    if name in VECTOR_PARAMS:
        ok = (isinstance(value, (list, tuple)) and len(value) == 2
              and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                      for v in value))
        if not ok:
            raise ValueError(f"{name}: must be a pair of finite numbers [x, y], got {value!r}")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: must be a number in {describe(name)}, got {value!r}")
    lo, hi, lo_in, hi_in = RANGES[name]
    above = value >= lo if lo_in else value > lo
    below = value <= hi if hi_in else value < hi
    if not (above and below and math.isfinite(value)):
        raise ValueError(f"{name}: must be in {describe(name)}, got {value!r}")


def check_params(values: dict) -> None:
    """Check every given value and the relations between them.

    ``values`` holds overrides of :data:`jaxherd.types.PARAM_DEFAULTS`; the
    relations (V_A < V_D, hold_min <= hold_max) are checked on the merged set.
    """
    for name, value in values.items():
        check_value(name, value)
    merged = {**PARAM_DEFAULTS, **values}
    if not merged["V_A"] < merged["V_D"]:
        raise ValueError(f"V_A: must be below V_D = {merged['V_D']:g} (the defenders must be faster), "
                         f"got {merged['V_A']:g}")
    if not merged["hold_min"] <= merged["hold_max"]:
        raise ValueError(f"hold_min: must be <= hold_max = {merged['hold_max']:g}, "
                         f"got {merged['hold_min']:g}")


def check_N(N) -> None:
    """Raise unless N is an integer >= 3."""
    if isinstance(N, bool) or not isinstance(N, int) or N < 3:
        raise ValueError(f"N: must be an integer >= 3 (a fence needs three sides), got {N!r}")
