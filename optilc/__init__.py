"""optilc: optimisation-based iterative learning control design."""
__version__ = "0.1.0"
