"""Optimizers: flat-buffer Adam and the paper's sliding-window OGD."""

from nsrl.optim.flat import FlatAdam, FlatParams
from nsrl.optim.ogd import SlidingWindowOGD

__all__ = ["FlatAdam", "FlatParams", "SlidingWindowOGD"]
