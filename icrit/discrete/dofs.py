"""Degree-of-freedom codes shared by the backends.

Each dof of the site numbering (:mod:`icrit.discrete.couples`) carries a code: one of the
negative constants below, or a number >= 0 naming the prescribed-motion group that drives it.
"""

#: Free, no load on it.
DOF_FREE = -1
#: Held at its displacement: a symmetry plane, the axis r = 0, or a site without mass.
DOF_FIXED = -2
#: Free, with a nodal load (its work is booked).
DOF_LOADED = -3
