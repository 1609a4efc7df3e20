"""Continuous-time events of one control period.

Under the zero-order hold every agent moves on a straight line during a
period, and so does the fence centre: a position is ``p(s) = p0 + s (p1 - p0)``
with ``s = tau / dt`` in [0, 1], exact for the simulated dynamics. Obstacle
centres move by their closed forms; over one period they are replaced by the
chord between their positions at both ends (the error is bounded in
``docs/model.md``). An event is then the first ``s`` at which a relative
position enters a disc (a quadratic in ``s``) or a signed edge distance
crosses zero (linear in ``s``), so an event between two samples is never
missed, and the events of one period are ordered by when they happen.

Every function is branch-free and divides only through
:func:`jaxherd.numerics.safe_div`: no NaN is produced, and gradients stay
finite. "No event" is ``inf``. A fraction is reported as soon as its sampled
counterpart holds at the end of the period (``s <= 1`` then, whatever the
rounding), so the swept test finds every event the sampled test finds.
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxherd import numerics

NEVER = jnp.inf
"""The fraction reported when no event happens in the period."""


def _dot(a, b):
    """``<a, b>`` over the last axis of 2-vectors, written out (XLA's CPU code
    handles a reduction over a length-2 axis poorly)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def disc_entry(d0, d1, radius):
    """First fraction ``s`` in [0, 1] with ``|d0 + s (d1 - d0)| < radius``.

    Args:
      d0, d1: the relative position at the start and end of the period ``[..., 2]``.
      radius: the disc's radius ``[...]`` (broadcast).

    Returns:
      ``[...]``: 0 if already inside at the start, the smaller root of
      ``|d(s)|^2 = radius^2`` if it lies in [0, 1], else :data:`NEVER`.
      The root is computed as ``c / (-b + sqrt(b^2 - a c))`` (no division by
      ``a``, which vanishes for a standing pair).
    """
    w = d1 - d0
    a = _dot(w, w)
    b = _dot(d0, w)
    c = _dot(d0, d0) - radius**2
    disc = b * b - a * c
    root = numerics.safe_div(c, -b + numerics.safe_sqrt(disc), fallback=NEVER)
    end_inside = _dot(d1, d1) < radius**2
    crossing = (b < 0) & (disc > 0) & (root <= 1.0)
    s = jnp.where(end_inside, jnp.minimum(root, 1.0), jnp.where(crossing, root, NEVER))
    return jnp.where(c < 0, 0.0, s)


def min_distance(d0, d1, s_end):
    """Smallest ``|d0 + s (d1 - d0)|`` over ``s`` in [0, s_end] ``[...]``."""
    w = d1 - d0
    s = jnp.clip(numerics.safe_div(-_dot(d0, w), _dot(w, w), fallback=0.0), 0.0, s_end)
    d = d0 + s[..., None] * w
    return numerics.safe_sqrt(_dot(d, d))


def polygon_exit(inside0, inside1):
    """First fraction at which a point leaves a convex polygon.

    Args:
      inside0, inside1: the point's inward distance to each edge line at the
        start and the end of the period ``[..., n]`` (positive inside); both
        the point and the polygon move linearly, and the polygon only
        translates, so each distance is linear in ``s``.

    Returns:
      ``[...]``: 0 if outside at the start, the earliest edge crossing if the
      point is outside at the end, else :data:`NEVER`. The relative path is
      a segment and the polygon convex, so a point inside at both ends was
      inside throughout: leaving and re-entering within a period is impossible.
    """
    crossing = numerics.safe_div(inside0, inside0 - inside1, fallback=0.0)
    edge = jnp.where(inside1 < 0, jnp.clip(crossing, 0.0, 1.0), NEVER)
    s = jnp.min(edge, axis=-1)
    return jnp.where(jnp.min(inside0, axis=-1) < 0, 0.0, s)
