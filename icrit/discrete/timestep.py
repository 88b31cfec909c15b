"""The stable time step of the explicit scheme, for every backend.

Central differences with a lumped mass M are stable for Δt <= 2/ω_max, ω_max² the
largest eigenvalue of M⁻¹K. Two limits are computed here, from plain arrays, so that
every backend passes its own element matrices and masses and gets the same number for
the same discretisation:

* the element bound (:func:`element_bound`): 2 / max_e ω_e, ω_e² the largest eigenvalue
  of M_e⁻¹K_e of each cell alone. Since xᵀKx = Σ_e x_eᵀK_e x_e <= Σ_e ω_e² x_eᵀM_e x_e,
  it holds for the assembled system whatever ties between the cells are released later:
  the limit of runs in which couple sets split;
* the tied limit (:func:`tied_limit`): 2/ω_max of the assembled system with its current
  ties, by Lanczos; never below the element bound.

Held degrees of freedom are left out
------------------------------------
A held dof (a symmetry plane, the axis r = 0, a prescribed motion, a site without mass)
neither moves nor accelerates, so the modes of the scheme are those of K and M on the
free dofs only, and the element inequality above is needed only for the x that vanish
on the held dofs. Each cell's held dofs are therefore removed from its matrices before
its eigenvalue is taken, and the tied system is solved on its free dofs. This is not a
refinement: a strip one cell high held at u_y on every node (uniaxial strain) is a 1D
bar, a bilinear quad with u_y held has ω_e = 2c/h, and the exact limit of the strip is
h/c, the step at which the 1D scheme carries waves without dispersion. With u_y free the
quad's largest mode couples through Poisson's ratio and shear, and its bound (0.81 h/c
at ν = 0.35, plane strain) would make such a strip step at four fifths of its limit, with
the dispersion that comes with it.

Rounding to the safe side
-------------------------
The element bound is lowered by :data:`SAFE_MARGIN` (eigvalsh is accurate to round-off;
1e-10 covers it with room), so that it never exceeds the tied limit of a system whose
two limits coincide (that strip). The Lanczos estimate of ω_max² is the largest Ritz
value plus its residual bound, :data:`LANCZOS_TOL` relative: an estimate that errs on
the large side, i.e. a smaller step. Systems of at most :data:`DENSE_LIMIT` free dofs
are solved densely, exact to round-off.

Examples are in :func:`element_eigenvalues`, :func:`element_bound` and :func:`tied_limit`.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from icrit.discrete import fem

#: Relative amount by which :func:`element_bound` lowers the limit (eigvalsh's round-off, with room).
SAFE_MARGIN = 1e-10
#: Relative accuracy of the Lanczos estimate of the largest eigenvalue of the tied system.
LANCZOS_TOL = 1e-10
#: Tied systems with at most this many free dofs are solved densely.
DENSE_LIMIT = 64


def step_limit(omega_squared: float, margin: float = 0.0) -> float:
    """The limit 2/ω × (1 − ``margin``) of a largest eigenvalue ω² of M⁻¹K; inf for ω² <= 0."""
    return 2.0 / math.sqrt(omega_squared) * (1.0 - margin) if omega_squared > 0 else math.inf


def element_eigenvalues(stiffness: np.ndarray, mass: np.ndarray, free: np.ndarray | None = None) -> np.ndarray:
    """Largest eigenvalue ω_e² of M_e⁻¹K_e of each element, its held dofs left out, shape (n,).

    Parameters
    ----------
    stiffness : numpy.ndarray
        Element stiffness matrices (n, dim nen, dim nen), dofs interleaved per node (dim = 2 in
        plane cells, 3 in solid ones).
    mass : numpy.ndarray
        Lumped nodal masses (n, nen); every component of a node carries its mass.
    free : numpy.ndarray of bool, optional
        Free dofs of each element (n, dim nen); held dofs drop out (default: all free).

    Examples
    --------
    >>> from icrit.discrete import fem
    >>> xy = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])
    >>> D = fem.elasticity_matrix(1.0, 0.0, "plane_stress")
    >>> k = fem.element_stiffness(xy, D, "quad", "plane_stress")
    >>> m = fem.lumped_mass(xy, 1.0, "quad", "plane_stress")
    >>> float(np.round(element_eigenvalues(k, m)[0], 12))     # 4 c² / h² of a bar element
    4.0
    """
    stiffness = np.asarray(stiffness, dtype=float)
    mass = np.asarray(mass, dtype=float)
    # Every dof of a node (2 in plane cells, 3 in solid ones) carries the node's mass.
    scale = 1.0 / np.sqrt(np.repeat(mass, stiffness.shape[-1] // mass.shape[-1], axis=1))
    if free is not None:
        # Scale 0 puts a held dof into the null space: its row and column vanish.
        scale = np.where(free, scale, 0.0)
    a = scale[:, :, None] * stiffness * scale[:, None, :]
    return np.linalg.eigvalsh(0.5 * (a + a.transpose(0, 2, 1)))[:, -1]


def largest_element_eigenvalue(kind_stiffness: np.ndarray, kind_mass: np.ndarray, cell_kind: np.ndarray | None = None,
                               cell_free: np.ndarray | None = None) -> float:
    """max_e ω_e² over cells that share element matrices (0.0 without cells).

    Cells of one kind (the same element matrices) and one pattern of free dofs share one
    eigenproblem, so a structured mesh of a million cells costs a few of them.

    Parameters
    ----------
    kind_stiffness : numpy.ndarray
        Stiffness matrix of each kind of element, (n_kinds, 2 nen, 2 nen).
    kind_mass : numpy.ndarray
        Lumped nodal masses of each kind, (n_kinds, nen).
    cell_kind : numpy.ndarray of int, optional
        Kind of each cell (default: cell k is of kind k).
    cell_free : numpy.ndarray of bool, optional
        Free dofs of each cell, (n_cells, 2 nen) (default: all free).
    """
    nd = np.shape(kind_stiffness)[1]
    kinds = np.arange(len(kind_stiffness)) if cell_kind is None else np.asarray(cell_kind, dtype=np.int64)
    if kinds.size == 0:
        return 0.0
    if cell_free is None:
        bits = np.full(len(kinds), (1 << nd) - 1, dtype=np.int64)
    else:
        bits = (np.asarray(cell_free, dtype=np.int64) << np.arange(nd, dtype=np.int64)).sum(axis=1)
    keys = np.unique(kinds * (1 << nd) + bits)
    worst = 0.0
    for lo in range(0, len(keys), fem.CELL_BATCH):
        part = keys[lo:lo + fem.CELL_BATCH]
        kind_of = part >> nd
        free = ((part[:, None] >> np.arange(nd)) & 1).astype(bool)
        values = element_eigenvalues(np.asarray(kind_stiffness)[kind_of], np.asarray(kind_mass)[kind_of], free)
        worst = max(worst, float(values.max()))
    return worst


def element_bound(kind_stiffness: np.ndarray, kind_mass: np.ndarray, cell_kind: np.ndarray | None = None,
                  cell_free: np.ndarray | None = None, margin: float = SAFE_MARGIN) -> float:
    """The element bound 2 / max_e ω_e in s, each cell's held dofs left out (inf without cells).

    Valid whatever ties between the cells are released, as long as the cells keep their held
    dofs. Arguments as :func:`largest_element_eigenvalue`; ``margin`` lowers the result to
    the safe side (see the module notes; 0 gives the plain value, e.g. for closed forms).

    Examples
    --------
    A strip of two quads one cell high, u_y held on every node: the exact limit h/c.

    >>> from icrit.discrete import fem
    >>> xy = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])
    >>> D = fem.elasticity_matrix(1.0, 0.3, "plane_strain")
    >>> k = fem.element_stiffness(xy, D, "quad", "plane_strain")
    >>> m = fem.lumped_mass(xy, 1.0, "quad", "plane_strain")
    >>> only_x_free = np.array([[True, False] * 4, [True, False] * 4])
    >>> c = float(np.sqrt(D[0, 0] / 1.0))                   # ρ = 1
    >>> round(element_bound(k, m, np.array([0, 0]), only_x_free, margin=0.0) * c, 12)
    1.0
    """
    return step_limit(largest_element_eigenvalue(kind_stiffness, kind_mass, cell_kind, cell_free), margin)


def largest_eigenvalue(matvec, start: np.ndarray, tol: float = LANCZOS_TOL, max_iter: int = 2000) -> float:
    """Largest eigenvalue of a symmetric positive semi-definite operator, rounded up (Lanczos).

    The three-term recurrence without reorthogonalisation and without restarts: its largest
    Ritz value θ converges to λ_max from below (lost orthogonality only repeats converged
    values). Every 10 iterations the residual bound r = β_j |s_j| of θ is checked; once it
    is below ``tol`` θ, θ + r is returned, an estimate that errs on the large side (a
    smaller, safe time step).

    Parameters
    ----------
    matvec : callable
        x ↦ A x for float64 vectors of the length of ``start``.
    start : numpy.ndarray
        Start vector (not orthogonal to the top eigenvector: a random one).

    Examples
    --------
    >>> A = sp.diags([np.arange(1.0, 201.0)], [0]).tocsr()
    >>> bool(abs(largest_eigenvalue(lambda x: A @ x, np.ones(200)) - 200.0) < 1e-6)
    True
    """
    # einsum, not BLAS: threaded BLAS on vectors is slow on a loaded machine.
    q = start / math.sqrt(float(np.einsum("i,i->", start, start)))
    q_prev = np.zeros_like(q)
    alphas, betas = [], []
    beta, theta, bound = 0.0, 0.0, math.inf
    for j in range(1, max_iter + 1):
        w = matvec(q) - beta * q_prev
        alpha = float(np.einsum("i,i->", q, w))
        w -= alpha * q
        beta = math.sqrt(float(np.einsum("i,i->", w, w)))
        alphas.append(alpha)
        betas.append(beta)
        if j % 10 == 0 or beta == 0.0 or j == max_iter:
            values, vectors = scipy.linalg.eigh_tridiagonal(np.array(alphas), np.array(betas[:-1]), select="i",
                                                            select_range=(j - 1, j - 1))
            theta = float(values[-1])
            bound = beta * abs(float(vectors[-1, -1]))
            if bound <= tol * abs(theta) or beta == 0.0:
                break
        q_prev, q = q, w / beta
    return theta + bound


def tied_limit(stiffness, site_mass: np.ndarray, free: np.ndarray) -> float:
    """The tied limit 2/ω_max in s, ω_max² the largest eigenvalue of M⁻¹K on the free dofs.

    Parameters
    ----------
    stiffness : scipy.sparse matrix or callable
        The assembled stiffness over the site dofs (dof ``dim s + c`` is component c of site s,
        dim = 2 or 3), square of size ``dim len(site_mass)``; or a function x ↦ K x over those dofs (its result
        is used before the next call, so it may reuse one output array).
    site_mass : numpy.ndarray
        Lumped mass of each site (n_sites,).
    free : numpy.ndarray of bool
        Free dofs (dim n_sites,): held ones (fixed, prescribed, without mass) are left out.

    Returns
    -------
    float
        inf when no dof is free. At most :data:`DENSE_LIMIT` free dofs: dense eigvalsh (exact
        to round-off); else Lanczos (:func:`largest_eigenvalue`) on M^{-½} K M^{-½} from a
        seeded random start, relative accuracy :data:`LANCZOS_TOL`, rounded to the safe side.

    Examples
    --------
    Two unit masses on a spring of stiffness 1 (x only): ω² = 2, limit 2/√2.

    >>> K = sp.csr_matrix(np.array([[1.0, 0, -1.0, 0], [0, 0, 0, 0], [-1.0, 0, 1.0, 0], [0, 0, 0, 0]]))
    >>> round(tied_limit(K, np.ones(2), np.array([True, False, True, False])), 12)
    1.414213562373
    """
    free = np.asarray(free, dtype=bool)
    if not free.any():
        return math.inf
    site_mass = np.asarray(site_mass, dtype=float)
    dof_mass = np.repeat(site_mass, len(free) // max(len(site_mass), 1))     # 2 or 3 dofs per site
    scale = np.zeros(len(free))
    # Scale 0 puts the held dofs into the null space of M^{-½} K M^{-½}.
    scale[free] = 1.0 / np.sqrt(dof_mass[free])
    if callable(stiffness):
        def matvec(x):
            return scale * stiffness(scale * x)
    else:
        D = sp.diags(scale)
        A = (D @ sp.csr_matrix(stiffness) @ D).tocsr()
        A = (0.5 * (A + A.T)).tocsr()                # exactly symmetric: the recurrence assumes it

        def matvec(x):
            return A @ x
    index = np.flatnonzero(free)
    if len(index) <= DENSE_LIMIT:
        columns = []
        for i in index:
            unit = np.zeros(len(free))
            unit[i] = 1.0
            columns.append(matvec(unit)[index])
        A_free = np.column_stack(columns)
        lam = float(np.linalg.eigvalsh(0.5 * (A_free + A_free.T))[-1])
    else:
        start = np.random.default_rng(0).standard_normal(len(free)) * free
        lam = largest_eigenvalue(matvec, start)
    return step_limit(lam)
