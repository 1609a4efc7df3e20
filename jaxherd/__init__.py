"""jaxherd: Monte-Carlo evaluation of a dual-stage safe-herding controller in JAX.

The documented API, importable from the package itself::

    import jaxherd
    res = jaxherd.simulate("paper", seed=0)
    jaxherd.run_sweep("sweeps/smoke.toml", "out/smoke")

Each name is imported from its module on first use (``import jaxherd``
alone loads neither JAX nor pandas): ``jaxherd.simulate is jaxherd.batch.simulate``.
"""

from jaxherd.lazy import lazy_names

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
_MODULE_OF, __getattr__, __dir__ = lazy_names(__name__, _API)

__all__ = sorted(_MODULE_OF)
