"""The fracture-rule protocol: how the criterion is evaluated and what a fulfilled criterion does.

A rule is attached to a running backend. After every substep the orchestrator
calls :meth:`FractureRule.after_substep`; the rule reads the stresses it needs,
pushes them into its incubation-time windows (:mod:`icrit.criterion.window`), and, where
the criterion holds, releases couple sets, kills elements or advances a crack,
returning the :class:`~icrit.rules.events.Event` records.

Rules
-----
:class:`ElementStressRule`
    Criterion (5): the window of the element normal stresses, per direction.
    ``action="none"`` only records where and when it is met (first time per cell
    and direction); ``"ties"`` releases couple sets by direction (paper, section 8);
    ``"erode"`` kills the element (element death). The action may differ by
    direction, e.g. ``{"x": "ties", "y": "ties", "t": "erode"}`` in axisymmetric
    runs: σrr and σzz split couple sets, hoop tension σθθ, which a 2D split cannot
    represent, kills the cell.
:class:`icrit.rules.crack_line.CrackLineRule`
    A crack growing along a symmetry line of a half model, by constraint release;
    criterion (3) on K_I or (1) on the stress averaged over d ahead of the tip.
"""

from __future__ import annotations

import abc
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

    from icrit.discrete.couples import CoupleSets


class FractureRule(abc.ABC):
    """Base class of the fracture rules."""

    #: True if the rule changes couple sets or kills elements (the stable time step must
    #: then hold for the fully released mesh).
    changes_topology: bool = False
    #: Cell fields of the rule's own that snapshots may ask for (see :meth:`snapshot_field`).
    snapshot_fields: tuple = ()

    @abc.abstractmethod
    def attach(self, backend, problem, dt: float) -> None:
        """Called once, after ``backend.start(dt)`` and before the first substep."""

    @abc.abstractmethod
    def after_substep(self, backend, step: int) -> list:
        """Evaluate the criterion after substep ``step``; apply releases; return the events."""

    def series(self) -> dict:
        """Scalars recorded on the time axis (e.g. ``crack/length``); names → float."""
        return {}

    def summary(self) -> dict:
        """Figures for the run summary (e.g. the peak criterion value)."""
        return {}

    def snapshot_field(self, name: str):
        """The field ``name`` of :attr:`snapshot_fields` (an array), ``None`` for any other name."""
        return None

    def alive_cells(self) -> np.ndarray | None:
        """Which cells are alive (bool per cell) when the rule kills cells; ``None`` when it keeps none.

        Snapshots of the ``alive`` field read it.
        """
        return None

    def couple_sets(self) -> CoupleSets | None:
        """The couple sets the rule releases, ``None`` when it releases none (snapshots of ``tie``)."""
        return None

    @abc.abstractmethod
    def state(self):
        """A copy of the rule's state, for roll-back."""

    @abc.abstractmethod
    def set_state(self, state) -> None:
        """Return to a state from :meth:`state`."""
