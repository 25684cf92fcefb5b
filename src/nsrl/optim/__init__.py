"""Optimizers: flat-buffer Adam and the paper's sliding-window OGD."""

from nsrl.optim.flat import FlatAdam, FlatParams

__all__ = ["FlatAdam", "FlatParams"]
