"""The criterion layer: the incubation-time criterion and the fracture mechanics it is checked against.

The incubation-time windows of the three forms (:mod:`~icrit.criterion.window`), built from
the block layout and its error bound (:mod:`~icrit.criterion.blocks`), the history arrays
(:mod:`~icrit.criterion.columns`) and the compiled loops (:mod:`~icrit.criterion.kernels`);
the names of the forms (:mod:`~icrit.criterion.forms`); when a value crossed its threshold
inside a substep (:mod:`~icrit.criterion.crossing`); the criterion's closed forms
(:mod:`~icrit.criterion.closed_forms`) and the steady crack-speed laws with their line model
(:mod:`~icrit.criterion.crack_speed`); linear elastic fracture mechanics
(:mod:`~icrit.criterion.lefm`) and the dynamic J integral (:mod:`~icrit.criterion.jintegral`).
Imports the model and discrete layers.
"""
