"""The problem description: a user's own specimen in one TOML file (``model = "problem"``).

A problem names a mesh (a gmsh ``.geo`` that icrit meshes, or any mesh file meshio reads) and
attaches everything else to the mesh's named groups: materials to cell groups, loads and
supports to boundary groups, fracture rules to cell groups, contacts between cell groups,
probes to points. This module holds the schema of that file — every table and key with its
type, unit, default, allowed range and meaning — and checks a document against it; the set-up
builder (:mod:`icrit.setups.problem`) turns a checked document into a run. The reference page
``cases/README.md`` is written from this schema (:func:`reference_markdown`), so the two
cannot drift apart.

The tables whose name is followed by ``.NAME`` (``[materials.NAME]``, ``[loads.NAME]``, ...)
hold any number of entries, each named by the user. An entry with a ``kind`` key takes only
the keys its kind uses. A key the schema does not know — a typo, or a key of another kind — is
refused with the closest valid key.

Examples
--------
>>> doc = {"case": {"model": "problem"}, "mesh": {"file": "plate.msh"}, "time": {"end": 1e-5},
...        "materials": {"glass": {"name": "homalite-100", "groups": ["plate"]}},
...        "loads": {"pull": {"kind": "pressure", "group": "right",
...                           "history": {"kind": "step", "amplitude": -1e6}}}}
>>> checked = check_problem(doc)
>>> checked["time"]["safety"], checked["loads"]["pull"]["history"]["start"]
(0.9, 0.0)
>>> check_problem({**doc, "time": {"end": 1e-5, "saftey": 0.5}})
Traceback (most recent call last):
...
icrit.errors.UnknownNameError: unknown key 'time.saftey' (did you mean 'time.safety'?); valid: ...
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import tomli_w

from icrit.errors import InputError, UnknownNameError

#: The model name of a problem description (``[case] model``).
MODEL = "problem"


class _Required:
    """The default of a key that must be given."""

    def __repr__(self) -> str:
        return "required"


#: Marks a key without a default.
REQUIRED = _Required()


@dataclass(frozen=True)
class Key:
    """One key of a table: its type, unit, default, range and meaning."""

    #: ``"float"``, ``"int"``, ``"str"``, ``"bool"``, ``"list[str]"``, ``"list[float]"``,
    #: ``"history"`` (a time-history sub-table), ``"actions"`` (direction -> action sub-table),
    #: ``"pulses"`` (a list of pulse sub-tables) or ``"counts"`` (a sub-table of name = integer,
    #: each in the key's range, in the order given).
    kind: str
    #: The default (:data:`REQUIRED`: none).
    default: object
    #: What the key means (one sentence for the reference page).
    doc: str
    #: SI unit (``""`` for none).
    unit: str = ""
    #: Lowest allowed value of a number (``None``: no bound).
    low: float | None = None
    #: Whether ``low`` itself is excluded.
    low_open: bool = False
    #: Highest allowed value of a number (``None``: no bound).
    high: float | None = None
    #: The allowed values of a text (or of each item of a list of texts); empty: any.
    choices: tuple = ()
    #: An example value for the reference page (``None``: the default).
    example: object = None
    #: Whether -inf and inf are allowed (a limit open on one side); NaN never is.
    infinite: bool = False
    #: Other values a text may be given as, each meaning one of the choices: ((alias, choice), ...);
    #: an integer alias may be given as the integer (``form = 1`` for ``"space-time"``).
    aliases: tuple = ()

    def describe_range(self) -> str:
        """The allowed values, as the reference page and the error messages say them."""
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices) + (
                " (or " + ", ".join(alias for alias, _ in self.aliases) + ")" if self.aliases else "")
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"<= {self.high:g}")
        return " and ".join(parts) if parts else "any"


@dataclass(frozen=True)
class Table:
    """A table of the description (``named``: a table of entries, each a table of these keys)."""

    #: What the table is for.
    doc: str
    #: Its keys.
    keys: dict
    #: Entries named by the user (``[loads.NAME]``) rather than one table (``[time]``).
    named: bool = False
    #: For named tables with a ``kind`` key: the keys each kind uses (``kind`` itself implied).
    kinds: dict = field(default_factory=dict)
    #: Whether the table must be present.
    required: bool = False


_TIME_UNIT = "s"

#: The keys of a time history (``history = {kind = "trapezoid", ...}``), by kind. The value of
#: the history is in the unit of the load it drives (Pa, m/s or m).
HISTORY = Table(
    "A time history f(t): the load is f(t) times its direction (in the load's unit).",
    {
        "kind": Key("str", REQUIRED, "the shape of the history", choices=(
            "constant", "step", "ramp", "trapezoid", "pulses", "table")),
        "value": Key("float", REQUIRED, "the value at every time (kind constant)"),
        "amplitude": Key("float", REQUIRED, "the value after the step / on the plateau"),
        "start": Key("float", 0.0, "when the history starts", unit=_TIME_UNIT, low=0.0),
        "rate": Key("float", REQUIRED, "slope of the ramp, f = rate (t - start), in the load's unit per s"),
        "rise": Key("float", 0.0, "rise time of the pulse", unit=_TIME_UNIT, low=0.0),
        "plateau": Key("float", REQUIRED, "duration of the plateau", unit=_TIME_UNIT, low=0.0),
        "decay": Key("float", 0.0, "decay time of the pulse", unit=_TIME_UNIT, low=0.0),
        "pulses": Key("pulses", REQUIRED, "trapezoid pulses summed: a list of tables of amplitude, rise, "
                      "plateau, decay, start", example=[{"amplitude": 1e6, "plateau": 1e-6}]),
        "times": Key("list[float]", REQUIRED, "times of the table, strictly increasing", unit=_TIME_UNIT),
        "values": Key("list[float]", REQUIRED, "values at those times (linear in between, constant beyond)"),
        "scale": Key("float", 1.0, "a factor on the whole history (a load level: --set "
                     "loads.NAME.history.scale=2 doubles the load)"),
    },
    kinds={"constant": ("value", "scale"), "step": ("amplitude", "start", "scale"), "ramp": ("rate", "start", "scale"),
           "trapezoid": ("amplitude", "rise", "plateau", "decay", "start", "scale"), "pulses": ("pulses", "scale"),
           "table": ("times", "values", "scale")},
)

#: The keys of one pulse of a ``pulses`` history.
PULSE_KEYS = ("amplitude", "rise", "plateau", "decay", "start")

#: Directions of criterion (5): normal stresses σxx, σyy, σzz (solid) and (axisymmetric) the hoop stress.
DIRECTIONS = ("x", "y", "z", "t")

#: What a fulfilled criterion does in a direction: release the couple sets (split-node
#: regions), kill the cell, or only record the first time (``off``).
ACTIONS = ("ties", "erode", "off")

#: The tables of a problem description, in the order of the reference page.
SCHEMA: dict[str, Table] = {
    "case": Table("What the file is.", {
        "model": Key("str", REQUIRED, "always \"problem\" for a problem description", choices=(MODEL,)),
        "description": Key("str", "", "one line for listings and reports"),
        "study": Key("str", "", "a study of icrit that derives sizes and times left at 0 and adds its figures "
                     "(closed forms, ...) to the summary; its parameters are the [study] table (see 'Studies' below)",
                     example="pulse-threshold"),
    }, required=True),
    "mesh": Table("The mesh and its named groups (gmsh physical groups, meshio cell sets).", {
        "file": Key("str", "", "a gmsh .geo (meshed by icrit) or any mesh file meshio reads "
                    "(.msh, .vtu, .med, ...); relative to the case file (give file or generator)",
                    example="plate.geo"),
        "generator": Key("str", "", "a mesh generator of icrit instead of a file (its keys join [mesh]; see "
                         "'Mesh generators' below)", example="rectangle"),
        "size": Key("float", 0.0, "cell size outside the fracture regions of a .geo; 0 = 4 x the smallest "
                    "fracture-region cell size (d / cells_per_d)", unit="m", low=0.0, example=1.5e-3),
        "cells_per_d": Key("int", 1, "cells per process-zone size d in the fracture regions of a .geo "
                           "(criterion (5) stands for (1) in cells of size d: keep 1)", low=1, high=8),
        "cell": Key("str", "quad", "cell type of a meshed .geo", choices=("quad", "tri")),
        "unit": Key("float", 1.0, "metres per unit of the file's coordinates (1e-3 for a file in mm)",
                    unit="m", low=0.0, low_open=True),
    }, required=True),
    "groups": Table("Groups made from other groups: the members of group `of` (cells by centroid, edges and "
                    "faces by midpoint, nodes by position) inside the limits x, y (and z, solid).", {
        "of": Key("str", REQUIRED, "the group to select from (all: every cell)", example="bottom"),
        "x": Key("list[float]", [], "[lowest, highest] x (-inf, inf: open on that side); [] = no limit", unit="m",
                 example=[-1.0, 0.0], infinite=True),
        "y": Key("list[float]", [], "[lowest, highest] y (-inf, inf: open on that side); [] = no limit", unit="m",
                 example=[0.0, 0.001], infinite=True),
        "z": Key("list[float]", [], "[lowest, highest] z of a solid (-inf, inf: open on that side); [] = no limit",
                 unit="m", example=[0.0, 0.001], infinite=True),
    }, named=True),
    "body": Table("The idealisation of the body.", {
        "analysis": Key("str", "plane_strain", "plane strain, plane stress, axisymmetric about x = 0 "
                        "(x = r >= 0, y = z), or solid (a 3D mesh: x, y, z)",
                        choices=("plane_strain", "plane_stress", "axisymmetric", "solid")),
        "thickness": Key("float", 1.0, "out-of-plane thickness (plane analyses; forces and energies are "
                         "per this thickness; 1 in solid and axisymmetric runs)", unit="m", low=0.0, low_open=True),
    }),
    "materials": Table("Materials, each on cell groups: a library material (``icrit materials``), "
                       "with any of the six constants overridden, or the six constants (those the case's study "
                       "derives, e.g. a density from a mass, left at 0).", {
        "groups": Key("list[str]", [], "the cell groups of this material; empty = every cell "
                      "(only when there is one material)", example=["plate"]),
        "name": Key("str", "", "a library material; empty = give all six constants"),
        "rho": Key("float", 0.0, "density (0 = the library value)", unit="kg/m^3", low=0.0),
        "E": Key("float", 0.0, "Young's modulus (0 = the library value)", unit="Pa", low=0.0),
        "nu": Key("float", 0.0, "Poisson's ratio (0 = the library value; give 1e-9 for a true 0)", low=0.0,
                  high=0.5),
        "sigma_c": Key("float", 0.0, "quasistatic tensile strength (0 = the library value)", unit="Pa", low=0.0),
        "K_IC": Key("float", 0.0, "fracture toughness (0 = the library value)", unit="Pa*m^0.5", low=0.0),
        "tau": Key("float", 0.0, "incubation time (0 = the library value)", unit="s", low=0.0),
        "rigid": Key("bool", False, "the cells of this material move as one rigid body: all their nodes one site "
                     "(translation only, no strain; e.g. a hard impactor); its density gives the body's mass"),
    }, named=True, required=True),
    "loads": Table("Loads on named groups, each with a time history.", {
        "kind": Key("str", REQUIRED, "pressure (pushes into the body), traction (a vector), velocity or "
                    "displacement of one component, initial_velocity of a group",
                    choices=("pressure", "traction", "velocity", "displacement", "initial_velocity")),
        "group": Key("str", REQUIRED, "the boundary group (pressure, traction: edges, or faces of a solid), any "
                     "group (velocity, displacement, initial_velocity: its nodes)", example="right"),
        "component": Key("str", REQUIRED, "the component prescribed (z: solid)", choices=("x", "y", "z")),
        "direction": Key("list[float]", REQUIRED, "traction = history(t) * [dx, dy] ([dx, dy, dz]: solid)",
                         example=[1.0, 0.0]),
        "value": Key("list[float]", REQUIRED, "the initial velocity [vx, vy] ([vx, vy, vz]: solid; at the point "
                     "about)", unit="m/s", example=[0.0, -100.0]),
        "gradient": Key("list[float]", [], "a linear field v = value + G (x - about), G row by row = [dvx/dx, "
                        "dvx/dy, dvy/dx, dvy/dy] (nine entries dvx/dx .. dvz/dz: solid); [] = uniform", unit="1/s",
                        example=[1.0, 0.0, 0.0, -0.3]),
        "about": Key("list[float]", [0.0, 0.0], "the point where the velocity is value (with a gradient; [x, y, z] "
                     "in a solid, where the default [0, 0] is the origin)", unit="m"),
        "history": Key("history", REQUIRED, "the time history (Pa, m/s or m; see the history table)",
                       example={"kind": "step", "amplitude": 1e6}),
    }, named=True, kinds={"pressure": ("group", "history"), "traction": ("group", "direction", "history"),
                          "velocity": ("group", "component", "history"),
                          "displacement": ("group", "component", "history"),
                          "initial_velocity": ("group", "value", "gradient", "about")}),
    "supports": Table("Supports on named groups (zero displacement components).", {
        "kind": Key("str", REQUIRED, "fixed (every component), roller (one component), symmetry (the "
                    "component normal to a straight group x = const or y = const, or a plane z = const: solid)",
                    choices=("fixed", "roller", "symmetry")),
        "group": Key("str", REQUIRED, "the group whose nodes are held", example="bottom"),
        "component": Key("str", REQUIRED, "the component held by a roller (z: solid)", choices=("x", "y", "z")),
    }, named=True, kinds={"fixed": ("group",), "roller": ("group", "component"), "symmetry": ("group",)}),
    "initial": Table("The state at t = 0.", {
        "state": Key("str", "rest", "rest (undeformed, at rest but for initial velocities) or static (at rest "
                     "in the static equilibrium of the loads at t = 0: a preload)", choices=("rest", "static")),
    }),
    "fracture": Table("Where and how the body fractures: by criterion (5) on cells of size d (split-node, "
                      "element-death), or a crack along a line by criterion (1) or (3) (crack-line).", {
        "kind": Key("str", REQUIRED, "split-node (cells get nodes of their own, tied until the criterion "
                    "releases them), element-death (a cell is removed when the criterion holds), crack-line "
                    "(a crack of a half model grows along its symmetry line y = const) or interface (two bodies "
                    "that touch at t = 0 part without adhesion)",
                    choices=("split-node", "element-death", "crack-line", "interface")),
        "groups": Key("list[str]", REQUIRED, "the cell groups that can fracture", example=["zone"]),
        "directions": Key("list[str]", ["x", "y"], "the normal stresses checked (z: solid; t: hoop stress, "
                          "axisymmetric)",
                          choices=DIRECTIONS),
        "action": Key("str", "", "what a fulfilled criterion does: ties, erode or off (record only); empty = "
                      "ties for split-node, erode for element-death", choices=("",) + ACTIONS),
        "actions": Key("actions", {}, "per-direction actions, e.g. {x = \"ties\", y = \"ties\", t = \"erode\"} "
                       "(overrides action)", example={"x": "ties", "y": "off"}),
        "track_peak": Key("bool", False, "record the largest criterion value reached (peak_criterion in the "
                          "summary; one more pass over the values per substep)"),
        "line": Key("str", REQUIRED, "the boundary group ahead of the tip on y = const (the ligament): held "
                    "(u_y = 0) until the crack passes", example="ligament"),
        "faces": Key("str", "", "the boundary group of the loaded crack faces (their pressure enters J); "
                     "empty = unloaded faces", example="faces"),
        "tip": Key("list[float]", REQUIRED, "the initial crack tip [x, y], a node of the line", unit="m",
                   example=[0.0, 0.0]),
        "form": Key("str", "space-time", "the form that advances the tip: space-time (1, the stress over d "
                    "ahead) or stress-intensity (3, K_I from J); the numbers mean the same",
                    choices=("space-time", "stress-intensity"),
                    aliases=(("1", "space-time"), ("3", "stress-intensity"))),
        "advance": Key("bool", True, "grow the crack by d each time the form is met (false: record the first "
                       "time each form is met)"),
        "j_radius": Key("float", REQUIRED, "radius of the J-integral domain around the tip (K_I for crack/sif); "
                        "0 only when the case's study derives it", unit="m", low=0.0, example=1e-3),
        "mirror": Key("bool", False, "a rigid frictionless mirror under the line keeps closing crack faces on "
                      "their side (contact: numpy; FreeFEM on a mesh whose mirror matches the line's nodes)"),
        "stop": Key("float", 0.0, "the tip does not advance past this x (the end of a fine mesh region): the "
                    "line is evaluated only up to stop + d, and the summary says reached_x_stop; 0 = no stop, the "
                    "whole line (unless the case's study derives it)", unit="m", example=0.04),
        "length": Key("float", 0.0, "the crack length at the initial tip, reported as crack/length (which grows "
                      "with the tip); 0 = crack/length is the extension", unit="m", low=0.0),
        "speed_window": Key("int", 3, "tip advances per crack-speed estimate (the slope of the last n steps)",
                            low=1, high=1000),
        "both_forms": Key("bool", True, "evaluate both forms at the tip every substep (the first time each is "
                          "met is recorded); false = only the one that advances it (form), K_I then only "
                          "at the records (much cheaper with form = space-time)"),
        "history": Key("str", "point", "whose window form (1) reads at the tip: point (each point of the line "
                       "keeps its own from t = 0: criterion (1) as written), or the variants, not criterion (1) as "
                       "written: reset (a point's window starts when it becomes the tip) and tip (one window that "
                       "travels with the tip, never reset); the laws are in icrit.criterion.crack_speed",
                       choices=("point", "reset", "tip")),
        "release_length": Key("float", 0.0, "how far the tip advances each time the criterion holds, while form "
                              "(1) still averages over d; 0 = d (criterion (1) as written; any other length is a "
                              "variant); a whole number of line cells", unit="m", low=0.0),
        "between": Key("list[str]", REQUIRED, "the two cell groups that touch, at least one in a split-node region: "
                       "the couple sets holding nodes of both open for good once the normal stress across them "
                       "turns tensile after compression (contact without adhesion, no contact algorithm)",
                       example=["flyer", "target"]),
        "normal": Key("str", REQUIRED, "the direction normal to the interface", choices=("x", "y")),
    }, named=True, kinds={"split-node": ("groups", "directions", "action", "actions", "track_peak"),
                          "element-death": ("groups", "directions", "action", "actions", "track_peak"),
                          "crack-line": ("line", "faces", "tip", "form", "advance", "j_radius", "mirror",
                                         "stop", "length", "speed_window", "both_forms", "history",
                                         "release_length"),
                          "interface": ("between", "normal")}),
    "contacts": Table("Contacts between bodies that share no nodes (node-to-segment, no friction).", {
        "impactor": Key("str", REQUIRED, "the cell group whose boundary is the master surface", example="striker"),
        "target": Key("str", REQUIRED, "the cell group whose nodes are kept out of it", example="beam"),
    }, named=True),
    "time": Table("The time span and the substep.", {
        "end": Key("float", REQUIRED, "end time of the run (0: the case's study derives it)", unit="s", low=0.0,
                   example=2e-5),
        "dt": Key("float", 0.0, "the substep; 0 = safety x the stability limit", unit="s", low=0.0),
        "safety": Key("float", 0.9, "fraction of the stability limit when dt = 0", low=0.05, high=1.0),
        "resolution": Key("int", 20, "substeps per incubation time tau at least (caps the substep; 0 = no cap, "
                          "the stability limit alone)", low=0, high=100000),
        "dt_max": Key("float", 0.0, "the largest substep accuracy allows; 0 = the smallest tau / resolution",
                      unit="s", low=0.0),
        "stop_after_events": Key("int", 0, "stop once this many fracture events happened; 0 = run to the end",
                                 low=0),
    }, required=True),
    "output": Table("What the run writes besides the time series, energies and the event ledger.", {
        # No choices here: the fields a run can write depend on its backend and rules, and the run
        # checks them before it starts (icrit.run.orchestrator.check_snapshot_fields).
        "fields": Key("list[str]", ["displacement"], "fields of the snapshots: displacement, velocity, "
                      "acceleration, alive, tie, and what the backend gives (stress on numpy and FreeFEM)",
                      example=["displacement", "stress"]),
        "snapshots": Key("int", 0, "number of field snapshots, evenly spaced in time", low=0, high=100000),
        "record_every": Key("int", 0, "record the time series (energies, probes, crack) every this many "
                            "substeps; 0 = about 2000 records per run", low=0),
        "checkpoint_every": Key("float", 60.0, "seconds of run time between checkpoints (0 = none)", unit="s",
                                low=0.0),
    }),
    "probes": Table("Point probes, recorded as probes/NAME every record.", {
        "at": Key("list[float]", REQUIRED, "the point [x, y] ([x, y, z]: solid; the nearest node is read)", unit="m",
                  example=[0.0, 0.001]),
        "quantity": Key("str", REQUIRED, "what is read: a displacement or velocity component",
                        choices=("u_x", "u_y", "u_z", "v_x", "v_y", "v_z")),
    }, named=True),
    "numerics": Table("Numerical controls every case has.", {
        "energy_error_limit": Key("float", 0.1, "stop when the relative energy-balance error exceeds this "
                                  "(0 = no monitor)", low=0.0),
        "bulk_viscosity": Key("list[float]", [], "artificial bulk viscosity [linear, quadratic] ([] = none; "
                              "e.g. [0.06, 1.2])", low=0.0, example=[0.06, 1.2]),
        "max_hours": Key("float", 4.0, "longest estimated run time accepted", unit="h", low=0.0, low_open=True),
        "max_blocks": Key("int", 32, "blocks kept per incubation-time window", low=2, high=1024),
        "window_precision": Key("str", "float64", "precision of the windows' history rings (float32: half "
                                "the memory, 1e-8 of the stress from float64)", choices=("float64", "float32")),
    }),
}

#: Top-level keys besides the tables: ``extends`` names the case this file builds on.
TOP_LEVEL_KEYS = ("extends",)

#: The table of a study's parameters: its keys are the study's (:mod:`icrit.setups.studies`),
#: checked when the set-up is built; here only its shape (a table of values).
STUDY_TABLE = "study"


# ------------------------------------------------------------------ checking
def check_problem(data: dict) -> dict:
    """The description ``data`` checked against :data:`SCHEMA`, every default filled in.

    Raises
    ------
    UnknownNameError
        For an unknown table, key or kind (with the closest valid names).
    InputError
        For a missing key, a value of the wrong type, out of range or not finite (naming the
        dotted key and what is allowed).
    """
    for name, value in data.items():
        if name in TOP_LEVEL_KEYS:
            continue
        if name not in SCHEMA and name != STUDY_TABLE:
            raise UnknownNameError("table of a problem", name, list(SCHEMA) + [STUDY_TABLE, *TOP_LEVEL_KEYS])
        if not isinstance(value, dict):
            raise InputError(name, _short(value), f"a table [{name}] of keys")
    out: dict = {}
    for name, table in SCHEMA.items():
        given = data.get(name)
        if given is None:
            if table.required:
                raise InputError(f"[{name}]", "missing", f"a [{name}{'.NAME' if table.named else ''}] table "
                                 f"({table.doc})")
            given = {}
        if table.named:
            entries = {}
            for entry, values in given.items():
                if not isinstance(values, dict):
                    raise InputError(f"{name}.{entry}", _short(values), f"a table [{name}.{entry}] of keys "
                                     f"({table.doc})")
                entries[entry] = _check_table(f"{name}.{entry}", table, values)
            if table.required and not entries:
                raise InputError(f"[{name}]", "empty", f"at least one [{name}.NAME] table ({table.doc})")
            out[name] = entries
        elif name == "mesh":
            out[name] = _check_mesh(table, given)
        else:
            out[name] = _check_table(name, table, given)
    study = data.get(STUDY_TABLE, {})
    if study and not out["case"]["study"]:
        raise InputError(STUDY_TABLE, sorted(study), "a [study] table only with case.study naming the study")
    out[STUDY_TABLE] = {key: _copy(value) for key, value in study.items()}
    return out


def _check_mesh(table: Table, values: dict) -> dict:
    """``[mesh]``: a file or a generator, whose own keys (:mod:`icrit.model.generators`) join the table."""
    from icrit.model.generators import get_generator

    name = values.get("generator", "")
    generator = None
    if name:
        if not isinstance(name, str):
            raise InputError("mesh.generator", _short(name), "the name of a mesh generator")
        generator = get_generator(name)
        table = Table(table.doc, {**table.keys, **generator.keys})
    checked = _check_table("mesh", table, values)
    if bool(checked["file"]) == bool(checked["generator"]):
        raise InputError("mesh", "both file and generator" if checked["file"] else "neither file nor generator",
                         "a mesh file (mesh.file) or a mesh generator (mesh.generator)")
    if generator is not None:
        # Keys of a mesh file that a generator would silently ignore.
        for key in ("size", "unit"):
            if key not in generator.keys and checked[key] != table.keys[key].default:
                raise InputError(f"mesh.{key}", checked[key], f"{table.keys[key].default!r}: mesh.{key} is of a mesh "
                                 f"file; the generator {name!r} makes cells of d / mesh.cells_per_d (its own "
                                 "keys set the sizes)")
    return checked


def _check_table(where: str, table: Table, values: dict) -> dict:
    """One table's keys checked and completed (a kind's own keys only, when the table has kinds)."""
    keys = list(table.keys)
    if table.kinds:
        kind = values.get("kind")
        if kind is None:
            raise InputError(f"{where}.kind", "missing", "one of " + ", ".join(map(repr, table.kinds)))
        if kind not in table.kinds:
            raise UnknownNameError(f"kind of {where}", kind, list(table.kinds))
        keys = ["kind", *table.kinds[kind]]
    for key in values:
        if key not in keys:
            other = ""
            if key in table.keys:
                other = f" (a {values.get('kind')!r} entry does not take '{key}')"
            raise UnknownNameError(f"key{other}", f"{where}.{key}", [f"{where}.{k}" for k in keys])
    out = {}
    for key in keys:
        spec = table.keys[key]
        dotted = f"{where}.{key}"
        if key not in values:
            if spec.default is REQUIRED:
                raise InputError(dotted, "missing", f"{spec.doc} ({spec.describe_range()})")
            out[key] = _copy(spec.default)
            continue
        out[key] = check_value(dotted, spec, values[key])
    return out


def _copy(value):
    if isinstance(value, list):
        return [_copy(v) for v in value]
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    return value


def check_value(dotted: str, spec: Key, value):
    """``value`` of key ``dotted`` checked against ``spec`` (type, finiteness, range, choices)."""
    kind = spec.kind
    if kind == "history":
        if not isinstance(value, dict):
            raise InputError(dotted, _short(value), "a history table, e.g. {kind = \"step\", amplitude = 1e6}")
        return _check_history(dotted, value)
    if kind == "actions":
        if not isinstance(value, dict):
            raise InputError(dotted, _short(value), "a table of direction = action, e.g. {x = \"ties\"}")
        for direction, action in value.items():
            if direction not in DIRECTIONS:
                raise UnknownNameError(f"direction of {dotted}", direction, DIRECTIONS)
            if action not in ACTIONS:
                raise InputError(f"{dotted}.{direction}", _short(action), "one of " + ", ".join(map(repr, ACTIONS)))
        return dict(value)
    if kind == "counts":
        if not isinstance(value, dict):
            raise InputError(dotted, _short(value), "a table of name = integer, e.g. {flyer = 6, target = 16}")
        item = Key("int", None, spec.doc, low=spec.low, high=spec.high)
        return {str(name): check_value(f"{dotted}.{name}", item, count) for name, count in value.items()}
    if kind == "pulses":
        if not isinstance(value, list) or not value:
            raise InputError(dotted, _short(value), "a non-empty list of pulse tables {amplitude, plateau, ...}")
        pulses = []
        for i, pulse in enumerate(value):
            if not isinstance(pulse, dict):
                raise InputError(f"{dotted}[{i}]", _short(pulse), "a pulse table {amplitude, plateau, ...}")
            pulses.append(_check_history(f"{dotted}[{i}]", {"kind": "trapezoid", **pulse}, own_kind=False))
        return pulses
    if kind.startswith("list["):
        if not isinstance(value, list):
            raise InputError(dotted, _short(value), f"a list of {kind[5:-1]} ({spec.doc})")
        item = Key(kind[5:-1], None, spec.doc, low=spec.low, high=spec.high, choices=spec.choices,
                   low_open=spec.low_open, infinite=spec.infinite)
        return [check_value(f"{dotted}[{i}]", item, v) for i, v in enumerate(value)]
    if kind == "bool":
        if not isinstance(value, bool):
            raise InputError(dotted, _short(value), "true or false")
        return value
    if kind == "str":
        aliases = dict(spec.aliases)
        if aliases and isinstance(value, (str, int)) and not isinstance(value, bool) and str(value) in aliases:
            value = aliases[str(value)]
        if not isinstance(value, str):
            raise InputError(dotted, _short(value), f"a text ({spec.describe_range()})")
        if spec.choices and value not in spec.choices:
            if len(spec.choices) > 1:
                named = {c: [a for a, meant in spec.aliases if meant == c] for c in spec.choices if c}
                raise UnknownNameError(f"value of {dotted}", value,
                                       [f"{c} ({', '.join(a)})" if a else c for c, a in named.items()])
            raise InputError(dotted, value, spec.describe_range())
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(dotted, _short(value), f"a number ({spec.describe_range()})")
    if kind == "int":
        if not isinstance(value, int):
            raise InputError(dotted, value, f"an integer ({spec.describe_range()})")
    else:
        value = float(value)
        if math.isnan(value) or (math.isinf(value) and not spec.infinite):
            raise InputError(dotted, value, "a finite number (NaN and infinities are not allowed)"
                             if not spec.infinite else "a number or -inf/inf (NaN is not allowed)")
    below = spec.low is not None and (value < spec.low or (spec.low_open and value == spec.low))
    above = spec.high is not None and value > spec.high
    if below or above:
        raise InputError(dotted, value, f"a value {spec.describe_range()}{' ' + spec.unit if spec.unit else ''}")
    return value


def _check_history(where: str, values: dict, own_kind: bool = True) -> dict:
    checked = _check_table(where, HISTORY, values)
    if not own_kind:
        checked.pop("kind")
    if checked.get("kind") == "table":
        times, vals = checked["times"], checked["values"]
        if len(times) < 2 or len(times) != len(vals):
            raise InputError(f"{where}.values", f"{len(times)} times, {len(vals)} values",
                             "at least two times and one value per time")
        if any(b <= a for a, b in zip(times, times[1:], strict=False)):
            raise InputError(f"{where}.times", _short(times), "strictly increasing times")
    return checked


def _short(value, limit: int = 80):
    text = repr(value)
    return value if len(text) <= limit else text[:limit] + "..."


# ------------------------------------------------------------------ reference page
def reference_markdown() -> str:
    """The reference of the problem description, as Markdown (the generated part of
    ``cases/README.md``): every table and key with its type, unit, default, range, meaning and
    an example value."""
    lines = []
    for name, table in SCHEMA.items():
        header = f"[{name}.NAME]" if table.named else f"[{name}]"
        lines += [f"### `{header}`{' (required)' if table.required else ''}", "", table.doc, ""]
        lines += key_table(table)
    lines += ["### Time histories (`history = {kind = ..., ...}`)", "", HISTORY.doc, ""]
    lines += key_table(HISTORY)
    from icrit.model.generators import all_generators

    lines += ["### Mesh generators (`[mesh] generator = ...`)", ""]
    for name, generator in all_generators().items():
        lines += [f"`{name}`: {generator.doc}.", ""]
        lines += key_table(Table(generator.doc, generator.keys))
    return "\n".join(lines)


def key_table(table: Table) -> list[str]:
    """The Markdown lines of a table's keys: type, unit, default, range, example, meaning."""
    lines = []
    if table.kinds:
        lines += ["Kinds and the keys each takes: " + "; ".join(
            f"`{kind}`: " + ", ".join(f"`{k}`" for k in keys) for kind, keys in table.kinds.items()) + ".", ""]
    lines += ["| key | type | unit | default | allowed | example | meaning |", "|---|---|---|---|---|---|---|"]
    for key, spec in table.keys.items():
        default = "required" if spec.default is REQUIRED else toml_value(spec.default)
        example = spec.example if spec.example is not None else (
            spec.default if spec.default is not REQUIRED else (spec.choices[0] if spec.choices else None))
        shown = f"`{toml_value(example)}`" if example is not None else ""
        lines.append(f"| `{key}` | {spec.kind} | {spec.unit or '-'} | {default} | {spec.describe_range()} | {shown} | "
                     f"{spec.doc} |")
    lines.append("")
    return lines


def toml_value(value) -> str:
    """A value as TOML writes it (for the reference page and starting files)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        # tomli_w escapes quotes, backslashes and control characters (a newline cannot end the value).
        return tomli_w.dumps({"v": value})[4:].strip()
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    return str(value)
