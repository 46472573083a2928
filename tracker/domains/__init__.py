"""Benchmark POMDPs for validating the online solvers: Tag and RockSample(n, k)."""

from .rocksample import ROCKSAMPLE_LAYOUTS, RockSample
from .tag import Tag

__all__ = ["Tag", "RockSample", "ROCKSAMPLE_LAYOUTS"]
