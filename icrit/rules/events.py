"""The event ledger: every release, kill and crack advance of a run."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class Event:
    """One fracture event.

    ``time`` is interpolated inside the substep at which the criterion crossed
    its threshold; ``step`` is that substep's index (the release itself takes
    effect at the end of that substep).
    """

    #: Time at which the criterion reached its threshold, in s (sub-substep interpolated).
    time: float
    #: Index of the substep at whose end the event was detected and applied.
    step: int
    #: Position (x, y) of the event (site position, cell centroid or new crack tip); z: see :attr:`z`.
    x: float
    y: float
    #: Release direction: "x", "y", "z" (solid runs), "both" (couple sets; every node apart), two
    #: planes joined by "+" (a set of a solid mesh split into quarters, e.g. "y+x": by the plane of the
    #: earlier crossing first), "tip" (crack advance), or the criterion direction of a kill or detection.
    direction: str
    #: What happened: "release", "kill", "tip-advance" or "detected" (criterion met, nothing released).
    kind: str
    #: The criterion value that was reached (windowed stress in Pa or K_I in Pa·√m).
    value: float
    #: The threshold it was compared with (σc or K_IC).
    threshold: float
    #: Site, cell or tip-node index the event refers to.
    index: int
    #: Which criterion form fired, by number: "5" ("element", element stress), "3" ("stress-intensity",
    #: K_I), "1" ("space-time", stress over d ahead of a tip); see :mod:`icrit.criterion.forms`.
    form: str = "5"
    #: Energy the backend booked as released for this event in J (NaN: not measured). A
    #: substep's batch of events shares the batch's energy equally.
    energy: float = float("nan")
    #: Position z of the event in solid (3D) runs (site position or cell centroid), 0 in 2D runs.
    z: float = 0.0

    def as_dict(self) -> dict:
        return asdict(self)
