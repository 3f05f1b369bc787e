"""The package's version, importable from every layer (``torch_garl.__version__`` re-exports it). Imports
nothing: ``torch-garl --version`` reads it without loading torch."""

__version__ = "0.1.0"
