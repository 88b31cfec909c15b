"""The results of a run: ``results.h5`` (HDF5, h5py) and ``fields.xdmf`` (ParaView).

A run folder holds one ``results.h5``, written by :class:`ResultsWriter` while the
run goes on, and, once a field snapshot has been taken, ``fields.xdmf`` beside it.
The file is opened once for the whole run; time series and events are buffered and
written in batches, each batch followed by an HDF5 flush, so that a run killed
outright (even by SIGKILL) leaves a file that h5py can still open in most cases,
holding everything up to the last batch. Such a file says ``status = "running"``
and ``complete = False``.

Layout (version :data:`LAYOUT_VERSION`)
---------------------------------------

Root attributes

=================  ==========================================================================
attribute          meaning
=================  ==========================================================================
``layout``         layout version of this file (int, currently 1)
``case``           case name
``case_hash``      SHA-256 (hex) of the resolved case text; ``""`` when there was no case file
``backend``        registry name of the backend
``icrit_version``  version of icrit that wrote the file
``complete``       ``False`` until the run ends cleanly
``status``         ``"running"``, ``"complete"``, ``"interrupted"`` or ``"failed: <message>"``
``started``        ISO 8601 local time with offset at which the file was created
``finished``       ISO 8601 time at which the file was closed (``""`` while running)
``parameters``     JSON of the resolved parameters
``analysis``       ``"plane_strain"``, ``"plane_stress"``, ``"axisymmetric"`` or ``"solid"`` (3D)
``dt``             substep in s (NaN until set)
``n_substeps``     substeps done: the last recorded ``step`` unless set explicitly
(others)           anything set with :meth:`ResultsWriter.set_attr` (dicts and lists as JSON)
=================  ==========================================================================

Groups and datasets (``n`` rows on the time axis, ``e`` events, ``k`` snapshots)

=========================  ================  ==========================================================
path                       shape, type       meaning
=========================  ================  ==========================================================
``material/<name>``        group             attributes ``rho, E, nu, sigma_c, K_IC, tau`` (SI) and
                                             ``source``
``time``                   (n,) float64      time of each record in s
``step``                   (n,) int64        substep index of each record
``energy/kinetic``         (n,) float64      kinetic energy ½ vᵀMv in J (never negative; NaN: not booked)
``energy/strain``          (n,) float64      strain energy ½ uᵀKu in J
``energy/external``        (n,) float64      work of the loads since t = 0 in J
``energy/released``        (n,) float64      energy removed by releases and kills since t = 0 in J
``energy/dissipated``      (n,) float64      energy dissipated by artificial viscosity in J
``energy/conserved``       (n,) float64      mechanical energy in the form the time integrator
                                             conserves exactly, in J: ``conserved + released +
                                             dissipated − external`` is constant to round-off
                                             (the balance of :func:`icrit.discrete.energy.energy_balance_error`).
                                             Central differences: the leapfrog
                                             ½ v_{n-½}ᵀMv_{n+½} + ½ u_nᵀKu_n, which is
                                             ``kinetic + strain − Δt²/8 aᵀMa``; trapezoidal
                                             Newmark: ``kinetic + strain``. NaN: not booked
``crack/length``           (n,) float64      optional: crack length in m
``crack/sif``              (n,) float64      optional: K_I in Pa·√m
``crack/tip_x``            (n,) float64      optional: x of the crack tip in m
``probes/<name>``          (n[, c]) float64  optional: any number of named probes
``events/time``            (e,) float64      time at which the criterion was reached (interpolated
                                             inside the substep) in s
``events/step``            (e,) int64        substep at whose end the event was applied
``events/x``, ``/y``       (e,) float64      position in m
``events/z``               (e,) float64      optional: position z in m (solid runs; 0 in 2D runs and
                                             when the file has no such dataset)
``events/direction``       (e,) str          ``"x"``, ``"y"``, ``"z"``, ``"both"``, ``"y+x"`` (quarters),
                                             ``"tip"``, ``"kill"``, ...
``events/kind``            (e,) str          ``"release"``, ``"kill"``, ``"tip-advance"``, ...
``events/value``           (e,) float64      criterion value that was reached
``events/threshold``       (e,) float64      threshold it was compared with
``events/index``           (e,) int64        site, cell or tip-node index (-1: none)
``events/energy``          (e,) float64      energy released in J (NaN: not measured)
``events/form``            (e,) str          criterion form that fired (``"1"``, ``"3"``, ``"5"``; ``""``)
``fields/mesh/points``     (N, d) float64    node coordinates: d = 2 (x, y), or 3 (x, y, z) in solid runs
``fields/mesh/cells``      (M, p) int64      connectivity, attribute ``cell_type``: ``"quad"`` (p = 4) or
                                             ``"tri"`` (3) with d = 2; ``"hex"`` (8) or ``"tet"`` (4)
                                             with d = 3, in VTK's node order (hex: bottom face 0-3,
                                             then the top face 4-7, node 4 + i above node i)
``fields/time``            (k,) float64      time of each snapshot in s
``fields/<name>``          (k, N, d)         nodal vectors (``displacement``, ``velocity``, ...), one
                                             component per coordinate
``fields/<name>``          (k, N)            nodal scalars (``tie``: site of each node, int64)
``fields/<name>``          (k, M[, c])       cell data (``stress`` with ``c`` = 3 or 4 components
                                             ``xx, yy, xy[, tt]``, or 6 ``xx, yy, zz, yz, xz, xy``
                                             in solid runs; ``alive``; ``criterion``)
=========================  ================  ==========================================================

Every dataset on the time axis (also the optional series) has the attribute
``axis = "time"`` and, where known, ``units``; series that first appear after row 0,
or are missing from some records, hold NaN there. String columns are variable-length
UTF-8 (``h5py.string_dtype()``). Field datasets carry the attributes ``center``
(``"node"`` or ``"cell"``), ``components`` (comma-separated component names) and
``boolean`` (1 when the field was boolean and is stored as uint8). Only the fields
asked for are written, and every snapshot holds the same fields.

``fields.xdmf`` is an XDMF 3 temporal collection with one grid per snapshot,
rewritten (atomically) after every snapshot, so that it is valid for the snapshots
written so far even after a crash. Each grid's Topology (Quadrilateral or Triangle; in
solid runs Hexahedron or Tetrahedron, whose node order XDMF takes from VTK, as the mesh
stores it) references ``fields/mesh/cells``, its Geometry (XY; XYZ in solid runs)
``fields/mesh/points``, and each attribute a hyperslab of one snapshot:

- 3-component nodal fields (solid runs) are ``Vector`` attributes, read by every XDMF
  reader as they are. 2-component nodal fields are written as ``Vector`` attributes too. ParaView's
  "XDMF Reader" pads them with z = 0 to 3-component vectors, usable by
  *Warp By Vector* as they are; the "Xdmf3 Reader" shows them as 2-component arrays
  (colour by magnitude or component; warp after a Calculator
  ``displacement_X*iHat + displacement_Y*jHat``). The data are not duplicated: each
  attribute is a view of one snapshot (``fields/views/<attribute>/<k>``, an HDF5 virtual
  dataset of the field's rows), so that readers of plain HDF datasets (meshio's
  ``TimeSeriesReader``) read it too; files written before the views use hyperslabs.
- scalar fields are ``Scalar`` attributes;
- fields with other numbers of components (e.g. stress) become one ``Scalar``
  attribute per component, named ``<name>_<component>`` (``stress_xx``, ..., ``stress_zz``,
  ``stress_yz``, ``stress_xz`` in solid runs).

Examples
--------
>>> import tempfile, pathlib
>>> from icrit.model.materials import get_material
>>> from icrit.model.mesh import rectangle
>>> out = pathlib.Path(tempfile.mkdtemp()) / "run"
>>> with ResultsWriter(out, case="demo", case_hash="", backend="numpy", parameters={"t_end": 1e-6},
...                    materials=[get_material("homalite-100")], analysis="plane_strain") as w:
...     w.write_mesh(rectangle(1.0, 1.0, 2, 2))
...     for i in range(3):
...         w.append(time=i * 1e-7, step=i, energy={"kinetic": 0.0, "strain": 0.0, "external": 0.0},
...                  series={"crack/length": 0.001 * i})
...     w.add_event(time=1.5e-7, step=2, x=0.5, y=0.0, direction="y", kind="release",
...                 value=5.1e7, threshold=4.8e7, index=4)
...     w.snapshot(2e-7, {"displacement": np.zeros((9, 2))})
>>> r = read_results(out)
>>> r.status, r.complete, len(r.time), r.events["kind"].tolist(), r.fields["displacement"].shape
('complete', True, 3, ['release'], (1, 9, 2))
>>> sorted(p.name for p in out.iterdir())
['fields.xdmf', 'results.h5']
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import enum
import hashlib
import json
import math
import operator
import os
import re
import stat
import time as wallclock
import xml.etree.ElementTree as ET
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

import h5py
import numpy as np

from icrit import __version__
from icrit.discrete.energy import energy_balance_error
from icrit.errors import IcritError, InputError, ResultsFileError
from icrit.model.materials import Material, check_analysis, dimension
from icrit.run.backend import SOLID_STRESS_COMPONENTS, STRESS_COMPONENTS
from icrit.run.outfolder import check_entry

#: Version of the layout described in the module docstring.
LAYOUT_VERSION = 1
#: File name of the HDF5 results inside a run folder.
RESULTS_FILE = "results.h5"
#: File name of the XDMF description of the field snapshots, beside the results file.
XDMF_FILE = "fields.xdmf"
#: Energy datasets, in the order of :class:`icrit.run.backend.Energies`.
ENERGY_NAMES = ("kinetic", "strain", "external", "released", "dissipated", "conserved")
#: The six material constants stored under ``material/<name>``.
MATERIAL_CONSTANTS = ("rho", "E", "nu", "sigma_c", "K_IC", "tau")
#: Event columns and their kinds: ``"f"`` float64, ``"i"`` int64, ``"s"`` UTF-8 string.
EVENT_COLUMNS = {
    "time": "f", "step": "i", "x": "f", "y": "f", "direction": "s", "kind": "s",
    "value": "f", "threshold": "f", "index": "i", "energy": "f", "form": "s", "z": "f",
}
#: Columns :meth:`ResultsWriter.add_event` must be given; the others have defaults.
EVENT_REQUIRED = ("time", "step", "x", "y", "direction", "kind")
#: Defaults of the optional event columns (a file without one of them reads as if it held its default).
EVENT_DEFAULTS = {"value": math.nan, "threshold": math.nan, "index": -1, "energy": math.nan, "form": "", "z": 0.0}
#: Mesh cell types of the snapshot mesh: name -> (coordinates per node, nodes per cell).
MESH_CELL_TYPES = {"quad": (2, 4), "tri": (2, 3), "hex": (3, 8), "tet": (3, 4)}
#: The XDMF topology of each cell type (XDMF numbers the nodes of these cells as VTK does).
XDMF_TOPOLOGIES = {"quad": "Quadrilateral", "tri": "Triangle", "hex": "Hexahedron", "tet": "Tetrahedron"}
#: Snapshot fields known to live on nodes.
NODE_FIELDS = ("displacement", "velocity", "acceleration", "tie")
#: Snapshot fields known to live on cells.
CELL_FIELDS = ("stress", "alive", "criterion")
#: Statuses :meth:`ResultsWriter.close` accepts (plus any ``"failed: ..."``).
FINAL_STATUSES = ("complete", "interrupted")

_STATUS_RUNNING = "running"
# Root attributes the writer manages itself; set_attr refuses them.
_MANAGED_ATTRS = ("layout", "case", "case_hash", "backend", "icrit_version", "complete", "status",
                  "started", "finished", "parameters", "analysis")
# Top-level names a series may not use (they hold the fixed part of the layout).
_RESERVED_GROUPS = ("time", "step", "energy", "events", "fields", "material")
_UNITS = {"time": "s", "step": "", **{f"energy/{name}": "J" for name in ENERGY_NAMES},
          "crack/length": "m", "crack/sif": "Pa*m^0.5", "crack/tip_x": "m"}
_SERIES_NAME = re.compile(r"^[A-Za-z0-9_.+\-]+(/[A-Za-z0-9_.+\-]+)+$")
_FIELD_NAME = re.compile(r"^[A-Za-z0-9_.+\-]+$")
_TIME_CHUNK = 1024           # rows per chunk on the time axis (8 KiB of float64)
_EVENT_CHUNK = 256
_FIELD_CHUNK_BYTES = 1 << 20  # about 1 MiB per chunk of a snapshot field
_STRING = h5py.string_dtype()


def case_text_hash(text: str) -> str:
    """SHA-256 (hex) of a resolved case text, the value of the ``case_hash`` attribute.

    >>> case_text_hash("")[:12]
    'e3b0c44298fc'
    """
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# --------------------------------------------------------------------------- helpers
def _now() -> str:
    return datetime.datetime.now().astimezone().isoformat(timespec="seconds")


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (Path, enum.Enum)):
        return str(obj.value if isinstance(obj, enum.Enum) else obj)
    if isinstance(obj, (datetime.date, datetime.time)):
        return obj.isoformat()
    if isinstance(obj, Material):
        return obj.as_dict()
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj, key=str)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def _to_json(field: str, value) -> str:
    try:
        return json.dumps(value, sort_keys=True, default=_json_default, allow_nan=True)
    except (TypeError, ValueError) as err:
        raise InputError(field, repr(value)[:200], f"JSON-serialisable values ({err})") from None


def _split_path(path) -> tuple[Path, Path]:
    """(folder, results file) of a run folder or of a ``*.h5`` path."""
    path = Path(path)
    if path.suffix in (".h5", ".hdf5"):
        return path.parent, path
    return path, path / RESULTS_FILE


def _existing_results(path) -> Path:
    """The results file of a run folder (or a results file path), if it is a readable regular file.

    Raises
    ------
    ResultsFileError
        Naming what is there instead: nothing, a directory, a broken symlink, a FIFO or
        device, a file that cannot be read.
    """
    folder, h5path = _split_path(path)
    try:
        return _examine_results_path(path, folder, h5path)
    except OSError as exc:
        # The file system refusing even to look (a folder without search permission, say).
        raise ResultsFileError(h5path, f"cannot be examined: {exc.strerror or exc}") from None


def _examine_results_path(path, folder: Path, h5path: Path) -> Path:
    if not h5path.exists():
        if h5path.is_symlink():
            raise ResultsFileError(h5path, f"is a broken symlink to {os.readlink(h5path)}")
        if h5path.parent.is_file():
            raise ResultsFileError(h5path.parent, "is a file, not a run folder")
        if Path(path).suffix in (".h5", ".hdf5") or not folder.exists():
            raise ResultsFileError(h5path if folder.exists() else folder, "does not exist")
        raise ResultsFileError(folder, f"holds no {RESULTS_FILE} (not a run folder, or its run never started)")
    label = _results_label(h5path)
    if h5path.is_dir():
        raise ResultsFileError(label, "is a directory, not a results file")
    mode = h5path.stat().st_mode
    if not stat.S_ISREG(mode):
        # HDF5 would block on a FIFO and read nothing sensible from a device.
        kind = ("a FIFO" if stat.S_ISFIFO(mode) else "a character device" if stat.S_ISCHR(mode)
                else "a block device" if stat.S_ISBLK(mode) else "a socket" if stat.S_ISSOCK(mode) else "special")
        raise ResultsFileError(label, f"is not a regular file ({kind})")
    if not os.access(h5path, os.R_OK):
        raise ResultsFileError(label, "cannot be read: permission denied")
    return h5path


def _results_label(h5path: Path) -> str:
    """How messages name a results file: its path, and where it leads when it is a symlink."""
    if h5path.is_symlink():
        return f"{h5path} (a symlink to {h5path.resolve()})"
    return str(h5path)


def _open_results_file(h5path: Path, label: str) -> h5py.File:
    """``h5py.File(h5path, "r")`` without HDF5 file locking; what HDF5 refuses becomes a ResultsFileError."""
    size = h5path.stat().st_size
    if size == 0:
        raise ResultsFileError(label, "is empty (0 bytes): not an HDF5 file")
    try:
        # No file locking, so that a run can be inspected while it writes.
        return h5py.File(h5path, "r", locking=False)
    except PermissionError:
        raise ResultsFileError(label, "cannot be read: permission denied") from None
    except OSError as exc:
        message = str(exc)
        truncated = re.search(r"truncated file: eof = (\d+).*stored_eof = (\d+)", message)
        if truncated:
            raise ResultsFileError(label, f"is truncated: {truncated[1]} of its {truncated[2]} bytes are there "
                                          "(an unfinished copy, or a full disk?)") from None
        if "signature not found" in message:
            raise ResultsFileError(label, "is not an HDF5 file (no HDF5 signature: corrupt, truncated, "
                                          "or another kind of file)") from None
        raise ResultsFileError(label, f"is corrupt or not an HDF5 file: HDF5 cannot open it ({message})") from None


# --------------------------------------------------------------------------- layout check
#: Datasets every results file holds on its time axis (``energy/released``, ``/dissipated`` and
#: ``/conserved`` may be missing from files written before those series existed).
REQUIRED_COLUMNS = ("time", "step", "energy/kinetic", "energy/strain", "energy/external")
#: Root attributes that hold text when present.
_TEXT_ATTRS = ("case", "case_hash", "backend", "icrit_version", "status", "started", "finished", "analysis")
#: Root attributes that hold a JSON object when present.
_JSON_ATTRS = ("parameters", "summary")
#: What each dtype kind code of the layout accepts: float columns also take integers
#: (their values are exact as floats); integer columns take no floats.
_KINDS = {"f": ("fiu", "numbers"), "i": ("iu", "integers"), "s": ("", "strings"), "n": ("fiub", "numbers")}
#: How the layout checks report a problem: raise with the file's name (``ResultsReader._fail``).
_Fail = Callable[[str], NoReturn]
_JSON_TYPES = {list: "an array", str: "a string", bool: "a boolean", int: "a number", float: "a number",
               type(None): "null"}
# Errors h5py raises when the HDF5 library meets damaged metadata or data.
_DAMAGE = (OSError, RuntimeError, KeyError, ValueError)


def _kind_of(value) -> str:
    """A short description of an attribute value's type, for messages."""
    if isinstance(value, np.ndarray):
        return f"an array of {value.dtype} with shape {value.shape}"
    return f"a {type(value).__name__}"


def _dataset(f, name: str, fail: _Fail) -> h5py.Dataset:
    """The dataset ``name``; ``fail`` when it is missing or a group."""
    obj = f.get(name)
    if obj is None:
        fail(f"has no dataset '{name}'")
    if not isinstance(obj, h5py.Dataset):
        fail(f"has a group '{name}' where the layout has a dataset")
    return obj


def _check_dtype(ds: h5py.Dataset, name: str, kind: str, fail: _Fail) -> None:
    """``fail`` unless the values of ``ds`` are of ``kind`` (a key of :data:`_KINDS`)."""
    codes, what = _KINDS[kind]
    is_string = h5py.check_string_dtype(ds.dtype) is not None
    if kind == "s" and not is_string:
        fail(f"dataset {name} has dtype {ds.dtype}, expected strings")
    if kind != "s" and (is_string or ds.dtype.kind not in codes or ds.dtype.names is not None):
        fail(f"dataset {name} has dtype {ds.dtype}, expected {what}")


def _check_rows(ds: h5py.Dataset, name: str, ndim: tuple, fail: _Fail) -> int:
    """Number of rows of ``ds``; ``fail`` unless its number of dimensions is in ``ndim``."""
    if ds.ndim not in ndim:
        expected = " or ".join({1: "(n,)", 2: "(n, c)", 3: "(n, c, d)"}[d] for d in ndim)
        fail(f"dataset {name} has shape {ds.shape}, expected {expected}")
    return ds.shape[0]


def _material_from(group, name: str, fail: _Fail) -> Material:
    """The material stored in group ``material/<name>``; ``fail`` when it is incomplete or out of range."""
    where = f"material/{name}"
    if not isinstance(group, h5py.Group):
        fail(f"has a dataset '{where}' where the layout has a group")
    attrs = {key: _attr_value(value) for key, value in group.attrs.items()}
    constants = {}
    for key in MATERIAL_CONSTANTS:
        if key not in attrs:
            fail(f"group {where} has no attribute '{key}'")
        value = attrs[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail(f"group {where} has attribute {key} = {value!r}, expected a number")
        constants[key] = float(value)
    source = attrs.get("source", "")
    try:
        return Material(name, **constants, source=source if isinstance(source, str) else str(source))
    except InputError as exc:
        fail(f"group {where} holds a material icrit refuses: {exc}")


def _check_layout(f: h5py.File, fail: _Fail) -> None:
    """Check an open results file against the layout of the module notes, reading metadata only.

    Root attributes, the presence, dtype and shape of every dataset, the lengths on the time
    axis and of the event columns, the materials and the mesh and field shapes; ``fail(problem)``
    (which raises) at the first thing that is wrong. No array data are read: the check costs
    the same for a run of ten records as for one of ten million.

    A file whose run did not end cleanly (``complete`` false: interrupted, failed, or killed)
    is a valid partial result; only there may the columns differ in length (a process killed
    between the resizes of one batch), and the readers keep the rows all of them hold.
    """
    attrs = f.attrs
    if "time" not in f:
        fail("has no dataset 'time'" + ("" if "layout" in attrs else ": not an icrit results file"))
    if "layout" not in attrs:
        fail("has no attribute 'layout': not an icrit results file")
    layout = _attr_value(attrs["layout"])
    if isinstance(layout, bool) or not isinstance(layout, int) or layout < 1:
        fail(f"has attribute layout = {layout!r}, expected an integer 1 .. {LAYOUT_VERSION}")
    if layout > LAYOUT_VERSION:
        fail(f"has layout {layout}, newer than this icrit reads ({LAYOUT_VERSION}): upgrade icrit")

    for key in _TEXT_ATTRS:
        if key in attrs and not isinstance(_attr_value(attrs[key]), str):
            fail(f"has attribute '{key}' that is {_kind_of(_attr_value(attrs[key]))}, expected text")
    analysis = _attr_value(attrs.get("analysis", "plane_strain"))
    try:
        check_analysis(analysis)
    except IcritError as exc:
        fail(f"has attribute 'analysis' = {analysis!r}: {exc}")
    complete = _attr_value(attrs.get("complete", False))
    if not isinstance(complete, (bool, int)):
        fail(f"has attribute 'complete' that is {_kind_of(complete)}, expected a boolean")
    for key in _JSON_ATTRS:
        if key not in attrs:
            continue
        text = _attr_value(attrs[key])
        if not isinstance(text, str):
            fail(f"has attribute '{key}' that is {_kind_of(text)}, expected JSON text")
        if not text:
            continue                          # "" reads as {} (RunResults.parameters)
        try:
            value = json.loads(text)
        except ValueError as exc:
            fail(f"has attribute '{key}' that is not valid JSON ({exc})")
        if not isinstance(value, dict):
            fail(f"has attribute '{key}' holding {_JSON_TYPES.get(type(value), type(value).__name__)}, "
                 "expected a JSON object")

    # The time axis: the fixed columns, then every series that says it lives there.
    n = _check_rows(_dataset(f, "time", fail), "time", (1,), fail)
    _check_dtype(f["time"], "time", "f", fail)
    columns = {}
    for name in REQUIRED_COLUMNS[1:]:
        columns[name] = _dataset(f, name, fail)

    def collect(name, obj):
        if isinstance(obj, h5py.Dataset) and name != "time" and _attr_value(obj.attrs.get("axis", "")) == "time":
            columns.setdefault(name, obj)

    f.visititems(collect)
    for name, ds in columns.items():
        fixed = name == "step" or name.startswith("energy/")
        rows = _check_rows(ds, name, (1,) if fixed else (1, 2, 3), fail)
        _check_dtype(ds, name, "i" if name == "step" else "f", fail)
        if complete and rows != n:
            fail(f"dataset {name} has {rows} values, time has {n}")

    if "events" in f:
        events = f["events"]
        if not isinstance(events, h5py.Group):
            fail("has a dataset 'events' where the layout has a group")
        lengths = {}
        for name, kind in EVENT_COLUMNS.items():
            if name not in events:
                if name in EVENT_REQUIRED:
                    fail(f"has no dataset 'events/{name}'")
                continue
            ds = _dataset(f, f"events/{name}", fail)
            lengths[name] = _check_rows(ds, f"events/{name}", (1,), fail)
            _check_dtype(ds, f"events/{name}", kind, fail)
        for name, rows in lengths.items():
            if complete and rows != lengths["time"]:
                fail(f"dataset events/{name} has {rows} values, events/time has {lengths['time']}")

    if "material" in f:
        if not isinstance(f["material"], h5py.Group):
            fail("has a dataset 'material' where the layout has a group")
        for name, group in f["material"].items():
            _material_from(group, name, fail)

    if "fields" in f:
        _check_fields(f, fail)


def _check_fields(f: h5py.File, fail: _Fail) -> None:
    """The ``fields`` part of :func:`_check_layout`: mesh, snapshot times and field shapes."""
    fields = f["fields"]
    if not isinstance(fields, h5py.Group):
        fail("has a dataset 'fields' where the layout has a group")
    names = [name for name in fields if name not in ("mesh", "time") and isinstance(fields[name], h5py.Dataset)]
    if "mesh" not in fields:
        if names:
            fail(f"has field snapshots ({', '.join(names)}) but no fields/mesh")
        return
    points = _dataset(f, "fields/mesh/points", fail)
    cells = _dataset(f, "fields/mesh/cells", fail)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        fail(f"dataset fields/mesh/points has shape {points.shape}, expected (N, 2), or (N, 3) in solid runs")
    _check_dtype(points, "fields/mesh/points", "f", fail)
    if cells.ndim != 2 or cells.shape[1] not in (3, 4, 8):
        fail(f"dataset fields/mesh/cells has shape {cells.shape}, expected (M, 4) or (M, 3), or (M, 8) in solid runs")
    _check_dtype(cells, "fields/mesh/cells", "i", fail)
    if "cell_type" not in cells.attrs:
        fail("dataset fields/mesh/cells has no attribute 'cell_type'")
    cell_type = _attr_value(cells.attrs["cell_type"])
    if cell_type not in MESH_CELL_TYPES or cells.shape[1] != MESH_CELL_TYPES[cell_type][1]:
        fail(f"dataset fields/mesh/cells of shape {cells.shape} has cell_type = {cell_type!r}, "
             "expected 'quad' with 4 nodes per cell or 'tri' with 3, or in solid runs 'hex' with 8 or 'tet' with 4")
    dim = MESH_CELL_TYPES[cell_type][0]
    if points.shape[1] != dim:
        fail(f"dataset fields/mesh/points has shape {points.shape}, expected (N, {dim}) for {cell_type} cells")
    n_nodes, n_cells = points.shape[0], cells.shape[0]
    if "time" in fields:
        _check_rows(_dataset(f, "fields/time", fail), "fields/time", (1,), fail)
        _check_dtype(fields["time"], "fields/time", "f", fail)
    for name in names:
        ds = fields[name]
        where = f"fields/{name}"
        _check_dtype(ds, where, "n", fail)
        center = _attr_value(ds.attrs.get("center", ""))
        sizes: tuple[int, ...]
        if name in NODE_FIELDS or center == "node":
            sizes, on = (n_nodes,), f"on the {n_nodes} nodes"
        elif name in CELL_FIELDS or center == "cell":
            sizes, on = (n_cells,), f"on the {n_cells} cells"
        else:
            sizes, on = (n_nodes, n_cells), f"on the {n_nodes} nodes or the {n_cells} cells"
        vector = name in ("displacement", "velocity", "acceleration")
        if vector:
            good = ds.ndim == 3 and ds.shape[1] in sizes and ds.shape[2] == dim
            expected = f"(k, {sizes[0]}, {dim})"
        else:
            good = ds.ndim in (2, 3) and ds.shape[1] in sizes
            expected = "(k, N|M[, c])"
        if not good:
            fail(f"dataset {where} has shape {ds.shape}, expected {expected} {on}")


def _check_cells(label: str, cells: np.ndarray, n_nodes: int) -> None:
    """Connectivity that refers only to existing nodes (checked where the cells are read anyway)."""
    if cells.size and (int(cells.min()) < 0 or int(cells.max()) >= n_nodes):
        bad = int(cells.min()) if int(cells.min()) < 0 else int(cells.max())
        raise ResultsFileError(label, f"dataset fields/mesh/cells refers to node {bad}, but "
                                      f"fields/mesh/points holds {n_nodes} nodes")


def _attr_value(value):
    """An HDF5 attribute as a plain Python value."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.generic):
        return value.item()
    return value


def _as_float(field: str, value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise InputError(field, value, "a number") from None


def _as_int(field: str, value) -> int:
    try:
        return operator.index(value)
    except TypeError:
        pass
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not number.is_integer():
        raise InputError(field, value, "an integer")
    return int(number)


def _broadcast_rows(field: str, value, n: int, row_shape: tuple) -> np.ndarray:
    """``value`` as ``n`` rows of shape ``row_shape`` (a single row is repeated)."""
    array = np.asarray(value)
    try:
        return np.broadcast_to(array, (n, *row_shape))
    except ValueError:
        raise InputError(field, array.shape, f"{n} values of shape {row_shape}, or one") from None


def _read_prefix(ds: h5py.Dataset, n: int | None = None, strings: bool = False) -> np.ndarray:
    """The first ``n`` rows of ``ds`` (all by default), or as many leading chunks as can be read.

    A process killed between two flushes can leave chunk addresses on disk that point past the
    end of the file; the rows before them are still good, so a reader keeps those.
    """
    n = len(ds) if n is None else min(n, len(ds))
    source = ds.asstr() if strings else ds
    try:
        return source[:n]
    except OSError:
        pass
    step = ds.chunks[0] if ds.chunks else n
    parts = []
    for start in range(0, n, max(step, 1)):
        try:
            parts.append(source[start:min(start + step, n)])
        except OSError:
            break
    if not parts:
        return source[:0]
    return np.concatenate(parts)


def _xdmf_number_type(dtype: np.dtype) -> tuple[str, int]:
    dtype = np.dtype(dtype)
    if dtype.kind == "f":
        return "Float", dtype.itemsize
    if dtype.kind == "i":
        return ("Char" if dtype.itemsize == 1 else "Int"), dtype.itemsize
    if dtype.kind in "ub":
        return ("UChar" if dtype.itemsize == 1 else "UInt"), dtype.itemsize
    raise InputError("fields dtype", str(dtype), "float, integer or boolean data")


def _storage_dtype(array: np.ndarray) -> np.dtype:
    if array.dtype.kind == "b":
        return np.dtype(np.uint8)
    if array.dtype.kind in "iu" and array.dtype.itemsize in (1, 2, 4, 8):
        return array.dtype.newbyteorder("=")
    if array.dtype.kind == "f" and array.dtype.itemsize in (4, 8):
        return array.dtype.newbyteorder("=")
    if array.dtype.kind in "iuf":
        return np.dtype(np.float64)
    raise InputError("fields dtype", str(array.dtype), "float, integer or boolean data")


def _material_entries(materials) -> dict[str, Material]:
    if isinstance(materials, Material):
        materials = [materials]
    if isinstance(materials, Mapping):
        items = list(materials.items())
    else:
        items = [(getattr(m, "name", None), m) for m in materials]
    out: dict[str, Material] = {}
    for name, material in items:
        if not isinstance(material, Material):
            raise InputError("materials", repr(material)[:80],
                             "Material objects (a sequence or a name -> Material map)")
        if not name or "/" in str(name):
            raise InputError("materials", name, "material names without '/'")
        if name in out and out[name] != material:
            raise InputError("materials", name, "one set of constants per material name")
        out[str(name)] = material
    return out


# --------------------------------------------------------------------------- writer
def _event_data(event) -> dict:
    """The columns of one event given as a mapping, or as an object with the column names as
    attributes (its other attributes ignored)."""
    if isinstance(event, Mapping):
        return dict(event)
    return {name: getattr(event, name) for name in EVENT_COLUMNS if hasattr(event, name)}


def _event_column(events: h5py.Group, name: str, rows: int = 0) -> None:
    """Create the event column ``name`` in ``events``, growable, with ``rows`` rows of its default."""
    dtype = {"f": np.float64, "i": np.int64, "s": _STRING}[EVENT_COLUMNS[name]]
    ds = events.create_dataset(name, shape=(rows,), maxshape=(None,), chunks=(_EVENT_CHUNK,), dtype=dtype)
    if rows:
        ds[...] = [EVENT_DEFAULTS[name]] * rows


class ResultsWriter:
    """Writes ``results.h5`` (and ``fields.xdmf``) for one run; see the module docstring for the layout.

    Parameters
    ----------
    path : str or pathlib.Path
        The run folder (created if missing), or the path of the results file (``*.h5``) inside it.
        Nothing is written outside that folder.
    case : str
        Case name.
    case_hash : str
        SHA-256 hex digest of the resolved case text (:func:`case_text_hash`), or ``""``.
    backend : str
        Backend name.
    parameters : dict
        The resolved parameters (stored as JSON).
    materials : sequence of Material, or dict name -> Material
        The materials of the problem.
    analysis : str
        ``"plane_strain"``, ``"plane_stress"`` or ``"axisymmetric"``.
    overwrite : bool
        Replace an existing results file (and its XDMF). Without it an existing file is refused,
        so that a run folder never loses earlier results.
    flush_rows : int
        Write buffered records and events once this many are waiting.
    flush_seconds : float
        ... or once this much wall time has passed since the last write.
    clock : callable
        Monotonic wall clock in s (for the flush timer).

    Raises
    ------
    InputError
        ``out`` when the folder already holds results and ``overwrite`` is false; ``case_hash``,
        ``materials``, ``parameters``, ``analysis`` (UnknownNameError) for bad values.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from icrit.model.materials import get_material
    >>> out = pathlib.Path(tempfile.mkdtemp())
    >>> w = ResultsWriter(out, case="c", case_hash="", backend="numpy", parameters={},
    ...                   materials=[get_material("basalt")], analysis="axisymmetric")
    >>> with w:
    ...     w.append(time=0.0, step=0, energy={"kinetic": 0.0, "strain": 0.0, "external": 0.0})
    >>> read_results(out).attrs["status"]
    'complete'
    """

    #: Whether :meth:`close` has run (set by ``_start_buffering`` for a new or a reopened file).
    _closed: bool

    def __init__(self, path, *, case: str, case_hash: str, backend: str, parameters: Mapping | None,
                 materials, analysis: str, overwrite: bool = False, flush_rows: int = 1000,
                 flush_seconds: float = 2.0, clock=wallclock.monotonic):
        if not (isinstance(case_hash, str) and (case_hash == "" or re.fullmatch(r"[0-9a-f]{64}", case_hash))):
            raise InputError("case_hash", case_hash, "a SHA-256 hex digest (64 lowercase hex digits) or ''")
        check_analysis(analysis)
        if not (isinstance(flush_rows, int) and flush_rows >= 1):
            raise InputError("flush_rows", flush_rows, "an integer >= 1")
        if not (flush_seconds >= 0):
            raise InputError("flush_seconds", flush_seconds, "a time >= 0 s")
        material_map = _material_entries(materials)
        parameters_json = _to_json("parameters", dict(parameters or {}))

        self.folder, self.path = _split_path(path)
        self.xdmf_path = self.folder / XDMF_FILE
        for entry in (self.path, self.xdmf_path):
            # Never through a link: with overwrite, h5py would replace the file it points to.
            check_entry(entry, "file")
        if not overwrite:
            for existing in (self.path, self.xdmf_path):
                if existing.exists():
                    raise InputError("out", str(self.folder),
                                     f"a folder without {existing.name} (or overwrite=True)")
        self.folder.mkdir(parents=True, exist_ok=True)
        try:
            # "w-" fails if the file appeared meanwhile. No HDF5 file locking, so that the run can be
            # inspected (summary, ParaView) while it writes; "w-" still keeps a second writer out.
            self._file = h5py.File(self.path, "w" if overwrite else "w-", locking=False)
        except FileExistsError:
            raise InputError("out", str(self.folder),
                             f"a folder without {self.path.name} (or overwrite=True)") from None
        if overwrite and self.xdmf_path.exists():
            self.xdmf_path.unlink()  # it described the replaced file

        self._start_buffering(flush_rows, flush_seconds, clock)
        self._last_step = 0

        f = self._file
        f.attrs.update({
            "layout": LAYOUT_VERSION, "case": str(case), "case_hash": case_hash, "backend": str(backend),
            "icrit_version": __version__, "complete": False, "status": _STATUS_RUNNING,
            "started": _now(), "finished": "", "parameters": parameters_json, "analysis": analysis,
            "dt": math.nan, "n_substeps": 0,
        })
        for name, material in material_map.items():
            group = f.create_group(f"material/{name}")
            for key in MATERIAL_CONSTANTS:
                group.attrs[key] = float(getattr(material, key))
            group.attrs["source"] = material.source

        # Time axis: written rows, buffered chunks per dataset, per-row shapes of the series.
        self._n_written = 0
        self._n_buffered = 0
        self._columns: dict[str, tuple] = {}      # name -> (dataset, per-row shape, fill row)
        self._buffers: dict[str, list] = {}       # name -> buffered rows (scalars or row arrays)
        self._create_column("time", (), np.float64, math.nan)
        self._create_column("step", (), np.int64, -1)
        for name in ENERGY_NAMES:
            self._create_column(f"energy/{name}", (), np.float64, math.nan)

        self._events_written = 0
        self._events_buffered = 0
        self._event_buffers: dict[str, list] = {name: [] for name in EVENT_COLUMNS}
        events = f.create_group("events")
        for name in EVENT_COLUMNS:
            _event_column(events, name)

        self._mesh_sizes: tuple[int, int] | None = None
        self._field_specs: dict[str, dict] | None = None
        self._n_snapshots = 0
        f.flush()

    # ------------------------------------------------------------------ properties
    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    @property
    def n_rows(self) -> int:
        """Records appended so far (written and buffered)."""
        return self._n_written + self._n_buffered

    @property
    def n_rows_written(self) -> int:
        """Records already written to the file."""
        return self._n_written

    @property
    def n_events(self) -> int:
        """Events added so far (written and buffered)."""
        return self._events_written + self._events_buffered

    @property
    def n_snapshots(self) -> int:
        return self._n_snapshots

    # ------------------------------------------------------------------ time axis
    def _create_column(self, name: str, row_shape: tuple, dtype, fill) -> None:
        ds = self._file.create_dataset(name, shape=(self._n_written, *row_shape), maxshape=(None, *row_shape),
                                       chunks=(_TIME_CHUNK, *row_shape), dtype=dtype, fillvalue=fill)
        ds.attrs["axis"] = "time"
        ds.attrs["units"] = _UNITS.get(name, "")
        fill_row = fill if not row_shape else np.full(row_shape, fill, dtype=dtype)
        self._columns[name] = (ds, tuple(row_shape), fill_row)
        # Records already buffered in this batch have no value for a new series.
        self._buffers[name] = [fill_row] * self._n_buffered

    def register_series(self, name: str, shape: tuple = (), units: str = "") -> None:
        """Declare an optional series on the time axis (``crack/length``, ``probes/<name>``, ...).

        :meth:`append` registers unknown names by itself; call this to set units or to create
        the dataset before the first value. Records before registration hold NaN.

        Parameters
        ----------
        name : str
            Slash-separated path such as ``"crack/sif"`` or ``"probes/gauge_1"``; its first
            part may not be one of ``time, step, energy, events, fields, material``.
        shape : tuple
            Shape of one value (``()`` for a scalar, ``(2,)`` for a 2-vector probe).
        units : str
            Stored as the dataset's ``units`` attribute.
        """
        self._check_open()
        # The reserved first parts also keep a series from writing into time, step or energy/*.
        if not (isinstance(name, str) and _SERIES_NAME.match(name)) or name.split("/")[0] in _RESERVED_GROUPS:
            raise InputError("series", name, "a name like 'crack/length' or 'probes/<name>' outside "
                             + ", ".join(_RESERVED_GROUPS))
        shape = tuple(int(n) for n in shape)
        if name in self._columns:
            if self._columns[name][1] != shape:
                raise InputError(f"series.{name}", shape, f"values of shape {self._columns[name][1]} per record")
        else:
            self._create_column(name, shape, np.float64, math.nan)
        if units:
            self._columns[name][0].attrs["units"] = units

    def append(self, *, time, step, energy=None, series: Mapping | None = None) -> None:
        """Add one record (or a block of records) on the time axis.

        Parameters
        ----------
        time : float or array_like
            Time in s. An array adds one record per entry; the other values then have a
            leading axis of the same length (or are broadcast).
        step : int or array_like
            Substep index.
        energy : dict or icrit.run.backend.Energies, optional
            Energies by name (:data:`ENERGY_NAMES`). Missing ``kinetic``, ``strain`` or
            ``external`` are NaN; missing ``released``/``dissipated`` are 0, as in ``Energies``;
            a missing ``conserved`` is ``kinetic + strain`` (a scheme that conserves the physical
            energies; :func:`energy_balance_error` reads a mapping without it the same way),
            while an ``Energies`` object always carries its own (NaN: not booked).
        series : dict, optional
            Optional series by name (registered on first use); absent ones are NaN in this record.
        """
        self._check_open()
        energies = self._energy_dict(energy)
        if np.ndim(time) == 0:
            self._append_record(time, step, energies, series or {})
        else:
            self._append_block(time, step, energies, series or {})
        self._maybe_flush()

    def _append_record(self, time, step, energies: dict, series: Mapping) -> None:
        # One record from Python scalars: the common case, kept free of array work.
        t = _as_float("time", time)
        if not math.isfinite(t):
            raise InputError("time", time, "a finite time in s")
        step_number = _as_int("step", step)
        record = {"time": t, "step": step_number}
        for name in ENERGY_NAMES:
            record[f"energy/{name}"] = _as_float(f"energy.{name}", energies[name])
        for name, value in series.items():
            if isinstance(value, (float, int)) and not isinstance(value, bool):
                value, shape = float(value), ()
            else:
                array = np.asarray(value, dtype=np.float64)
                value, shape = (float(array) if array.ndim == 0 else array.copy()), array.shape
            self._check_series(name, shape, record)
            record[name] = value
        for name, (_, _, fill_row) in self._columns.items():
            self._buffers[name].append(record.get(name, fill_row))
        self._n_buffered += 1
        self._last_step = step_number

    def _append_block(self, time, step, energies: dict, series: Mapping) -> None:
        t = np.asarray(time, dtype=np.float64)
        if t.ndim != 1 or not np.all(np.isfinite(t)):
            raise InputError("time", time, "a finite time in s or a 1D array of them")
        n = len(t)
        steps = np.asarray(step)
        if steps.dtype.kind not in "iu" and not (steps.dtype.kind == "f" and np.all(steps == np.round(steps))):
            raise InputError("step", step, "integer substep indices")
        values = {"time": t, "step": _broadcast_rows("step", steps.astype(np.int64), n, ())}
        for name in ENERGY_NAMES:
            values[f"energy/{name}"] = _broadcast_rows(f"energy.{name}", energies[name], n, ())
        for name, value in series.items():
            array = np.asarray(value, dtype=np.float64)
            shape = array.shape[1:] if array.ndim else ()
            self._check_series(name, shape, values)
            values[name] = _broadcast_rows(f"series.{name}", array, n, self._columns[name][1])
        for name, (_, row_shape, fill_row) in self._columns.items():
            if name in values:
                rows = values[name]
                self._buffers[name].extend(rows.tolist() if not row_shape else list(rows))
            else:
                self._buffers[name].extend([fill_row] * n)
        self._n_buffered += n
        if n:
            self._last_step = int(values["step"][-1])

    def _check_series(self, name: str, shape: tuple, taken: Mapping) -> None:
        """Register a new series; refuse one that clashes with a fixed column or changes shape."""
        if name not in self._columns or name in taken or name.startswith("energy/"):
            self.register_series(name, shape)
        elif self._columns[name][1] != shape:
            raise InputError(f"series.{name}", shape, f"values of shape {self._columns[name][1]} per record")

    @staticmethod
    def _energy_dict(energy) -> dict:
        if energy is None:
            return {name: math.nan for name in ENERGY_NAMES}
        if dataclasses.is_dataclass(energy) and not isinstance(energy, type):
            energy = dataclasses.asdict(energy)
        if not isinstance(energy, Mapping):
            raise InputError("energy", type(energy).__name__, "a dict of energies or an Energies object")
        unknown = sorted(set(energy) - set(ENERGY_NAMES))
        if unknown:
            raise InputError("energy", unknown, "names among " + ", ".join(ENERGY_NAMES))
        out = {"kinetic": math.nan, "strain": math.nan, "external": math.nan, "released": 0.0, "dissipated": 0.0}
        out.update(energy)
        if "conserved" not in out:
            out["conserved"] = np.add(out["kinetic"], out["strain"])
        return out

    # ------------------------------------------------------------------ events
    def add_event(self, event=None, /, **columns) -> None:
        """Record one fracture event, or a block of them.

        Parameters
        ----------
        event : object, optional
            An :class:`icrit.rules.events.Event` (or any object or dict with the column names as
            attributes/keys; other attributes of an object are ignored).
        **columns
            Or the columns as keywords: ``time, step, x, y, direction, kind`` (required) and
            ``value, threshold, index, energy, form, z`` (optional, see :data:`EVENT_DEFAULTS`).
            Arrays add one event per entry; scalars are broadcast.
        """
        self._check_open()
        if event is not None:
            if columns:
                raise InputError("event", "an event and keyword columns", "one or the other")
            data = _event_data(event)
        else:
            data = columns
        unknown = sorted(set(data) - set(EVENT_COLUMNS))
        if unknown:
            raise InputError("event", unknown, "columns among " + ", ".join(EVENT_COLUMNS))
        missing = [name for name in EVENT_REQUIRED if name not in data]
        if missing:
            raise InputError("event", f"missing {', '.join(missing)}", "the columns " + ", ".join(EVENT_REQUIRED))
        data = {**EVENT_DEFAULTS, **data}
        if all(isinstance(value, str) or np.ndim(value) == 0 for value in data.values()):
            # One event from scalars: the common case, kept free of array work. Every column is
            # checked before any is buffered, so that a refused event leaves the columns aligned.
            row: dict[str, str | int | float] = {}
            for name, kind in EVENT_COLUMNS.items():
                value = data[name]
                if kind == "s":
                    if not isinstance(value, str):
                        raise InputError(f"event.{name}", value, "a string")
                    row[name] = value
                elif kind == "i":
                    row[name] = _as_int(f"event.{name}", value)
                else:
                    row[name] = _as_float(f"event.{name}", value)
            for name, value in row.items():
                self._event_buffers[name].append(value)
            self._events_buffered += 1
        else:
            self._add_event_block(data)
        self._maybe_flush()

    def add_events(self, events) -> None:
        """Record several events (objects with the column names as attributes, e.g. a substep's
        :class:`icrit.rules.events.Event` list): the same rows as :meth:`add_event` for each, as one
        block of columns when there are several."""
        rows = [_event_data(event) for event in events]
        if len(rows) > 1 and all(row.keys() == rows[0].keys() for row in rows):
            self.add_event(**{name: [row[name] for row in rows] for name in rows[0]})
            return
        for row in rows:
            self.add_event(row)

    def _add_event_block(self, data: dict) -> None:
        arrays = {}
        for name, kind in EVENT_COLUMNS.items():
            value = data[name]
            if kind == "s":
                array = np.asarray(value, dtype=object)
                if not all(isinstance(v, str) for v in array.ravel()):
                    raise InputError(f"event.{name}", value, "a string or strings")
            elif kind == "i":
                array = np.asarray(value)
                if array.dtype.kind not in "iu" and not (array.dtype.kind == "f" and np.all(array == np.round(array))):
                    raise InputError(f"event.{name}", value, "an integer or integers")
                array = array.astype(np.int64)
            else:
                array = np.asarray(value, dtype=np.float64)
            if array.ndim > 1:
                raise InputError(f"event.{name}", array.shape, "a scalar or a 1D array")
            arrays[name] = array
        try:
            (count,) = np.broadcast_shapes(*(a.shape for a in arrays.values()))
        except ValueError:
            raise InputError("event", {k: a.shape for k, a in arrays.items()}, "columns of one common length") from None
        for name, array in arrays.items():
            self._event_buffers[name].extend(np.broadcast_to(array, (count,)).tolist())
        self._events_buffered += count

    # ------------------------------------------------------------------ flushing
    def _maybe_flush(self) -> None:
        if (self._n_buffered + self._events_buffered >= self.flush_rows
                or self._clock() - self._last_flush >= self.flush_seconds):
            self.flush()

    def flush(self) -> None:
        """Write every buffered record and event and flush the HDF5 file to disk."""
        self._check_open()
        if self._n_buffered:
            start, stop = self._n_written, self._n_written + self._n_buffered
            for name, (ds, _, _) in self._columns.items():
                ds.resize(stop, axis=0)
                ds[start:stop] = np.asarray(self._buffers[name], dtype=ds.dtype)
                self._buffers[name] = []
            self._n_written, self._n_buffered = stop, 0
        if self._events_buffered:
            start, stop = self._events_written, self._events_written + self._events_buffered
            events = self._file["events"]
            for name in EVENT_COLUMNS:
                ds = events[name]
                ds.resize(stop, axis=0)
                values = self._event_buffers[name]
                ds[start:stop] = values if EVENT_COLUMNS[name] == "s" else np.asarray(values, dtype=ds.dtype)
                self._event_buffers[name] = []
            self._events_written, self._events_buffered = stop, 0
        if not self._n_substeps_explicit:
            self._file.attrs["n_substeps"] = self._last_step
        self._file.flush()
        self._last_flush = self._clock()

    # ------------------------------------------------------------------ fields
    def write_mesh(self, mesh) -> None:
        """Store the mesh the snapshots live on (once per run).

        Parameters
        ----------
        mesh : icrit.model.mesh.Mesh or icrit.model.volume_mesh.VolumeMesh
            Or any object with ``points`` (N, 2) and ``cells`` (M, 4|3) of ``cell_type``
            ``"quad"``/``"tri"``, or ``points`` (N, 3) and ``cells`` (M, 8|4) of ``cell_type``
            ``"hex"``/``"tet"`` (the node order of :mod:`icrit.model.volume_mesh`, VTK's).
        """
        self._check_open()
        if self._mesh_sizes is not None:
            raise InputError("mesh", "written twice", "one write_mesh() per run")
        points = np.asarray(mesh.points, dtype=np.float64)
        cells = np.asarray(mesh.cells, dtype=np.int64)
        cell_type = str(mesh.cell_type)
        dim, nodes_per_cell = MESH_CELL_TYPES.get(cell_type, (0, 0))
        if not nodes_per_cell or cells.ndim != 2 or cells.shape[1] != nodes_per_cell:
            raise InputError("mesh.cells", (cell_type, cells.shape),
                             "quad (M, 4) or tri (M, 3) cells, or hex (M, 8) or tet (M, 4) cells")
        if points.ndim != 2 or points.shape[1] != dim:
            raise InputError("mesh.points", points.shape, f"an array of shape (N, {dim}) for {cell_type} cells")
        analysis = str(_attr_value(self._file.attrs.get("analysis", "plane_strain")))
        if dimension(analysis) != dim:
            # The file's analysis says which mesh it holds (readers pick the 2D or 3D pictures by it).
            raise InputError("mesh", f"{cell_type} cells with analysis '{analysis}'",
                             "hex or tet cells in solid runs, quad or tri cells in 2D runs")
        if not np.all(np.isfinite(points)):
            raise InputError("mesh.points", "NaN or inf", "finite coordinates")
        if cells.size and (int(cells.min()) < 0 or int(cells.max()) >= len(points)):
            raise InputError("mesh.cells", f"node indices {int(cells.min())} .. {int(cells.max())}",
                             f"indices of the {len(points)} nodes")
        group = self._file.require_group("fields")
        mesh_group = group.create_group("mesh")
        mesh_group.create_dataset("points", data=points)
        mesh_group.create_dataset("cells", data=cells).attrs["cell_type"] = cell_type
        ds = group.create_dataset("time", shape=(0,), maxshape=(None,), chunks=(64,), dtype=np.float64)
        ds.attrs["units"] = "s"
        self._mesh_sizes = (len(points), len(cells))
        self._file.flush()

    def snapshot(self, time: float, fields: Mapping, components: Mapping | None = None) -> None:
        """Store a snapshot of fields at ``time`` and rewrite ``fields.xdmf``.

        Parameters
        ----------
        time : float
            Time of the snapshot in s.
        fields : dict
            Field name -> array: (N, c) or (N,) on nodes, (M, c) or (M,) on cells. Names in
            :data:`NODE_FIELDS` and :data:`CELL_FIELDS` say where they live; other names are
            placed by their length (refused when N == M). Every snapshot holds the same fields.
        components : dict, optional
            Field name -> component names (default: ``x, y`` for nodal 2-vectors and ``x, y, z`` for
            3-vectors, ``xx, yy, xy[, tt]`` for ``stress`` and ``xx, yy, zz, yz, xz, xy`` for the six
            stresses of solid runs, else ``0, 1, ...``).
        """
        self._check_open()
        if self._mesh_sizes is None:
            raise InputError("mesh", None, "write_mesh(mesh) before the first snapshot()")
        if not np.isfinite(time):
            raise InputError("snapshot time", time, "a finite time in s")
        if not fields:
            raise InputError("fields", {}, "at least one field")
        arrays = {name: np.asarray(value) for name, value in fields.items()}
        group = self._file["fields"]
        if self._field_specs is None:
            specs = {name: self._field_spec(name, array, dict(components or {}).get(name))
                     for name, array in arrays.items()}
            for name, spec in specs.items():
                ds = group.create_dataset(name, shape=(0, *spec["shape"]), maxshape=(None, *spec["shape"]),
                                          chunks=(1, *spec["chunk"]), dtype=spec["dtype"])
                ds.attrs.update(center=spec["center"], components=",".join(spec["components"]),
                                boolean=int(spec["boolean"]))
            self._field_specs = specs
        elif set(arrays) != set(self._field_specs):
            raise InputError("fields", sorted(arrays),
                             "the fields of the first snapshot: " + ", ".join(self._field_specs))
        for name, array in arrays.items():
            spec = self._field_specs[name]
            if array.shape != spec["shape"]:
                raise InputError(f"fields.{name}", array.shape, f"shape {spec['shape']} as in the first snapshot")
            if array.dtype.kind not in "biuf":
                raise InputError(f"fields.{name}", str(array.dtype), "float, integer or boolean data")
        k = self._n_snapshots
        for name, array in arrays.items():
            ds = group[name]
            ds.resize(k + 1, axis=0)
            ds[k] = array.astype(self._field_specs[name]["dtype"], copy=False)
        group["time"].resize(k + 1, axis=0)
        group["time"][k] = float(time)
        write_views(group, k)
        self._n_snapshots = k + 1
        # The data must be on disk before an XDMF that points at it.
        self.flush()
        write_xdmf(self._file, self.xdmf_path)

    def _field_spec(self, name: str, array: np.ndarray, components) -> dict:
        if not (isinstance(name, str) and _FIELD_NAME.match(name)) or name in ("mesh", "time"):
            raise InputError("fields", name, "a name of letters, digits, '_', '-', '.' other than mesh, time")
        assert self._mesh_sizes is not None  # snapshot() refuses fields before write_mesh()
        n_nodes, n_cells = self._mesh_sizes
        if array.ndim not in (1, 2) or array.size == 0:
            raise InputError(f"fields.{name}", array.shape, "(n, c) or (n,) with n = nodes or cells")
        if name in NODE_FIELDS:
            center = "node"
        elif name in CELL_FIELDS:
            center = "cell"
        elif array.shape[0] == n_nodes and n_nodes != n_cells:
            center = "node"
        elif array.shape[0] == n_cells and n_nodes != n_cells:
            center = "cell"
        else:
            raise InputError(f"fields.{name}", array.shape,
                             f"a first axis of {n_nodes} (nodes) or {n_cells} (cells), told apart by length")
        expected = n_nodes if center == "node" else n_cells
        if array.shape[0] != expected:
            raise InputError(f"fields.{name}", array.shape, f"one row per {center}: ({expected}, ...)")
        n_comp = 1 if array.ndim == 1 else array.shape[1]
        if components is None:
            if array.ndim == 1:
                components = ()
            elif name == "stress" and n_comp == len(SOLID_STRESS_COMPONENTS):
                components = SOLID_STRESS_COMPONENTS
            elif name == "stress" and n_comp <= len(STRESS_COMPONENTS):
                components = STRESS_COMPONENTS[:n_comp]
            elif center == "node" and n_comp in (2, 3):
                components = ("x", "y", "z")[:n_comp]
            else:
                components = tuple(str(i) for i in range(n_comp))
        components = tuple(str(c) for c in components)
        if array.ndim == 2 and len(components) != n_comp:
            raise InputError(f"components.{name}", components, f"{n_comp} component names")
        dtype = _storage_dtype(array)
        row_bytes = n_comp * dtype.itemsize
        chunk_rows = max(1, min(array.shape[0], _FIELD_CHUNK_BYTES // row_bytes))
        return {"center": center, "shape": array.shape, "chunk": (chunk_rows, *array.shape[1:]), "dtype": dtype,
                "components": components, "boolean": array.dtype.kind == "b"}

    # ------------------------------------------------------------------ attributes, closing
    def set_attr(self, key: str, value) -> None:
        """Set a root attribute (``dt``, ``n_substeps``, ``wall_time_s``, ...).

        ``None`` is stored as ``""``; dicts, lists and tuples of mixed values as JSON. The
        attributes the writer manages (``status``, ``complete``, ``case``, ...) are refused.
        """
        self._check_open()
        if not isinstance(key, str) or not key or "/" in key or key in _MANAGED_ATTRS:
            raise InputError("attribute", key, "a name without '/' other than " + ", ".join(_MANAGED_ATTRS))
        if value is None:
            value = ""
        elif isinstance(value, (dict, list, tuple, set)):
            array = np.asarray(list(value)) if not isinstance(value, dict) else None
            if array is None or array.dtype.kind not in "biuf":
                value = _to_json(f"attribute {key}", value)
            else:
                value = array
        elif isinstance(value, Path):
            value = str(value)
        self._file.attrs[key] = value
        if key == "n_substeps":
            self._n_substeps_explicit = True

    def close(self, status: str = "complete") -> None:
        """Write what is buffered, set ``status``, ``complete`` and ``finished``, and close the file.

        Parameters
        ----------
        status : str
            ``"complete"`` (sets ``complete = True``), ``"interrupted"`` or ``"failed: <message>"``.
            Closing twice does nothing.
        """
        if self._closed:
            return
        if not (status in FINAL_STATUSES or (isinstance(status, str) and status.startswith("failed"))):
            raise InputError("status", status, "'complete', 'interrupted' or 'failed: <message>'")
        try:
            self.flush()
            self._file.attrs["status"] = status
            self._file.attrs["complete"] = status == "complete"
            self._file.attrs["finished"] = _now()
            self._file.flush()
        finally:
            self._file.close()
            self._closed = True

    def _check_open(self) -> None:
        if self._closed:
            raise InputError("results", str(self.path), "an open ResultsWriter (this one is closed)")

    def __enter__(self) -> ResultsWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close("complete")
        elif issubclass(exc_type, KeyboardInterrupt):
            self.close("interrupted")
        else:
            message = f"{exc_type.__name__}: {exc}" if str(exc) else exc_type.__name__
            self.close(f"failed: {message}")
        # None: the exception, if any, propagates

    # ------------------------------------------------------------------ resuming
    @classmethod
    def reopen(cls, path, *, n_rows: int, n_events: int, n_snapshots: int, flush_rows: int = 1000,
               flush_seconds: float = 2.0, clock=wallclock.monotonic) -> ResultsWriter:
        """Go on writing the results file of an interrupted run from a checkpoint (:mod:`icrit.run.checkpoint`).

        The file is cut back to its first ``n_rows`` records, ``n_events`` events and
        ``n_snapshots`` snapshots (what the run wrote after its checkpoint is dropped, to be
        computed again), its status is ``running`` again, and the writer appends from there.
        The kept part is copied into a new file beside the old one, read the way the readers
        read (so that a tail a kill left half written stays behind), fsynced and renamed over
        the old file: a crash while resuming leaves the old file as it was.

        Parameters
        ----------
        path : str or pathlib.Path
            The run folder or its results file.
        n_rows, n_events, n_snapshots : int
            What the checkpoint counted.
        flush_rows, flush_seconds, clock
            As for :class:`ResultsWriter`.

        Raises
        ------
        InputError
            ``results`` when the file cannot be opened or holds less than the checkpoint counts.
        """
        folder, h5path = _split_path(path)
        for entry in (h5path, folder / XDMF_FILE):
            check_entry(entry, "file")       # never through a link, as for a new file
        temporary = folder / (h5path.name + ".resume.tmp")
        if os.path.lexists(temporary):
            os.unlink(temporary)             # left by a resume that was killed; never written through a link
        try:
            old = h5py.File(h5path, "r", locking=False)
        except OSError as exc:
            raise InputError("results", str(h5path), f"a results file HDF5 can open to resume ({exc})") from None
        try:
            with old, h5py.File(temporary, "w-", locking=False) as new:
                _copy_prefix(old, new, {"time": int(n_rows), "events": int(n_events), "fields": int(n_snapshots)})
            fd = os.open(temporary, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        except BaseException:
            temporary.unlink(missing_ok=True)
            raise
        os.replace(temporary, h5path)
        writer = cls.__new__(cls)
        writer._attach(h5path, flush_rows, flush_seconds, clock)
        return writer

    def _start_buffering(self, flush_rows: int, flush_seconds: float, clock) -> None:
        """The flush policy and the writer's open state (a new file, or one reopened to resume)."""
        self.flush_rows = flush_rows
        self.flush_seconds = float(flush_seconds)
        self._clock = clock
        self._closed = False
        self._last_flush = clock()
        self._n_substeps_explicit = False

    def _attach(self, h5path: Path, flush_rows: int, flush_seconds: float, clock) -> None:
        """The writer state of :meth:`__init__` for an existing file (see :meth:`reopen`)."""
        self.folder, self.path = _split_path(h5path)
        self.xdmf_path = self.folder / XDMF_FILE
        self._file = h5py.File(self.path, "r+", locking=False)
        self._start_buffering(flush_rows, flush_seconds, clock)
        f = self._file
        f.attrs.update({"complete": False, "status": _STATUS_RUNNING, "finished": ""})

        self._columns = {}
        self._buffers = {}

        def collect(name, obj):
            if isinstance(obj, h5py.Dataset) and _attr_value(obj.attrs.get("axis", "")) == "time":
                row_shape = tuple(obj.shape[1:])
                fill = obj.fillvalue
                self._columns[name] = (obj, row_shape, fill if not row_shape else np.full(row_shape, fill, obj.dtype))
                self._buffers[name] = []

        f.visititems(collect)
        self._n_written = len(f["time"])
        self._n_buffered = 0
        self._last_step = int(f["step"][-1]) if self._n_written else 0
        self._events_written = len(f["events/time"])
        self._events_buffered = 0
        self._event_buffers = {name: [] for name in EVENT_COLUMNS}
        # An optional column the file does not hold yet gets its default for the events kept.
        for name in EVENT_COLUMNS:
            if name not in f["events"]:
                _event_column(f["events"], name, self._events_written)

        self._mesh_sizes = None
        self._field_specs = None
        self._n_snapshots = 0
        fields = f.get("fields")
        if fields is not None and "mesh" in fields:
            self._mesh_sizes = (fields["mesh/points"].shape[0], fields["mesh/cells"].shape[0])
            names = [name for name in fields if name not in ("mesh", "time") and isinstance(fields[name], h5py.Dataset)]
            if names:
                self._field_specs = {}
                for name in names:
                    ds = fields[name]
                    components = _attr_value(ds.attrs.get("components", ""))
                    self._field_specs[name] = {
                        "center": _attr_value(ds.attrs.get("center", "node")), "shape": tuple(ds.shape[1:]),
                        "chunk": tuple(ds.chunks[1:]), "dtype": ds.dtype,
                        "components": tuple(components.split(",")) if components else (),
                        "boolean": bool(_attr_value(ds.attrs.get("boolean", 0)))}
            self._n_snapshots = len(fields["time"]) if "time" in fields else 0
        f.flush()
        # The XDMF must describe the snapshots kept, no more.
        if write_xdmf(f, self.xdmf_path) is None and self.xdmf_path.exists():
            self.xdmf_path.unlink()


def _copy_prefix(old: h5py.File, new: h5py.File, keep: dict) -> None:
    """Copy ``old`` into ``new``, its time axis, events and snapshots cut to ``keep["time"]``,
    ``keep["events"]`` and ``keep["fields"]`` rows; everything else whole, attributes included."""

    def rows_of(ds: h5py.Dataset):
        if _attr_value(ds.attrs.get("axis", "")) == "time":
            return keep["time"]
        if ds.parent.name == "/events":
            return keep["events"]
        if ds.name.startswith("/fields/") and not ds.name.startswith("/fields/mesh/"):
            return keep["fields"]
        return None

    def copy_group(source: h5py.Group, target: h5py.Group) -> None:
        for key, value in source.attrs.items():
            target.attrs[key] = value
        for name, obj in source.items():
            if obj.name == f"/fields/{VIEWS}":
                continue                     # views of the snapshots kept are made again below
            if isinstance(obj, h5py.Group):
                copy_group(obj, target.create_group(name))
                continue
            n = rows_of(obj)
            if n is None:
                source.copy(obj, target, name=name)
                continue
            strings = h5py.check_string_dtype(obj.dtype) is not None
            data = _read_prefix(obj, n, strings=strings)
            if len(data) < n:
                raise InputError("results", obj.name, f"at least the {n} rows the checkpoint counts "
                                 f"({len(data)} could be read): the file lost data the checkpoint relies on")
            options = {} if strings else {"fillvalue": obj.fillvalue}
            if obj.compression is not None:
                options.update(compression=obj.compression, compression_opts=obj.compression_opts)
            ds = target.create_dataset(name, shape=(n, *obj.shape[1:]), maxshape=obj.maxshape, chunks=obj.chunks,
                                       dtype=obj.dtype, **options)
            if n:
                ds[...] = data
            for key, value in obj.attrs.items():
                ds.attrs[key] = value

    copy_group(old, new)
    if "fields" in new and "mesh" in new["fields"]:
        for index in range(int(keep["fields"])):
            write_views(new["fields"], index)


# --------------------------------------------------------------------------- XDMF
def _data_item(parent, h5name: str, ds: h5py.Dataset) -> ET.Element:
    number_type, precision = _xdmf_number_type(ds.dtype)
    item = ET.SubElement(parent, "DataItem", Dimensions=" ".join(map(str, ds.shape)), NumberType=number_type,
                         Precision=str(precision), Format="HDF")
    item.text = f"{h5name}:{ds.name}"
    return item


def _hyperslab(parent, h5name: str, ds: h5py.Dataset, index: int, component: int | None) -> None:
    """A HyperSlab DataItem selecting snapshot ``index`` (and optionally one component) of ``ds``."""
    shape = ds.shape
    start = [index] + [0] * (len(shape) - 1)
    count = [1, *shape[1:]]
    if component is not None:
        start[2] = component
        count[2] = 1
    out_dims = [shape[1]] if component is not None else list(shape[1:])
    slab = ET.SubElement(parent, "DataItem", ItemType="HyperSlab", Dimensions=" ".join(map(str, out_dims)),
                         Type="HyperSlab")
    selection = ET.SubElement(slab, "DataItem", Dimensions=f"3 {len(shape)}", NumberType="Int", Format="XML")
    selection.text = " ".join(map(str, start + [1] * len(shape) + count))
    _data_item(slab, h5name, ds)


#: The group of ``fields`` that holds the per-snapshot views (HDF5 virtual datasets).
VIEWS = "views"


def xdmf_attributes(ds: h5py.Dataset) -> list[tuple[str, str, str, int | None]]:
    """How a stored field appears in ``fields.xdmf``: ``(name, kind, centre, component)`` per attribute.

    Scalars and 2- or 3-component nodal fields are one attribute (``Scalar``/``Vector``); other
    fields one ``Scalar`` per component, named ``<field>_<component>`` (``stress_xx``, ...).
    """
    center = "Node" if _attr_value(ds.attrs.get("center", "node")) == "node" else "Cell"
    n_comp = 1 if ds.ndim == 2 else ds.shape[2]
    if ds.ndim == 2 or (center == "Node" and n_comp in (2, 3)):
        return [(ds.name.rsplit("/", 1)[-1], "Scalar" if ds.ndim == 2 else "Vector", center, None)]
    labels = str(_attr_value(ds.attrs.get("components", ""))).split(",")
    if len(labels) != n_comp:
        labels = [str(j) for j in range(n_comp)]
    name = ds.name.rsplit("/", 1)[-1]
    return [(f"{name}_{label}", "Scalar", center, j) for j, label in enumerate(labels)]


def write_views(fields: h5py.Group, index: int) -> None:
    """Views of snapshot ``index``: one HDF5 virtual dataset per XDMF attribute (no data copied).

    ``fields/views/<attribute>/<index:05d>`` maps the snapshot's rows (and component) of the field's
    dataset, in the same file (source ``"."``: the views follow the file when it is moved). An XDMF
    reader that takes plain HDF datasets only (meshio's) reads them as it reads any dataset; a
    reader of hyperslabs (ParaView) would not need them.
    """
    group = fields.require_group(VIEWS)
    for name in fields:
        ds = fields[name]
        if name in ("mesh", "time", VIEWS) or not isinstance(ds, h5py.Dataset) or ds.shape[0] <= index:
            continue
        for label, _, _, component in xdmf_attributes(ds):
            path = f"{label}/{index:05d}"
            if path in group:
                continue
            shape = ds.shape[1:] if component is None else ds.shape[1:2]
            layout = h5py.VirtualLayout(shape=shape, dtype=ds.dtype)
            source = h5py.VirtualSource(".", ds.name, shape=ds.shape, dtype=ds.dtype)
            layout[...] = source[index] if component is None else source[index, :, component]
            group.create_virtual_dataset(path, layout)


def xdmf_text(h5file: h5py.File, h5name: str = RESULTS_FILE) -> str:
    """The XDMF 3 description of the snapshots in an open results file (``""`` if it has none).

    ``h5name`` is how the XDMF refers to the results file (relative to the XDMF's folder).
    """
    fields = h5file.get("fields")
    if fields is None or "mesh" not in fields or "time" not in fields:
        return ""
    times = _read_prefix(fields["time"])
    names = [name for name in fields if name not in ("mesh", "time") and isinstance(fields[name], h5py.Dataset)]
    # A crash between resizes can leave datasets of unequal length; describe what all of them hold.
    k = min([len(times)] + [fields[name].shape[0] for name in names])
    if k == 0:
        return ""
    points, cells = fields["mesh/points"], fields["mesh/cells"]
    topology = XDMF_TOPOLOGIES[_attr_value(cells.attrs["cell_type"])]
    geometry_type = "XYZ" if points.shape[1] == 3 else "XY"

    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    collection = ET.SubElement(domain, "Grid", Name="snapshots", GridType="Collection", CollectionType="Temporal")
    for i in range(k):
        grid = ET.SubElement(collection, "Grid", Name=f"snapshot_{i:04d}", GridType="Uniform")
        ET.SubElement(grid, "Time", Value=repr(float(times[i])))
        topo = ET.SubElement(grid, "Topology", TopologyType=topology, NumberOfElements=str(cells.shape[0]))
        _data_item(topo, h5name, cells)
        geometry = ET.SubElement(grid, "Geometry", GeometryType=geometry_type)
        _data_item(geometry, h5name, points)
        views = fields.get(VIEWS)
        for name in names:
            ds = fields[name]
            for label, kind, center, component in xdmf_attributes(ds):
                attribute = ET.SubElement(grid, "Attribute", Name=label, AttributeType=kind, Center=center)
                view = views.get(f"{label}/{i:05d}") if views is not None else None
                if view is not None:
                    _data_item(attribute, h5name, view)        # a plain dataset: every XDMF reader takes it
                else:
                    _hyperslab(attribute, h5name, ds, i, component)
    ET.indent(root)
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_xdmf(results, xdmf_path=None) -> Path | None:
    """(Re)write ``fields.xdmf`` beside a results file; returns its path (``None``: no snapshots).

    Parameters
    ----------
    results : h5py.File or path
        An open results file, a run folder or the path of a results file.
    xdmf_path : path, optional
        Where to write (default: ``fields.xdmf`` beside the results file).

    The file is written to a temporary name and renamed, so that a reader never sees half of it.
    """
    if isinstance(results, h5py.File):
        h5path = Path(results.filename)
        text = xdmf_text(results, h5path.name)
    else:
        h5path = _existing_results(results)
        with h5py.File(h5path, "r", locking=False) as f:
            text = xdmf_text(f, h5path.name)
    if not text:
        return None
    target = Path(xdmf_path) if xdmf_path is not None else h5path.parent / XDMF_FILE
    temporary = target.with_name(target.name + ".tmp")
    temporary.write_text(text, encoding="utf-8")
    os.replace(temporary, target)
    return target


# --------------------------------------------------------------------------- reading
@dataclass(frozen=True, eq=False)
class RunResults:
    """Everything in a ``results.h5``, as numpy arrays and plain values."""

    #: The results file.
    path: Path
    #: Root attributes as plain Python values (``parameters`` is still the JSON text).
    attrs: dict
    #: Time of each record in s, shape (n,).
    time: np.ndarray
    #: Substep index of each record, shape (n,).
    step: np.ndarray
    #: Energies by name (:data:`ENERGY_NAMES`), each shape (n,), in J.
    energy: dict
    #: Optional series on the time axis by path (``"crack/length"``, ``"probes/<name>"``), each (n, ...).
    series: dict
    #: Event columns by name (:data:`EVENT_COLUMNS`), each shape (e,); strings as ``str`` arrays.
    events: dict
    #: Materials by name, rebuilt from ``material/<name>``.
    materials: dict
    #: Node coordinates (N, 2) of the snapshot mesh, (N, 3) in solid runs, or ``None``.
    mesh_points: np.ndarray | None
    #: Cell connectivity (M, 4|3), (M, 8|4) in solid runs, or ``None``.
    mesh_cells: np.ndarray | None
    #: ``"quad"``, ``"tri"``, ``"hex"``, ``"tet"`` or ``None``.
    cell_type: str | None
    #: Time of each snapshot in s, shape (k,).
    field_time: np.ndarray
    #: Snapshot fields by name, each (k, N|M[, c]) (empty when read with ``fields=False``).
    fields: dict

    @property
    def case(self) -> str:
        return self.attrs.get("case", "")

    @property
    def backend(self) -> str:
        return self.attrs.get("backend", "")

    @property
    def status(self) -> str:
        return self.attrs.get("status", "")

    @property
    def complete(self) -> bool:
        return bool(self.attrs.get("complete", False))

    @property
    def parameters(self) -> dict:
        """The resolved parameters (parsed from JSON)."""
        return json.loads(self.attrs.get("parameters", "{}") or "{}")

    @property
    def summary(self) -> dict:
        """The case's own figures (attribute ``summary``, parsed from JSON; ``{}`` without one)."""
        return json.loads(self.attrs.get("summary", "{}") or "{}")

    @property
    def n_events(self) -> int:
        return len(self.events.get("time", ()))

    def energy_balance_error(self) -> np.ndarray:
        """:func:`energy_balance_error` of every record."""
        return energy_balance_error(self.energy)

    @property
    def dim(self) -> int:
        """Space dimension of the snapshot mesh: 3 for solid runs, else 2 (also without a mesh)."""
        if self.mesh_points is not None:
            return int(self.mesh_points.shape[1])
        return 3 if self.attrs.get("analysis") == "solid" else 2

    def mesh(self):
        """The snapshot mesh (``None`` without one): an :class:`icrit.model.mesh.Mesh`, or an
        :class:`icrit.model.volume_mesh.VolumeMesh` for the hexahedra or tetrahedra of solid runs
        (the boundary groups are not stored: it has none)."""
        from icrit.model.mesh import Mesh
        from icrit.model.volume_mesh import VolumeMesh

        if self.mesh_points is None:
            return None
        if self.cell_type in ("hex", "tet"):
            return VolumeMesh(self.mesh_points, self.mesh_cells, self.cell_type)
        return Mesh(self.mesh_points, self.mesh_cells, self.cell_type)


class ResultsReader:
    """Read access to a ``results.h5``, also while its run is still going on.

    This is the one way icrit reads a results file (:func:`read_results`, :func:`summary`,
    ``icrit show``, ``report`` and ``render`` go through it). Opening checks the file against
    the layout of the module notes (metadata and shapes only, see :func:`_check_layout`), so
    that a file that is missing, not HDF5, not ours or not in the layout fails here with a
    :class:`~icrit.errors.ResultsFileError` that names it and the problem, not later with
    an error from deep inside numpy or h5py. Damage HDF5 meets while reading (a file
    corrupted after the check) raises the same error. A partial file (``complete`` false:
    interrupted, failed, or killed while running) is valid and reads as far as it goes.

    The file is opened without HDF5 file locking, so that a run can be inspected while it
    writes; what is read is then the state of its last flushed batch.

    Parameters
    ----------
    path : str or pathlib.Path
        A run folder or the path of its results file.

    Raises
    ------
    ResultsFileError
        The file is missing, unreadable, not HDF5, or not in the layout (the message says which).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from icrit.model.materials import get_material
    >>> out = pathlib.Path(tempfile.mkdtemp())
    >>> with ResultsWriter(out, case="c", case_hash="", backend="numpy", parameters={"a": 1},
    ...                    materials=[get_material("basalt")], analysis="axisymmetric") as w:
    ...     pass
    >>> with ResultsReader(out) as r:
    ...     r.attrs["case"], r.read(fields=False).parameters
    ('c', {'a': 1})
    """

    def __init__(self, path):
        self.path = _existing_results(path)
        #: The file as messages name it (with its target when it is a symlink).
        self.label = _results_label(self.path)
        self._file = _open_results_file(self.path, self.label)
        try:
            with self._reading():
                _check_layout(self._file, self._fail)
        except BaseException:
            self._file.close()
            raise

    def _fail(self, problem: str) -> NoReturn:
        raise ResultsFileError(self.label, problem)

    @contextlib.contextmanager
    def _reading(self):
        """Turn what h5py raises on damaged metadata or data into a ResultsFileError naming the file."""
        try:
            yield
        except IcritError:
            raise
        except _DAMAGE as exc:
            # A reader can also meet a batch half written by a live run (there is no file locking).
            raise ResultsFileError(self.label, f"is corrupt: HDF5 could not read it ({exc}); if its run is "
                                               "still going on, try again") from None

    @property
    def attrs(self) -> dict:
        """Root attributes as plain Python values."""
        with self._reading():
            return {key: _attr_value(value) for key, value in self._file.attrs.items()}

    @property
    def field_names(self) -> list[str]:
        with self._reading():
            fields = self._file.get("fields")
            if fields is None:
                return []
            return [name for name in fields
                    if name not in ("mesh", "time") and isinstance(fields[name], h5py.Dataset)]

    @property
    def snapshot_times(self) -> np.ndarray:
        with self._reading():
            fields = self._file.get("fields")
            if fields is None or "time" not in fields:
                return np.zeros(0)
            k = min([len(fields["time"])] + [fields[name].shape[0] for name in self.field_names])
            return _read_prefix(fields["time"], k)

    def field(self, name: str, index: int) -> np.ndarray:
        """Snapshot ``index`` of field ``name`` (without reading the others)."""
        names = self.field_names
        if name not in names:
            from icrit.errors import UnknownNameError
            raise UnknownNameError("field", name, names)
        with self._reading():
            ds = self._file["fields"][name]
            return self._field_values(ds, ds[index])

    def field_attrs(self, name: str) -> dict:
        """Attributes of the stored field ``name`` (``center``, ``components``, ``boolean``) as plain values."""
        names = self.field_names
        if name not in names:
            from icrit.errors import UnknownNameError
            raise UnknownNameError("field", name, names)
        with self._reading():
            return {key: _attr_value(value) for key, value in self._file["fields"][name].attrs.items()}

    @staticmethod
    def _field_values(ds: h5py.Dataset, values: np.ndarray) -> np.ndarray:
        return values.astype(bool) if int(ds.attrs.get("boolean", 0)) else values

    def read(self, *, fields: bool = True) -> RunResults:
        """Everything in the file; ``fields=False`` skips the snapshot data (which may be large)."""
        with self._reading():
            return self._read(fields)

    def _read(self, fields: bool) -> RunResults:
        f = self._file
        time_datasets = {}

        def collect(name, obj):
            # The fixed columns count even without their axis attribute (the check requires them).
            if isinstance(obj, h5py.Dataset) and (
                    name in REQUIRED_COLUMNS or _attr_value(obj.attrs.get("axis", "")) == "time"):
                time_datasets[name] = obj

        f.visititems(collect)
        # After a crash in the middle of a batch the columns may differ in length: keep the common part.
        columns = {name: _read_prefix(ds) for name, ds in time_datasets.items()}
        n = min((len(values) for values in columns.values()), default=0)
        columns = {name: values[:n] for name, values in columns.items()}
        time = columns.pop("time", np.zeros(0))
        step = columns.pop("step", np.zeros(0, np.int64))
        energy = {name: columns.pop(f"energy/{name}") for name in ENERGY_NAMES if f"energy/{name}" in columns}
        series = dict(sorted(columns.items()))

        events = {}
        if "events" in f:
            group = f["events"]
            # The known columns only: a stray dataset in the group must not cut the events short.
            for name in group:
                ds = group[name]
                if name in EVENT_COLUMNS and isinstance(ds, h5py.Dataset):
                    strings = h5py.check_string_dtype(ds.dtype) is not None
                    values = _read_prefix(ds, strings=strings)
                    events[name] = np.array(values, dtype=str) if strings else values
            e = min((len(values) for values in events.values()), default=0)
            events = {name: values[:e] for name, values in events.items()}
            # An optional column the file does not hold (written before the column existed) reads
            # as its default, so that every file gives every column.
            for name, default in EVENT_DEFAULTS.items():
                if name not in events:
                    events[name] = np.full(e, default, dtype=str if EVENT_COLUMNS[name] == "s" else None)

        materials = {}
        for name, group in f.get("material", {}).items():
            materials[name] = _material_from(group, name, self._fail)

        mesh_points = mesh_cells = cell_type = None
        field_time = self.snapshot_times
        field_data = {}
        if "fields" in f and "mesh" in f["fields"]:
            mesh_points = f["fields/mesh/points"][()]
            mesh_cells = f["fields/mesh/cells"][()]
            cell_type = _attr_value(f["fields/mesh/cells"].attrs["cell_type"])
            _check_cells(self.label, mesh_cells, len(mesh_points))
            if fields:
                for name in self.field_names:
                    ds = f["fields"][name]
                    field_data[name] = self._field_values(ds, _read_prefix(ds, len(field_time)))
                k = min((len(values) for values in field_data.values()), default=len(field_time))
                field_time = field_time[:k]
                field_data = {name: values[:k] for name, values in field_data.items()}
        return RunResults(path=self.path, attrs=self.attrs, time=time, step=step, energy=energy, series=series,
                          events=events, materials=materials, mesh_points=mesh_points, mesh_cells=mesh_cells,
                          cell_type=cell_type, field_time=field_time, fields=field_data)

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> ResultsReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_results(path, *, fields: bool = True) -> RunResults:
    """Read a run folder's ``results.h5`` into a :class:`RunResults`.

    Parameters
    ----------
    path : str or pathlib.Path
        A run folder or the path of its results file.
    fields : bool
        Also read the snapshot fields (all snapshots at once).
    """
    with ResultsReader(path) as reader:
        return reader.read(fields=fields)


def summary(path) -> str:
    """A short human-readable account of a run: what ran, how far, what broke, whether energy adds up.

    Parameters
    ----------
    path : str, pathlib.Path or RunResults
        A run folder or the path of its results file (read with ``fields=False``), or what
        :meth:`ResultsReader.read` returned for one.

    Raises
    ------
    ResultsFileError
        From :class:`ResultsReader`, for a file that cannot be read as a results file.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from icrit.model.materials import get_material
    >>> out = pathlib.Path(tempfile.mkdtemp())
    >>> with ResultsWriter(out, case="demo", case_hash="", backend="numpy", parameters={},
    ...                    materials=[get_material("basalt")], analysis="plane_strain") as w:
    ...     w.append(time=1e-6, step=10, energy={"kinetic": 1.0, "strain": 2.0, "external": 4.0,
    ...                                          "released": 0.5, "dissipated": 0.25})
    >>> print(summary(out).splitlines()[0])
    case demo, backend numpy: complete
    """
    r = path if isinstance(path, RunResults) else read_results(path, fields=False)
    a = r.attrs
    status = r.status
    if status == _STATUS_RUNNING:
        status += " (not closed: still running, or the process died)"
    lines = [f"case {r.case or '?'}, backend {r.backend or '?'}: {status}"]
    if not r.complete:
        lines.append(f"incomplete run (complete = false, status {r.status or '?'}): the results below are partial, "
                     "up to the last record written")
    lines.append(f"icrit {a.get('icrit_version', '?')}, {a.get('analysis', '?')}, started {a.get('started', '?')}"
                 + (f", finished {a['finished']}" if a.get("finished") else ""))
    dt = a.get("dt", math.nan)
    dt_text = f"dt = {dt:.4g} s" if isinstance(dt, (int, float)) and math.isfinite(dt) else "dt not recorded"
    if len(r.time):
        lines.append(f"time {r.time[0]:.6g} .. {r.time[-1]:.6g} s in {len(r.time)} records, "
                     f"{a.get('n_substeps', 0)} substeps, {dt_text}")
    else:
        lines.append(f"no records, {dt_text}")
    if r.n_events:
        counts = Counter(r.events["kind"].tolist())
        by_kind = ", ".join(f"{kind} {count}" for kind, count in sorted(counts.items()))
        lines.append(f"events: {r.n_events} ({by_kind})")
        first = int(np.argmin(r.events["time"]))
        ev = r.events
        where = f"x = {ev['x'][first]:.6g} m, y = {ev['y'][first]:.6g} m"
        if r.dim == 3:
            where += f", z = {ev['z'][first]:.6g} m"
        lines.append(f"first event: {ev['kind'][first]} ({ev['direction'][first]}) at t = {ev['time'][first]:.6g} s, "
                     + where)
    else:
        lines.append("events: none")
    if len(r.time) and r.energy:
        final = {name: float(values[-1]) for name, values in r.energy.items()}
        lines.append("final energies: " + ", ".join(f"{name} {value:.6g} J" for name, value in final.items()))
        if all(name in final for name in ("kinetic", "strain", "external")):
            error = float(energy_balance_error(r.energy)[-1])
            lines.append("energy balance error: " + (f"{error:.3g}" if math.isfinite(error) else "n/a (no energy yet)"))
    length = r.series.get("crack/length")
    if length is not None and np.any(np.isfinite(length)):
        lines.append(f"crack length {np.nanmin(length):.6g} .. {np.nanmax(length):.6g} m")
    if len(r.field_time):
        with ResultsReader(r.path) as reader:
            names = reader.field_names
        lines.append(f"snapshots: {len(r.field_time)} ({', '.join(names)}) at {r.field_time[0]:.6g} .. "
                     f"{r.field_time[-1]:.6g} s")
    return "\n".join(lines)
