"""Contact between an impactor and its target: kinematic, frictionless, node-to-segment (node-to-face in 3D).

A :class:`Contact` names a *master* surface (boundary edges of one body, e.g. the
impactor) and the *slave* nodes of the other body that may touch it (for an
eroding target: all its nodes, since erosion exposes interior nodes). Backends
with the ``"contact"`` feature enforce it; the numpy backend does so with
:class:`icrit.adapters._contact.ContactPass`, whose algorithm is described here.

Algorithm (forward increment, in the style of explicit codes)
-------------------------------------------------------------
After each kernel pass the state is u_{n+1}, v_{n+½}, a_{n+1}. For the slave
nodes and the master surface nodes the position of the next substep is predicted,

    x_{n+2} = X + u_{n+1} + Δt (v_{n+½} + Δt a_{n+1}),

which is exactly where the next substep puts them unless a force is added.

1. *Search.* A bounding box of the master surface (current and predicted
   positions, widened by one master edge length) filters the slave nodes; the
   rest are matched against the master edges through a uniform grid, each node
   against the edges near the segment it sweeps, so the cost grows with the
   number of nodes near the impactor, not with the target.
2. *Contact face.* A slave node is in contact with a master edge when its
   predicted position lies behind the edge's predicted line (signed distance
   h_{n+2} < 0), its projection falls on the edge, and it is now in front of that
   line (h_{n+1} >= -tolerance × edge length). Of several such edges the one it
   crosses last, the largest h_{n+1}⁺ / (h_{n+1}⁺ − h_{n+2}), is taken: the face
   it enters through (near a convex corner, the latest crossing of the face lines
   is the entry into the body); ties (nodes sitting on the surface) go to the
   edge the node is most in front of. A node that projects onto no edge but whose
   predicted closest feature is a vertex it lies behind (by the vertex
   pseudo-normal, the sum of the two edge normals) meets that vertex, pushed
   towards it: the wedge behind a concave vertex. The sweep from the current to
   the predicted position is part of the search, so a node that would cross the
   surface within a substep is found however fast it moves. Master edges on a
   symmetry plane or on the axis r = 0 (both nodes held normal to the edge) are no
   surface, since the body continues across by symmetry: a slave node on that
   plane meets the edge leaving it alone, or its end vertex, pushed along the
   plane (without this, a node held on the plane and lying on the master's
   plane edge would count as on the surface, never inside, and be missed).
3. *Forces.* With the normal n and segment coordinate ξ of a frame, a force λ n
   on the slave and −(1 − ξ) λ n, −ξ λ n on the two master nodes shift the
   predicted gap by Δt² λ w, w = Σ c_k² (n ⊙ n)·m_k⁻¹ over the free degrees of
   freedom of the sites involved (c_k = 1, −(1 − ξ), −ξ; a held dof takes no
   correction and the other side takes the whole). The λ >= 0 that make every
   predicted gap zero are found by projected Gauss–Seidel: several slaves on one
   master node (or on a rigid impactor, one site) couple, and the sweeps run until
   every residual gap is below 1e-10 of the longest master edge (at most
   :data:`icrit.adapters._contact.MAX_SWEEPS`). The first frame is the predicted
   geometry without contact forces; the forces move the master nodes, so the
   solve is repeated in the frame of the corrected prediction (at most
   :data:`icrit.adapters._contact.MAX_FRAMES` times, until n changes by < 1e-12)
   and the forces end up normal to the edge they close on: without this, a node
   sliding along an edge that the correction turns is pushed along the edge, and
   that tangential push does work (energy is created at a loaded punch corner).
   Forces are added to the accelerations, a += M⁻¹ g, before the next substep
   uses them.
4. *Tunnelling.* The current position of every searched slave node is classified
   against its closest feature on the master surface (an edge, or a vertex with
   its pseudo-normal). A node found behind the surface by more than
   ``tolerance`` × the edge length has passed through unnoticed and stops the run
   with a :class:`~icrit.errors.StabilityError` naming it (at t = 0: an
   :class:`~icrit.errors.InputError`, the bodies overlap). Since the sweep is
   searched, this happens when a pair cannot be separated (both sides held, e.g.
   a driven impactor on a clamped face) or the corrections fail to converge.

Assumptions
-----------
* Frictionless: the force is along the master normal only.
* Inelastic in the normal direction: the contacting points end a substep with
  the same normal velocity (no restitution); the bodies separate when the
  predicted gap opens without a force (λ = 0), never by adhesion.
* Node-to-segment, one pass: slave nodes are kept out of the master surface, not
  master nodes out of the slave body. Master vertices may dip between slave nodes;
  make the slave side the finer mesh. At the rim of a flat nose the target node
  just outside the radius is pushed sideways by the impactor's side face while the
  corner vertex sinks into the target surface next to it: the punch edge is
  resolved only to a cell.
* The master surface is a set of chains or closed loops (every node starts at
  most one edge and ends at most one), each edge with its body on the left;
  the classification of step 4 needs closed loops around the master body, as
  :func:`boundary_edges` gives. Master cells are not eroded (an edge with a
  massless node is skipped, which leaves a hole in the surface).

What is exact, what is not
--------------------------
Exact (to round-off): total momentum (the forces come in equal and opposite
sets); the energy balance ``kinetic + strain + released + dissipated = external +
initial`` (the contact's trapezoidal work is booked in ``dissipated``); zero
tangential force; λ >= 0. Not exact: the zero gap is that of the constraint
linearised about the last frame, so a master segment that the correction turns
leaves a gap error of second order in the correction (read out as the
penetration; removed at the next substep); ``dissipated`` grows over any few
substeps, but a pair that opens and closes again within a substep, or that
changes edge at a vertex, can give one increment slightly below zero; a collision at t = 0
(bodies touching with different velocities) happens inside the initial
evaluation, so its loss is part of the leapfrog initial energy, not of
``dissipated``; the inelastic normal impact of two nodes loses the relative
kinetic energy of the nodal masses, which vanishes as the mesh is refined.

Rigid impactor
--------------
A rigid body is an elastic mesh whose nodes all share one site
(:func:`rigid_tie`): it carries no strain and only translates; its master edges
keep their reference geometry, the contact forces of all its edges go to its one
site.

Three dimensions
----------------
:class:`FaceContact` is the same contact on a :class:`~icrit.model.volume_mesh.VolumeMesh`
(node-to-face, :class:`icrit.adapters._contact3d.FaceContactPass`): the master surface is
a set of triangles (:func:`boundary_faces`, outward by the right-hand rule), the normal
of a frame is the predicted triangle's, the segment coordinate becomes the barycentric
coordinates (N_1, N_2, N_3) of the foot of the perpendicular, and the forces are λ n on
the slave and −N_k λ n on the three master nodes. Every step above carries over: the
contact face is the triangle crossed last; a node behind the surface that projects onto
no triangle meets its closest edge or vertex (behind it by the edge's pseudo-normal, the
sum of the normals of its two faces, or the vertex's, the angle-weighted sum of the
normals of its faces), pushed towards it; the tunnelling check classifies the current
position by the same pseudo-normals (which tell inside from outside exactly for a closed
surface); master triangles on a symmetry plane (all three nodes held normal to it) are
no surface. Hexahedron faces are split into two triangles along their shorter diagonal
(the first, 0-2, when both are equally long): a split face is the piecewise-linear
surface whose barycentric weights are the face's linear shape functions, with a closed
form projection, a normal constant over each triangle and exact weights; a bilinear face
would need an iterative projection per pair and a normal that varies over the face, and
on the flat faces of an impactor's nose both are the same plane. The tolerance is a
fraction of the triangle's longest edge. One rule is added to step 2: a triangle whose
plane the node is already behind (by more than 1e-6 of its longest edge) is its contact
face only if the node is inside the body by the classification of step 4. A node behind
that plane but outside the body lies beside the body, beyond the triangle's edge: bodies
that meet rim to rim bulge alike, and the target's rim nodes end up on the impactor's side
edges, behind the plane of its nose; pushed back through the rim in one substep, they
would be given energy (the contact's work would turn negative). The box of step 1 is
widened by the tolerance only (not by an edge length): a node whose sweep stays outside
it is outside the body now and predicted, and behind no triangle on its span, so it can
neither pair nor have tunnelled; the nodes inside are matched as in 2D.

Symmetry planes in 3D: the master surface of a quarter or half model is open along its
planes, and the body continues across them in its mirror image. A slave node found beyond
such a plane (a loose fragment of an eroded target drifting across it, where in the whole
body its mirror image would have met it) is out of what the model holds: it would meet the
master's mirror image, and coming back it would enter the master through the opening and
stop the run as tunnelled. It leaves the contact for good (``escaped_nodes`` of the pass,
reported by the studies that use it); the energy books stay closed (the contact does no work
on it). Measured on ``pmma-ballistic-3d`` (4-10 mm plates, 100-600 m/s): 0 to 6623 nodes of
the debris of the eroded region, against 3e4-1.2e5 nodes of the plate; the impactor itself
never crosses a plane (its nodes on them are held).

Examples
--------
>>> import numpy as np
>>> from icrit.model.mesh import rectangle, Mesh
>>> flyer = rectangle(1.0, 1.0, 2, 2, x0=-1.0)
>>> target = rectangle(2.0, 1.0, 4, 2)
>>> points = np.vstack([flyer.points, target.points])
>>> cells = np.vstack([flyer.cells, target.cells + flyer.n_nodes])
>>> mesh = Mesh(points, cells, "quad")
>>> contact = impact_contact(mesh, np.arange(4), np.arange(4, 12), name="flyer")
>>> contact.master_edges.shape, contact.slave_nodes.size
((8, 2), 15)
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from icrit.errors import InputError
from icrit.model.volume_mesh import VolumeMesh

#: Default tunnelling tolerance, as a fraction of the master edge length (see :class:`Contact`).
TOLERANCE = 0.1

#: Overlap area, relative to the smaller of two triangles, below which they only touch
#: (shared edges and vertices give clipped areas of round-off size, ~1e-16).
_OVERLAP_AREA = 1e-9


@dataclass(frozen=True, eq=False)
class Contact:
    """A master surface and the slave nodes kept out of it (frictionless, no adhesion).

    Parameters
    ----------
    master_edges : array_like of int, shape (n, 2)
        Boundary edges of the master body, node pairs with the body on the left of
        each edge (outward normal to the right), e.g. :func:`boundary_edges`.
    slave_nodes : array_like of int
        Nodes of the other body that may touch the master surface.
    name : str
        Used in messages and read-outs.
    tolerance : float
        A slave node found behind the master surface by more than this fraction of
        the edge length has tunnelled: the run stops.

    Examples
    --------
    >>> c = Contact([[0, 1], [1, 2], [2, 0]], [3, 4, 4], name="wedge")
    >>> c.slave_nodes.tolist(), c.name
    ([3, 4], 'wedge')
    """

    #: Master surface: node pairs (n, 2), each edge with its body on the left.
    master_edges: np.ndarray
    #: Slave nodes (sorted, distinct): the nodes that may touch the master surface.
    slave_nodes: np.ndarray
    #: Name of the contact in messages and read-outs.
    name: str = "contact"
    #: Tunnelling tolerance, a fraction of the master edge length (0 < tolerance < 1).
    tolerance: float = TOLERANCE

    def __post_init__(self):
        edges = np.asarray(self.master_edges)
        if edges.ndim != 2 or edges.shape[1] != 2 or len(edges) == 0 or not np.issubdtype(edges.dtype, np.integer):
            raise InputError(f"contact {self.name!r}.master_edges", edges.shape,
                             "a non-empty integer array of node pairs, shape (n, 2)")
        edges = np.ascontiguousarray(edges, dtype=np.int64)
        if edges.min() < 0:
            raise InputError(f"contact {self.name!r}.master_edges", "negative node index", "node indices >= 0")
        if np.any(edges[:, 0] == edges[:, 1]):
            bad = int(np.flatnonzero(edges[:, 0] == edges[:, 1])[0])
            raise InputError(f"contact {self.name!r}.master_edges", f"edge {bad} joins node {edges[bad, 0]} to itself",
                             "edges between two different nodes")
        for end, word in ((0, "starts"), (1, "ends")):
            _, counts = np.unique(edges[:, end], return_counts=True)
            if counts.max() > 1:
                node = int(np.unique(edges[:, end])[np.argmax(counts)])
                raise InputError(f"contact {self.name!r}.master_edges", f"node {node} {word} {counts.max()} edges",
                                 "chains or closed loops: every node starts at most one edge and ends at most one")
        slaves = _checked_slaves(self.name, self.slave_nodes, edges)
        if not isinstance(self.name, str) or not self.name:
            raise InputError("contact.name", self.name, "a non-empty string")
        if not (0.0 < float(self.tolerance) < 1.0):
            raise InputError(f"contact {self.name!r}.tolerance", self.tolerance,
                             "0 < tolerance < 1 (of the edge length)")
        object.__setattr__(self, "master_edges", edges)
        object.__setattr__(self, "slave_nodes", slaves)
        object.__setattr__(self, "tolerance", float(self.tolerance))

    def is_closed(self) -> bool:
        """True when the master edges form closed loops (every node starts one edge and ends one)."""
        return np.array_equal(np.sort(self.master_edges[:, 0]), np.sort(self.master_edges[:, 1]))

    def check_mesh(self, mesh) -> None:
        """Refuse node indices outside ``mesh`` and closed loops oriented with the body on the right.

        The shoelace sum over closed loops that all have their body on the left is the
        body's area (holes subtract), so it must be positive.

        Examples
        --------
        >>> from icrit.model.mesh import rectangle
        >>> m = rectangle(2.0, 1.0, 2, 1)
        >>> Contact(boundary_edges(m, [0])[:, ::-1], [4, 5], name="x").check_mesh(m)
        Traceback (most recent call last):
        ...
        icrit.errors.InputError: contact 'x'.master_edges = 'loops enclosing area -1' is not allowed: ...
        """
        n = mesh.n_nodes
        for field, index in (("master_edges", self.master_edges), ("slave_nodes", self.slave_nodes)):
            if index.max() >= n:
                raise InputError(f"contact {self.name!r}.{field}", f"node {int(index.max())}",
                                 f"node indices in [0, {n})")
        if self.is_closed():
            xa, xb = mesh.points[self.master_edges[:, 0]], mesh.points[self.master_edges[:, 1]]
            area = 0.5 * float(np.sum(xa[:, 0] * xb[:, 1] - xb[:, 0] * xa[:, 1]))
            if area <= 0:
                raise InputError(f"contact {self.name!r}.master_edges", f"loops enclosing area {area:.3g}",
                                 "edges with the master body on their left (counter-clockwise outer loops)")


@dataclass(frozen=True, eq=False)
class FaceContact:
    """A master surface of triangles and the slave nodes kept out of it, on a 3D mesh.

    The 3D counterpart of :class:`Contact` (same assumptions; see the module notes).

    Parameters
    ----------
    master_faces : array_like of int, shape (n, 3)
        Boundary triangles of the master body, each ordered so that the right-hand rule
        gives the outward normal, e.g. :func:`boundary_faces`.
    slave_nodes : array_like of int
        Nodes of the other body that may touch the master surface.
    name : str
        Used in messages and read-outs.
    tolerance : float
        A slave node found behind the master surface by more than this fraction of the
        triangle's longest edge has tunnelled: the run stops.

    Examples
    --------
    >>> tetrahedron = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]
    >>> c = FaceContact(tetrahedron, [5, 4, 4], name="tip")
    >>> c.slave_nodes.tolist(), c.is_closed()
    ([4, 5], True)
    """

    #: Master surface: node triples (n, 3), outward by the right-hand rule.
    master_faces: np.ndarray
    #: Slave nodes (sorted, distinct): the nodes that may touch the master surface.
    slave_nodes: np.ndarray
    #: Name of the contact in messages and read-outs.
    name: str = "contact"
    #: Tunnelling tolerance, a fraction of the longest edge of the triangle (0 < tolerance < 1).
    tolerance: float = TOLERANCE

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise InputError("contact.name", self.name, "a non-empty string")
        field = f"contact {self.name!r}.master_faces"
        faces = np.asarray(self.master_faces)
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0 or not np.issubdtype(faces.dtype, np.integer):
            raise InputError(field, faces.shape, "a non-empty integer array of node triples, shape (n, 3)")
        faces = np.ascontiguousarray(faces, dtype=np.int64)
        if faces.min() < 0:
            raise InputError(field, "negative node index", "node indices >= 0")
        flat = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 2] == faces[:, 0])
        if flat.any():
            bad = int(np.flatnonzero(flat)[0])
            raise InputError(field, f"face {bad} {faces[bad].tolist()} repeats a node",
                             "triangles of three different nodes")
        # An oriented surface walks each edge at most once in each direction (a second face on
        # the same directed edge is folded over or oriented against its neighbour).
        directed = _directed_edges(faces)
        _, counts = np.unique(directed, axis=0, return_counts=True)
        if counts.max() > 1:
            edge = np.unique(directed, axis=0)[np.argmax(counts)]
            raise InputError(field, f"edge {edge.tolist()} is walked the same way by {counts.max()} faces",
                             "an oriented surface: neighbouring faces walk their common edge in opposite "
                             "directions (normals all outward)")
        slaves = _checked_slaves(self.name, self.slave_nodes, faces)
        tolerance = float(self.tolerance)
        if not (0.0 < tolerance < 1.0):
            raise InputError(f"contact {self.name!r}.tolerance", self.tolerance,
                             "0 < tolerance < 1 (of the longest edge of a face)")
        object.__setattr__(self, "master_faces", faces)
        object.__setattr__(self, "slave_nodes", slaves)
        object.__setattr__(self, "tolerance", tolerance)

    def open_edges(self) -> np.ndarray:
        """Directed edges (k, 2) of the surface that no other face walks back: its openings."""
        directed = _directed_edges(self.master_faces)
        both = np.concatenate([directed, directed[:, ::-1]])
        _, inverse, counts = np.unique(both, axis=0, return_inverse=True, return_counts=True)
        alone = counts[inverse.reshape(-1)][:len(directed)] == 1
        return directed[alone]

    def is_closed(self) -> bool:
        """True when every edge is walked back by a neighbouring face (a closed oriented surface)."""
        return len(self.open_edges()) == 0

    def check_mesh(self, mesh) -> None:
        """Refuse node indices outside ``mesh`` and a closed surface oriented inwards.

        By the divergence theorem, Σ x_0 · (x_1 × x_2) / 6 over a closed surface with outward
        normals is the enclosed volume, so it must be positive.

        Examples
        --------
        >>> from icrit.model.volume_mesh import box
        >>> m = box(2.0, 1.0, 1.0, 2, 1, 1)
        >>> inward = boundary_faces(m, [0])[:, ::-1]
        >>> FaceContact(inward, np.setdiff1d(m.cells[1], m.cells[0]), name="x").check_mesh(m)
        Traceback (most recent call last):
        ...
        icrit.errors.InputError: contact 'x'.master_faces = 'a surface enclosing volume -1' is not allowed: ...
        """
        n = mesh.n_nodes
        if getattr(mesh, "points", np.zeros((0, 3))).shape[1:] != (3,):
            raise InputError(f"contact {self.name!r}", "a 2D mesh", "a VolumeMesh for a FaceContact "
                             "(icrit.model.contact.Contact on 2D meshes)")
        for field, index in (("master_faces", self.master_faces), ("slave_nodes", self.slave_nodes)):
            if index.max() >= n:
                raise InputError(f"contact {self.name!r}.{field}", f"node {int(index.max())}",
                                 f"node indices in [0, {n})")
        if self.is_closed():
            x = mesh.points[self.master_faces]
            volume = float(np.einsum("ij,ij->", x[:, 0], np.cross(x[:, 1], x[:, 2]))) / 6.0
            if volume <= 0:
                raise InputError(f"contact {self.name!r}.master_faces", f"a surface enclosing volume {volume:.3g}",
                                 "faces with outward normals (right-hand rule)")


def boundary_faces(mesh, cells, tie=None) -> np.ndarray:
    """Outer faces of a set of cells of a 3D mesh as triangles, outward by the right-hand rule.

    Parameters
    ----------
    mesh : icrit.model.volume_mesh.VolumeMesh
    cells : array_like of int or bool mask
        The cells (e.g. the impactor's).
    tie : array_like of int, optional
        Node → representative map: a face is inner when another cell of the set has the
        same representatives (split-node meshes). Default: node indices.

    Returns
    -------
    numpy.ndarray of int64, shape (k, 3)
        Triangles in the orientation of the cell that owns each face, sorted. A hexahedron's
        face is split along its shorter diagonal (0-2 of the face when both are equally
        long; see the module notes).

    Examples
    --------
    >>> from icrit.model.volume_mesh import box
    >>> faces = boundary_faces(box(2.0, 1.0, 1.0, 2, 1, 1), [0, 1])
    >>> faces.shape                      # 10 outer squares, two triangles each
    (20, 3)
    """
    cells = _cell_indices(mesh, cells, "boundary_faces.cells")
    polygons = _outer_faces(mesh, cells, _representatives(mesh, tie, "boundary_faces.tie"))
    if polygons.shape[1] == 4:
        x = mesh.points[polygons]
        d02 = np.sum((x[:, 2] - x[:, 0]) ** 2, axis=1)
        d13 = np.sum((x[:, 3] - x[:, 1]) ** 2, axis=1)
        # The shorter diagonal; 0-2 unless 1-3 is shorter beyond round-off (squares split alike).
        across = d13 < d02 * (1.0 - 1e-9)
        first = np.where(across[:, None], polygons[:, [0, 1, 3]], polygons[:, [0, 1, 2]])
        second = np.where(across[:, None], polygons[:, [1, 2, 3]], polygons[:, [0, 2, 3]])
        polygons = np.concatenate([first, second])
    return polygons[np.lexsort(polygons.T[::-1])]


def _checked_slaves(name: str, slave_nodes, master: np.ndarray) -> np.ndarray:
    """The slave nodes sorted and distinct; refuses an empty list, negative indices and nodes of
    the master surface (node indices ``master``)."""
    slaves = np.asarray(slave_nodes)
    if slaves.size == 0 or not np.issubdtype(slaves.dtype, np.integer):
        raise InputError(f"contact {name!r}.slave_nodes", slaves.shape, "a non-empty integer array of nodes")
    slaves = np.unique(slaves.astype(np.int64).ravel())
    if slaves[0] < 0:
        raise InputError(f"contact {name!r}.slave_nodes", "negative node index", "node indices >= 0")
    shared = np.intersect1d(slaves, master.ravel())
    if shared.size:
        raise InputError(f"contact {name!r}.slave_nodes", f"node {int(shared[0])} is also a master node",
                         "slave nodes off the master surface (no self-contact)")
    return slaves


def _representatives(mesh, tie, field: str) -> np.ndarray:
    rep = np.arange(mesh.n_nodes) if tie is None else np.asarray(tie, dtype=np.int64)
    if rep.shape != (mesh.n_nodes,):
        raise InputError(field, rep.shape, f"one representative per node, shape ({mesh.n_nodes},)")
    return rep


def _outer_faces(mesh, cells: np.ndarray, rep: np.ndarray) -> np.ndarray:
    """The faces (k, 4 or 3) of ``cells`` that no other of them shares (by the representatives
    ``rep`` of their nodes), in their cell's outward order; faces that the representatives
    collapse (two nodes of one site) are none."""
    from icrit.model.volume_mesh import HEX_FACES, TET_FACES

    local = HEX_FACES if mesh.cell_type == "hex" else TET_FACES
    faces = mesh.cells[cells][:, local].reshape(-1, local.shape[1])
    key = np.sort(rep[faces], axis=1)
    if len(key) == 0:
        return faces
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    outer = counts[inverse.reshape(-1)] == 1
    outer &= np.all(key[:, 1:] != key[:, :-1], axis=1)
    return faces[outer]


def _directed_edges(faces: np.ndarray) -> np.ndarray:
    """The directed edges (3n, 2) of triangles ``faces`` (n, 3): 0→1, 1→2, 2→0 of each."""
    return np.column_stack([faces.ravel(), np.roll(faces, -1, axis=1).ravel()])


def boundary_edges(mesh, cells, tie=None) -> np.ndarray:
    """Outer edges of a set of cells, each with the cells on its left (outward normal to the right).

    Parameters
    ----------
    mesh : icrit.model.mesh.Mesh
    cells : array_like of int
        The cells (e.g. the impactor's).
    tie : array_like of int, optional
        Node → representative map: an edge is inner when another cell of the set has
        the same pair of representatives (split-node meshes). Default: node indices.

    Returns
    -------
    numpy.ndarray of int64, shape (k, 2)
        Node pairs in the orientation of the cell that owns each edge (cells are
        counter-clockwise), sorted by first node.

    Examples
    --------
    >>> from icrit.model.mesh import rectangle
    >>> boundary_edges(rectangle(2.0, 1.0, 2, 1), [0, 1]).tolist()
    [[0, 2], [1, 0], [2, 4], [3, 1], [4, 5], [5, 3]]
    """
    cells = _cell_indices(mesh, cells, "boundary_edges.cells")
    conn = mesh.cells[cells]
    first = conn.ravel()
    second = np.roll(conn, -1, axis=1).ravel()
    rep = np.arange(mesh.n_nodes) if tie is None else np.asarray(tie, dtype=np.int64)
    if rep.shape != (mesh.n_nodes,):
        raise InputError("boundary_edges.tie", rep.shape, f"one representative per node, shape ({mesh.n_nodes},)")
    ra, rb = rep[first], rep[second]
    key = np.column_stack([np.minimum(ra, rb), np.maximum(ra, rb)])
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    outer = counts[inverse.reshape(-1)] == 1
    outer &= ra != rb
    edges = np.column_stack([first[outer], second[outer]])
    return edges[np.lexsort((edges[:, 1], edges[:, 0]))]


def impact_contact(mesh, impactor_cells, target_cells, name: str = "impactor", *, tie=None,
                   tolerance: float = TOLERANCE) -> Contact | FaceContact:
    """The contact of an impactor (master: its boundary) with a target (slaves: all its nodes).

    All target nodes are slaves, so that the nodes an erosion of the target exposes are
    kept out of the impactor too. ``tie`` as in :func:`boundary_edges` (for an impactor
    meshed with split nodes; not the tie of a rigid impactor). On a 3D mesh
    (:class:`~icrit.model.volume_mesh.VolumeMesh`) the contact is a :class:`FaceContact` on
    the impactor's :func:`boundary_faces`.

    >>> from icrit.model.volume_mesh import box, VolumeMesh
    >>> a, b = box(1.0, 1.0, 1.0, 1, 1, 1, origin=(0.0, 0.0, 1.0)), box(1.0, 1.0, 1.0, 1, 1, 1)
    >>> mesh3 = VolumeMesh(np.vstack([a.points, b.points]), np.vstack([a.cells, b.cells + 8]))
    >>> c3 = impact_contact(mesh3, [0], [1])
    >>> c3.master_faces.shape, c3.slave_nodes.tolist()
    ((12, 3), [8, 9, 10, 11, 12, 13, 14, 15])

    Examples
    --------
    >>> from icrit.model.mesh import rectangle, Mesh
    >>> a, b = rectangle(1.0, 1.0, 1, 1, y0=1.0), rectangle(1.0, 1.0, 1, 1)
    >>> mesh = Mesh(np.vstack([a.points, b.points]), np.vstack([a.cells, b.cells + 4]), "quad")
    >>> impact_contact(mesh, [0], [1]).slave_nodes.tolist()
    [4, 5, 6, 7]
    """
    impactor = _cell_indices(mesh, impactor_cells, "impactor_cells")
    target = _cell_indices(mesh, target_cells, "target_cells")
    contact: Contact | FaceContact
    if isinstance(mesh, VolumeMesh):
        contact = FaceContact(boundary_faces(mesh, impactor, tie), np.unique(mesh.cells[target]), name=name,
                              tolerance=tolerance)
    else:
        contact = Contact(boundary_edges(mesh, impactor, tie), np.unique(mesh.cells[target]), name=name,
                          tolerance=tolerance)
    contact.check_mesh(mesh)
    return contact


def rigid_tie(tie, cells, mesh) -> np.ndarray:
    """A tie in which all nodes of ``cells`` move as one site: a rigid body (translation only).

    Parameters
    ----------
    tie : array_like of int or None
        The node → site map to start from (``None``: every node its own site).
    cells : array_like of int
        The cells of the rigid body.
    mesh : icrit.model.mesh.Mesh

    Returns
    -------
    numpy.ndarray of int64
        ``tie`` with every node of ``cells`` mapped to the body's first node. Nodes
        outside keep their sites.

    Raises
    ------
    InputError
        If a node of the body is tied to a node outside it or the other way round
        (the rigid body would take that other body along).

    Examples
    --------
    >>> from icrit.model.mesh import rectangle
    >>> m = rectangle(3.0, 1.0, 3, 1)
    >>> rigid_tie(None, [0], m).tolist()
    [0, 0, 0, 0, 4, 5, 6, 7]
    """
    n = mesh.n_nodes
    base = np.arange(n, dtype=np.int64) if tie is None else np.array(tie, dtype=np.int64)
    if base.shape != (n,) or (n and (base.min() < 0 or base.max() >= n)):
        raise InputError("rigid_tie.tie", base.shape, f"one site index in [0, {n}) per node")
    cells = _cell_indices(mesh, cells, "rigid_tie.cells")
    if cells.size == 0:
        raise InputError("rigid_tie.cells", "no cells", "at least one cell of the rigid body")
    inside = np.zeros(n, dtype=bool)
    inside[mesh.cells[cells].ravel()] = True
    site_inside = np.zeros(n, dtype=bool)
    site_inside[base[inside]] = True
    crossing = site_inside[base] != inside
    if crossing.any():
        node = int(np.flatnonzero(crossing)[0])
        raise InputError("rigid_tie.tie", f"node {node} shares a site across the rigid body's boundary",
                         "a rigid body whose nodes are tied only among themselves")
    out = base.copy()
    out[inside] = int(mesh.cells[cells[0], 0])
    return out


def check_no_overlap(mesh, impactor_cells, target_cells) -> None:
    """Refuse an impactor that overlaps its target at t = 0 (touching is allowed).

    Cells are cut into triangles; every pair of an impactor triangle and a target
    triangle whose boxes overlap is clipped (Sutherland–Hodgman), and an
    intersection area above 1e-9 of the smaller triangle is an overlap. Shared edges
    and vertices give areas of round-off size.

    Raises
    ------
    InputError
        ``impactor``: naming the first overlapping pair of cells and their common area.

    Examples
    --------
    >>> from icrit.model.mesh import rectangle, Mesh
    >>> a, b = rectangle(1.0, 1.0, 1, 1, y0=0.5), rectangle(1.0, 1.0, 1, 1)
    >>> mesh = Mesh(np.vstack([a.points, b.points]), np.vstack([a.cells, b.cells + 4]), "quad")
    >>> check_no_overlap(mesh, [0], [1])
    Traceback (most recent call last):
    ...
    icrit.errors.InputError: impactor = 'cell 0 overlaps target cell 1 by an area of 0.5' is not allowed: ...
    """
    impactor = _cell_indices(mesh, impactor_cells, "impactor_cells")
    target = _cell_indices(mesh, target_cells, "target_cells")
    if impactor.size == 0 or target.size == 0:
        return
    tri_i, owner_i = _triangles(mesh, impactor)
    tri_t, owner_t = _triangles(mesh, target)
    lo_i, hi_i = tri_i.min(axis=1), tri_i.max(axis=1)
    lo_t, hi_t = tri_t.min(axis=1), tri_t.max(axis=1)
    scale = float(np.abs(mesh.points).max()) or 1.0
    slack = 1e-12 * scale
    # Only triangles inside the other body's box can overlap it (strictly inside: touching boxes pass).
    near_t = np.all((lo_t < hi_i.max(axis=0) - slack) & (hi_t > lo_i.min(axis=0) + slack), axis=1)
    if not near_t.any():
        return
    near_i = np.all((lo_i < hi_t[near_t].max(axis=0) - slack) & (hi_i > lo_t[near_t].min(axis=0) + slack), axis=1)
    ii, tt = np.flatnonzero(near_i), np.flatnonzero(near_t)
    hit, area = _first_overlap(tri_i[ii], tri_t[tt], slack, _OVERLAP_AREA)
    if hit[0] >= 0:
        cell_i, cell_t = int(owner_i[ii[hit[0]]]), int(owner_t[tt[hit[1]]])
        # The common area of the two cells: the sum over their triangles.
        area = sum(_clip_area(a, b, slack) for a in tri_i[owner_i == cell_i] for b in tri_t[owner_t == cell_t])
        raise InputError("impactor", f"cell {cell_i} overlaps target cell {cell_t} by an area of {area:.3g}",
                         "an impactor that touches the target at most (no overlap at t = 0)")


# ------------------------------------------------------------------ internals
def _cell_indices(mesh, cells, field: str) -> np.ndarray:
    cells = np.asarray(cells)
    if cells.dtype == bool:
        if cells.shape != (mesh.n_cells,):
            raise InputError(field, cells.shape, f"a mask of shape ({mesh.n_cells},) or cell indices")
        return np.flatnonzero(cells)
    cells = cells.astype(np.int64).ravel()
    if cells.size and (cells.min() < 0 or cells.max() >= mesh.n_cells):
        raise InputError(field, "cell index out of range", f"indices in [0, {mesh.n_cells})")
    return cells


def _triangles(mesh, cells: np.ndarray):
    """Counter-clockwise triangles (k, 3, 2) covering ``cells`` and the cell of each."""
    xy = mesh.points[mesh.cells[cells]]
    if mesh.cell_type == "tri":
        return xy, cells
    # A quad is cut along the diagonal that leaves two triangles of positive area
    # (0-2 for a convex quad; through the reflex vertex for a non-convex one).
    def area(p, q, r):
        return 0.5 * ((q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (r[:, 0] - p[:, 0]) * (q[:, 1] - p[:, 1]))

    ok = (area(xy[:, 0], xy[:, 1], xy[:, 2]) > 0) & (area(xy[:, 0], xy[:, 2], xy[:, 3]) > 0)
    first = np.where(ok[:, None], np.array([0, 1, 2])[None, :], np.array([1, 2, 3])[None, :])
    second = np.where(ok[:, None], np.array([0, 2, 3])[None, :], np.array([1, 3, 0])[None, :])
    rows = np.arange(len(xy))[:, None]
    tris = np.concatenate([xy[rows, first], xy[rows, second]])
    return tris, np.concatenate([cells, cells])


@numba.njit(cache=True)
def _clip_area(subject, clip, shrink):
    """Area of triangle ``subject`` ∩ triangle ``clip`` (both counter-clockwise), the clip
    triangle's edges moved inwards by ``shrink``."""
    poly = np.empty((12, 2))
    work = np.empty((12, 2))
    n = 3
    for i in range(3):
        poly[i, 0] = subject[i, 0]
        poly[i, 1] = subject[i, 1]
    for k in range(3):
        ax, ay = clip[k, 0], clip[k, 1]
        bx, by = clip[(k + 1) % 3, 0], clip[(k + 1) % 3, 1]
        tx, ty = bx - ax, by - ay
        length = np.hypot(tx, ty)
        m = 0
        for i in range(n):
            px, py = poly[i, 0], poly[i, 1]
            qx, qy = poly[(i + 1) % n, 0], poly[(i + 1) % n, 1]
            # Signed distance to the left of the clip edge (inside is left).
            dp = (tx * (py - ay) - ty * (px - ax)) / length
            dq = (tx * (qy - ay) - ty * (qx - ax)) / length
            if dp >= shrink:
                work[m, 0] = px
                work[m, 1] = py
                m += 1
            if (dp >= shrink) != (dq >= shrink):
                s = (dp - shrink) / (dp - dq)
                work[m, 0] = px + s * (qx - px)
                work[m, 1] = py + s * (qy - py)
                m += 1
        n = m
        if n < 3:
            return 0.0
        for i in range(n):
            poly[i, 0] = work[i, 0]
            poly[i, 1] = work[i, 1]
    area = 0.0
    for i in range(n):
        j = (i + 1) % n
        area += poly[i, 0] * poly[j, 1] - poly[j, 0] * poly[i, 1]
    return 0.5 * area


@numba.njit(cache=True)
def _first_overlap(tri_a, tri_b, slack, rel_area):
    """First pair (i, j) of triangles whose common area exceeds ``rel_area`` of the smaller one."""
    hit = np.array([-1, -1])
    na, nb = tri_a.shape[0], tri_b.shape[0]
    for i in range(na):
        ax0 = min(tri_a[i, 0, 0], tri_a[i, 1, 0], tri_a[i, 2, 0])
        ax1 = max(tri_a[i, 0, 0], tri_a[i, 1, 0], tri_a[i, 2, 0])
        ay0 = min(tri_a[i, 0, 1], tri_a[i, 1, 1], tri_a[i, 2, 1])
        ay1 = max(tri_a[i, 0, 1], tri_a[i, 1, 1], tri_a[i, 2, 1])
        area_a = 0.5 * ((tri_a[i, 1, 0] - tri_a[i, 0, 0]) * (tri_a[i, 2, 1] - tri_a[i, 0, 1])
                        - (tri_a[i, 2, 0] - tri_a[i, 0, 0]) * (tri_a[i, 1, 1] - tri_a[i, 0, 1]))
        for j in range(nb):
            bx0 = min(tri_b[j, 0, 0], tri_b[j, 1, 0], tri_b[j, 2, 0])
            bx1 = max(tri_b[j, 0, 0], tri_b[j, 1, 0], tri_b[j, 2, 0])
            by0 = min(tri_b[j, 0, 1], tri_b[j, 1, 1], tri_b[j, 2, 1])
            by1 = max(tri_b[j, 0, 1], tri_b[j, 1, 1], tri_b[j, 2, 1])
            if ax1 <= bx0 + slack or bx1 <= ax0 + slack or ay1 <= by0 + slack or by1 <= ay0 + slack:
                continue
            area_b = 0.5 * ((tri_b[j, 1, 0] - tri_b[j, 0, 0]) * (tri_b[j, 2, 1] - tri_b[j, 0, 1])
                            - (tri_b[j, 2, 0] - tri_b[j, 0, 0]) * (tri_b[j, 1, 1] - tri_b[j, 0, 1]))
            # Clipping to a slightly shrunk triangle keeps only the interior overlap.
            common = _clip_area(tri_a[i], tri_b[j], slack)
            if common > rel_area * min(area_a, area_b):
                hit[0] = i
                hit[1] = j
                return hit, common
    return hit, 0.0
