"""icrit: dynamic brittle fracture with the Petrov-Morozov incubation-time criterion.

The package drives a finite-element backend one substep at a time, reads the
stresses back, evaluates the incubation-time criterion and rewrites which
coincident nodes are still tied.
"""

__version__ = "0.1.0"
