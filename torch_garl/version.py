"""The package's version, importable from every layer (``torch_garl.__version__`` re-exports it)."""

__version__ = "0.1.0"
