"""The rules layer: what a fulfilled criterion does to the mesh.

The protocol (:mod:`~icrit.rules.base`), criterion (5) on element stresses
(:mod:`~icrit.rules.element`), a crack along a line (:mod:`~icrit.rules.crack_line`),
unilateral contact of released interfaces (:mod:`~icrit.rules.interface`), and the
event records (:mod:`~icrit.rules.events`).
"""
