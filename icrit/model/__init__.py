"""The model layer: what a problem is, before any discretisation.

Case files (:mod:`~icrit.model.case`), materials, meshes and mesh generation, loads
and supports, contact and bulk-viscosity descriptions, and the :class:`~icrit.model.problem.Problem`
that gathers them. Imports nothing of icrit but :mod:`icrit.errors` and :mod:`icrit.budget`.
"""
