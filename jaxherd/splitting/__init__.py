"""Rare failures by splitting episodes: generalised adaptive multilevel splitting.

:mod:`jaxherd.splitting.ams` is the estimator over any system of particles,
:mod:`jaxherd.splitting.toy` a random walk with an exact answer,
:mod:`jaxherd.splitting.episodes` the herding episodes (scores, strata,
replay) and :mod:`jaxherd.splitting.run` the cell-level :func:`rare`
(``jaxherd.rare``). The package is not named ``rare`` so that
``jaxherd.rare`` stays the function.
"""

from jaxherd.splitting.episodes import replay as replay_failure
from jaxherd.splitting.run import RareReport, rare

__all__ = ["RareReport", "rare", "replay_failure"]
