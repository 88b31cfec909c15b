"""Block stepping with roll-back: advance many substeps per backend call, resolve events to one substep.

A backend whose calls are expensive (a solver launch, a round trip to a process) advances
a *block* of substeps at once and returns, for every substep of the block, what the
fracture rules read: the watched stresses and the energies (:class:`Frames`). The
orchestrator then replays the block substep by substep through a :class:`FrameView`, which
looks to a rule like the backend at that substep. When a rule changes the topology (a tie
release, an element kill, a freed constraint) at substep k of the block, or the run must
stop there, the backend is rolled back to the checkpoint taken at the start of the block,
re-advanced by exactly k substeps, and the recorded changes are applied to it: the events
and their substeps are those of substep-by-substep control. A rule that reads something
the frames do not hold (a nodal field, say) ends block stepping for the run: the block is
rolled back, the rules' states restored, and the run goes on one substep at a time.

A backend offers blocks by setting ``block_substeps > 1`` and filling ``last_frames`` (a
:class:`Frames`) in ``advance``; :class:`RecordingBackend` gives any backend that form
(one substep at a time underneath), which is how the mechanism is tested against plain
stepping on the numpy backend.

Examples
--------
>>> import numpy as np
>>> frames = Frames(steps=np.array([1, 2]), times=np.array([1e-8, 2e-8]),
...                 stress=np.zeros((2, 3, 1)), energy=np.zeros((2, 3)))
>>> frames.n
2
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icrit.run.backend import Energies


@dataclass
class Frames:
    """Per-substep results of one block: row k belongs to substep ``steps[k]``."""

    #: Substep index after each substep of the block, shape (n,).
    steps: np.ndarray
    #: Time after each substep in s, shape (n,).
    times: np.ndarray
    #: Watched stresses, shape (n, n_watched, n_components) (``None``: not recorded).
    stress: np.ndarray | None
    #: Kinetic, strain and external energy, shape (n, 3) (NaN where a backend does not book one).
    energy: np.ndarray
    #: Released energy (constant within a block without topology changes).
    released: float = 0.0
    #: Energy dissipated by artificial viscosity since t = 0, shape (n,) (``None``: none dissipated).
    dissipated: np.ndarray | None = None
    #: Optional nodal fields by name, each of shape (n, n_nodes, 2).
    nodal: dict | None = None
    #: The conserved energy (:attr:`icrit.run.backend.Energies.conserved`), shape (n,) (``None``: not booked).
    conserved: np.ndarray | None = None

    @property
    def n(self) -> int:
        return len(self.steps)


class FrameMiss(Exception):
    """A rule read something the frames of a block do not hold."""


#: Backend methods that change the topology (recorded by a FrameView, applied after a roll-back).
TOPOLOGY_CHANGES = ("set_tie", "set_alive", "release_constraint")


class FrameView:
    """A backend as it was after one substep of a recorded block (read-only, changes recorded).

    Parameters
    ----------
    backend : icrit.run.backend.Backend
        The real backend (for everything that does not change within a block).
    frames : Frames
    """

    def __init__(self, backend, frames: Frames):
        self._backend = backend
        self._frames = frames
        self.k = 0
        #: Topology changes requested while replaying: (method name, args), in order.
        self.changes: list[tuple[str, tuple]] = []

    def select(self, k: int) -> None:
        self.k = int(k)

    @property
    def name(self):
        return self._backend.name

    @property
    def problem(self):
        return self._backend.problem

    @property
    def time(self) -> float:
        return float(self._frames.times[self.k])

    def element_stress(self) -> np.ndarray:
        if self._frames.stress is None:
            raise FrameMiss("element_stress")
        return self._frames.stress[self.k]

    def energies(self) -> Energies:
        kinetic, strain, external = (float(x) for x in self._frames.energy[self.k])
        conserved = self._frames.conserved
        dissipated = self._frames.dissipated
        return Energies(kinetic=kinetic, strain=strain, external=external, released=self._frames.released,
                        dissipated=0.0 if dissipated is None else float(dissipated[self.k]),
                        conserved=float("nan") if conserved is None else float(conserved[self.k]))

    def released_energy(self) -> float:
        return float(self._frames.released)

    def nodal_field(self, name: str) -> np.ndarray:
        if not self._frames.nodal or name not in self._frames.nodal:
            raise FrameMiss(f"nodal_field({name!r})")
        # A copy, as backends hand out: a caller may work in the array it gets.
        return np.array(self._frames.nodal[name][self.k], copy=True)

    def constraint_force(self, nodes, component):
        # A backend that records the constraint forces of every substep keeps them as the
        # nodal field "reaction" (a node carries its site's force).
        if not self._frames.nodal or "reaction" not in self._frames.nodal:
            raise FrameMiss("constraint_force")
        nodes = np.asarray(nodes, dtype=np.int64).ravel()
        return np.array(self._frames.nodal["reaction"][self.k][nodes, int(component)], copy=True)

    def cell_field(self, name):
        raise FrameMiss(f"cell_field({name!r})")

    def watch(self, cells, components=("xx", "yy")):
        raise FrameMiss("watch")

    def set_tie(self, tie):
        self.changes.append(("set_tie", (np.array(tie, copy=True),)))

    def set_alive(self, alive):
        self.changes.append(("set_alive", (np.array(alive, copy=True),)))

    def release_constraint(self, nodes, component):
        self.changes.append(("release_constraint", (np.array(nodes, copy=True), int(component))))

    def critical_dt(self, released=False):
        return self._backend.critical_dt(released)

    def apply_changes(self, backend) -> None:
        """Apply the recorded topology changes to ``backend``, in order."""
        apply = {"set_tie": backend.set_tie, "set_alive": backend.set_alive,
                 "release_constraint": backend.release_constraint}
        for method, args in self.changes:
            apply[method](*args)
        self.changes = []


class RecordingBackend:
    """Any backend, advanced in blocks: one substep at a time underneath, every substep recorded.

    Wraps ``backend``; everything not defined here is the wrapped backend's. ``record`` names
    the nodal fields kept per substep (besides the watched stresses and the energies).

    >>> import tempfile
    >>> from icrit.model.mesh import rectangle
    >>> from icrit.model.materials import get_material
    >>> from icrit.model.problem import Problem
    >>> from icrit.model.loads import InitialVelocity
    >>> from icrit.run.backend import get_backend
    >>> problem = Problem(rectangle(1.0, 0.5, 4, 2), (get_material("basalt"),), "plane_strain",
    ...                   (InitialVelocity((1.0, 0.0)),))
    >>> wrapped = RecordingBackend(get_backend("numpy")(problem, tempfile.mkdtemp()), block_substeps=5)
    >>> wrapped.start(0.5 * wrapped.critical_dt())
    >>> wrapped.advance(5)
    >>> wrapped.last_frames.n, wrapped.last_frames.stress.shape
    (5, (5, 8, 2))
    """

    records_frames = True

    def __init__(self, backend, block_substeps: int = 16, record=()):
        self._inner = backend
        self.block_substeps = int(block_substeps)
        self.record = tuple(record)
        self.last_frames: Frames | None = None

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def advance(self, n_substeps: int = 1) -> None:
        inner = self._inner
        steps, times, stress, energy, conserved, dissipated = [], [], [], [], [], []
        nodal: dict[str, list] = {name: [] for name in self.record}
        for _ in range(int(n_substeps)):
            inner.advance(1)
            steps.append(inner.step_index)
            times.append(inner.time)
            stress.append(np.array(inner.element_stress(), copy=True))
            e = inner.energies()
            energy.append((e.kinetic, e.strain, e.external))
            conserved.append(e.conserved)
            dissipated.append(e.dissipated)
            for name in self.record:
                nodal[name].append(np.array(inner.nodal_field(name), copy=True))
        self.last_frames = Frames(steps=np.array(steps), times=np.array(times),
                                  stress=np.array(stress) if stress else None,
                                  energy=np.array(energy).reshape(-1, 3),
                                  released=inner.energies().released,
                                  nodal={k: np.array(v) for k, v in nodal.items()} or None,
                                  conserved=np.array(conserved, dtype=float),
                                  dissipated=np.array(dissipated, dtype=float))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._inner.close()
        return False
