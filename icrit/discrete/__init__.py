"""The discrete layer: one discretisation, used by every backend.

Element matrices, lumped masses, assembly and load patterns (:mod:`~icrit.discrete.fem`),
the sites of couple sets (:mod:`~icrit.discrete.couples`), the codes of their degrees of
freedom (:mod:`~icrit.discrete.dofs`), the stable time step
(:mod:`~icrit.discrete.timestep`), the load schedule (:mod:`~icrit.discrete.loading`) and
the energy balance (:mod:`~icrit.discrete.energy`). Backends map these onto their solver and
never derive them again. Imports only the model layer.
"""
