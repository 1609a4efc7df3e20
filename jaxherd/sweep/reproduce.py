"""Replaying a row of a sweep's episodes table, in Python or as a ``jaxherd run`` command."""

from __future__ import annotations

import numpy as np

from jaxherd.batch import broadcast_params, episode_key, run_batch, run_config
from jaxherd.spec import STATIC_KEYS, traced_overrides
from jaxherd.sweep.plan import REPLAY_STATICS
from jaxherd.types import OUTCOMES, PARAM_NAMES, STRATEGIES, Config, Summary, make_params


def replay(row, lanes: int | None = None, specialise: bool | None = None) -> dict:
    """Simulate one episodes-table row again, bit for bit.

    The row's episode (its key from ``seed``, ``cell`` and ``episode`` alone)
    runs through :func:`jaxherd.batch.run_batch`, as in the sweep.

    Args:
      row: a mapping (e.g. a pandas row) with ``seed``, ``cell``, ``episode``,
        ``scenario``, the static settings (``N``, ``controller``, ``horizon``,
        ``dt``, ...) and the traced parameters by name.
      lanes: the sweep's lane count (its manifest's ``lanes``); None:
        :func:`jaxherd.batch.default_lanes`, what a sweep uses unless told.
      specialise: whether the sweep's step was specialised (its manifest's
        ``specialised``); None: :func:`jaxherd.batch.default_specialise`.

    Returns:
      ``{summary field: numpy scalar}`` with ``outcome`` and ``strategy`` as names.
    """
    config = Config(**{k: getattr(row[k], "item", lambda v=row[k]: v)() for k in STATIC_KEYS if k in row})
    values = {k: row[k] for k in PARAM_NAMES if k in row}
    if not any(k.startswith("w_") for k in values):  # the drawn strategy, one-hot: the same draw
        values["strategy"] = row["strategy"]
    params = make_params(**traced_overrides(values, row["scenario"]))
    config = run_config(config, row["scenario"], params.weights, specialise)
    key = episode_key(int(row["seed"]), int(row["cell"]), int(row["episode"]))
    summary = run_batch(key[None], config, broadcast_params(params, 1), row["scenario"], lanes=lanes)
    out = {f: np.asarray(getattr(summary, f))[0] for f in Summary._fields}
    out["outcome"] = OUTCOMES[int(out["outcome"])]
    out["strategy"] = STRATEGIES[int(out["strategy"])]
    return out


def replay_command(row) -> str:
    """The ``jaxherd run`` command that replays one episodes-table row.

    ``jaxherd run`` computes the episode in the same lane shape as the sweep
    (:func:`jaxherd.batch.record_episode`, the platform's default lane count),
    so it reproduces the row of a sweep run with that lane count exactly.

    Args:
      row: a mapping (e.g. a pandas row) with ``seed``, ``cell``, ``episode``,
        ``scenario``, the replay statics and the traced parameters.

    Raises:
      ValueError: the row has a static setting ``jaxherd run`` cannot set.
    """
    default = Config()
    extra = [k for k in STATIC_KEYS if k in row and k not in REPLAY_STATICS]
    if extra:
        raise ValueError(f"{extra[0]}: jaxherd run cannot set it; "
                         "replay with jaxherd.batch.simulate(config=...)")
    parts = ["jaxherd run", f"--scenario {row['scenario']}", f"--seed {row['seed']}", f"--cell {row['cell']}",
             f"--episode {row['episode']}", f"--N {row['N']}", f"--controller {row['controller']}"]
    if row["horizon"] != default.horizon:
        parts.append(f"--horizon {row['horizon']}")
    if row["dt"] != default.dt:
        parts.append(f"--dt {row['dt']!r}")
    for name in PARAM_NAMES:
        if name in row:
            value = row[name]
            if np.ndim(value):
                text = "[" + ",".join(repr(float(v)) for v in value) + "]"
            else:
                text = repr(float(value))
            parts.append(f"--set {name}={text}")
    return " ".join(parts)
