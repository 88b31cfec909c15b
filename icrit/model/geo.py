"""Mesh a user's gmsh ``.geo`` file into an icrit :class:`~icrit.model.mesh.Mesh`.

:func:`mesh_geo` meshes the file with the gmsh Python API, at one cell size everywhere and
smaller sizes inside chosen physical surfaces, with quadrilaterals or triangles, and returns a
mesh in metres whose groups are the file's physical groups, by name: physical surfaces become
cell groups, physical curves edge groups, physical points node groups (an unnamed physical group
is named by its number, ``"3"``). The mesh goes through a temporary ``.msh`` file and
:func:`icrit.model.meshing.read_mesh`, so its groups are handled exactly like those of a mesh file.

A ``.geo`` file is a program, not data
--------------------------------------
gmsh's ``.geo`` language runs shell commands (``System "..."``), writes files
(``Save``, ``Printf(...) > "file"``), reads any file (``Merge``, ``Include``), ends the process
(``Exit``; ``General.AbortOnError = 4`` then an ``Error``) and can build any of these from a string
(``S2N[StrCat("Sys", "tem")]``): all of this was checked to happen with gmsh 4.15 during a plain
``gmsh.merge``. Before gmsh sees a file, :func:`scan_geo` therefore reads it token by token,
the way gmsh's lexer does (comments and strings removed, so that ``// System`` or
``Printf("Save")`` are fine), and refuses every such command with its line number; the list with
the reason of each is :data:`REFUSED_COMMANDS`, plus these forms:

- ``Printf(...) > "file"`` and ``>> "file"`` (``Printf(...)`` alone prints and is fine);
- ``Delete All``, ``Delete Model`` and ``Delete Options`` (they wipe the model being meshed or
  the options icrit sets);
- ``Mesh n;`` (meshes inside the script, before icrit's size check; ``Mesh.Option = v`` is fine);
- ``Include`` of anything but a literal plain file name ending in ``.geo`` in the file's own folder
  (``Include "part.geo";``), which is then scanned the same way (no cycles, at most
  :data:`MAX_INCLUDE_DEPTH` deep, all files together at most :data:`MAX_GEO_BYTES`);
- gmsh option categories other than ``Mesh`` and ``Geometry`` and the ``Geometry`` options that
  hold shell commands (``DoubleClicked...Command``).

Where the scan could read the text differently from gmsh's lexer, it refuses instead: NUL and
other control characters (gmsh ends a comment or string at a NUL and runs what follows),
strings longer than :data:`MAX_STRING_BYTES` (gmsh cuts a string at 1023 bytes and lexes the rest
of it as code), unterminated comments and strings; a ``//`` comment ends at ``\\r`` as well as at
``\\n`` here (gmsh only ends it at ``\\n``: reading more text as code only refuses more).
gmsh then reads copies of the scanned files in a temporary folder (a final newline added where it
is missing: gmsh runs only the first statement of a last line without one), so that what it runs is
what was scanned, and anything a file could still write relative to itself lands there.

What the scan does not bound is running time: a ``For`` loop of 10⁹ turns runs for as long as it
takes, and so does gmsh's 2D meshing of some broken geometry. A surface whose curves cross or touch
each other (corners of a curve loop in the wrong order, a hole through the outline) made gmsh 4.15
loop for over ten minutes with every 2D algorithm; :func:`mesh_geo` refuses such surfaces from their
1D mesh before meshing them, but nothing in this process can interrupt gmsh once it loops (not even
Ctrl-C: it runs without its signal handlers). Files from untrusted sources need a time limit around
the whole process.
"""

from __future__ import annotations

import math
import re
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import NoReturn

import numpy as np

from icrit.budget import check_cells
from icrit.errors import InputError, UnknownNameError
from icrit.model.mesh import Mesh
from icrit.model.meshing import _GmshSession, read_mesh

#: Largest .geo file accepted, in bytes (its included files counted in): geometry scripts are a few
#: kB; a larger file is far more likely a mesh or CAD export given the wrong suffix.
MAX_GEO_BYTES = 1_000_000

#: Longest string literal accepted, in bytes. gmsh's lexer stops a string at 1023 bytes and lexes
#: the rest of it as code, which a scan that sees one string would not check.
MAX_STRING_BYTES = 1000

#: Deepest chain of ``Include`` files accepted.
MAX_INCLUDE_DEPTH = 8

#: Words of the .geo language refused anywhere outside comments and strings, with what they do.
#: Sources: gmsh's lexer and grammar (``src/parser/Gmsh.l``, ``Gmsh.y``: the ``Command`` rule,
#: ``Printf``, ``Delete``, the option assignments) and its option table (``DefaultOptions.h``).
REFUSED_COMMANDS: dict[str, str] = {
    # run programs
    "System": "runs a shell command",
    "SystemCall": "runs a shell command",
    "NonBlockingSystemCall": "runs a shell command",
    "OnelabRun": "runs a ONELAB client program",
    "Plugin": "runs a post-processing plugin (several write files)",
    "SendToServer": "sends a view to a server socket",
    # write files
    "Save": "writes a file",
    "Print": "writes an image file (or sets the Print options it uses)",
    "CreateDir": "creates a folder",
    "AdaptMesh": "meshes and writes meshAdapt-*.msh files in the working folder",
    # read other files or the environment
    "Merge": "reads another file",
    "MergeWithBoundingBox": "reads another file",
    "ShapeFromFile": "reads a CAD file",
    "ListFromFile": "reads numbers from a file",
    "FileExists": "probes the file system",
    "GetEnv": "reads the process environment",
    # end or stall the process
    "Exit": "ends the process",
    "Sleep": "stalls the process",
    # escape this scan, or change what icrit meshes
    "StringToName": "turns a string into a command or option name, which no scan of the text can check",
    "S2N": "turns a string into a command or option name, which no scan of the text can check",
    "NewModel": "replaces the model being meshed",
    "Homology": "adds physical groups computed while meshing",
    "Cohomology": "adds physical groups computed while meshing",
    "Betti": "adds physical groups computed while meshing",
    # option categories other than Mesh and Geometry
    "General": "sets General options (General.AbortOnError = 4 ends the process at the next error, "
               "General.LogFileName writes a file)",
    "Solver": "sets the programs ONELAB runs",
    "PostProcessing": "sets post-processing options",
    "View": "makes post-processing views or sets their options (Save View writes files)",
}

#: ``Geometry`` options holding shell commands (run by the gmsh app on a double click).
_COMMAND_OPTION = re.compile(r"DoubleClicked\w*Command")

#: Words that ``Delete`` must not be followed by.
_REFUSED_DELETES = {"All": "wipes the model being meshed", "Model": "wipes the model being meshed",
                    "Options": "resets the options icrit sets"}

#: One token of gmsh's lexer (``src/parser/Gmsh.l``), tried in this order at each position:
#: whitespace, the openings of comments and strings, numbers, names, any other character.
_TOKEN = re.compile(r"""
    (?P<space>[ \t\n\r\f]+)
  | (?P<block>/\*)
  | (?P<line>//)
  | (?P<quote>["'])
  | (?P<number>[0-9]+\.[0-9]*(?:[Ee][-+]?[0-9]+)?|[0-9]*\.[0-9]+(?:[Ee][-+]?[0-9]+)?|[0-9]+[Ee][-+]?[0-9]+|[0-9]+)
  | (?P<name>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<op>.)
""", re.VERBOSE | re.DOTALL)

#: Characters gmsh's lexer could read differently from this scan (NUL ends its comments and
#: strings early; the others are no whitespace to it): refused.
_CONTROL = re.compile(r"[\x00-\x08\x0b\x0e-\x1f\x7f]")

#: A plain file name for ``Include``: no folder part, no leading dot.
_PLAIN_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]*\.geo")

#: Cells per (cell size)² of area, to estimate a mesh before it is made: one square per h² for
#: quads, one equilateral triangle (area √3/4·h²) per 0.433·h² for triangles.
_CELLS_PER_H2 = {"quad": 1.0, "tri": 4.0 / math.sqrt(3.0)}


@dataclass(frozen=True)
class _Token:
    kind: str          # "name", "string", "number" or "op"
    text: str          # the name, the string's content, the number or the character
    pos: int           # offset in the file's text


@dataclass
class GeoScan:
    """What :func:`scan_geo` found in an accepted file.

    Attributes
    ----------
    files : dict of str to bytes
        The file and every file it includes, by file name, byte for byte as scanned.
    options : set of str
        The gmsh options the files may set (``"Mesh.Algorithm"``, ...).
    """

    files: dict[str, bytes]
    options: set[str]


# ------------------------------------------------------------------ scanning
def _line(text: str, pos: int) -> int:
    return text.count("\n", 0, pos) + 1


def _tokens(text: str, refuse) -> list[_Token]:
    """The tokens of a .geo text, as gmsh's lexer splits it; ``refuse(pos, why)`` raises."""
    bad = _CONTROL.search(text)
    if bad:
        refuse(bad.start(), f"control character {bad.group()!r}, which gmsh could read differently "
                            "from this check")
    tokens = []
    pos, end = 0, len(text)
    while pos < end:
        match = _TOKEN.match(text, pos)
        assert match is not None            # the last alternative matches any character
        kind = match.lastgroup
        if kind == "space":
            pos = match.end()
        elif kind == "block":
            close = text.find("*/", pos + 2)
            if close < 0:
                refuse(pos, "a /* comment that is never closed")
            pos = close + 2
        elif kind == "line":
            # gmsh ends a // comment at \n only; ending it at \r too reads more text as code,
            # which can only refuse more.
            stops = [i for i in (text.find("\n", pos), text.find("\r", pos)) if i >= 0]
            pos = min(stops) if stops else end
        elif kind == "quote":
            quote = match.group()
            close = text.find(quote, pos + 1)   # gmsh has no escapes: the next quote ends it
            if close < 0:
                refuse(pos, "a string that is never closed")
            content = text[pos + 1:close]
            if len(content.encode()) > MAX_STRING_BYTES:
                refuse(pos, f"a string of more than {MAX_STRING_BYTES} bytes (gmsh cuts strings at 1023 "
                            "bytes and reads the rest as commands)")
            tokens.append(_Token("string", content, pos))
            pos = close + 1
        else:
            tokens.append(_Token(str(kind), match.group(), pos))
            pos = match.end()
    return tokens


def _is_op(token: _Token | None, char: str) -> bool:
    return token is not None and token.kind == "op" and token.text == char


def _closing_parens(tokens: list[_Token]) -> dict[int, int]:
    """Index of the matching ``)`` of each ``(`` that is closed, by the index of the ``(``."""
    closing, open_ = {}, []
    for i, token in enumerate(tokens):
        if _is_op(token, "("):
            open_.append(i)
        elif _is_op(token, ")") and open_:
            closing[open_.pop()] = i
    return closing


def scan_geo(path, *, field: str = "mesh.file") -> GeoScan:
    """Check a .geo file (and the files it includes) before gmsh runs it.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.geo`` file.
    field : str
        What errors name as the source of the file (a case key).

    Returns
    -------
    GeoScan
        The bytes of every file to give gmsh and the options the files may set.

    Raises
    ------
    InputError
        A missing file, not a ``.geo``, over :data:`MAX_GEO_BYTES`, not UTF-8 text, or a refused
        command (the message names it, its file and line, and why it is refused).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> geo = folder / "plate.geo"
    >>> _ = geo.write_text('// System "x" in a comment is fine\\nPrintf("Save");\\nMesh.Algorithm = 8;\\n')
    >>> sorted(scan_geo(geo).options)
    ['Mesh.Algorithm']
    >>> _ = geo.write_text('Point(1) = {0, 0, 0};\\nSystem "echo hello";\\n')
    >>> scan_geo(geo)
    Traceback (most recent call last):
    ...
    icrit.errors.InputError: mesh.file = '...plate.geo' is not allowed: expected a .geo file without \
commands that run programs, touch other files or end the process: line 2 has System (runs a shell command)
    >>> import shutil; shutil.rmtree(folder)
    """
    path = Path(path)
    files: dict[str, bytes] = {}
    options: set[str] = set()
    _scan_file(path, field, path, files, options, chain=())
    return GeoScan(files, options)


def _scan_file(path: Path, field: str, top: Path, files: dict[str, bytes], options: set[str],
               chain: tuple[str, ...]) -> None:
    shown = str(top)

    def refuse(why: str) -> NoReturn:
        raise InputError(field, shown, why)

    if not path.is_file():
        refuse("an existing .geo file" if not chain else f"an existing file for Include {path.name!r} "
               f"(in {chain[-1]})")
    if path.suffix.lower() != ".geo":
        refuse("a gmsh .geo file (the name ends in .geo)")
    room = MAX_GEO_BYTES - sum(len(b) for b in files.values())
    with open(path, "rb") as stream:
        raw = stream.read(room + 1)         # no more than that: the file could be huge or growing
    if len(raw) > room:
        refuse(f"a .geo file of at most {MAX_GEO_BYTES} bytes, its included files counted in "
               f"({path.name} makes more)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        refuse(f"UTF-8 text ({path.name} has a byte {raw[exc.start]:#04x} at offset {exc.start})")
    files[path.name] = raw
    where = f"{path.name} line" if chain else "line"

    def refuse_at(pos: int, what: str) -> NoReturn:
        refuse("a .geo file without commands that run programs, touch other files or end the process: "
               f"{where} {_line(text, pos)} has {what}")

    tokens = _tokens(text, refuse_at)
    closing_paren = _closing_parens(tokens)
    for i, token in enumerate(tokens):
        if token.kind != "name":
            continue
        word = token.text
        after = tokens[i + 1] if i + 1 < len(tokens) else None
        if word in REFUSED_COMMANDS:
            refuse_at(token.pos, f"{word} ({REFUSED_COMMANDS[word]})")
        if _COMMAND_OPTION.fullmatch(word):
            refuse_at(token.pos, f"{word} (an option holding a shell command)")
        if word == "Delete" and after is not None and after.kind == "name" and after.text in _REFUSED_DELETES:
            refuse_at(token.pos, f"Delete {after.text} ({_REFUSED_DELETES[after.text]})")
        if word == "Mesh" and not (_is_op(after, ".") or _is_op(after, "[")):
            refuse_at(token.pos, "Mesh as a command (meshing is icrit's: the mesh sizes and the size "
                                 "check come from the case)")
        if word in ("Mesh", "Geometry") and _is_op(after, ".") and i + 2 < len(tokens):
            options.add(f"{word}.{tokens[i + 2].text}")
        if word == "Printf" and _is_op(after, "("):
            closing = closing_paren.get(i + 1, len(tokens))
            if closing + 1 < len(tokens) and _is_op(tokens[closing + 1], ">"):
                refuse_at(tokens[closing + 1].pos, "Printf(...) > file (writes a file)")
        if word == "Include":
            name = after.text if after is not None and after.kind == "string" else None
            end = tokens[i + 2] if i + 2 < len(tokens) else None
            if name is None or not _is_op(end, ";"):
                refuse_at(token.pos, 'Include of something else than a literal file name (Include "part.geo";)')
            assert name is not None
            if not _PLAIN_NAME.fullmatch(name) or ".." in name:
                refuse_at(token.pos, f"Include {name!r}: only a plain .geo file name in the same folder "
                                     "is allowed (no folder, no leading dot)")
            included = path.parent / name
            if included.is_symlink() or (included.exists() and included.resolve().parent != path.parent.resolve()):
                refuse_at(token.pos, f"Include {name!r}: a symbolic link (only plain files in the same folder)")
            if name in files or name in chain or name == path.name:
                refuse_at(token.pos, f"Include {name!r} a second time (a cycle, or the same file twice)")
            if len(chain) + 1 > MAX_INCLUDE_DEPTH:
                refuse_at(token.pos, f"Include {name!r} deeper than {MAX_INCLUDE_DEPTH} files")
            _scan_file(included, field, top, files, options, chain + (path.name,))


# ------------------------------------------------------------------ meshing
def _positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(value) or value <= 0:
        raise InputError(name, value, "a finite number > 0")
    return float(value)


def _gmsh_errors(gmsh, start: int, folder: Path, original: Path) -> tuple[list[str], int]:
    """gmsh's error lines logged since message ``start``, with the temporary folder's name put
    back to the user's, and the new message count."""
    messages = gmsh.logger.get()
    errors = [m.replace(str(folder), str(original.parent)) for m in messages[start:] if m.startswith("Error")]
    return errors, len(messages)


def _surface_problems(gmsh, cell_type: str) -> str:
    """What is wrong with the 2D mesh gmsh made for ``cell_type`` ("" when nothing)."""
    types = {int(t) for t in gmsh.model.mesh.getElementTypes(2)}
    wanted = 3 if cell_type == "quad" else 2          # gmsh element types: 2 triangle, 3 quadrangle
    if not types:
        return "no 2D cells"
    if types - {wanted}:
        names = {2: "triangles", 3: "quadrangles"}
        return "also " + ", ".join(names.get(t, f"gmsh element type {t}") for t in sorted(types - {wanted}))
    if cell_type == "quad":
        node_tags, coords, _ = gmsh.model.mesh.getNodes()
        index = np.zeros(int(node_tags.max()) + 1, dtype=np.int64)
        index[node_tags.astype(np.int64)] = np.arange(len(node_tags))
        xy = coords.reshape(-1, 3)[:, :2]
        _, quad_nodes = gmsh.model.mesh.getElementsByType(3)
        corners = xy[index[quad_nodes.astype(np.int64)].reshape(-1, 4)]
        edges = np.roll(corners, -1, axis=1) - corners
        following = np.roll(edges, -1, axis=1)
        turn = edges[..., 0] * following[..., 1] - edges[..., 1] * following[..., 0]
        # Convex: every corner turns the same way (gmsh orients a surface's cells alike, either way).
        bad = int(np.count_nonzero(~(np.all(turn > 0, axis=1) | np.all(turn < 0, axis=1))))
        if bad:
            return f"{bad} non-convex quadrangles"
    return ""


def _first_crossing(xy: np.ndarray, ends: np.ndarray) -> int | None:
    """A segment ``xy[ends[i]]`` that crosses or touches another one they share no node with (or
    None): each passes strictly between the ends of the other, or an end of one lies on the other
    (two distinct nodes at one place included).

    Segments are hashed into a grid of cells about two median segment lengths wide and only the
    segments of one cell are compared; the few much longer segments are compared with all.
    """
    n = len(ends)
    if n < 2:
        return None
    a, b = xy[ends[:, 0]], xy[ends[:, 1]]
    length = np.linalg.norm(b - a, axis=1)
    cell = 2.0 * max(float(np.median(length)), 1e-300)
    lo = np.floor(np.minimum(a, b) / cell)
    span = np.floor(np.maximum(a, b) / cell) - lo + 1
    short = np.flatnonzero(span.prod(axis=1) <= 16)
    long_ = np.setdiff1d(np.arange(n), short)
    # One entry per (grid cell, short segment), sorted by cell.
    counts = span[short].prod(axis=1).astype(np.int64)
    owner = np.repeat(short, counts)
    k = np.arange(len(owner)) - np.repeat(np.cumsum(counts) - counts, counts)
    nx = span[owner, 0].astype(np.int64)
    ix = lo[owner, 0] + k % nx
    iy = lo[owner, 1] + k // nx
    order = np.lexsort((iy, ix))
    owner, ix, iy = owner[order], ix[order], iy[order]
    pairs_i, pairs_j = [], []
    for step in range(1, len(owner)):
        same = (ix[step:] == ix[:-step]) & (iy[step:] == iy[:-step])
        if not same.any():
            break                                # sorted by cell: no cell holds step + 1 entries
        pairs_i.append(owner[:-step][same])
        pairs_j.append(owner[step:][same])
    for i in long_:
        pairs_i.append(np.full(n, i))
        pairs_j.append(np.arange(n))
    if not pairs_i:
        return None
    i, j = np.concatenate(pairs_i), np.concatenate(pairs_j)
    # Neighbours along a curve meet at their shared node: that is no defect.
    share = (ends[i, 0] == ends[j, 0]) | (ends[i, 0] == ends[j, 1]) | \
            (ends[i, 1] == ends[j, 0]) | (ends[i, 1] == ends[j, 1]) | (i == j)
    i, j = i[~share], j[~share]
    tol = 1e-9 * cell

    def side(p, q, r):
        """Signed distance of r from the line p -> q."""
        d = q - p
        return (d[:, 0] * (r[:, 1] - p[:, 1]) - d[:, 1] * (r[:, 0] - p[:, 0])) / np.maximum(
            np.hypot(d[:, 0], d[:, 1]), 1e-300)

    def on(p, q, r, distance):
        """r lies on the segment p-q (within tol)."""
        d = q - p
        t = ((r - p) * d).sum(axis=1) / np.maximum((d * d).sum(axis=1), 1e-300)
        slack = tol / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-300)
        return (abs(distance) <= tol) & (t >= -slack) & (t <= 1 + slack)

    ai, bi, aj, bj = a[i], b[i], a[j], b[j]
    s1, s2, s3, s4 = side(ai, bi, aj), side(ai, bi, bj), side(aj, bj, ai), side(aj, bj, bi)
    bad = ((s1 * s2 < 0) & (s3 * s4 < 0)) | on(ai, bi, aj, s1) | on(ai, bi, bj, s2) | \
        on(aj, bj, ai, s3) | on(aj, bj, bi, s4)
    hits = np.flatnonzero(bad)
    return int(i[hits[0]]) if len(hits) else None


def _boundary_crossing(gmsh, surfaces: list[int]) -> tuple[int, np.ndarray] | None:
    """A surface whose boundary and embedded curves cross or touch each other, and where (from the
    1D mesh)."""
    node_tags, coords, _ = gmsh.model.mesh.getNodes()
    if not len(node_tags):
        return None
    index = np.zeros(int(node_tags.max()) + 1, dtype=np.int64)
    index[node_tags.astype(np.int64)] = np.arange(len(node_tags))
    xy = coords.reshape(-1, 3)[:, :2]
    for s in surfaces:
        curves = {abs(t) for d, t in gmsh.model.getBoundary([(2, s)], combined=False, oriented=False) if d == 1}
        curves |= {t for d, t in gmsh.model.mesh.getEmbedded(2, s) if d == 1}
        segments = []
        for c in sorted(curves):
            for etype, _, nodes in zip(*gmsh.model.mesh.getElements(1, c), strict=True):
                if int(etype) == 1:              # 2-node lines
                    segments.append(index[nodes.astype(np.int64)].reshape(-1, 2))
        if not segments:
            continue
        ends = np.concatenate(segments)
        hit = _first_crossing(xy, ends)
        if hit is not None:
            return s, xy[ends[hit]].mean(axis=0)
    return None


def mesh_geo(path, *, size: float, region_sizes: dict | None = None, cell_type: str = "quad",
             unit: float = 1.0, field: str = "mesh.file") -> Mesh:
    """Mesh a gmsh ``.geo`` file; the groups of the mesh are its physical groups.

    The file is checked by :func:`scan_geo` before gmsh runs it, then merged into a private gmsh
    model and meshed in 2D at cell size ``size``, ``region_sizes[name]`` inside the named physical
    surfaces (a gmsh ``Constant`` field on their surfaces, under a ``Min`` field with the
    uniform size: where sizes meet, the smaller wins). A point size given in the file that is
    smaller still wins along the curves through that point, as gmsh takes the minimum; inside the
    surfaces the fields alone set the size (``Mesh.MeshSizeExtendFromBoundary = 0``), so that the
    sizes asked for hold where they are asked for. The fields replace any background field of the
    file; the options icrit needs (first order, no partitions, sizes, algorithms, the output format)
    are set after the file, over what it set.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.geo`` file, with at least one ``Physical Surface``. Only surfaces in a physical
        surface are part of the mesh (gmsh's rule for saving meshes).
    size : float
        Cell size everywhere, in metres (> 0).
    region_sizes : dict of str to float, optional
        ``{physical surface name: cell size in metres}``, a (smaller) size inside those surfaces
        and on their boundary; a size larger than ``size`` has no effect.
    cell_type : {"quad", "tri"}
        ``"quad"``: all quadrilaterals (gmsh's blossom full-quad recombination; where it leaves a
        triangle or a non-convex quad, the mesh is made again at twice the size and every cell split
        into quads, which leaves quads only); ``"tri"``: linear triangles (quads a file recombines
        are split).
    unit : float
        Length of the file's unit in metres: 1e-3 for a file written in mm. The returned mesh is
        in metres.
    field : str
        What errors name as the source of the file (a case key).

    Returns
    -------
    Mesh
        First order, all ``cell_type`` cells, counter-clockwise; ``cell_groups`` from the physical
        surfaces, ``edge_groups`` from the physical curves (body on the left), ``node_groups``
        from the physical points.

    Raises
    ------
    InputError
        Refused by :func:`scan_geo`; gmsh errors reading or meshing the file (its error lines are in
        the message); no physical surface; a 3D or non-planar geometry; a surface whose curves cross
        or touch each other (gmsh would loop for ever on it); a mesh too large for the
        memory (see :func:`icrit.budget.check_cells`, estimated from the surfaces' bounding boxes);
        a bad ``size``, ``region_sizes``, ``cell_type`` or ``unit``.
    UnknownNameError
        A name of ``region_sizes`` that is no physical surface of the file.

    Notes
    -----
    The cells are estimated before meshing from the bounding box of each surface over its cell
    size squared (point sizes of the file are not counted) and refused by
    :func:`icrit.budget.check_cells` when they could not fit in memory.

    gmsh runs in a session of its own (:class:`icrit.model.meshing._GmshSession`), finalised even
    on error. Called inside a gmsh session of the caller, it meshes in a model of its own and puts
    back the current model, the options it or the file set, and removes the file's new parser
    variables (a ``SetFactory`` of the file stays in effect for the caller's next ``.geo``, and gmsh's
    logger, which it reads, is stopped afterwards).

    Examples
    --------
    A 2 mm × 1 mm plate written in mm, finer in its left half:

    >>> import pathlib, tempfile
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (folder / "plate.geo").write_text('''
    ... Point(1) = {0, 0, 0}; Point(2) = {1, 0, 0}; Point(3) = {2, 0, 0};
    ... Point(4) = {2, 1, 0}; Point(5) = {1, 1, 0}; Point(6) = {0, 1, 0};
    ... Line(1) = {1, 2}; Line(2) = {2, 3}; Line(3) = {3, 4}; Line(4) = {4, 5};
    ... Line(5) = {5, 6}; Line(6) = {6, 1}; Line(7) = {2, 5};
    ... Curve Loop(1) = {1, 7, 5, 6}; Plane Surface(1) = {1};
    ... Curve Loop(2) = {2, 3, 4, -7}; Plane Surface(2) = {2};
    ... Physical Surface("fine") = {1}; Physical Surface("coarse") = {2};
    ... Physical Curve("bottom") = {1, 2};
    ... ''')
    >>> mesh = mesh_geo(folder / "plate.geo", size=0.25e-3, region_sizes={"fine": 0.1e-3}, unit=1e-3)
    >>> mesh.cell_type, sorted(mesh.cell_groups), sorted(mesh.edge_groups)
    ('quad', ['coarse', 'fine'], ['bottom'])
    >>> round(float(mesh.cell_areas().sum()) * 1e6, 9)        # mm²
    2.0
    >>> fine, coarse = (len(mesh.cell_groups[k]) for k in ("fine", "coarse"))
    >>> bool(fine > 2 * coarse)
    True
    >>> import shutil; shutil.rmtree(folder)
    """
    size = _positive("mesh.size", size)
    unit = _positive("mesh.unit", unit)
    if cell_type not in _CELLS_PER_H2:
        raise InputError("mesh.cell", cell_type, "'quad' or 'tri'")
    regions = {str(name): _positive(f"mesh.region_sizes[{name!r}]", value)
               for name, value in dict(region_sizes or {}).items()}
    path = Path(path)
    scan = scan_geo(path, field=field)
    shown = str(path)

    with tempfile.TemporaryDirectory(prefix="icrit-geo-") as tmp:
        folder = Path(tmp)
        # gmsh reads copies of what was scanned: the files cannot change between the scan and the
        # parse, and paths relative to the file point into this folder. A final newline is added
        # where it is missing: gmsh stops reading at the end of the file, so of a last line without
        # one it runs the first statement only.
        for name, raw in scan.files.items():
            (folder / name).write_bytes(raw if raw.endswith(b"\n") else raw + b"\n")
        mesh_file = folder / "icrit-mesh.msh"
        _mesh_in_gmsh(folder / path.name, mesh_file, path, scan, size=size / unit,
                      regions={k: v / unit for k, v in regions.items()}, cell_type=cell_type,
                      field=field, shown=shown, unit=unit)
        mesh = read_mesh(mesh_file, field=field)
    if unit != 1.0:
        mesh = replace(mesh, points=mesh.points * unit)
    return mesh


def _mesh_in_gmsh(geo: Path, mesh_file: Path, original: Path, scan: GeoScan, *, size: float, regions: dict,
                  cell_type: str, field: str, shown: str, unit: float) -> None:
    """Merge, mesh and write the mesh of ``geo``; sizes in the file's units."""
    with _GmshSession() as session:
        gmsh = session.gmsh
        # Options the file sets would outlive it in a caller's gmsh session: remember them.
        restore_strings = {}
        if not session.owner:
            for option in scan.options:
                try:
                    session.changed_options.setdefault(option, gmsh.option.getNumber(option))
                except Exception:
                    try:
                        restore_strings[option] = gmsh.option.getString(option)
                    except Exception:
                        pass                    # not an option: the file's own error, reported below
        names_before = set(gmsh.parser.getNames()) if not session.owner else set()
        gmsh.logger.start()
        try:
            _merge_and_mesh(session, geo, mesh_file, original, size=size, regions=regions,
                            cell_type=cell_type, field=field, shown=shown, unit=unit)
        except Exception as exc:
            if type(exc) is not Exception:      # gmsh raises plain Exceptions; anything else is ours
                raise
            errors, _ = _gmsh_errors(gmsh, 0, geo.parent, original)
            detail = "; ".join(errors[-5:]) or str(exc)
            raise InputError(field, shown, f"a .geo file gmsh can mesh (gmsh: {detail})") from None
        finally:
            gmsh.logger.stop()
            if not session.owner:
                for option, value in restore_strings.items():
                    gmsh.option.setString(option, value)
                for name in set(gmsh.parser.getNames()) - names_before:
                    gmsh.parser.clear(name)


def _merge_and_mesh(session, geo: Path, mesh_file: Path, original: Path, *, size: float, regions: dict,
                    cell_type: str, field: str, shown: str, unit: float) -> None:
    gmsh = session.gmsh
    folder = geo.parent
    seen = 0

    def fail(stage: str, errors: list[str], exc: Exception | None = None) -> NoReturn:
        detail = "; ".join(errors[:5]) or (str(exc) if exc is not None else "no message")
        raise InputError(field, shown, f"a .geo file gmsh can {stage} (gmsh: {detail})")

    # A parse error thrown as an exception (General.AbortOnError = 2, the API's default) leaves
    # gmsh's lexer with the rest of the file in its buffer: every later .geo parse in this process
    # then fails with "line 0: syntax error". Without the throw the parser finishes and flushes.
    session.set_number("General.AbortOnError", 0)
    try:
        gmsh.merge(str(geo))
    except Exception as exc:
        errors, seen = _gmsh_errors(gmsh, seen, folder, original)
        fail("read", errors, exc)
    errors, seen = _gmsh_errors(gmsh, seen, folder, original)
    if errors:
        fail("read", errors)
    # From here on an error is an exception again: nothing below goes through the parser.
    session.set_number("General.AbortOnError", 2)

    model = gmsh.model
    volumes = model.getEntities(3)
    if volumes:
        raise InputError(field, shown, f"a 2D geometry (the file makes {len(volumes)} "
                                       f"volume{'s' if len(volumes) > 1 else ''})")
    surfaces = [tag for _, tag in model.getEntities(2)]
    if not model.getPhysicalGroups(2):
        raise InputError(field, shown, 'define Physical Surface("name") = {...}: icrit fractures, loads and '
                                       'supports attach to named groups')
    # Planar: the points of the geometry, not its bounding box (OpenCASCADE's adds a tolerance).
    corners = np.array([model.getValue(0, tag, []) for _, tag in model.getEntities(0)]).reshape(-1, 3)
    if len(corners):
        extent = max(float(np.ptp(corners[:, :2], axis=0).max()), 1e-300)
        z_span = float(np.ptp(corners[:, 2]))
        if z_span > 1e-9 * extent:
            raise InputError(field, shown, f"a plane geometry in z = const (the points' z spans {z_span:.6g})")

    # Unnamed physical groups are named by their number, so that every group reaches the Mesh.
    for dim in (0, 1, 2):
        for _, tag in model.getPhysicalGroups(dim):
            if not model.getPhysicalName(dim, tag):
                model.setPhysicalName(dim, tag, str(tag))
    surface_groups = {model.getPhysicalName(2, tag): [int(s) for s in model.getEntitiesForPhysicalGroup(2, tag)]
                      for _, tag in model.getPhysicalGroups(2)}
    for name in regions:
        if name not in surface_groups:
            raise UnknownNameError(f"physical surface of {shown}", name, surface_groups)

    # The size of each surface, for the estimate: the smallest of the sizes that apply to it.
    surface_size = dict.fromkeys(surfaces, size)
    for name, region_size in regions.items():
        for s in surface_groups[name]:
            surface_size[s] = min(surface_size[s], region_size)
    estimate = 0.0
    for s in surfaces:
        x0, y0, _, x1, y1, _ = model.getBoundingBox(2, s)
        estimate += (x1 - x0) * (y1 - y0) / surface_size[s] ** 2
    # check_cells says "lower <keys>": name what lowers the resolution.
    check_cells(estimate * _CELLS_PER_H2[cell_type], "the resolution (raise mesh.size and the region sizes)")

    fields = model.mesh.field
    uniform = fields.add("MathEval")
    fields.setString(uniform, "F", repr(size))
    size_fields = [uniform]
    for name, region_size in regions.items():
        constant = fields.add("Constant")
        fields.setNumbers(constant, "SurfacesList", surface_groups[name])
        fields.setNumber(constant, "VIn", region_size)      # VOut keeps gmsh's "no size" (1e22)
        size_fields.append(constant)
    smallest = fields.add("Min")
    fields.setNumbers(smallest, "FieldsList", size_fields)
    fields.setAsBackgroundMesh(smallest)

    # Over whatever the file set: what icrit's mesh needs and what the written file must be.
    own = {
        "Mesh.ElementOrder": 1, "Mesh.SecondOrderLinear": 0,     # split cells put new nodes on curves
        "Mesh.MeshSizeFactor": 1, "Mesh.MeshSizeMin": 0, "Mesh.MeshSizeMax": 1e22,
        "Mesh.MeshSizeFromPoints": 1, "Mesh.MeshSizeFromCurvature": 0, "Mesh.MeshSizeExtendFromBoundary": 0,
        "Mesh.MeshOnlyVisible": 0, "Mesh.MeshOnlyEmpty": 0, "Mesh.NbPartitions": 0,
        "Mesh.MshFileVersion": 4.1, "Mesh.Binary": 0, "Mesh.SaveAll": 0, "Mesh.SaveParametric": 0,
        "Mesh.ScalingFactor": 1, "Mesh.PartitionSplitMeshFiles": 0,
        "Mesh.SubdivisionAlgorithm": 0,
    }
    if cell_type == "quad":
        own.update({"Mesh.Algorithm": 8,                    # frontal-Delaunay for quads
                    "Mesh.RecombineAll": 1, "Mesh.RecombinationAlgorithm": 3})   # blossom full-quad
    else:
        own.update({"Mesh.Algorithm": 6, "Mesh.RecombineAll": 0})                # frontal-Delaunay
    for option, value in own.items():
        session.set_number(option, value)

    def generate() -> str:
        nonlocal seen
        try:
            model.mesh.generate(2)
        except Exception as exc:
            errors, seen = _gmsh_errors(gmsh, seen, folder, original)
            return "gmsh: " + ("; ".join(errors[:5]) or str(exc))
        if cell_type == "tri" and 3 in list(model.mesh.getElementTypes(2)):
            model.mesh.splitQuadrangles(1.0)     # quads of a file's own Recombine: split them all
        return _surface_problems(gmsh, cell_type)

    # gmsh's 2D algorithms can loop for ever on a surface whose curves cross (a curve loop with
    # its points in the wrong order, a hole through the outline), and nothing interrupts them in
    # this process: such surfaces are refused from their 1D mesh first.
    model.mesh.generate(1)
    crossing = _boundary_crossing(gmsh, surfaces)
    if crossing is not None:
        s, (x, y) = crossing
        raise InputError(field, shown, f"surfaces whose curves do not cross: the curves of surface {s} cross or "
                                       f"touch near ({x:.6g}, {y:.6g}) in the file's coordinates (gmsh cannot "
                                       "mesh it)")

    problem = generate()
    if problem and cell_type == "quad":
        # Blossom full-quad can leave a triangle or a bad quad. Subdivision splits every cell of a
        # recombined mesh into quads (a triangle into 3, a quad into 4), so it leaves quads only;
        # it halves the cells, hence the doubled sizes.
        model.mesh.clear()
        session.set_number("Mesh.RecombinationAlgorithm", 1)   # blossom
        session.set_number("Mesh.SubdivisionAlgorithm", 1)     # all quadrangles
        session.set_number("Mesh.MeshSizeFactor", 2)
        problem = generate()
    if problem:
        raise InputError(field, shown, f"a .geo file gmsh can mesh with {cell_type} cells at size "
                                       f"{size * unit:.6g} m ({problem}); try another mesh.size or cell type")
    gmsh.write(str(mesh_file))
