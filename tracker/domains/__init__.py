"""Benchmark POMDPs for validating the online solvers: Tag and RockSample(n, k).

The tracker itself never uses them. They live in the core, next to the solvers, because they are
how the solvers are checked: ``tests/test_domains.py`` checks them against their published
definitions, ``tests/test_despot.py`` runs :class:`tracker.despot.Despot` on Tag, and
``bench/despot.py`` compares DESPOT and POMCP on both with the published AR-DESPOT figures and the
reference C++ DESPOT. They implement :class:`tracker.pomdp.POMDPModel` like the context POMDP, so a
change to that interface is tried on them too; like the rest of ``tracker`` they need numpy only.
"""

from .rocksample import ROCKSAMPLE_LAYOUTS as ROCKSAMPLE_LAYOUTS
from .rocksample import RockSample as RockSample
from .tag import Tag as Tag
