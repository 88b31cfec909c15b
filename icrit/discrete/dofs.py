"""Degree-of-freedom codes shared by the backends.

Each dof of the site numbering (:mod:`icrit.discrete.couples`) carries a code: one of the
negative constants below, or a number >= 0 naming the prescribed-motion group that drives it.
Dof ``dim s + c`` is component ``c`` (0 = x or r, 1 = y or z; 2 = z in 3D) of site ``s``,
with ``dim`` components per site: 2 in 2D runs (the default of every function here), 3 in
solid runs.
"""

from __future__ import annotations

import numpy as np

from icrit.errors import InputError

#: Free, no load on it.
DOF_FREE = -1
#: Held at its displacement: a symmetry plane, the axis r = 0, or a site without mass.
DOF_FIXED = -2
#: Free, with a nodal load (its work is booked).
DOF_LOADED = -3


def _check_dim(dim) -> int:
    if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim < 1:
        raise InputError("dim", dim, "the number of components per site, an integer >= 1 (2 or 3)")
    return int(dim)


def site_dofs(site_of_node: np.ndarray, dim: int = 2) -> np.ndarray:
    """Site dof of every node dof: ``dim site[n] + c`` at ``dim n + c``, shape (dim n_nodes,).

    Examples
    --------
    >>> site_dofs(np.array([0, 0, 2])).tolist()
    [0, 1, 0, 1, 4, 5]
    >>> site_dofs(np.array([1, 0]), dim=3).tolist()
    [3, 4, 5, 0, 1, 2]
    """
    dim = _check_dim(dim)
    site = np.asarray(site_of_node, dtype=np.int64)
    return (dim * site[:, None] + np.arange(dim)).ravel()


def _node_dof_mask(values, name: str, n_nodes: int, dim: int) -> np.ndarray:
    """A per-node-dof array, (n_nodes, dim) or (dim n_nodes,), flattened; refused by name when
    its size is not that of ``dim`` components per node (e.g. 2D masks given to a 3D call)."""
    flat = np.asarray(values).ravel()
    if flat.size != dim * n_nodes:
        raise InputError(name, np.shape(values), f"one entry per node dof: shape ({n_nodes}, {dim}) or "
                                                 f"({dim * n_nodes},) for {dim} components per node")
    return flat


def dof_codes(site_of_node: np.ndarray, site_mass: np.ndarray, *, loaded: np.ndarray | None = None,
              fixed: np.ndarray | None = None, group: np.ndarray | None = None, dim: int = 2) -> np.ndarray:
    """The code of every site dof, shape (dim n_sites,), int32.

    A site dof takes the code of its nodes' dofs, in this order of precedence (a later
    one wins): :data:`DOF_FREE`; :data:`DOF_LOADED` where a node's dof carries a nodal load;
    :data:`DOF_FIXED` where a node's dof is held; the group index where a prescribed motion
    drives a node's dof; and :data:`DOF_FIXED` for every dof of a site without mass (frozen:
    no live cell touches it, or the id names no site at all).

    Parameters
    ----------
    site_of_node : numpy.ndarray of int
        Site of each mesh node (n_nodes,), compact or not: ``n_sites = len(site_mass)``.
    site_mass : numpy.ndarray
        Lumped mass of each site (n_sites,).
    loaded, fixed : numpy.ndarray of bool, optional
        Node dofs with a nodal load, and node dofs held (symmetry planes, the axis), shape
        (n_nodes, dim) or (dim n_nodes,).
    group : numpy.ndarray of int, optional
        Prescribed-motion group of each node dof (-1: none), same shapes.
    dim : int
        Components per node and site: 2, or 3 in solid runs.

    Examples
    --------
    Two nodes tied into site 0, a third node alone on site 1, a site id 2 without mass:

    >>> codes = dof_codes(np.array([0, 0, 1]), np.array([1.0, 1.0, 0.0]),
    ...                   loaded=np.array([[False, False], [True, True], [False, False]]),
    ...                   fixed=np.array([[False, True], [False, False], [False, False]]),
    ...                   group=np.array([[-1, -1], [-1, -1], [0, -1]]))
    >>> codes.tolist()          # site 0: x loaded, y held; site 1: x driven by group 0; site 2 frozen
    [-3, -2, 0, -1, -2, -2]
    >>> dof_codes(np.array([0, 1]), np.array([1.0, 0.0]), fixed=np.array([[False, False, True]] * 2),
    ...           dim=3).tolist()                  # z held on site 0; site 1 frozen
    [-1, -1, -2, -2, -2, -2]
    """
    dim = _check_dim(dim)
    n_sites = len(site_mass)
    n_nodes = len(np.asarray(site_of_node))
    code = np.full(dim * n_sites, DOF_FREE, dtype=np.int32)
    node_to_site = site_dofs(site_of_node, dim)
    if loaded is not None:
        code[node_to_site[_node_dof_mask(loaded, "loaded", n_nodes, dim).astype(bool)]] = DOF_LOADED
    if fixed is not None:
        code[node_to_site[_node_dof_mask(fixed, "fixed", n_nodes, dim).astype(bool)]] = DOF_FIXED
    if group is not None:
        group = _node_dof_mask(group, "group", n_nodes, dim)
        driven = group >= 0
        code[node_to_site[driven]] = group[driven]
    frozen = np.flatnonzero(np.asarray(site_mass) <= 0)
    code[(dim * frozen[:, None] + np.arange(dim)).ravel()] = DOF_FIXED
    return code


def free_dofs(code: np.ndarray) -> np.ndarray:
    """The dofs that move by the equations of motion (free or loaded), bool of the shape of ``code``."""
    code = np.asarray(code)
    return (code == DOF_FREE) | (code == DOF_LOADED)


def cell_free_dofs(cell_sites: np.ndarray, code: np.ndarray, dim: int = 2) -> np.ndarray:
    """Free dofs of each cell, (n_cells, dim nen) bool, interleaved per node as the element matrices.

    ``cell_sites`` holds the site of each node of each cell (n_cells, nen); ``code`` the codes
    of :func:`dof_codes` with the same ``dim``.

    Examples
    --------
    >>> cell_free_dofs(np.array([[0, 1, 1]]), np.array([-1, -2, -3, -1])).tolist()
    [[True, False, True, True, True, True]]
    >>> cell_free_dofs(np.array([[1, 0]]), np.array([-1, -1, -2, -3, -2, -1]), dim=3).tolist()
    [[True, False, True, True, True, False]]
    """
    dim = _check_dim(dim)
    cell_sites = np.asarray(cell_sites, dtype=np.int64)
    dofs = (dim * cell_sites[:, :, None] + np.arange(dim)).reshape(len(cell_sites), -1)
    return free_dofs(code)[dofs]
