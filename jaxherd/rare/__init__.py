"""Rare failures by splitting episodes: generalised adaptive multilevel splitting.

:mod:`jaxherd.rare.ams` is the estimator over any system of particles,
:mod:`jaxherd.rare.toy` a random walk with an exact answer, and
:mod:`jaxherd.rare.episodes` the herding episodes (scores, strata, replay).
"""
