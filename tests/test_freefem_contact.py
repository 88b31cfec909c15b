"""Contact on the FreeFEM backend: the numpy backend's contact pass, run on the contact sites.

The FreeFEM adapter steps one substep per round when the problem has contacts, reads u, v, a
of the contact sites back, solves the contact forces in Python with the pass the numpy
backend runs (:class:`icrit.adapters._contact.ContactPass` on a
:class:`~icrit.adapters._contact.ContactSites` view) and sends the corrected accelerations to
FreeFEM before the next substep. On triangles both backends solve the same discrete system, so
the states, the contact read-outs and the energy terms agree to round-off, through tie releases
and roll-backs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import require_solver

from icrit.discrete.couples import CoupleSets
from icrit.errors import InputError
from icrit.model.case import load_case
from icrit.model.contact import impact_contact
from icrit.model.loads import InitialVelocity
from icrit.model.materials import get_material
from icrit.model.mesh import Mesh, rectangle
from icrit.model.meshing import split_nodes
from icrit.model.problem import Problem
from icrit.results.files import read_results
from icrit.run.backend import get_backend
from icrit.tools.run import run_case

pytestmark = pytest.mark.freefem

EXAMPLES = Path(__file__).parents[1] / "cases" / "examples"

#: Agreement of the two backends on the same triangles, relative to the largest value. Without
#: contact they agree to ~1e-15 (round-off of two solvers on the same matrices); the contact pass
#: gets the same inputs up to that round-off, and its projected Gauss-Seidel (a few sweeps, weights
#: of order 1) carries it on: measured 1e-14 in displacement and 1.5e-13 in the energies after 200
#: substeps of the impact below. 1e-9 leaves room for the growth of round-off over the run while
#: still failing on any mistake of the coupling (a missed or doubled force is a 1e-3..1 change).
SAME = 1e-9


def impact_problem():
    """A PMMA flyer (1 x 0.75 mm, 4 x 3 squares of two triangles) 10 um from a split-node PMMA target
    (3 x 1 mm, 12 x 4), flying into it at 50 m/s: contact from the third substep to the 30th."""
    flyer = rectangle(1e-3, 0.75e-3, 4, 3, x0=-1.01e-3, cell_type="tri")
    target, target_tie = split_nodes(rectangle(3e-3, 1e-3, 12, 4, cell_type="tri"))
    n, nf = flyer.n_nodes, flyer.n_cells
    mesh = Mesh(np.vstack([flyer.points, target.points]), np.vstack([flyer.cells, target.cells + n]), "tri",
                cell_groups={"flyer": np.arange(nf), "target": np.arange(nf, nf + target.n_cells)})
    tie = np.concatenate([np.arange(n), target_tie + n])
    contact = impact_contact(mesh, mesh.cell_groups["flyer"], mesh.cell_groups["target"], name="flyer")
    loads = (InitialVelocity((50.0, 0.0), group="flyer"),)
    return Problem(mesh, (get_material("pmma-ballistic"),), "plane_strain", loads, tie=tie, contacts=(contact,))


def assert_same(a, b):
    """State, energy terms and contact read-outs of the two backends equal to round-off."""
    for name in ("displacement", "velocity"):
        x, y = a.nodal_field(name), b.nodal_field(name)
        np.testing.assert_allclose(y, x, rtol=0, atol=SAME * np.abs(x).max(), err_msg=name)
    ea, eb = a.energies(), b.energies()
    scale = abs(ea.conserved)
    for term in ("strain", "external", "released", "dissipated", "conserved"):
        assert getattr(eb, term) == pytest.approx(getattr(ea, term), rel=0, abs=SAME * scale), term
    (pa,), (pb,) = a.passes(), b.passes()
    assert pb.active_nodes == pa.active_nodes
    assert pb.normal_force == pytest.approx(pa.normal_force, rel=SAME, abs=SAME * abs(pa.normal_force))


def balance_error(backend, initial):
    e = backend.energies()
    return abs(e.conserved + e.released + e.dissipated - e.external - initial) / abs(initial)


def test_impact_with_releases_and_rollback_matches_numpy(tmp_path):
    """Per substep, through a batch of tie releases in the contact region and a roll-back across
    them; FreeFEM's rounds of several substeps give the frames of each; the balance closes."""
    require_solver("freefem")
    problem = impact_problem()
    a = get_backend("numpy")(problem, tmp_path / "np")
    b = get_backend("freefem")(problem, tmp_path / "ff")
    sets = CoupleSets(problem.mesh, problem.tie)
    with a, b:
        dt = 0.9 * a.critical_dt(released=True)
        initial = {}
        for backend in (a, b):
            backend.start(dt)
            e = backend.energies()
            initial[backend] = e.conserved + e.released + e.dissipated - e.external
            backend.advance(15)
        assert a.passes()[0].active_nodes > 0          # the bodies are in contact
        assert_same(a, b)
        # A round of 15 substeps: its frames are those of the substeps, with the contact forces in.
        frames = b.last_frames
        assert frames.n == 15 and frames.conserved[-1] == b.energies().conserved
        assert frames.dissipated[-1] == b.energies().dissipated
        saved = a.checkpoint(), b.checkpoint()
        # Couple sets at the impacted face split: the contact sites follow the new ties.
        target = np.unique(problem.mesh.cells[problem.mesh.cell_groups["target"]])
        sites = np.intersect1d(sets.sites(), target)
        face = sites[sets.positions[sites, 0] < 0.6e-3]
        assert len(face) > 3
        sets.release(face, "both")
        for backend in (a, b):
            backend.set_tie(sets.tie)
            backend.advance(30)
        assert_same(a, b)
        after = b.energies().conserved
        for backend, state in zip((a, b), saved, strict=True):
            backend.restore(state)
        assert_same(a, b)
        for backend in (a, b):
            backend.advance(30)
        assert_same(a, b)
        assert b.energies().conserved != after               # the tied run differs from the released one
        # The inelastic impact's loss is booked as dissipated: the balance closes to round-off (measured 1e-13).
        assert b.energies().dissipated > 0.0
        assert balance_error(b, initial[b]) < 1e-11


def test_three_point_bend_short_on_freefem_equals_numpy(tmp_path):
    """The striker of the three-point-bend example on triangles, to just past the first release
    at the notch tip (11.9 us): the same striker velocity history, energies and first event on
    both backends; on FreeFEM the balance closes with the contact's work in dissipated."""
    require_solver("freefem")
    runs = {}
    for backend in ("numpy", "freefem"):
        case = load_case(str(EXAMPLES / "three-point-bend.toml"), ['mesh.cell="tri"', "time.end=12.5e-6"])
        with pytest.warns(UserWarning):
            summary = run_case(case, tmp_path / backend, backend=backend, progress=False)
        runs[backend] = summary, read_results(tmp_path / backend)
    (s_np, r_np), (s_ff, r_ff) = runs["numpy"], runs["freefem"]
    assert s_np["n_events"] > 0
    assert s_ff["n_events"] == s_np["n_events"]
    # Event times are substep times (k dt), equal when the same substep fires; dt agrees to 1e-9
    # (the same element matrices through two eigenvalue solvers).
    assert s_ff["first_event_time"] == pytest.approx(s_np["first_event_time"], rel=1e-9)
    v_np, v_ff = (np.asarray(r.series["probes/striker"]) for r in (r_np, r_ff))
    assert v_np[0] == pytest.approx(-20.0) and abs(v_np[-1]) < 19.0       # the striker slows down
    np.testing.assert_allclose(v_ff, v_np, rtol=0, atol=SAME * 20.0)
    for term in ("strain", "dissipated", "conserved"):
        x, y = np.asarray(r_np.energy[term]), np.asarray(r_ff.energy[term])
        np.testing.assert_allclose(y, x, rtol=0, atol=SAME * np.abs(r_np.energy["conserved"]).max(), err_msg=term)
    assert np.asarray(r_ff.energy["dissipated"])[-1] > 0
    # Contact forces do no net work beyond what dissipated books: round-off (measured 3e-13).
    assert np.nanmax(np.abs(r_ff.energy_balance_error())) < 1e-9


def test_non_conforming_touching_bodies_are_refused_before_the_run(tmp_path):
    """FreeFEM merges coincident nodes into one vertex: the crack cases' rigid mirror, coarser
    than the crack line it lies under, leaves line nodes inside the mirror's edges, which its
    mesh reader refuses (Bamg error 1100). The adapter refuses the mesh first, naming the key."""
    from icrit.adapters._external import hanging_nodes
    from icrit.setups import build_setup

    overrides = ["mesh.method='grid'", "mesh.cells_per_d=1", 'mesh.cell="tri"', "time.end=1e-6"]
    setup = build_setup(load_case("ravi-chandar-knauss", overrides))
    assert len(hanging_nodes(setup.problem.mesh.points, setup.problem.mesh.cells)) > 0
    with pytest.raises(InputError, match=r"conforming mesh.*fracture.tip.mirror"):
        run_case(load_case("ravi-chandar-knauss", overrides), tmp_path / "run", backend="freefem", progress=False)
    assert not (tmp_path / "run").exists()
    # Without the mirror the same mesh is conforming.
    plain = build_setup(load_case("ravi-chandar-knauss", [*overrides, "fracture.tip.mirror=false"]))
    assert len(hanging_nodes(plain.problem.mesh.points, plain.problem.mesh.cells)) == 0
