"""Mode-I stress-intensity factor from finite-element fields: the dynamic J domain integral.

A straight crack runs along the line ``y = y_tip`` with its faces at
``x < x_tip`` and its tip at ``(x_tip, y_tip)``. From nodal displacement,
velocity and acceleration arrays (plain numpy, whatever backend produced them),
:class:`JIntegral` evaluates the dynamic J integral over a domain of fixed
physical size around the tip, and from it the mode-I stress-intensity factor
``K_I``. The closed forms it is checked against (Freund's K_I(t), the universal
functions of a moving crack) are in :mod:`~icrit.criterion.lefm`.

The J integral
--------------
The energy flux into the tip, per unit crack advance and unit thickness, is
Freund's contour integral on a vanishing contour Γ around the tip, with the
normal ``n`` pointing away from the tip::

    J = lim_{Γ→0} ∫_Γ [ (W + T) n_1 − σ_ij n_j u_{i,1} ] ds ,

``W = ½ σ_ij ε_ij`` the strain energy density, ``T = ½ ρ u̇_i u̇_i`` the kinetic
energy density. Call ``P_1j = (W + T) δ_1j − σ_ij u_{i,1}``. Take a weight
``q`` that is 1 at the tip and 0 on the outer edge C of a domain A, and let A be
bounded by C, the crack faces F (and, in a half model, the ligament) and Γ.
On ∂A the outward normal is ``m`` (``m = −n`` on Γ). The divergence theorem on
``P_1j q`` gives::

    ∫_Γ P_1j n_j q ds = ∫_F P_1j m_j q ds − ∫_A ( P_1j q_{,j} + P_1j,j q ) dA .

Pointwise, with a homogeneous material, ``W_{,1} = σ_ij u_{i,j1}`` cancels
``σ_ij u_{i,1j}``; the equation of motion ``σ_ij,j = ρ ü_i`` and
``T_{,1} = ρ u̇_i u̇_{i,1}`` leave ``P_1j,j = ρ u̇_i u̇_{i,1} − ρ ü_i u_{i,1}``.
On a face along x, ``m_1 = 0`` and ``P_1j m_j = −t_i u_{i,1}`` with ``t_i``
the traction on the body. Hence the form evaluated here::

    J = ∫_A [ σ_ij u_{i,1} − (W + T) δ_1j ] q_{,j} dA
      + ∫_A ρ [ ü_i u_{i,1} − u̇_i u̇_{i,1} ] q dA
      − ∫_F t_i u_{i,1} q ds .

The sign of T follows from ``(W + T) n_1`` in the contour integral (Freund's
energy flux, the one that holds for a moving tip too). For a stationary tip the
kinetic term vanishes on Γ → 0 and the variant with ``W − T`` has the same limit,
but only the ``W + T`` form is the energy release rate of a running crack. With a
face pressure ``p`` (pushing into the body), ``t = −p m`` and the face term is
``+p ∫_F m_i u_{i,1} q ds``; on the upper face of a crack (``m = (0, −1)``) it
is ``−p ∫ u_{y,1} q dx > 0`` for an opening crack.

In a symmetric half model (the body above the crack line, ``u_y = 0`` on the
ligament) the ligament adds nothing (``σ_xy = 0`` and ``u_{y,1} = 0`` there) and
the lower half contributes as much as the upper one: ``J = 2 J_half``.

From J to K_I
-------------
``J = A_I(v) K_I² / E'`` with ``E' = E / (1 − ν²)`` in plane strain and
``E' = E`` in plane stress, and ``A_I(0) = 1``. J is quadratic in K_I and
cannot see its sign: :meth:`JIntegral.k_I` takes the sign of the crack opening
near the tip, so that interpenetrating faces (a model without contact under
compression) give a negative K_I instead of a spurious positive one.

Examples
--------
>>> import numpy as np
>>> from icrit.model.materials import get_material
>>> from icrit.model.mesh import rectangle
>>> from icrit.criterion.jintegral import JIntegral
>>> m = get_material("homalite-100")
>>> mesh = rectangle(2.0, 1.0, nx=40, ny=20, x0=-1.0)
>>> bottom = mesh.edges_of("bottom")
>>> faces = bottom[mesh.points[bottom].max(axis=1)[:, 0] <= 0.0]   # x <= x_tip = 0
>>> jint = JIntegral(mesh, m, "plane_strain", tip=(0.0, 0.0), radius=0.5, face_edges=faces)
>>> u = np.zeros((mesh.n_nodes, 2))
>>> jint.j(u), jint.k_I(u)
(0.0, 0.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from icrit.criterion.lefm import check_plane, plane_modulus, universal_function_a_i
from icrit.discrete.fem import quadrature, shape_functions, strain_displacement
from icrit.errors import InputError
from icrit.model.materials import Material
from icrit.model.mesh import Mesh

__all__ = ["JIntegral", "JParts", "gauss_data"]


# ------------------------------------------------------------------ element routines
def gauss_data(points: np.ndarray, cells: np.ndarray, cell_type: str):
    """Isoparametric quadrature data of the given cells: the element routines of the FEM
    (:func:`~icrit.discrete.fem.strain_displacement`), so that J sees the fields as the FEM made them.

    Parameters
    ----------
    points : (n_nodes, 2) array
    cells : (n_cells, nen) int array
    cell_type : {"quad", "tri"}
        Q4 with 2×2 Gauss points, or T3 with one point.

    Returns
    -------
    n : (n_gauss, nen) array
        Shape functions at the Gauss points (the same for every cell).
    dndx : (n_cells, n_gauss, nen, 2) array
        Physical shape-function gradients ∂N_a/∂x_j.
    wdet : (n_cells, n_gauss) array
        Quadrature weight times the Jacobian determinant (the area each point stands for).

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])
    >>> n, dndx, wdet = gauss_data(pts, np.array([[0, 1, 2, 3]]), "quad")
    >>> float(wdet.sum())
    2.0
    """
    rule, weights = quadrature(cell_type, "plane_strain")     # the Gauss rule of both plane idealisations
    n, _ = shape_functions(cell_type, rule)
    B, det = strain_displacement(points[cells], "plane_strain", rule)
    # Rows ε_xx = Σ ∂N_a/∂x u_ax and ε_yy = Σ ∂N_a/∂y u_ay of B hold the shape-function gradients.
    dndx = np.stack([B[..., 0, 0::2], B[..., 1, 1::2]], axis=-1)
    return n, dndx, weights[None, :] * det


# ------------------------------------------------------------------ the domain kernel
@numba.njit(cache=True, nogil=True)
def _domain_terms(conn, n_shape, dndx, wq, wqx, wqy, u, v, a, lam, mu, rho, dynamic):
    """The three domain terms of J (half-model values), one pass over the Gauss points.

    Returns (static, kinetic, inertia): ∫(σ_ij u_{i,1} − W δ_1j) q_{,j}, −∫T q_{,1} and
    ∫ρ(ü_i u_{i,1} − u̇_i u̇_{i,1}) q. ``wq``, ``wqx``, ``wqy`` are the quadrature weights
    times q, q_{,x}, q_{,y}; ``v`` and ``a`` are read only when ``dynamic``.
    """
    static = 0.0
    kinetic = 0.0
    inertia = 0.0
    n_cells, nen = conn.shape
    n_gauss = n_shape.shape[0]
    for c in range(n_cells):
        for g in range(n_gauss):
            ux_x = 0.0
            uy_x = 0.0
            ux_y = 0.0
            uy_y = 0.0
            vx = 0.0
            vy = 0.0
            vx_x = 0.0
            vy_x = 0.0
            ax = 0.0
            ay = 0.0
            for k in range(nen):
                node = conn[c, k]
                gx = dndx[c, g, k, 0]
                gy = dndx[c, g, k, 1]
                ux_x += gx * u[node, 0]
                uy_x += gx * u[node, 1]
                ux_y += gy * u[node, 0]
                uy_y += gy * u[node, 1]
                if dynamic:
                    shape = n_shape[g, k]
                    vx += shape * v[node, 0]
                    vy += shape * v[node, 1]
                    vx_x += gx * v[node, 0]
                    vy_x += gx * v[node, 1]
                    ax += shape * a[node, 0]
                    ay += shape * a[node, 1]
            trace = ux_x + uy_y
            s_xx = lam * trace + 2.0 * mu * ux_x
            s_yy = lam * trace + 2.0 * mu * uy_y
            gamma = ux_y + uy_x
            s_xy = mu * gamma
            w = 0.5 * (s_xx * ux_x + s_yy * uy_y + s_xy * gamma)
            static += (s_xx * ux_x + s_xy * uy_x - w) * wqx[c, g] + (s_xy * ux_x + s_yy * uy_x) * wqy[c, g]
            if dynamic:
                kinetic -= 0.5 * rho * (vx * vx + vy * vy) * wqx[c, g]
                inertia += rho * (ax * ux_x + ay * uy_x - vx * vx_x - vy * vy_x) * wq[c, g]
    return static, kinetic, inertia


# ------------------------------------------------------------------ the J integral
@dataclass(frozen=True)
class JParts:
    """The terms of the J integral at one instant, in J/m² (already doubled in a half model)."""

    #: ∫ (σ_ij u_{i,1} − W δ_1j) q_{,j} dA: the quasistatic domain term.
    static: float
    #: −∫ T q_{,1} dA: the kinetic-energy part of the q-gradient term.
    kinetic: float
    #: ∫ ρ (ü_i u_{i,1} − u̇_i u̇_{i,1}) q dA: the inertia term.
    inertia: float
    #: −∫ t_i u_{i,1} q ds over the pressure-loaded crack faces.
    face: float

    @property
    def total(self) -> float:
        """J, the sum of the four terms."""
        return self.static + self.kinetic + self.inertia + self.face


class JIntegral:
    """Dynamic J domain integral around a crack tip, precomputed for one mesh and tip.

    The weight ``q`` is a function of the distance r to the tip, evaluated at the
    nodes and interpolated by the element shape functions: 1 for r <= ``plateau``·R,
    falling linearly to 0 at r = R. The domain has a fixed physical size R whatever
    the mesh, so J converges to the exact value under mesh refinement instead of
    following the element size. Only the cells in the disc r < R are kept; their
    shape-function gradients and the quadrature weights times q and ∇q are computed
    once (and again by :meth:`move_tip`), so that an evaluation is one compiled pass
    over the Gauss points of the domain plus two short dot products.

    Parameters
    ----------
    mesh : Mesh
        Q4 or T3 cells (split-node meshes are fine: pass the fields of every mesh node,
        tied nodes carrying their site's value).
    material : Material
        The (homogeneous) material of the cells in the domain.
    analysis : {"plane_strain", "plane_stress"}
        Axisymmetric runs raise :class:`~icrit.errors.InputError`.
    tip : (float, float)
        Tip position (x_tip, y_tip); the crack faces lie on y = y_tip, x < x_tip.
    radius : float
        Domain radius R in m (> 0). The disc must not reach a mesh boundary other than
        the crack line.
    face_edges : (k, 2) int array or str, optional
        The crack-face edges loaded by the face pressure (node pairs ordered with the
        body on their left, as in :class:`~icrit.model.mesh.Mesh` edge groups), or the name of
        such an edge group. Traction-free faces need not be listed.
    symmetric : bool
        True (default) for a symmetric half model (body on one side of the crack line,
        ``u_y = 0`` on the ligament): J is doubled. False for a model of the whole body.
    plateau : float
        Fraction of R over which q = 1 (0 <= plateau < 1). The default 0.5 keeps the
        q gradient away from the tip, where the discrete field is least accurate.

    Notes
    -----
    With the exact Williams field imposed on Q4 cells, a cone (``plateau=0``) gives
    first-order convergence of K_I (1 % at R = 16 cells), because its gradient samples
    the tip cells; ``plateau=0.5`` gives 1e-5 at R = 8 cells and 2e-7 at R = 16. The
    domain must hold one homogeneous material and live cells only (killed cells are not
    excluded), and the crack must be straight along x up to the tip.

    Examples
    --------
    >>> import numpy as np
    >>> from icrit.model.materials import get_material
    >>> from icrit.model.mesh import rectangle
    >>> mesh = rectangle(2.0, 1.0, nx=20, ny=10, x0=-1.0)
    >>> jint = JIntegral(mesh, get_material("basalt"), "plane_stress", tip=(0.0, 0.0), radius=0.6)
    >>> jint.n_cells <= mesh.n_cells and float(jint.q.max()) == 1.0
    True
    >>> jint.move_tip(0.1)
    >>> jint.tip
    (0.1, 0.0)
    """

    def __init__(self, mesh: Mesh, material: Material, analysis: str, tip, radius: float, *,
                 face_edges=None, symmetric: bool = True, plateau: float = 0.5):
        check_plane(analysis)
        if not isinstance(material, Material):
            raise InputError("material", material, "an icrit.model.materials.Material")
        try:
            radius_value = float(radius)
        except (TypeError, ValueError):
            radius_value = math.nan
        if not (math.isfinite(radius_value) and radius_value > 0):
            raise InputError("radius", radius, "a domain radius > 0 m")
        if not (0.0 <= plateau < 1.0):
            raise InputError("plateau", plateau, "0 <= plateau < 1")
        tip = tuple(float(c) for c in tip)
        if len(tip) != 2 or not all(math.isfinite(c) for c in tip):
            raise InputError("tip", tip, "a finite position (x_tip, y_tip)")
        self.mesh = mesh
        self.material = material
        self.analysis = analysis
        self.radius = radius_value
        self.plateau = float(plateau)
        self.symmetric = bool(symmetric)
        self._tip = tip
        # Tolerance for "on the crack line": far below any cell size, far above round-off.
        self._tol = 1e-6 * float(mesh.cell_sizes().min())

        # Plane constitutive constants: σ = λ' tr(ε) I + 2μ ε in the plane.
        mu = material.shear_modulus
        if analysis == "plane_strain":
            lam = material.lame_lambda
        else:
            lam = material.E * material.nu / (1.0 - material.nu**2)
        self._lam, self._mu, self._rho = lam, mu, material.rho

        if face_edges is None:
            faces = np.zeros((0, 2), dtype=np.int64)
        elif isinstance(face_edges, str):
            faces = mesh.edges_of(face_edges)
        else:
            faces = np.asarray(face_edges, dtype=np.int64).reshape(-1, 2)
        if faces.size and (faces.min() < 0 or faces.max() >= mesh.n_nodes):
            raise InputError("face_edges", "node index out of range", f"indices in [0, {mesh.n_nodes})")
        self._faces = faces
        self._outer_nodes = self._outer_boundary_nodes()
        self._build()

    # ------------------------------------------------------------------ set-up
    @property
    def tip(self) -> tuple:
        """The current tip position (x_tip, y_tip)."""
        return self._tip

    @property
    def n_cells(self) -> int:
        """Number of cells in the integration domain."""
        return len(self._cells)

    @property
    def cells(self) -> np.ndarray:
        """Indices of the cells in the integration domain."""
        return self._cells.copy()

    @property
    def q(self) -> np.ndarray:
        """Nodal values of the weight function q, shape (n_nodes,)."""
        return self._q_nodes.copy()

    def move_tip(self, x_tip: float) -> None:
        """Move the tip along the crack line to ``x_tip`` (the domain keeps its radius).

        Raises :class:`~icrit.errors.InputError` (and keeps the old tip) if the disc
        around the new tip would leave the mesh.
        """
        x_tip = float(x_tip)
        if not math.isfinite(x_tip):
            raise InputError("x_tip", x_tip, "a finite coordinate")
        old = self._tip
        self._tip = (x_tip, old[1])
        try:
            self._build()
        except InputError:
            self._tip = old
            self._build()
            raise

    def _outer_boundary_nodes(self) -> np.ndarray:
        """Nodes on mesh boundary edges that are not on the crack line.

        Boundary edges are found by geometry (an edge whose end points coincide with
        those of no other cell edge), so coincident split nodes count as one.
        """
        mesh = self.mesh
        a = mesh.cells.ravel()
        b = np.roll(mesh.cells, -1, axis=1).ravel()
        # Quantise coordinates so that coincident (split) nodes get the same key.
        key_pts = np.round(mesh.points / (1e-4 * float(mesh.cell_sizes().min()))).astype(np.int64)
        ka, kb = key_pts[a], key_pts[b]
        swap = (ka[:, 0] > kb[:, 0]) | ((ka[:, 0] == kb[:, 0]) & (ka[:, 1] > kb[:, 1]))
        lo = np.where(swap[:, None], kb, ka)
        hi = np.where(swap[:, None], ka, kb)
        keys = np.column_stack([lo, hi])
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        boundary = counts[inverse.ravel()] == 1
        ya, yb = mesh.points[a, 1], mesh.points[b, 1]
        on_line = (np.abs(ya - self._tip[1]) <= self._tol) & (np.abs(yb - self._tip[1]) <= self._tol)
        outer = boundary & ~on_line
        return np.unique(np.concatenate([a[outer], b[outer]]))

    def _build(self) -> None:
        mesh = self.mesh
        pts = mesh.points
        x_tip, y_tip = self._tip
        r = np.hypot(pts[:, 0] - x_tip, pts[:, 1] - y_tip)
        r_in = self.plateau * self.radius
        q = np.clip((self.radius - r) / (self.radius - r_in), 0.0, 1.0)
        if np.any(q[self._outer_nodes] > 0):
            nearest = float(r[self._outer_nodes].min())
            raise InputError("radius", self.radius,
                             f"a domain inside the mesh: R <= {nearest:.6g} m, the distance from the tip "
                             f"{self._tip} to the nearest boundary off the crack line")
        self._q_nodes = q
        cells = np.flatnonzero((q[mesh.cells] > 0).any(axis=1))
        if len(cells) == 0:
            raise InputError("radius", self.radius, "a domain that contains at least one cell")
        if self.symmetric:
            cy = mesh.centroids()[cells, 1] - y_tip
            if np.any(cy > self._tol) and np.any(cy < -self._tol):
                raise InputError("symmetric", True,
                                 "a half model (all domain cells on one side of the crack line); "
                                 "use symmetric=False for a model of the whole body")
        self._cells = cells
        conn = mesh.cells[cells]
        n_shape, dndx, wdet = gauss_data(pts, conn, mesh.cell_type)
        self._conn = np.ascontiguousarray(conn)
        self._n_shape = np.ascontiguousarray(n_shape)
        self._dndx = np.ascontiguousarray(dndx)
        # Quadrature weights times q and its gradient at the Gauss points, (n_cells, n_gauss).
        q_cell = q[conn]
        self._wq = np.ascontiguousarray(wdet * np.einsum("ga,ca->cg", n_shape, q_cell))
        self._wqx = np.ascontiguousarray(wdet * np.einsum("cga,ca->cg", dndx[..., 0], q_cell))
        self._wqy = np.ascontiguousarray(wdet * np.einsum("cga,ca->cg", dndx[..., 1], q_cell))
        self._build_face_operator(q)
        self._build_opening_operator(cells, q)

    def _build_face_operator(self, q: np.ndarray) -> None:
        """Linear map u -> ∫_F m_i u_{i,1} q ds (face term per unit pressure), as nodal weights."""
        faces = self._faces
        self._face_nodes = np.zeros(0, dtype=np.int64)
        self._face_weights = np.zeros((0, 2))
        if len(faces):
            pts = self.mesh.points
            pa, pb = pts[faces[:, 0]], pts[faces[:, 1]]
            x_tip, y_tip = self._tip
            off_line = (np.abs(pa[:, 1] - y_tip) > self._tol) | (np.abs(pb[:, 1] - y_tip) > self._tol)
            ahead = (np.maximum(pa[:, 0], pb[:, 0]) > x_tip + self._tol)
            if np.any(off_line | ahead):
                bad = int(np.flatnonzero(off_line | ahead)[0])
                raise InputError("face_edges", f"edge {faces[bad].tolist()}",
                                 f"crack-face edges on y = {y_tip:g} behind the tip x <= {x_tip:g}")
            qa, qb = q[faces[:, 0]], q[faces[:, 1]]
            inside = (qa > 0) | (qb > 0)
            fa, fb, pa, pb, qa, qb = faces[inside, 0], faces[inside, 1], pa[inside], pb[inside], qa[inside], qb[inside]
            dx = pb[:, 0] - pa[:, 0]
            length = np.abs(dx)
            # Outward normal: to the right of the edge direction (body on the left).
            normal = np.column_stack([pb[:, 1] - pa[:, 1], -dx]) / length[:, None]
            q_int = 0.5 * length * (qa + qb)                  # ∫ q ds, q linear on the edge
            coef = normal * (q_int / dx)[:, None]             # m_i u_{i,1} = m_i (u_i(b) − u_i(a)) / Δx
            nodes, index = np.unique(np.concatenate([fa, fb]), return_inverse=True)
            weights = np.zeros((len(nodes), 2))
            np.add.at(weights, index[:len(fa)], -coef)
            np.add.at(weights, index[len(fa):], coef)
            self._face_nodes, self._face_weights = nodes, weights

    def _build_opening_operator(self, cells: np.ndarray, q: np.ndarray) -> None:
        """Linear map u -> ∫ [u_y] q ds along the crack line (the sign of K_I).

        Every cell edge on the crack line contributes ``±∫ u_y q ds``, + for a cell above
        the line, − below: behind the tip this sums to the q-weighted opening, ahead of it
        the contributions cancel (tied nodes) or vanish (symmetry, u_y = 0).
        """
        mesh = self.mesh
        pts = mesh.points
        conn = mesh.cells[cells]
        a = conn.ravel()
        b = np.roll(conn, -1, axis=1).ravel()
        y_tip = self._tip[1]
        on_line = (np.abs(pts[a, 1] - y_tip) <= self._tol) & (np.abs(pts[b, 1] - y_tip) <= self._tol)
        side = np.sign(np.repeat(mesh.centroids()[cells, 1] - y_tip, conn.shape[1]))
        a, b, side = a[on_line], b[on_line], side[on_line]
        length = np.abs(pts[b, 0] - pts[a, 0])
        qa, qb = q[a], q[b]
        # ∫ u_y q ds with u_y and q linear on the edge.
        wa = side * length / 6.0 * (2 * qa + qb)
        wb = side * length / 6.0 * (qa + 2 * qb)
        nodes, index = np.unique(np.concatenate([a, b]), return_inverse=True)
        weights = np.zeros(len(nodes))
        np.add.at(weights, index, np.concatenate([wa, wb]))
        self._opening_nodes, self._opening_weights = nodes, weights

    # ------------------------------------------------------------------ evaluation
    def _check_field(self, name: str, field):
        arr = np.ascontiguousarray(field, dtype=np.float64)
        if arr.shape != (self.mesh.n_nodes, 2):
            raise InputError(name, arr.shape, f"a nodal array of shape ({self.mesh.n_nodes}, 2)")
        return arr

    def parts(self, u, v=None, a=None, face_pressure: float = 0.0) -> JParts:
        """The four terms of J (see :class:`JParts`); ``v``/``a`` ``None`` mean zero.

        Parameters
        ----------
        u, v, a : (n_nodes, 2) arrays
            Nodal displacement, velocity and acceleration.
        face_pressure : float
            The pressure on ``face_edges`` at this instant, in Pa (positive into the body).
        """
        u = self._check_field("u", u)
        dynamic = v is not None or a is not None
        if dynamic:
            v = np.zeros_like(u) if v is None else self._check_field("v", v)
            a = np.zeros_like(u) if a is None else self._check_field("a", a)
        else:
            v = a = u                                       # not read by the kernel
        static, kinetic, inertia = _domain_terms(self._conn, self._n_shape, self._dndx, self._wq, self._wqx,
                                                 self._wqy, u, v, a, self._lam, self._mu, self._rho, dynamic)
        face = float(face_pressure) * float(np.sum(self._face_weights * u[self._face_nodes]))
        factor = 2.0 if self.symmetric else 1.0
        return JParts(factor * static, factor * kinetic, factor * inertia, factor * face)

    def j(self, u, v=None, a=None, face_pressure: float = 0.0) -> float:
        """J in J/m² (energy release rate of the whole crack, both faces)."""
        return self.parts(u, v, a, face_pressure).total

    def opening(self, u) -> float:
        """The q-weighted crack opening ∫ [u_y] q ds along the crack line, in m² (its sign is K_I's)."""
        u = self._check_field("u", u)
        factor = 2.0 if self.symmetric else 1.0
        return factor * float(np.sum(self._opening_weights * u[self._opening_nodes, 1]))

    def k_I(self, u, v=None, a=None, face_pressure: float = 0.0, crack_speed: float = 0.0) -> float:
        """K_I in Pa·√m from ``J = A_I(v) K_I² / E'``, with the sign of the crack opening.

        A J below zero (round-off at the start of a run) gives K_I = 0.

        Parameters
        ----------
        crack_speed : float
            Current tip speed in m/s (0: stationary tip, A_I = 1).
        """
        j = self.j(u, v, a, face_pressure)
        a_i = 1.0 if crack_speed == 0 else universal_function_a_i(crack_speed, self.material, self.analysis)
        k = math.sqrt(max(j, 0.0) * plane_modulus(self.material, self.analysis) / a_i)
        return -k if self.opening(u) < 0 else k
