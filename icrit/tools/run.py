"""The ``icrit run`` job: build a case's set-up and run it into a results folder.

This is where the layers meet: the case (model), its set-up (setups), the
orchestrator (run) and the results file it writes (results).

Examples
--------
>>> import tempfile, pathlib
>>> from icrit.model.case import load_case
>>> out = pathlib.Path(tempfile.mkdtemp()) / "run"
>>> summary = run_case(load_case("strength-rate", ["mesh.nx=2"]), out, progress=False)
>>> summary["status"], summary["n_events"] > 0
('complete', True)
"""

from __future__ import annotations

from pathlib import Path

from icrit.errors import InputError
from icrit.model.case import get
from icrit.results.files import ResultsWriter
from icrit.run import outfolder
from icrit.run.backend import get_backend
from icrit.run.orchestrator import Orchestrator, check_snapshot_fields, sigterm_as_interrupt
from icrit.setups import build_setup


def run_case(case, out, *, backend: str = "numpy", progress: bool = True, overwrite: bool = False,
             backend_options: dict | None = None, resume: bool = False) -> dict:
    """Build the set-up of a :class:`~icrit.model.case.Case` and run it into folder ``out``.

    ``backend_options`` are added to (and override) the set-up's own backend options. The
    folder is checked before anything is built and locked while the run writes
    (:mod:`icrit.run.outfolder`); SIGTERM ends the run as Ctrl-C does (status ``interrupted``).
    ``resume`` continues the interrupted run in ``out`` from its checkpoint (:meth:`Orchestrator.run`).
    """
    out = outfolder.check_folder(out, create=False)
    _refuse_existing_results(out, overwrite or resume)      # resuming needs the results there
    setup = build_setup(case)
    if backend_options:
        setup.backend_options = {**setup.backend_options, **backend_options}
    numerics = case.data.get("numerics", {})        # a table: icrit.model.case checks the shape
    if "energy_error_limit" in numerics:
        limit = get(case.data, "numerics.energy_error_limit", float, low=0.0)
        setup.energy_error_limit = limit if limit > 0 else None      # 0: no monitor
    if "max_hours" in numerics:
        setup.max_hours = get(case.data, "numerics.max_hours", float, low=0.0, low_open=True)
    backend_cls = get_backend(backend)
    backend_cls.check_options(setup.backend_options)       # before the folder is made
    backend_cls.refuse_unsupported(setup.problem, setup.feature_keys)
    check_snapshot_fields(setup, backend_cls)
    orchestrator = Orchestrator(setup, backend, out, store=ResultsWriter, case_name=case.name, case_hash=case.hash,
                                parameters=case.data, progress=progress)
    with outfolder.claim(out), sigterm_as_interrupt():
        _refuse_existing_results(out, overwrite or resume)      # again: another run may have finished meanwhile
        try:
            return orchestrator.run(overwrite=overwrite, resume=resume)
        finally:
            _export(out)


def _export(out: Path) -> None:
    """The ledger and the fracture for other tools (:mod:`icrit.results.export`), also of a run that
    stopped early; a failure here is reported as a warning and never hides the run's own outcome."""
    import warnings

    from icrit.errors import IcritError
    from icrit.results.export import export_run

    if not (out / "results.h5").exists():
        return
    try:
        export_run(out)
    except (IcritError, OSError, ValueError) as exc:
        warnings.warn(f"the ledger and fracture files of {out} were not written: {exc}", stacklevel=3)


def _refuse_existing_results(out: Path, overwrite: bool) -> None:
    if (out / "results.h5").exists() and not overwrite:
        raise InputError("--out", str(out), "a folder without results.h5 (or pass --overwrite)")
