"""A rule that watches another: what a study reads from the fracture of a run, without changing it.

A study (:mod:`icrit.setups.studies`) that needs more than the rule's own summary — the first
fracture of one rule among several, a damage map, zone sizes on the time axis — wraps the
description's rule in a :class:`RuleObserver`. The observer hands every call to the rule it
watches and sees the events it returns (:meth:`RuleObserver.observe`); it never releases,
kills or advances anything itself, so the physics of the run stays the description's.

Examples
--------
>>> from icrit.rules.element import ElementStressRule
>>> class Counting(RuleObserver):
...     def __init__(self, rule):
...         super().__init__(rule)
...         self.count = 0
...     def observe(self, events, backend, step):
...         self.count += len(events)
...     def own_state(self):
...         return self.count
...     def set_own_state(self, state):
...         self.count = state
>>> watched = Counting(ElementStressRule(directions=("x",)))
>>> watched.changes_topology, watched.own_state()
(False, 0)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from icrit.rules.base import FractureRule

if TYPE_CHECKING:
    from icrit.rules.element import ElementStressRule


class RuleObserver(FractureRule):
    """Base of the observers: every protocol call goes to :attr:`rule`; subclasses read the events.

    Parameters
    ----------
    rule : icrit.rules.base.FractureRule
        The rule that fractures the body.
    """

    def __init__(self, rule: FractureRule):
        #: The rule watched.
        self.rule = rule
        self.changes_topology = rule.changes_topology
        self.snapshot_fields = tuple(rule.snapshot_fields)

    # ------------------------------------------------------------------ what subclasses give
    def observe(self, events: list, backend, step: int) -> None:
        """Called after every substep with the events the rule returned (read-only)."""

    def own_series(self) -> dict:
        """Scalars of the observer's own on the time axis (added to the rule's)."""
        return {}

    def own_summary(self) -> dict:
        """Figures of the observer's own (added to the rule's summary)."""
        return {}

    def own_snapshot_field(self, name: str):
        """A cell field of the observer's own (listed in :attr:`snapshot_fields` by the subclass)."""
        return None

    def own_state(self):
        """A copy of what the observer keeps, for roll-back and checkpoints."""
        return None

    def set_own_state(self, state) -> None:
        """Return to :meth:`own_state`."""

    # ------------------------------------------------------------------ the protocol, handed on
    def attach(self, backend, problem, dt: float) -> None:
        self.rule.attach(backend, problem, dt)

    def after_substep(self, backend, step: int) -> list:
        events = self.rule.after_substep(backend, step)
        self.observe(events, backend, step)
        return events

    def series(self) -> dict:
        return {**self.rule.series(), **self.own_series()}

    def summary(self) -> dict:
        return {**self.rule.summary(), **self.own_summary()}

    def snapshot_field(self, name: str):
        own = self.own_snapshot_field(name)
        return own if own is not None else self.rule.snapshot_field(name)

    def alive_cells(self):
        return self.rule.alive_cells()

    def couple_sets(self):
        return self.rule.couple_sets()

    def state(self):
        return {"rule": self.rule.state(), "own": self.own_state()}

    def set_state(self, state) -> None:
        self.rule.set_state(state["rule"])
        self.set_own_state(state["own"])


class LargestWindow(RuleObserver):
    """Records ``criterion/largest``: the largest window value of a cell criterion
    (:meth:`icrit.rules.element.ElementStressRule.largest_window`) at every record, in Pa: the
    criterion's history, to set against σc."""

    def __init__(self, rule: ElementStressRule):
        super().__init__(rule)
        #: The cell criterion watched.
        self.criterion = rule

    def own_series(self) -> dict:
        return {"criterion/largest": self.criterion.largest_window()}
