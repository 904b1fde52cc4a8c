"""online_gpis: online Gaussian process implicit surfaces for obstacle modelling and avoidance."""

__version__ = "0.1.0"
