"""Pictures of a run: a PNG of one field snapshot, or a GIF/MP4 of all of them (matplotlib, off-screen).

``icrit render DIR [--time T] [--field NAME] [--out PNG] [--scale S] [--size WxH] [--range LOW,HIGH]
[--clip P] [--edges/--no-edges] [--animate]`` draws the snapshot of ``DIR/results.h5`` nearest to
time ``T`` (default: the last one):

- the body coloured by a field: ``displacement`` (magnitude, the default), ``velocity``,
  ``acceleration`` (magnitudes; ``_x``/``_y`` for a component), ``stress_xx``, ``stress_yy``,
  ``stress_xy``, ``stress_tt`` (``stress`` alone is ``stress_xx``), ``criterion`` or any other
  stored field, with a colour bar titled with the field and its unit (stresses in MPa,
  displacements in m, mm or µm as their size asks);
- categorical fields in named colours with a legend: ``alive`` (alive / eroded), ``damage``
  (intact / damaged / fragmented, the crater's map) and ``tie`` (tied / released nodes);
- axes in mm (m for a body larger than 1 m) with a scale bar, in the deformed position: the
  mesh warped by ``scale`` × displacement (``--scale``, default 1: the true deformation; no
  displacement snapshot: the undeformed mesh);
- the colour range: ``--range LOW,HIGH`` (SI units of the field), else the ``--clip``
  percentiles of the drawn values (default 1 and 99: one singular cell, e.g. at a crack tip,
  does not darken the rest; the bar's arrows mark the clipped ends);
- cracks as black lines: the cell faces whose two sides no longer share a couple set at
  either end; released couples (nodes whose set changed since the reference) as red dots
  (neither over the ``damage`` map, whose categories show the fracture; no dots over ``tie``);
  The reference is the ``tie`` snapshot at t = 0 when the run has one, otherwise "coincident
  nodes are tied" (as :func:`icrit.model.meshing.split_nodes` makes them); without a ``tie``
  snapshot neither is shown;
- eroded cells (``alive == 0``) in light grey where they were at rest (their nodes, free of any
  live cell, drift off), not coloured by the field;
- cell edges (``--edges/--no-edges``; default: drawn when there are at most
  :data:`EDGES_UP_TO` cells).

``--animate`` writes every snapshot into one GIF (or MP4 when ``ffmpeg`` is installed), with
one colour range for all frames so that colours compare across time.

A solid (3D) run is drawn as its fracture pattern (:func:`render_pattern_3d`, pyvista off-screen,
``pip install 'icrit[render]'``): ``icrit render DIR [--time T] [--view front,side] [--mirror x,y]
[--out PNG] [--size WxH]`` writes one PNG per view of the crack surfaces (the released faces of
split-node fracture, coloured by depth z) and the eroded cells at rest, in the outline of the
body: ``front`` looks along −z, the impact direction of the 3D impact cases (radial cracks and
rings), ``side`` along +y with z upwards (the cone's profile). ``--mirror`` reflects a quarter or
half model across its symmetry planes x = 0 and/or y = 0 first, so that the picture shows the
whole plate.

Examples
--------
>>> parse_field("stress"), parse_field("displacement"), parse_field("velocity_x")
(('stress', 'xx'), ('displacement', 'magnitude'), ('velocity', 'x'))
>>> nice_length(7.3e-3)
0.005
"""

from __future__ import annotations

import contextlib
import io
import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click
import numpy as np

from icrit.errors import IcritError, InputError, ResultsFileError, UnknownNameError
from icrit.results.cracks import crack_faces

#: Nodal vector fields (2 components) and their components.
VECTOR_FIELDS = ("displacement", "velocity", "acceleration")
_VECTOR_PARTS = {"magnitude": None, "x": 0, "y": 1}

#: Colours of the overlays.
RELEASED_COLOUR = "red"
CRACK_COLOUR = "black"
ERODED_COLOUR = "#d9d9d9"
EDGE_COLOUR = "#4d4d4d"

#: Cell edges are drawn by default up to this many cells (beyond, they would cover the colours).
EDGES_UP_TO = 5000

#: Categorical fields: value -> (label, colour).
CATEGORIES = {
    "alive": {1: ("alive", "#4c72b0"), 0: ("eroded", ERODED_COLOUR)},
    "damage": {0: ("intact", "#c7d9e8"), 1: ("damaged", "#f0a030"), 2: ("fragmented", "#c0392b")},
    "tie": {0: ("all couples tied", "#c7d9e8"), 1: ("at a released couple", "#f4a582")},
}

#: SI unit of the stored fields (the first part of the name).
FIELD_UNITS = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s²", "stress": "Pa", "criterion": "Pa"}


def parse_field(name: str) -> tuple:
    """``"stress_yy"`` → ``("stress", "yy")``; vectors default to the magnitude, stress to ``xx``."""
    for vector in VECTOR_FIELDS:
        if name == vector:
            return vector, "magnitude"
        if name.startswith(vector + "_") and name[len(vector) + 1:] in _VECTOR_PARTS:
            return vector, name[len(vector) + 1:]
    if name == "stress":
        return "stress", "xx"
    if name.startswith("stress_"):
        return "stress", name[len("stress_"):]
    return name, None


def nice_length(span: float) -> float:
    """The largest 1, 2 or 5 × 10^k not above ``span`` (a scale bar's length)."""
    if not span > 0:
        return 0.0
    power = 10.0 ** math.floor(math.log10(span))
    return max(step * power for step in (1.0, 2.0, 5.0) if step * power <= span * (1 + 1e-12))


def display_unit(name: str, magnitude: float) -> tuple[str, float]:
    """The unit a field is shown in and the factor from SI: stresses in MPa, lengths in m, mm or µm."""
    unit = FIELD_UNITS.get(name, "")
    if unit == "Pa":
        return "MPa", 1e-6
    if unit == "m":
        for shown, factor in (("m", 1.0), ("mm", 1e3), ("µm", 1e6)):
            if magnitude * factor >= 1.0 or shown == "µm":
                return shown, factor
    return unit, 1.0


@dataclass(frozen=True)
class RenderInfo:
    """What a render showed."""

    #: The PNG (or animation) written.
    path: Path
    #: Time of the snapshot drawn, in s (the last frame of an animation).
    time: float
    #: Index of that snapshot.
    index: int
    #: The field drawn (``name`` or ``name_component``).
    field: str
    #: Smallest and largest value of the field over the drawn (live) cells or nodes, SI.
    value_range: tuple
    #: Nodes shown as released couples.
    n_released_nodes: int
    #: Cells removed as eroded.
    n_eroded_cells: int
    #: Displacement scale used (0 when there was no displacement snapshot).
    scale: float
    #: Image size (width, height) in pixels.
    size: tuple
    #: The range the colours span, SI (clipped or given); ``None`` for a categorical field.
    colour_range: tuple | None = None
    #: The unit the colour bar shows (e.g. ``"MPa"``).
    unit: str = ""
    #: Cell faces drawn as crack lines.
    n_crack_faces: int = 0
    #: Frames of an animation (1 for a picture).
    frames: int = 1
    #: The unit of the axes (``"mm"``, or ``"m"`` for a body larger than 1 m).
    length_unit: str = "mm"


def released_nodes(tie_now: np.ndarray, tie_reference: np.ndarray) -> np.ndarray:
    """Mask of the nodes whose reference set is split in ``tie_now`` (any label arrays).

    Examples
    --------
    >>> released_nodes(np.array([0, 0, 2, 2]), np.array([0, 0, 0, 0])).tolist()
    [True, True, True, True]
    >>> released_nodes(np.array([0, 0, 2, 3]), np.array([0, 0, 2, 2])).tolist()
    [False, False, True, True]
    """
    tie_now = np.asarray(tie_now, dtype=np.int64)
    tie_reference = np.asarray(tie_reference, dtype=np.int64)
    pairs = np.unique(np.column_stack([tie_reference, tie_now]), axis=0)
    groups, count = np.unique(pairs[:, 0], return_counts=True)
    split = np.zeros(int(tie_reference.max()) + 1 if tie_reference.size else 0, dtype=bool)
    split[groups[count > 1]] = True
    return split[tie_reference]


def _field_values(name: str, part, values: np.ndarray, components: list) -> tuple:
    """The scalar drawn and its label from a stored field array of one snapshot."""
    if name in VECTOR_FIELDS:
        index = _VECTOR_PARTS[part]
        scalar = np.hypot(values[:, 0], values[:, 1]) if index is None else values[:, index]
        return scalar, name if index is None else f"{name}_{part}"
    if values.ndim == 2:
        if part is None:
            part = components[0] if components else "0"
        if part not in components:
            raise UnknownNameError(f"component of {name}", part, components)
        return values[:, components.index(part)], f"{name}_{part}"
    return values.astype(float), name


@dataclass(frozen=True)
class _Frame:
    """One snapshot, ready to draw."""

    time: float
    index: int
    points: np.ndarray          # deformed positions
    reference: np.ndarray       # positions at rest (where eroded cells are drawn)
    cells: np.ndarray
    keep: np.ndarray            # live cells
    scalar: np.ndarray          # per cell or per node (categories: their codes)
    center: str
    label: str
    released: np.ndarray        # node mask
    cracks: np.ndarray          # (n, 2) node pairs
    scale: float


def _read_frames(folder, indices, field: str, scale: float) -> tuple[list[_Frame], str, str]:
    """The frames of the snapshots ``indices`` (``None``: the last), the case name and the field name."""
    from icrit.results.files import ResultsReader

    with ResultsReader(folder) as reader:
        run = reader.read(fields=False)
        names = reader.field_names
        times = reader.snapshot_times
        if run.mesh_points is None or run.mesh_cells is None or not len(times):
            raise ResultsFileError(reader.label, "holds no field snapshots (set output.fields and "
                                                 "output.snapshots in the case)")
        if run.dim == 3:
            raise ResultsFileError(reader.label, "holds a solid run: its pictures are those of its fracture "
                                                 "pattern (render_pattern_3d; icrit render draws it), not animated")
        name, part = parse_field(field)
        if name not in names:
            raise UnknownNameError("field", field, names)
        points, cells = run.mesh_points, run.mesh_cells
        reference = None
        if "tie" in names:
            if times[0] <= 0.0:
                reference = reader.field("tie", 0)
            else:
                from icrit.discrete.couples import coincident_tie

                reference = coincident_tie(points, 1e-6 * float(_cell_sizes(points, cells).min()))
        frames = []
        for index in (range(len(times)) if indices == "all" else [indices if indices is not None else len(times) - 1]):
            values = np.asarray(reader.field(name, index))
            components, center = _field_layout(reader.field_attrs(name), values.shape[0] == len(points))
            alive = reader.field("alive", index).astype(bool) if "alive" in names else np.ones(len(cells), bool)
            tie_now = reader.field("tie", index) if "tie" in names else None
            released = np.zeros(len(points), dtype=bool)
            cracks = np.zeros((0, 2), dtype=np.int64)
            if tie_now is not None and reference is not None:
                released = released_nodes(tie_now, reference)
                cracks = crack_faces(points, cells, tie_now, alive)
            if name == "tie":
                scalar, label, center = released.astype(float), "tie", "node"
            else:
                scalar, label = _field_values(name, part, values, components)
            moved, used = points, 0.0
            if "displacement" in names and scale > 0:
                moved, used = points + scale * np.asarray(reader.field("displacement", index)), float(scale)
            frames.append(_Frame(float(times[index]), int(index), moved, points, cells, alive,
                                 np.asarray(scalar, float), center, label, released, cracks, used))
    return frames, run.case or "run", name


def _drawn_values(frame: _Frame) -> np.ndarray:
    """The values of the live cells (or of their nodes)."""
    if frame.center == "cell":
        return frame.scalar[frame.keep]
    return frame.scalar[np.unique(frame.cells[frame.keep].ravel())]


def colour_range(values: np.ndarray, clip: float, given: tuple | None = None) -> tuple[float, float]:
    """The colour range: ``given``, else the ``clip`` and ``100 - clip`` percentiles of ``values``
    (their extremes when those coincide), widened a hair when it is a single value.

    Examples
    --------
    >>> low, high = colour_range(np.r_[np.linspace(0.0, 1.0, 101), 1e6], clip=1.0)    # one singular value
    >>> round(high, 3)                                                                    # not 1e6
    1.0
    """
    if given is not None:
        return float(given[0]), float(given[1])
    values = values[np.isfinite(values)]
    if not values.size:
        return 0.0, 1.0
    low, high = (float(v) for v in np.percentile(values, [clip, 100.0 - clip]))
    if high <= low:
        low, high = float(values.min()), float(values.max())
    if high <= low:
        span = max(abs(low), 1.0)
        low, high = low - 1e-9 * span, low + 1e-9 * span
    return round(low, 12), round(high, 12)


def render(folder, *, time: float | None = None, field: str = "displacement", out=None,
           scale: float = 1.0, size: tuple = (1200, 600), show_edges: bool | None = None,
           value_range: tuple | None = None, clip: float = 1.0) -> RenderInfo:
    """Render one snapshot of ``folder/results.h5`` to a PNG (see the module notes).

    Parameters
    ----------
    folder : path
        A run folder (or its ``results.h5``).
    time : float, optional
        Snapshot nearest to this time, in s (default: the last snapshot).
    field : str
        What colours the body (see :func:`parse_field`; ``alive``, ``damage``, ``tie``: categories).
    out : path, optional
        The PNG (default ``folder/render-<field>-<index>.png``).
    scale : float
        Displacement scale of the deformed mesh (>= 0; 1: true deformation).
    size : (int, int)
        Image width and height in pixels.
    show_edges : bool, optional
        Draw the cell edges (default: when there are at most :data:`EDGES_UP_TO` cells).
    value_range : (float, float), optional
        The colour range in the field's SI unit (default: the ``clip`` percentiles).
    clip : float
        Percentile clipped at each end of the colour range, in % (0 to 49; 0: the extremes).

    A solid (3D) run's picture is its fracture pattern seen from the front
    (:func:`render_pattern_3d`, whatever ``field``; ``field`` of the result: ``"fracture pattern"``),
    so that the tools that draw runs (reports, studies) draw solid ones too.
    """
    _check_options(scale, size, value_range, clip)
    if _is_solid(folder):
        pattern = render_pattern_3d(folder, time=time, out=out, views=("front",), size=size)
        return RenderInfo(path=pattern.paths["front"], time=pattern.time, index=pattern.index,
                          field="fracture pattern", value_range=(math.nan, math.nan), n_released_nodes=0,
                          n_eroded_cells=pattern.n_eroded_cells, scale=0.0, size=pattern.size,
                          n_crack_faces=pattern.n_crack_faces, length_unit=pattern.length_unit)
    index = None
    if time is not None:
        from icrit.results.files import ResultsReader

        with ResultsReader(folder) as reader:
            times = reader.snapshot_times
        index = int(np.argmin(np.abs(times - float(time)))) if len(times) else None
    frames, case, name = _read_frames(folder, index, field, scale)
    frame = frames[0]
    drawn = _drawn_values(frame)
    data_range = (float(drawn.min()), float(drawn.max())) if drawn.size else (math.nan, math.nan)
    out = Path(out) if out is not None else _folder(folder) / f"render-{frame.label}-{frame.index}.png"
    limits = None if name in CATEGORIES else colour_range(drawn, clip, value_range)
    unit = _draw_png(out, frame, case, name, size, show_edges, limits)
    return _info(out, frame, name, data_range, limits, unit, size, len(frames))


def animate(folder, *, field: str = "displacement", out=None, scale: float = 1.0, size: tuple = (900, 450),
            show_edges: bool | None = None, value_range: tuple | None = None, clip: float = 1.0,
            fps: float = 4.0) -> RenderInfo:
    """Every snapshot of ``folder/results.h5`` as the frames of a GIF (or an MP4 with ``ffmpeg``).

    One colour range spans all frames (the ``clip`` percentiles of all their values, or
    ``value_range``), so that a colour means the same value at every time.
    """
    _check_options(scale, size, value_range, clip)
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and 0 < fps <= 60):
        raise InputError("--fps", fps, "frames per second in (0, 60]")
    frames, case, name = _read_frames(folder, "all", field, scale)
    out = Path(out) if out is not None else _folder(folder) / f"render-{frames[0].label}.gif"
    if out.suffix.lower() not in (".gif", ".mp4"):
        raise InputError("--out", str(out), "a .gif or .mp4 file for --animate")
    if out.suffix.lower() == ".mp4" and shutil.which("ffmpeg") is None:
        raise InputError("--out", str(out), "a .gif (an .mp4 needs ffmpeg on PATH: apt-get install ffmpeg)")
    everything = np.concatenate([_drawn_values(f) for f in frames])
    limits = None if name in CATEGORIES else colour_range(everything, clip, value_range)
    images, unit = [], ""
    for frame in frames:
        buffer = io.BytesIO()
        unit = _draw_png(buffer, frame, case, name, size, show_edges, limits)
        images.append(buffer.getvalue())
    _write_animation(out, images, fps)
    last = frames[-1]
    drawn = _drawn_values(last)
    data_range = (float(drawn.min()), float(drawn.max())) if drawn.size else (math.nan, math.nan)
    return _info(out, last, name, data_range, limits, unit, size, len(frames))


def _check_options(scale, size, value_range, clip) -> None:
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale >= 0):
        raise InputError("--scale", scale, "a displacement scale >= 0")
    width, height = (int(v) for v in size)
    if width < 16 or height < 16:
        raise InputError("--size", size, "at least 16 x 16 pixels")
    if value_range is not None and not (len(value_range) == 2 and all(math.isfinite(v) for v in value_range)
                                        and value_range[0] < value_range[1]):
        raise InputError("--range", value_range, "LOW,HIGH with LOW < HIGH, finite (SI units of the field)")
    if not (isinstance(clip, (int, float)) and 0.0 <= clip < 50.0):
        raise InputError("--clip", clip, "a percentile in [0, 50)")


def _folder(folder) -> Path:
    return Path(folder if Path(folder).is_dir() else Path(folder).parent)


def _info(out, frame, name, data_range, limits, unit, size, n_frames) -> RenderInfo:
    released_shown = frame.released & _node_mask(frame.cells[frame.keep], len(frame.points))
    return RenderInfo(path=out, time=frame.time, index=frame.index, field=frame.label, value_range=data_range,
                      n_released_nodes=int(released_shown.sum()), n_eroded_cells=int((~frame.keep).sum()),
                      scale=frame.scale, size=tuple(int(v) for v in size), colour_range=limits, unit=unit,
                      n_crack_faces=len(frame.cracks), frames=n_frames, length_unit=_length_unit(frame.reference)[0])


def _field_layout(attrs: dict, on_nodes: bool) -> tuple:
    """Component names and centre (``"node"``/``"cell"``) of a stored field (results layout 1).

    Parameters
    ----------
    attrs : dict
        The field's attributes (:meth:`icrit.results.files.ResultsReader.field_attrs`).
    on_nodes : bool
        Whether the field has one value per node (the centre when the file does not say).
    """
    components = attrs.get("components", "")
    center = attrs.get("center", "node" if on_nodes else "cell")
    as_text = [v.decode() if isinstance(v, bytes) else str(v) for v in (components, center)]
    return [c for c in as_text[0].split(",") if c], as_text[1]


def _cell_sizes(points, cells):
    xy = points[cells]
    edges = np.roll(xy, -1, axis=1) - xy
    return np.sqrt((edges**2).sum(axis=2)).min(axis=1)


def _node_mask(cells, n_nodes):
    mask = np.zeros(n_nodes, dtype=bool)
    mask[cells.ravel()] = True
    return mask


# ----------------------------------------------------------------- drawing
def _length_unit(points: np.ndarray) -> tuple[str, float]:
    """The axes' unit and its factor from m: mm, or m for a body larger than 1 m."""
    return ("m", 1.0) if float(np.ptp(points, axis=0).max()) >= 1.0 else ("mm", 1e3)


def _draw_png(out, frame: _Frame, case: str, name: str, size: tuple, show_edges, limits) -> str:
    """Draw ``frame`` into the PNG ``out`` (a path or a binary buffer); returns the colour bar's unit."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection, PolyCollection
    from matplotlib.patches import Patch
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    width, height = (int(v) for v in size)
    dpi = 100
    length_unit, length_factor = _length_unit(frame.reference)
    xy = frame.points * length_factor
    polygons = xy[frame.cells]
    # Eroded cells as ghosts where they were: their nodes, free of any live cell, drift off.
    ghosts = (frame.reference * length_factor)[frame.cells[~frame.keep]]
    edges = (len(frame.cells) <= EDGES_UP_TO) if show_edges is None else bool(show_edges)
    edge_style: dict[str, Any] = ({"edgecolors": EDGE_COLOUR, "linewidths": 0.3} if edges
                                  else {"edgecolors": "face", "linewidths": 0.0})
    fig = plt.figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    try:
        ax = fig.add_axes((0.08, 0.14, 0.72, 0.74))
        unit = ""
        live = frame.keep
        if name in CATEGORIES:
            categories = CATEGORIES[name]
            codes = frame.scalar if frame.center == "cell" else _cell_codes_from_nodes(frame)
            colours = [categories.get(int(round(c)), ("?", "magenta"))[1] for c in codes[live]]
            ax.add_collection(PolyCollection(ghosts, facecolors=ERODED_COLOUR, edgecolors="none"))
            ax.add_collection(PolyCollection(polygons[live], facecolors=colours, **edge_style))
            present = sorted({int(round(c)) for c in codes[live]})
            handles = [Patch(facecolor=categories[c][1], edgecolor=EDGE_COLOUR, label=categories[c][0])
                       for c in present if c in categories]
            if not live.all():
                handles.append(Patch(facecolor=ERODED_COLOUR, edgecolor="none", label="eroded (where it was)"))
            ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False, fontsize=8)
        else:
            low, high = limits
            magnitude = max(abs(low), abs(high))
            unit, factor = display_unit(name, magnitude)
            norm = matplotlib.colors.Normalize(vmin=low * factor, vmax=high * factor)
            cmap = "RdBu_r" if low < 0 < high and frame.label != name else "viridis"
            if frame.center == "cell":
                body = PolyCollection(polygons[live], array=frame.scalar[live] * factor, cmap=cmap, norm=norm,
                                      **edge_style)
                ax.add_collection(body)
                mappable: Any = body
            else:
                triangles = _triangles(frame.cells[live])
                from matplotlib.tri import Triangulation

                mappable = ax.tripcolor(Triangulation(xy[:, 0], xy[:, 1], triangles), frame.scalar * factor,
                                        shading="gouraud", cmap=cmap, norm=norm)
                if edges:
                    ax.add_collection(PolyCollection(polygons[live], facecolors="none", **edge_style))
            if not live.all():
                ax.add_collection(PolyCollection(ghosts, facecolors=ERODED_COLOUR, edgecolors="none", zorder=0))
            drawn = _drawn_values(frame)
            extend = _extend(drawn, low, high)
            # Beside the body whatever its aspect ratio (the divider follows the axes' equal-aspect box).
            from mpl_toolkits.axes_grid1 import make_axes_locatable

            ax.set_aspect("equal", adjustable="box")
            cax = make_axes_locatable(ax).append_axes("right", size=0.15, pad=0.1)
            bar = fig.colorbar(mappable, cax=cax, extend=extend)
            bar.set_label(f"{frame.label} [{unit}]" if unit else frame.label, fontsize=8)
            bar.ax.tick_params(labelsize=7)
        # The damage map's categories are the fracture itself: lines and dots over them would hide
        # the damaged/fragmented distinction; the tie categories already mark the released couples.
        if len(frame.cracks) and name != "damage":
            ax.add_collection(LineCollection(xy[frame.cracks], colors=CRACK_COLOUR, linewidths=1.6))
        shown = frame.released & _node_mask(frame.cells[live], len(frame.points))
        if shown.any() and name not in ("damage", "tie"):
            ax.scatter(xy[shown, 0], xy[shown, 1], s=max(4.0, height / 60.0), c=RELEASED_COLOUR, zorder=5,
                       linewidths=0, label="released couples")
        used = np.unique(frame.cells[live].ravel())
        every = np.vstack([xy[used], ghosts.reshape(-1, 2)]) if len(ghosts) else xy[used]
        low_xy, high_xy = every.min(axis=0), every.max(axis=0)
        pad = 0.03 * max(float((high_xy - low_xy).max()), 1e-30)
        ax.set_xlim(low_xy[0] - pad, high_xy[0] + pad)
        ax.set_ylim(low_xy[1] - pad, high_xy[1] + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(f"x [{length_unit}]", fontsize=8)
        ax.set_ylabel(f"y [{length_unit}]", fontsize=8)
        ax.tick_params(labelsize=7)
        bar_length = nice_length(0.25 * float(high_xy[0] - low_xy[0]))
        if bar_length > 0:
            ax.add_artist(AnchoredSizeBar(ax.transData, bar_length, f"{bar_length:g} {length_unit}", "lower right",
                                          pad=0.3, frameon=False, size_vertical=0.0, fontproperties={"size": 7}))
        scale_text = f", displacement x {frame.scale:g}" if frame.scale not in (0.0, 1.0) else (
            "" if frame.scale else ", undeformed")
        ax.set_title(f"{case}   t = {frame.time:.4g} s   {frame.label}{scale_text}", fontsize=9, loc="left")
        fig.savefig(out, format="png", dpi=dpi)
    finally:
        plt.close(fig)
    return unit


def _extend(values: np.ndarray, low: float, high: float) -> str:
    """The colour bar's arrows: which ends of the values lie outside the range."""
    below = bool(values.size and values.min() < low)
    above = bool(values.size and values.max() > high)
    return {(False, False): "neither", (True, False): "min", (False, True): "max", (True, True): "both"}[(below, above)]


def _triangles(cells: np.ndarray) -> np.ndarray:
    """Triangles of the cells (a quad as two), for a node field's smooth colouring."""
    if cells.shape[1] == 3:
        return cells
    return np.vstack([cells[:, [0, 1, 2]], cells[:, [0, 2, 3]]])


def _cell_codes_from_nodes(frame: _Frame) -> np.ndarray:
    """A node category per cell: the largest code of its nodes (a cell with a released node shows it)."""
    return frame.scalar[frame.cells].max(axis=1)


def _write_animation(out: Path, images: list[bytes], fps: float) -> None:
    """The PNG frames ``images`` as a GIF (Pillow) or an MP4 (ffmpeg)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".gif":
        from PIL import Image

        frames = [Image.open(io.BytesIO(image)).convert("RGB") for image in images]
        frames[0].save(out, save_all=True, append_images=frames[1:], duration=int(round(1000 / fps)), loop=0)
        return
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory(prefix="icrit-frames-") as scratch:
        for i, image in enumerate(images):
            (Path(scratch) / f"frame-{i:05d}.png").write_bytes(image)
        # Even sizes for the H.264 encoder; yuv420p for players that read nothing else.
        argv = ["ffmpeg", "-y", "-loglevel", "error", "-framerate", f"{fps:g}", "-i",
                str(Path(scratch) / "frame-%05d.png"), "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2",
                "-pix_fmt", "yuv420p", str(out)]
        done = subprocess.run(argv, capture_output=True, text=True)
        if done.returncode != 0:
            raise IcritError(f"ffmpeg could not write {out}: {done.stderr.strip()[:500]}")


# ----------------------------------------------------------------- solid runs: the fracture pattern
#: Views of the fracture pattern of a solid run: name -> (direction the camera looks along, the
#: picture's up). "front" looks along −z, the impact direction of the 3D impact cases, onto the
#: plate's face (radial cracks and rings); "side" looks along +y, z upwards (the cone's profile).
VIEWS_3D = {"front": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)), "side": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0))}
#: Symmetry planes a quarter or half model can be mirrored across: name -> the coordinate that flips.
MIRROR_PLANES = {"x": 0, "y": 1}
#: Colours of the 3D picture: the eroded cells and the outline of the body.
ERODED_COLOUR_3D = "#9e9e9e"
OUTLINE_COLOUR = "#4d4d4d"
#: Node orders that turn a mirrored cell inside out again (a reflection reverses the handedness):
#: a hexahedron's bottom and top faces swapped, a tetrahedron's nodes 1 and 2.
_REFLECTED_ORDER = {"hex": [4, 5, 6, 7, 0, 1, 2, 3], "tet": [0, 2, 1, 3]}


@dataclass(frozen=True, eq=False)
class FracturePattern:
    """The crack surfaces and eroded cells of one snapshot of a solid run, at rest."""

    #: Node coordinates (n, 3) the faces and cells refer to (the mesh's, mirrored as asked).
    points: np.ndarray
    #: Released faces (f, 4) of hexahedra or (f, 3) of tetrahedra (:func:`icrit.results.export.released_faces`).
    faces: np.ndarray
    #: Eroded cells (e, 8|4).
    eroded: np.ndarray
    #: ``"hex"`` or ``"tet"``.
    cell_type: str
    #: The body's bounds at rest, (2, 3): smallest and largest x, y, z (mirrored as asked).
    bounds: np.ndarray
    #: Time and index of the snapshot.
    time: float
    index: int
    #: The planes mirrored across (names of :data:`MIRROR_PLANES`).
    mirror: tuple = ()
    #: When each eroded cell was killed (e,), in s (from the run's kill events; NaN: not found).
    eroded_time: np.ndarray | None = None


def fracture_pattern(folder, *, time: float | None = None, mirror=()) -> FracturePattern:
    """The fracture pattern of a solid run's snapshot nearest to ``time`` (default: the last).

    Parameters
    ----------
    folder : path
        A run folder (or its ``results.h5``) of a solid run with ``tie`` or ``alive`` snapshots.
    time : float, optional
        Snapshot nearest to this time, in s.
    mirror : sequence of str
        Symmetry planes of a quarter or half model to mirror the pattern across, ``"x"``
        (the plane x = 0) and/or ``"y"`` (y = 0): each doubles the faces and cells.

    Raises
    ------
    InputError
        ``--mirror`` names an unknown plane, or the model does not lie on one side of it.
    ResultsFileError
        The run is not a solid one, or holds no snapshots of ``tie`` or ``alive``.
    """
    from icrit.results.export import CELL_FACES, released_faces
    from icrit.results.files import ResultsReader

    planes = _mirror_planes(mirror)
    with ResultsReader(folder) as reader:
        run = reader.read(fields=False)
        times = reader.snapshot_times
        if run.mesh_points is None or run.mesh_cells is None or not len(times):
            raise ResultsFileError(reader.label, "holds no field snapshots (set output.fields and "
                                                 "output.snapshots in the case)")
        cell_type = run.cell_type
        if run.dim != 3 or cell_type not in CELL_FACES:
            raise ResultsFileError(reader.label, "holds a 2D run: its fracture pattern is drawn by render()")
        index = len(times) - 1 if time is None else int(np.argmin(np.abs(times - float(time))))
        names = reader.field_names
        if "tie" not in names and "alive" not in names:
            raise ResultsFileError(reader.label, "holds no tie or alive snapshots, which show the fracture "
                                                 "(add them to output.fields in the case)")
        cells = run.mesh_cells
        keep = reader.field("alive", index).astype(bool) if "alive" in names else np.ones(len(cells), bool)
        tie = reader.field("tie", index) if "tie" in names else None
    points = run.mesh_points
    faces = (released_faces(points, cells, cell_type, tie, keep) if tie is not None
             else np.zeros((0, CELL_FACES[cell_type].shape[1]), dtype=np.int64))
    # The time each eroded cell was killed: its earliest kill event.
    killed_at = np.full(len(cells), np.nan)
    kills = (run.events["kind"] == "kill") & (run.events["index"] >= 0)
    order = np.argsort(run.events["time"][kills])[::-1]          # the earliest written last
    killed_at[run.events["index"][kills][order].astype(np.int64)] = run.events["time"][kills][order]
    pattern = FracturePattern(points, faces, cells[~keep], cell_type,
                              np.array([points.min(axis=0), points.max(axis=0)]), float(times[index]), index,
                              eroded_time=killed_at[~keep])
    for plane in planes:
        pattern = mirrored(pattern, plane)
    return pattern


def _mirror_planes(mirror) -> tuple:
    planes = tuple(mirror)
    for plane in planes:
        if plane not in MIRROR_PLANES:
            raise InputError("--mirror", plane, "the symmetry planes x (x = 0) and y (y = 0), e.g. x,y")
    if len(set(planes)) != len(planes):
        raise InputError("--mirror", ",".join(planes), "each plane once")
    return planes


def mirrored(pattern: FracturePattern, plane: str) -> FracturePattern:
    """``pattern`` and its mirror image across the plane ``plane`` = 0 (``"x"`` or ``"y"``).

    The model must lie on one side of the plane (a quarter or half model cut there); the mirror
    image's faces and cells are reordered so that they stay outward-oriented.

    Examples
    --------
    >>> p = FracturePattern(np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0]]), np.array([[0, 1, 2]]),
    ...                     np.zeros((0, 4), dtype=int), "tet", np.array([[0.0, 0, 0], [1, 1, 0]]), 0.0, 0)
    >>> m = mirrored(p, "x")
    >>> m.faces.tolist(), m.points[m.faces[1]][:, 0].tolist(), m.bounds[:, 0].tolist()
    ([[0, 1, 2], [5, 4, 3]], [-1.0, -1.0, -0.0], [-1.0, 1.0])
    """
    axis = MIRROR_PLANES[plane]
    low, high = pattern.bounds[:, axis]
    extent = float(np.ptp(pattern.bounds, axis=0).max())
    # 1e-9 of the extent: round-off of coordinates on the plane itself.
    if low < -1e-9 * extent and high > 1e-9 * extent:
        raise InputError("--mirror", plane, f"a model on one side of {plane} = 0 (this one spans "
                                            f"{low:.6g} .. {high:.6g} m): the planes it was cut at")
    image = pattern.points.copy()
    image[:, axis] *= -1.0
    n = len(pattern.points)
    # A reflection reverses the handedness: reversed faces, reordered cells.
    faces = np.vstack([pattern.faces, pattern.faces[:, ::-1] + n])
    eroded = np.vstack([pattern.eroded, pattern.eroded[:, _REFLECTED_ORDER[pattern.cell_type]] + n])
    bounds = pattern.bounds.copy()
    bounds[:, axis] = [min(low, -high), max(high, -low)]
    times = None if pattern.eroded_time is None else np.concatenate([pattern.eroded_time, pattern.eroded_time])
    return FracturePattern(np.vstack([pattern.points, image]), faces, eroded, pattern.cell_type, bounds,
                           pattern.time, pattern.index, (*pattern.mirror, plane), eroded_time=times)


@dataclass(frozen=True)
class PatternInfo:
    """What a picture of a solid run's fracture pattern showed."""

    #: The PNGs written, by view (:data:`VIEWS_3D`).
    paths: dict
    #: Time and index of the snapshot drawn.
    time: float
    index: int
    #: Released faces and eroded cells drawn (mirror images included).
    n_crack_faces: int
    n_eroded_cells: int
    #: The planes mirrored across.
    mirror: tuple
    #: Image size (width, height) in pixels.
    size: tuple
    #: The unit of the picture's lengths (``"mm"``, or ``"m"`` for a body larger than 1 m).
    length_unit: str = "mm"


def pattern_datasets(pattern: FracturePattern) -> tuple:
    """The pyvista datasets of a pattern: the crack faces (``PolyData`` with point data ``z``
    in the picture's length unit) and the eroded cells (``UnstructuredGrid``), each ``None``
    when empty."""
    import pyvista as pv

    from icrit.results.export import VTK_CELL_TYPES

    _, factor = _length_unit(pattern.bounds)
    points = pattern.points * factor
    cracks = eroded = None
    if len(pattern.faces):
        k = pattern.faces.shape[1]
        flat = np.column_stack([np.full(len(pattern.faces), k), pattern.faces]).ravel()
        cracks = pv.PolyData(points, faces=flat)
        cracks.point_data["z"] = points[:, 2]
    if len(pattern.eroded):
        vtk_type = {"hexahedron": pv.CellType.HEXAHEDRON, "tetra": pv.CellType.TETRA}[
            VTK_CELL_TYPES[pattern.cell_type]]
        eroded = pv.UnstructuredGrid({vtk_type: pattern.eroded}, points)
        if pattern.eroded_time is not None:
            eroded.cell_data["eroded at"] = pattern.eroded_time * 1e6       # µs
    return cracks, eroded


def render_pattern_3d(folder, *, time: float | None = None, out=None, views=("front", "side"), mirror=(),
                      size: tuple = (1000, 800)) -> PatternInfo:
    """Pictures of a solid run's fracture pattern (pyvista, off-screen): one PNG per view.

    The released faces (the crack surfaces of split-node fracture) coloured by their depth z,
    the eroded cells in grey and the outline of the body at rest, from the front (looking along
    −z) and from the side (:data:`VIEWS_3D`), with parallel projection so that lengths compare.

    Parameters
    ----------
    folder : path
        A solid run's folder (or its ``results.h5``).
    time : float, optional
        Snapshot nearest to this time, in s (default: the last).
    out : path, optional
        The PNG: with one view that file, with several ``<stem>-<view><suffix>`` beside it
        (default ``folder/fracture3d-<view>-<index>.png``).
    views : sequence of str
        Names of :data:`VIEWS_3D`.
    mirror : sequence of str
        Symmetry planes to mirror a quarter or half model across (:func:`fracture_pattern`).
    size : (int, int)
        Image width and height in pixels.
    """
    _check_options(1.0, size, None, 1.0)
    views = tuple(views)
    if not views or any(view not in VIEWS_3D for view in views) or len(set(views)) != len(views):
        raise InputError("--view", ",".join(views), "views among " + ", ".join(VIEWS_3D) + ", each once")
    try:
        import pyvista  # noqa: F401
    except ImportError:
        raise IcritError("pictures of solid runs need pyvista: pip install 'icrit[render]'") from None
    pattern = fracture_pattern(folder, time=time, mirror=mirror)
    from icrit.results.files import ResultsReader

    with ResultsReader(folder) as reader:
        case = str(reader.attrs.get("case", "") or "run")
    paths = {}
    for view in views:
        if out is None:
            target = _folder(folder) / f"fracture3d-{view}-{pattern.index}.png"
        elif len(views) == 1:
            target = Path(out)
        else:
            target = Path(out).with_name(f"{Path(out).stem}-{view}{Path(out).suffix or '.png'}")
        _draw_pattern(target, pattern, view, case, size)
        paths[view] = target
    return PatternInfo(paths=paths, time=pattern.time, index=pattern.index, n_crack_faces=len(pattern.faces),
                       n_eroded_cells=len(pattern.eroded), mirror=pattern.mirror,
                       size=tuple(int(v) for v in size), length_unit=_length_unit(pattern.bounds)[0])


@contextlib.contextmanager
def _vtk_errors_only():
    """VTK's messages on stderr cut to errors while drawing: off-screen on a machine without a
    display VTK warns that it found no X server before it falls back to EGL or OSMesa."""
    from vtkmodules.vtkCommonCore import vtkLogger

    before = vtkLogger.GetCurrentVerbosityCutoff()
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_ERROR)
    try:
        yield
    finally:
        vtkLogger.SetStderrVerbosity(before)


def _draw_pattern(out: Path, pattern: FracturePattern, view: str, case: str, size: tuple) -> None:
    """One view of ``pattern`` into the PNG ``out`` (off-screen)."""
    with _vtk_errors_only():
        _draw_pattern_view(out, pattern, view, case, size)


def _draw_pattern_view(out: Path, pattern: FracturePattern, view: str, case: str, size: tuple) -> None:
    import pyvista as pv

    unit, factor = _length_unit(pattern.bounds)
    cracks, eroded = pattern_datasets(pattern)
    width, height = (int(v) for v in size)
    plotter = pv.Plotter(off_screen=True, window_size=[width, height])
    try:
        plotter.set_background("white")
        bounds = pattern.bounds * factor
        outline = pv.Box(bounds=(bounds[0, 0], bounds[1, 0], bounds[0, 1], bounds[1, 1], bounds[0, 2], bounds[1, 2]))
        plotter.add_mesh(outline.outline(), color=OUTLINE_COLOUR, line_width=1.5)
        timed = eroded is not None and "eroded at" in eroded.cell_data and bool(
            np.isfinite(eroded.cell_data["eroded at"]).any())
        if timed:
            # Coloured by when they were killed: the order in which the pattern formed (the plug
            # under the nose first, then the cone and the rings around it).
            plotter.add_mesh(eroded, scalars="eroded at", cmap="plasma", nan_color=ERODED_COLOUR_3D,
                             show_edges=len(pattern.eroded) <= EDGES_UP_TO, edge_color=EDGE_COLOUR,
                             scalar_bar_args={"title": "eroded at [us]", "color": "black", "vertical": True,
                                              "position_x": 0.04, "position_y": 0.15, "width": 0.05,
                                              "height": 0.7, "title_font_size": 12, "label_font_size": 11,
                                              "fmt": "%.3g"})
        elif eroded is not None:
            plotter.add_mesh(eroded, color=ERODED_COLOUR_3D, opacity=0.6, show_edges=len(pattern.eroded) <= EDGES_UP_TO,
                             edge_color=EDGE_COLOUR)
        if cracks is not None:
            limits = (float(bounds[0, 2]), float(bounds[1, 2]))
            plotter.add_mesh(cracks, scalars="z", cmap="viridis", clim=limits, show_scalar_bar=False)
            # The faces' edges as lines too: a crack seen edge-on (a radial crack from the front, whose
            # faces contain z) covers no area of the picture, its edges still draw it.
            plotter.add_mesh(cracks.extract_all_edges(), scalars="z", cmap="viridis", clim=limits, line_width=2.0,
                             scalar_bar_args={"title": f"depth z [{unit}]", "color": "black", "vertical": True,
                                              "position_x": 0.86, "position_y": 0.15, "width": 0.05,
                                              "height": 0.7, "title_font_size": 12, "label_font_size": 11,
                                              "fmt": "%.3g"})
        planes = " and ".join(f"{plane} = 0" for plane in pattern.mirror)
        mirrored_text = f", mirrored across {planes}" if planes else ""
        plotter.add_text(f"{case}   t = {pattern.time:.4g} s   {view}: {len(pattern.faces)} crack faces, "
                         f"{len(pattern.eroded)} eroded cells{mirrored_text}", font_size=9, color="black")
        plotter.add_axes(color="black")
        looking, up = (np.asarray(v) for v in VIEWS_3D[view])
        centre = bounds.mean(axis=0)
        span = float(np.ptp(bounds, axis=0).max()) or 1.0
        plotter.camera_position = [tuple(centre - 3.0 * span * looking), tuple(centre), tuple(up)]
        plotter.enable_parallel_projection()
        plotter.reset_camera()
        out.parent.mkdir(parents=True, exist_ok=True)
        plotter.screenshot(str(out))
    finally:
        plotter.close()


# ----------------------------------------------------------------- command line
def _parse_size(ctx, param, value):
    try:
        width, height = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"{value!r}: expected WIDTHxHEIGHT, e.g. 1200x600") from None
    return width, height


def _parse_names(ctx, param, value):
    return tuple(name.strip() for name in value.split(",") if name.strip()) if value else ()


def _parse_range(ctx, param, value):
    if value is None:
        return None
    try:
        low, high = (float(v) for v in value.split(","))
    except ValueError:
        raise click.BadParameter(f"{value!r}: expected LOW,HIGH in the field's SI unit, e.g. -5e6,5e6") from None
    return low, high


@click.command("render")
@click.argument("folder", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--time", "time", type=float, default=None, help="Snapshot nearest to this time in s (default: last).")
@click.option("--field", "field", default="displacement", show_default=True,
              help="Colouring field: displacement, velocity (magnitude or _x/_y), stress_xx/yy/xy/tt, alive, "
                   "damage, tie, ...")
@click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="PNG to write (default: FOLDER/render-<field>-<index>.png; with --animate a .gif or .mp4).")
@click.option("--scale", "scale", type=float, default=1.0, show_default=True,
              help="Displacement scale of the deformed mesh (1: true deformation, 0: undeformed).")
@click.option("--size", "size", default="1200x600", show_default=True, callback=_parse_size,
              help="Image size WIDTHxHEIGHT in pixels.")
@click.option("--range", "value_range", default=None, callback=_parse_range, metavar="LOW,HIGH",
              help="Colour range in the field's SI unit (default: the --clip percentiles of the values).")
@click.option("--clip", "clip", type=float, default=1.0, show_default=True,
              help="Percentile clipped at each end of the colour range (0: the extremes).")
@click.option("--edges/--no-edges", "edges", default=None,
              help=f"Draw the cell edges (default: up to {EDGES_UP_TO} cells).")
@click.option("--animate", "animated", is_flag=True,
              help="Every snapshot into one GIF (or MP4 with ffmpeg), one colour range.")
@click.option("--fps", type=float, default=4.0, show_default=True, help="Frames per second of --animate.")
@click.option("--view", "views", default="front,side", show_default=True, callback=_parse_names,
              help="Solid runs: the views of the fracture pattern, front (along -z) and/or side.")
@click.option("--mirror", "mirror", default="", callback=_parse_names, metavar="PLANES",
              help="Solid runs: mirror a quarter or half model across x = 0 and/or y = 0 (e.g. x,y).")
def render_command(folder, time, field, out, scale, size, value_range, clip, edges, animated, fps, views, mirror):
    """Render a field snapshot of the run in FOLDER to a PNG, or all of them to a GIF/MP4 (off-screen).

    A solid (3D) run is drawn as its fracture pattern: crack surfaces and eroded cells, one PNG per view.
    """
    try:
        if _is_solid(folder):
            if animated:
                raise InputError("--animate", "a solid run", "a 2D run (solid runs: pictures of the fracture pattern)")
            pattern = render_pattern_3d(folder, time=time, out=out, views=views, mirror=mirror, size=size)
            for view, path in pattern.paths.items():
                click.echo(f"written {path} (fracture pattern, {view}, t = {pattern.time:.6g} s, snapshot "
                           f"{pattern.index}; {pattern.n_crack_faces} crack faces, {pattern.n_eroded_cells} "
                           "eroded cells)")
            return
        if mirror:
            raise InputError("--mirror", ",".join(mirror), "a solid run (2D pictures are not mirrored)")
        if animated:
            info = animate(folder, field=field, out=out, scale=scale, size=size, show_edges=edges,
                                     value_range=value_range, clip=clip, fps=fps)
        else:
            info = render(folder, time=time, field=field, out=out, scale=scale, size=size, show_edges=edges,
                          value_range=value_range, clip=clip)
    except IcritError as exc:
        raise click.ClickException(str(exc)) from None
    what = f"{info.frames} snapshots" if animated else f"t = {info.time:.6g} s, snapshot {info.index}"
    colours = ""
    if info.colour_range is not None:
        colours = f"; colours {info.colour_range[0]:.4g} .. {info.colour_range[1]:.4g} (SI)"
    click.echo(f"written {info.path} ({info.field} at {what}; range {info.value_range[0]:.4g} .. "
               f"{info.value_range[1]:.4g}{colours}; {info.n_released_nodes} released nodes, "
               f"{info.n_crack_faces} crack faces, {info.n_eroded_cells} eroded cells)")


def _is_solid(folder) -> bool:
    """Whether the run in ``folder`` is a solid (3D) one (its ``analysis`` attribute; the writer
    stores 3D meshes in solid runs only)."""
    from icrit.results.files import ResultsReader

    with ResultsReader(folder) as reader:
        return reader.attrs.get("analysis") == "solid"


#: Commands added to ``icrit`` (see :data:`icrit.cli.COMMAND_MODULES`).
COMMANDS = [render_command]
