"""The backend protocol and the backend registry.

Every solver (the built-in numpy reference, FreeFEM, GetDP, ...) is driven
through :class:`Backend`. Adapters live in the ``icrit.adapters`` package; each
module registers its class with :func:`register_backend` when imported. The
core never imports an adapter by name: :func:`get_backend` imports the adapter
package (and any ``icrit.backends`` entry points) and looks the name up.

The orchestrator's view of a backend, one substep at a time::

    backend = get_backend("numpy")(problem, workdir)
    dt = safety * backend.critical_dt()
    backend.start(dt)
    while ...:
        backend.advance(1)                     # one explicit substep
        s = backend.element_stress()           # (n_watch, n_components) centroid stress
        ...                                    # criterion, releases
        backend.set_tie(new_tie)               # couple sets changed
        backend.set_alive(alive)               # elements killed

Stress components are, in this order, ``xx, yy, xy`` and, in axisymmetric
runs, ``tt`` (hoop): :data:`STRESS_COMPONENTS`; in solid (3D) runs ``xx, yy, zz, yz, xz, xy``:
:data:`SOLID_STRESS_COMPONENTS`.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from icrit.errors import InputError, UnknownNameError

if TYPE_CHECKING:
    from icrit.model.problem import Problem
    from icrit.run.blockstep import Frames

#: Stress component names, in the column order of :meth:`Backend.element_stress`.
STRESS_COMPONENTS = ("xx", "yy", "xy", "tt")
#: Stress components of solid (3D) runs, in the order of :mod:`icrit.discrete.fem3d` (Voigt).
SOLID_STRESS_COMPONENTS = ("xx", "yy", "zz", "yz", "xz", "xy")


@dataclass(frozen=True)
class Energies:
    """Energy bookkeeping at the current substep, in J (per unit thickness or per radian).

    ``kinetic`` and ``strain`` are the physical energies of one state, never negative.
    ``conserved`` is the mechanical energy in the form the time integrator conserves exactly:
    ``conserved + released + dissipated − external`` stays at its value at t = 0 to
    round-off, which makes it the quantity of the energy-balance check
    (:func:`icrit.results.files.energy_balance_error`). It equals ``kinetic + strain`` for an
    energy-conserving scheme (trapezoidal Newmark) and differs from it for central
    differences (by Δt²/8 aᵀMa, which grows to the order of the energy itself near the
    stability limit). A backend that cannot compute a term gives NaN.
    """

    #: Kinetic energy ½ vᵀMv (velocity at the full step, or at the instant ``strain`` is taken).
    kinetic: float
    #: Strain energy ½ uᵀKu.
    strain: float
    #: Work done by loads and prescribed motions since t = 0.
    external: float
    #: Energy removed from the mesh by releases and element kills since t = 0
    #: (strain and kinetic energy of a killed element; mismatch energy of a release),
    #: booked as the drop of ``conserved`` at the change.
    released: float = 0.0
    #: Energy dissipated by artificial viscosity since t = 0.
    dissipated: float = 0.0
    #: Mechanical energy in the scheme's conserved form (central differences: the leapfrog
    #: ½ v_{n-½}ᵀMv_{n+½} + ½ u_nᵀKu_n; NaN: not booked).
    conserved: float = float("nan")


def _check_option(field: str, default, value) -> None:
    """A backend option of the type of its default (see :meth:`Backend.checked_options`)."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(field, value, "true or false")
    elif isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(field, value, f"an integer (the default is {default})")
    elif isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(field, value, f"a finite number (the default is {default:g})")
    elif isinstance(default, str):
        if not isinstance(value, str) or not value.strip() or "\x00" in value:
            raise InputError(field, value, f"a non-empty text (the default is {default!r})")


class Backend(abc.ABC):
    """A solver of 2D linear elastodynamics, stepped from outside.

    Parameters
    ----------
    problem : icrit.model.problem.Problem
        What to solve.
    workdir : pathlib.Path
        A folder the backend may write into (generated scripts, logs).
    options : dict, optional
        Backend-specific options (documented by each adapter).
    case_name, case_hash : str, optional
        The case being run, named in the header of every generated solver script.
    """

    #: The registry name (set by :func:`register_backend`).
    name: str = ""
    #: Optional parts of a problem this backend can solve (:meth:`icrit.model.problem.Problem.features`):
    #: ``"contact"`` (``problem.contacts``), ``"bulk_viscosity"`` (``problem.viscosity``),
    #: ``"initial_displacement"`` (a static preload), ``"axisymmetric"``, ``"several_materials"``.
    #: A problem that needs one it lacks is refused (:meth:`refuse_unsupported`).
    features: frozenset = frozenset()
    #: The backend's options and their defaults (:meth:`check_options`); ``None``: not declared,
    #: the options are then checked only when the backend is built.
    option_defaults: dict | None = None
    #: Names :meth:`cell_field` answers (snapshot fields a case may ask for beyond the nodal ones).
    cell_fields: tuple = ()
    #: Typical throughput in cell-substeps per second on a 2-core machine, for the run-time
    #: estimate that refuses runs of days before they start (:mod:`icrit.budget`).
    cell_steps_per_second: float = 1e6
    #: Typical cost of one substep besides its cells (rules, records, calls), in s; same use.
    substep_overhead_s: float = 1e-4
    #: How the solver is driven, which sets how ``icrit bench backends`` measures it:
    #: ``"in-process"`` (calls into this process), ``"session"`` (a solver process kept running,
    #: one round trip per :meth:`advance`, with its own clocks: :meth:`solver_clocks`) or
    #: ``"launch"`` (one solver run per :meth:`advance` of a block).
    coupling: str = "in-process"
    #: Whether :meth:`advance` of n substeps keeps what the rules read after each of them in
    #: :attr:`last_frames` (block stepping with roll-back, :mod:`icrit.run.blockstep`).
    records_frames: bool = False
    #: Substeps per :meth:`advance` call when the set-up does not choose (1: one at a time);
    #: larger only for a backend that :attr:`records_frames`.
    block_substeps: int = 1
    #: The per-substep results of the last :meth:`advance` (``None`` before one, or when the
    #: backend does not :attr:`records_frames`).
    last_frames: Frames | None = None

    def __init__(self, problem: Problem, workdir: Path, options: dict | None = None, *, case_name: str = "",
                 case_hash: str = ""):
        self.problem = problem
        self.workdir = Path(workdir)
        self.options = dict(options or {})
        self.case_name = case_name
        self.case_hash = case_hash
        self.refuse_unsupported(problem)

    @classmethod
    def solver_status(cls) -> SolverStatus:
        """Whether the solver this backend drives is there, where, and its version (``icrit backends``).

        The base: a backend that runs inside icrit (nothing to install). Adapters of external
        solvers override it, looking for their binary without starting a run.
        """
        return SolverStatus(True, "built in", "")

    @classmethod
    def refuse_unsupported(cls, problem: Problem, keys: dict | None = None) -> None:
        """Refuse a problem that needs a feature this backend lacks, before anything is built.

        The message names the feature, what in the problem needs it, the case key that asks for
        it (``keys``: feature -> key, from the set-up) and the backends that have it.
        """
        for feature, what in problem.features().items():
            if feature in cls.features:
                continue
            able = sorted(n for n, info in _REGISTRY.items() if feature in info.cls.features)
            key = f" ({(keys or {}).get(feature)})" if (keys or {}).get(feature) else ""
            raise InputError(f"problem ({feature}){key}", f"backend {cls.name or cls.__name__!r}",
                             f"a backend with {feature.replace('_', ' ')}, which {what} needs: "
                             f"{', '.join(able) or 'none registered'}")

    def checked_options(self, defaults: dict) -> dict:
        """``defaults`` updated with :attr:`options`; an unknown option lists the valid ones.

        Each option must have the type of its default: a flag true or false, a count an integer
        (not 1.5, not ``true``), a number finite (an integer will do), a text not empty.
        """
        return type(self).check_options(self.options, defaults)

    @classmethod
    def check_options(cls, options: dict, defaults: dict | None = None) -> dict:
        """:meth:`checked_options` without an instance (``defaults``: :attr:`option_defaults`),
        so that a run refuses bad options before it builds or writes anything."""
        defaults = cls.option_defaults if defaults is None else defaults
        if defaults is None:
            return dict(options)
        label = f"{cls.name or cls.__name__} backend option"
        for key, value in options.items():
            if key not in defaults:
                raise UnknownNameError(label, key, defaults)
            _check_option(f"{label} {key}", defaults[key], value)
        return {**defaults, **options}

    # --- set-up ----------------------------------------------------------
    @abc.abstractmethod
    def critical_dt(self, released: bool = False) -> float:
        """The stability limit of the explicit scheme, in s (no safety factor).

        With ``released=False``: the limit of the mesh with its current ties. With
        ``released=True``: a limit that still holds after every tie has been released
        (element-level bound), for runs in which couple sets can split.
        """

    def checked_stability_limit(self, dt: float, allow_unstable: bool) -> float:
        """The stability limit an explicit backend checks the substep ``dt`` against at a start.

        That is the element bound ``critical_dt(released=True)`` when ``dt`` is within it, else the
        tied limit ``critical_dt()``: the element bound never exceeds the tied limit, so below it
        the (costlier) tied limit is not needed. A ``dt`` above the limit is refused
        (:class:`~icrit.errors.InputError`) unless ``allow_unstable``.
        """
        limit = self.critical_dt(released=True)
        if dt > limit:
            limit = self.critical_dt()
        if dt > limit and not allow_unstable:
            raise InputError("time.dt", dt, f"0 < dt <= {limit:.6g} s, the stability limit 2/omega_max of "
                             "this mesh (backend option allow_unstable=True overrides)")
        return limit

    @abc.abstractmethod
    def start(self, dt: float) -> None:
        """Apply initial conditions and get ready to step with substep ``dt``."""

    # --- stepping --------------------------------------------------------
    #: Substeps taken since :meth:`start` (kept by the backend).
    step_index: int = 0
    #: The substep in s, ``None`` before :meth:`start` (kept by the backend).
    _dt: float | None = None

    @property
    def time(self) -> float:
        """Current time in s: ``step_index × dt`` (0 before :meth:`start`)."""
        return 0.0 if self._dt is None else self.step_index * self._dt

    @abc.abstractmethod
    def advance(self, n_substeps: int = 1) -> None:
        """Advance ``n_substeps`` substeps."""

    def watch(self, cells: np.ndarray | None, components: tuple = ("xx", "yy")) -> None:
        """Restrict :meth:`element_stress` to ``cells`` (``None``: all) and ``components``.

        A backend may use this to compute and transfer only what the criterion needs.
        """
        self._watch_cells = None if cells is None else np.asarray(cells, dtype=np.int64)
        self._watch_components = tuple(components)

    def _watch_layout(self, cells, components, n_cells: int, n_stress: int) -> tuple:
        """A checked :meth:`watch` request: ``(cells, component indices, slot)``.

        ``cells`` as an int64 array (every cell for ``None``), the indices of ``components``
        in :data:`STRESS_COMPONENTS` (:data:`SOLID_STRESS_COMPONENTS` in a solid run), and
        ``slot[e]`` = position of cell e among the watched (-1: not watched). Unknown
        components, cells out of range and repeated cells are refused.
        """
        allowed = SOLID_STRESS_COMPONENTS if self.problem.dim == 3 else STRESS_COMPONENTS[:n_stress]
        for comp in components:
            if comp not in allowed:
                raise UnknownNameError(f"stress component ({self.problem.analysis})", comp, allowed)
        cells_arr = np.arange(n_cells) if cells is None else np.asarray(cells, dtype=np.int64).ravel()
        if cells_arr.size and (cells_arr.min() < 0 or cells_arr.max() >= n_cells):
            raise InputError("watch.cells", "index out of range", f"cell indices in [0, {n_cells})")
        slot = np.full(n_cells, -1, dtype=np.int64)
        slot[cells_arr] = np.arange(len(cells_arr))
        if np.count_nonzero(slot >= 0) != len(cells_arr):
            raise InputError("watch.cells", "repeated cell", "distinct cell indices")
        return cells_arr, [allowed.index(c) for c in components], slot

    @abc.abstractmethod
    def element_stress(self) -> np.ndarray:
        """Centroid stress of the watched cells, shape (n_watched, n_watched_components)."""

    @abc.abstractmethod
    def energies(self) -> Energies:
        """Energy bookkeeping at the current substep."""

    def released_energy(self) -> float:
        """``energies().released``: the energy booked as released so far, in J. A backend may give it
        without the rest of the energies (the numpy backend: without a pass over the nodes for the
        kinetic energy), since rules read it before and after every change of topology."""
        return self.energies().released

    def substep_traffic(self) -> dict[str, int] | None:
        """Bytes one substep moves through memory, by array, for a backend that models its traffic
        (the numpy backend: its pass over the cells); None for one that does not (an external
        solver's traffic is its own). ``icrit bench`` reads it for the bandwidth fraction."""
        return None

    def kernel_threads(self) -> int:
        """Threads this backend's own kernels step on, recorded in results.h5 (``threads``):
        1 unless the backend runs threaded kernels of its own (an external solver's threads
        are its own business and not counted here)."""
        return 1

    @abc.abstractmethod
    def nodal_field(self, name: str) -> np.ndarray:
        """A nodal field, shape (n_nodes, 2): ``"displacement"``, ``"velocity"`` or
        ``"acceleration"`` (per mesh node; tied nodes report their site's value)."""

    def cell_field(self, name: str) -> np.ndarray:
        """A cell field: ``"stress"`` (n_cells, 3 or 4 components)."""
        raise UnknownNameError("cell field", name, ())

    # --- constraints -----------------------------------------------------
    @abc.abstractmethod
    def set_tie(self, tie: np.ndarray) -> None:
        """Replace the couple sets: node ``n`` moves with site ``tie[n]``.

        A node that gets a new site starts from the state of its old site, so that
        the displacement field is continuous at the instant of release.
        """

    @abc.abstractmethod
    def release_constraint(self, nodes: np.ndarray, component: int) -> None:
        """Remove the kinematic constraint (e.g. a symmetry plane) on ``component`` of ``nodes``.

        This is how a crack grows along a symmetry line in a half model.
        """

    def constraint_force(self, nodes: np.ndarray, component: int) -> np.ndarray:
        """Force (N, per unit thickness or per radian) that the constraints on ``component``
        exert on the body at ``nodes`` (0 where the dof is free).

        On a symmetry line this is the weak traction of the mirrored half; criterion (1)
        at a crack tip integrates it over d ahead of the tip.
        """
        raise NotImplementedError(f"backend {self.name!r} does not report constraint forces")

    @abc.abstractmethod
    def set_alive(self, alive: np.ndarray) -> None:
        """Element death: cells with ``alive[e] == False`` carry no stiffness or mass."""

    # --- roll-back -------------------------------------------------------
    @abc.abstractmethod
    def checkpoint(self) -> Any:
        """An opaque snapshot of the full state (for block stepping with roll-back)."""

    @abc.abstractmethod
    def restore(self, state: Any) -> None:
        """Return to a state taken by :meth:`checkpoint`."""

    def resume_refusal(self) -> str:
        """Why a run on this backend cannot be resumed in a new process; ``""`` when it can.

        Resuming (:mod:`icrit.run.checkpoint`) writes :meth:`checkpoint` to a file and hands it to
        :meth:`restore` of a new instance (same problem, options and ``dt``, after :meth:`start`).
        A backend answers ``""`` when its checkpoint is plain data (arrays, numbers, lists,
        tuples, dicts) and restores the whole state that way. A run on a backend that gives a
        reason keeps no checkpoint files, and ``icrit run --resume`` fails with that reason.
        """
        return (f"its checkpoint() is a roll-back state of the solver session that took it (block stepping); "
                f"the {self.name or type(self).__name__} backend does not declare that a new solver session "
                "restores it (resume_refusal)")

    def restore_frame(self, k: int) -> bool:
        """Go back to the state after substep ``k`` (0-based) of the last block, if the frames
        of that block hold the whole state; True when done, False when a rerun is needed.

        Block stepping with roll-back (:mod:`icrit.run.blockstep`) then sets the backend to the
        substep of an event without a second launch.
        """
        return False

    # --- measurement (``"session"`` backends) -----------------------------
    def solver_clocks(self) -> dict[str, float]:
        """The solver's own CPU time since :meth:`start`, by phase, in s, and its counts of rounds
        and substeps (keys ``rounds``, ``substeps``, ``step``, ``stress``, ``write``, ``read``,
        ``ack``). Offered by ``"session"`` backends, whose benchmark splits a substep's wall time
        into the solver's compute and the coupling's overhead with it."""
        raise NotImplementedError(f"backend {self.name!r} keeps no solver clocks (coupling {self.coupling!r})")

    def advance_compute_only(self, n_substeps: int) -> None:
        """Advance ``n_substeps`` in one round that evaluates the watched stresses at every substep,
        as coupled rounds do, but hands back only the last substep's (``"session"`` backends):
        its wall time per substep is the solver's work with the coupling spread thin."""
        raise NotImplementedError(f"backend {self.name!r} has no compute-only rounds (coupling {self.coupling!r})")

    def close(self) -> None:  # noqa: B027 - an optional hook, doing nothing by default
        """Release resources (processes, files). Safe to call twice.

        An optional hook: the default does nothing; a backend that runs a solver process or
        keeps files open overrides it."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


@dataclass(frozen=True)
class SolverStatus:
    """What ``icrit backends`` says of a backend's solver."""

    #: Whether the solver can run here.
    found: bool
    #: Where it is (the binary's path, or "built in").
    where: str
    #: Its version, as the solver reports it ("" when it does not, or is built in).
    version: str
    #: How to install it when it is missing ("" when found).
    install: str = ""


@dataclass(frozen=True)
class BackendInfo:
    name: str
    cls: type[Backend]
    description: str


_REGISTRY: dict[str, BackendInfo] = {}


def register_backend(name: str, description: str = ""):
    """Class decorator: register a :class:`Backend` subclass under ``name``."""

    def decorate(cls):
        cls.name = name
        _REGISTRY[name] = BackendInfo(name, cls, description or (cls.__doc__ or "").strip().split("\n")[0])
        return cls

    return decorate


def _load_adapters() -> None:
    import importlib
    import importlib.metadata

    importlib.import_module("icrit.adapters")
    for ep in importlib.metadata.entry_points(group="icrit.backends"):
        ep.load()


def available_backends() -> dict[str, BackendInfo]:
    """All registered backends, by name."""
    _load_adapters()
    return dict(_REGISTRY)


def get_backend(name: str) -> type[Backend]:
    """The backend class registered as ``name``; unknown names list the valid ones."""
    backends = available_backends()
    if name not in backends:
        raise UnknownNameError("backend", name, backends)
    return backends[name].cls
