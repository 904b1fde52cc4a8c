"""online_gpis: online Gaussian process implicit surfaces for obstacle modelling and avoidance."""

__version__ = "0.1.0"


def register_envs() -> tuple[str, ...]:
    """Register every task of the registry with Gymnasium as ``online_gpis/<Name>-v0``.

    See :mod:`online_gpis.envs`; returns the ids, and calling it again is harmless. Not run by
    ``import online_gpis`` itself: the library core (``gpis/``, ``control/``) is imported through
    this package and must not pull in the task registry (``tests/test_layering.py``).
    """
    from online_gpis.envs import register_envs as _register

    return _register()
