"""The criterion layer: the incubation-time criterion and the fracture mechanics it is checked against.

The incubation-time windows (:mod:`~icrit.criterion.window`), closed forms, and linear
elastic fracture mechanics (:mod:`~icrit.criterion.lefm`). Imports the model and discrete layers.
"""
