"""Mesh generators beyond the rectangle, one module each; every module registers its generator
with :func:`icrit.model.generators.register_generator` when :mod:`icrit.model.generators` loads it."""
