"""jaxplan: JAX-vectorised batch dynamic path planning."""

__version__ = "0.1.0"
