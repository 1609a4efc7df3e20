"""jaxherd: Monte-Carlo evaluation of a dual-stage safe-herding controller in JAX."""

__version__ = "0.1.0"
