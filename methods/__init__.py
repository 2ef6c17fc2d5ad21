"""Reconstruction methods behind one contract (see `methods.base`)."""
from methods.base import Method, Reconstruction, DepthPrediction, available_methods, load_method

__all__ = ["Method", "Reconstruction", "DepthPrediction", "available_methods", "load_method"]
