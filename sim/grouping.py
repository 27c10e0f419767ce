"""`sim.grouping` is a public path (`from sim.grouping import bond_levels`); the code lives in
sim/fracture/grouping.py."""
from sim.fracture.grouping import *  # noqa: F401,F403
from sim.fracture.grouping import bond_levels, hops_from, shape_levels, strength_from_levels  # noqa: F401
