"""jaxherd: Monte-Carlo evaluation of a dual-stage safe-herding controller in JAX.

The documented API, importable from the package itself::

    import jaxherd
    res = jaxherd.simulate("paper", seed=0)
    jaxherd.run_sweep("sweeps/smoke.toml", "out/smoke")

Each name is imported from its module on first use (``import jaxherd``
alone loads neither JAX nor pandas): ``jaxherd.simulate is jaxherd.batch.simulate``.
"""

import importlib

__version__ = "0.1.0"

_API = {
    "jaxherd.batch": ("EpisodeResult", "broadcast_params", "episode_key", "record_episode", "run_batch",
                      "run_cell", "simulate"),
    "jaxherd.scenarios": ("Scenario", "episode_params"),
    "jaxherd.constants": ("OUTCOMES", "STRATEGIES", "strategy_weights"),  # no JAX
    "jaxherd.types": ("Config", "Params", "State", "Summary", "make_params"),
    "jaxherd.sim": ("step",),
    "jaxherd.design": ("design_report",),
    "jaxherd.spec": ("load_spec",),
    "jaxherd.sweep": ("plan_sweep", "replay", "run_sweep"),
    "jaxherd.plots": ("heatmap",),
    "jaxherd.stats": ("load_cells", "aggregate_cells", "wilson_interval"),
    "jaxherd.figures": ("paper_figures", "plot_trajectory"),
    "jaxherd.adversary": ("AttackConfig", "attack", "attack_design", "load_attack", "save_attack"),
    "jaxherd.splitting": ("rare", "replay_failure"),
}
_MODULE_OF = {name: module for module, names in _API.items() for name in names}

__all__ = sorted(_MODULE_OF)


def __getattr__(name):
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'jaxherd' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__():
    return sorted([*globals(), *__all__])
