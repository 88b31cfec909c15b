"""Pictures of a run: a PNG of one field snapshot, rendered off-screen with pyvista.

``icrit render DIR [--time T] [--field NAME] [--out PNG] [--scale S] [--size WxH]``
draws the snapshot of ``DIR/results.h5`` nearest to time ``T`` (default: the
last one):

- the body coloured by a field: ``displacement`` (magnitude, the default),
  ``velocity``, ``acceleration`` (magnitudes; ``_x``/``_y`` for a component),
  ``stress_xx``, ``stress_yy``, ``stress_xy``, ``stress_tt`` (``stress`` alone is
  ``stress_xx``), ``alive``, ``criterion`` or any other stored field;
- in its deformed position: the mesh warped by ``scale`` × displacement
  (``--scale``, default 1: the true deformation; displacements of brittle
  fracture are small, so raise it to see them; no displacement snapshot: the
  undeformed mesh);
- released couples: nodes whose couple set changed since the reference, drawn
  as red dots. The reference is the ``tie`` snapshot at t = 0 when the run has one,
  otherwise "coincident nodes are tied" (every group of nodes at one position
  counts as one set at t = 0, as :func:`icrit.model.meshing.split_nodes` makes them);
  without a ``tie`` snapshot no couples are shown;
- eroded cells (``alive == 0``) removed from the body, their outline kept in grey.

Rendering is off-screen (``pyvista.OFF_SCREEN``; ``Plotter(off_screen=True)``),
so it works without a display: with VTK's EGL or OSMesa builds (the pip wheels
fall back to EGL when there is no X server), as in CI.

Examples
--------
>>> parse_field("stress"), parse_field("displacement"), parse_field("velocity_x")
(('stress', 'xx'), ('displacement', 'magnitude'), ('velocity', 'x'))
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import click
import numpy as np

from icrit.errors import IcritError, InputError, ResultsFileError, UnknownNameError

#: Nodal vector fields (2 components) and their components.
VECTOR_FIELDS = ("displacement", "velocity", "acceleration")
_VECTOR_PARTS = {"magnitude": None, "x": 0, "y": 1}

#: Colours of the overlays.
RELEASED_COLOUR = "red"
ERODED_COLOUR = "grey"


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


@dataclass(frozen=True)
class RenderInfo:
    """What a render showed."""

    #: The PNG written.
    path: Path
    #: Time of the snapshot drawn, in s.
    time: float
    #: Index of that snapshot.
    index: int
    #: The field drawn (``name`` or ``name_component``).
    field: str
    #: Smallest and largest value of the field over the drawn (live) cells or nodes.
    value_range: tuple
    #: Nodes shown as released couples.
    n_released_nodes: int
    #: Cells removed as eroded.
    n_eroded_cells: int
    #: Displacement scale used (0 when there was no displacement snapshot).
    scale: float
    #: Image size (width, height) in pixels.
    size: tuple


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


def render(folder, *, time: float | None = None, field: str = "displacement", out=None,
           scale: float = 1.0, size: tuple = (1200, 600), show_edges: bool = True) -> RenderInfo:
    """Render one snapshot of ``folder/results.h5`` to a PNG (see the module notes).

    Parameters
    ----------
    folder : path
        A run folder (or its ``results.h5``).
    time : float, optional
        Snapshot nearest to this time, in s (default: the last snapshot).
    field : str
        What colours the body (see :func:`parse_field`).
    out : path, optional
        The PNG (default ``folder/render-<field>-<index>.png``).
    scale : float
        Displacement scale of the deformed mesh (>= 0; 1: true deformation).
    size : (int, int)
        Image width and height in pixels.
    show_edges : bool
        Draw the cell edges.
    """
    from icrit.results.files import ResultsReader

    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale >= 0):
        raise InputError("--scale", scale, "a displacement scale >= 0")
    width, height = (int(v) for v in size)
    if width < 16 or height < 16:
        raise InputError("--size", size, "at least 16 x 16 pixels")
    with ResultsReader(folder) as reader:
        run = reader.read(fields=False)
        names = reader.field_names
        times = reader.snapshot_times
        if run.mesh_points is None or run.mesh_cells is None or not len(times):
            raise ResultsFileError(reader.label, "holds no field snapshots (set output.fields and "
                                                 "output.snapshots in the case)")
        index = len(times) - 1 if time is None else int(np.argmin(np.abs(times - float(time))))
        name, part = parse_field(field)
        if name not in names:
            raise UnknownNameError("field", field, names)
        values = reader.field(name, index)
        components, center = _field_layout(reader.field_attrs(name), values.shape[0] == len(run.mesh_points))
        displacement = reader.field("displacement", index) if "displacement" in names else None
        alive = reader.field("alive", index).astype(bool) if "alive" in names else None
        tie_now = reader.field("tie", index) if "tie" in names else None
        tie_reference = None
        if tie_now is not None:
            tie_reference = reader.field("tie", 0) if times[0] <= 0.0 else None
    points = run.mesh_points
    cells = run.mesh_cells
    scalar, label = _field_values(name, part, np.asarray(values), components)

    released = np.zeros(len(points), dtype=bool)
    if tie_now is not None:
        if tie_reference is None:
            from icrit.discrete.couples import coincident_tie

            sizes = _cell_sizes(points, cells)
            tie_reference = coincident_tie(points, 1e-6 * float(sizes.min()))
        released = released_nodes(tie_now, tie_reference)

    moved = points.copy()
    used_scale = 0.0
    if displacement is not None and scale > 0:
        moved = points + scale * np.asarray(displacement)
        used_scale = float(scale)
    keep = np.ones(len(cells), dtype=bool) if alive is None else alive
    n_eroded = int((~keep).sum())
    if center == "cell":
        shown = scalar[keep]
    else:
        used_nodes = np.unique(cells[keep].ravel())
        shown = scalar[used_nodes]
    value_range = (float(shown.min()), float(shown.max())) if shown.size else (math.nan, math.nan)

    out = Path(out) if out is not None else Path(folder if Path(folder).is_dir() else Path(folder).parent) / \
        f"render-{label}-{index}.png"
    _draw(out, moved, cells, keep, scalar, center, label, released, (width, height), show_edges,
          title=f"{run.case or 'run'}  t = {times[index]:.4g} s  ({label}, displacement x {used_scale:g})",
          value_range=value_range)
    released_shown = released & _node_mask(cells[keep], len(points))
    return RenderInfo(path=out, time=float(times[index]), index=index, field=label, value_range=value_range,
                      n_released_nodes=int(released_shown.sum()), n_eroded_cells=n_eroded, scale=used_scale,
                      size=(width, height))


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


def _grid(points2d, cells):
    import pyvista as pv

    points = np.column_stack([points2d, np.zeros(len(points2d))])
    cell_type = pv.CellType.QUAD if cells.shape[1] == 4 else pv.CellType.TRIANGLE
    return pv.UnstructuredGrid({cell_type: np.asarray(cells, dtype=np.int64)}, points)


def _draw(out, points2d, cells, keep, scalar, center, label, released, size, show_edges, title, value_range):
    try:
        import pyvista as pv
        import vtk
    except ImportError as exc:              # pragma: no cover - depends on the installation
        raise IcritError(f"icrit render needs pyvista ({exc}); install it with pip install 'icrit[render]'") from None
    pv.OFF_SCREEN = True
    # Off-screen on a machine without X, VTK first tries X and warns before it falls back to
    # EGL; the warning is noise here, and VTK's errors still show.
    logger = vtk.vtkLogger
    previous = logger.GetCurrentVerbosityCutoff()
    logger.SetStderrVerbosity(logger.VERBOSITY_ERROR)
    try:
        plotter = pv.Plotter(off_screen=True, window_size=list(size))
        try:
            body = _grid(points2d, cells[keep])
            if center == "cell":
                body.cell_data[label] = np.asarray(scalar[keep], dtype=float)
                plot_data = body
            else:
                full = _grid(points2d, cells)
                full.point_data[label] = np.asarray(scalar, dtype=float)
                plot_data = full.extract_cells(np.flatnonzero(keep)) if not keep.all() else full
            low, high = value_range
            if not (math.isfinite(low) and math.isfinite(high)) or high <= low:
                span = max(abs(low), abs(high), 1.0) if math.isfinite(low) else 1.0
                low, high = (low - 1e-9 * span, low + 1e-9 * span) if math.isfinite(low) else (0.0, 1.0)
            plotter.add_mesh(plot_data, scalars=label, show_edges=show_edges, edge_color="black",
                             cmap="viridis", clim=(low, high),
                             scalar_bar_args={"title": label, "vertical": True, "position_x": 0.87,
                                              "position_y": 0.1, "width": 0.06, "height": 0.8})
            if not keep.all():
                ghost = _grid(points2d, cells[~keep])
                plotter.add_mesh(ghost.extract_all_edges(), color=ERODED_COLOUR, line_width=1)
            if released.any():
                dots = pv.PolyData(np.column_stack([points2d[released], np.zeros(int(released.sum()))]))
                plotter.add_mesh(dots, color=RELEASED_COLOUR, point_size=max(4, size[1] // 60),
                                 render_points_as_spheres=True)
            plotter.add_text(title, font_size=9, position="upper_left")
            _fit_camera(plotter, points2d[np.unique(cells.ravel())], size)
            out.parent.mkdir(parents=True, exist_ok=True)
            plotter.screenshot(str(out))
        finally:
            plotter.close()
    finally:
        logger.SetStderrVerbosity(logger.ConvertToVerbosity(int(previous)))


def _fit_camera(plotter, points2d, size, body_share: float = 0.82, margin: float = 1.06):
    """Look down z at the body in parallel projection, filling the left ``body_share`` of the
    picture (the colour bar takes the right) whatever the body's aspect ratio."""
    low, high = points2d.min(axis=0), points2d.max(axis=0)
    centre = 0.5 * (low + high)
    extent = np.maximum(high - low, 1e-30)
    width, height = size
    view_aspect = body_share * width / height
    half_height = margin * max(0.5 * extent[1], 0.5 * extent[0] / view_aspect)
    # Shift the focal point right so that the body sits in the left part of the window.
    shift = (1.0 - body_share) * half_height * width / height
    focus = (centre[0] + shift, centre[1], 0.0)
    plotter.enable_parallel_projection()
    plotter.camera.focal_point = focus
    plotter.camera.position = (focus[0], focus[1], 1.0 + 10.0 * float(extent.max()))
    plotter.camera.up = (0.0, 1.0, 0.0)
    plotter.camera.parallel_scale = half_height
    plotter.reset_camera_clipping_range()


# ----------------------------------------------------------------- command line
def _parse_size(ctx, param, value):
    try:
        width, height = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"{value!r}: expected WIDTHxHEIGHT, e.g. 1200x600") from None
    return width, height


@click.command("render")
@click.argument("folder", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--time", "time", type=float, default=None, help="Snapshot nearest to this time in s (default: last).")
@click.option("--field", "field", default="displacement", show_default=True,
              help="Colouring field: displacement, velocity (magnitude or _x/_y), stress_xx/yy/xy/tt, alive, ...")
@click.option("--out", "out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="PNG to write (default: FOLDER/render-<field>-<index>.png).")
@click.option("--scale", "scale", type=float, default=1.0, show_default=True,
              help="Displacement scale of the deformed mesh (1: true deformation, 0: undeformed).")
@click.option("--size", "size", default="1200x600", show_default=True, callback=_parse_size,
              help="Image size WIDTHxHEIGHT in pixels.")
def render_command(folder, time, field, out, scale, size):
    """Render a field snapshot of the run in FOLDER to a PNG (off-screen)."""
    try:
        info = render(folder, time=time, field=field, out=out, scale=scale, size=size)
    except IcritError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(f"written {info.path} ({info.field} at t = {info.time:.6g} s, snapshot {info.index}; "
               f"range {info.value_range[0]:.4g} .. {info.value_range[1]:.4g}; "
               f"{info.n_released_nodes} released nodes, {info.n_eroded_cells} eroded cells)")


#: Commands added to ``icrit`` (see :data:`icrit.cli.COMMAND_MODULES`).
COMMANDS = [render_command]
