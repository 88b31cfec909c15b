"""Degree-of-freedom codes shared by the backends.

Each dof of the site numbering (:mod:`icrit.discrete.couples`) carries a code: one of the
negative constants below, or a number >= 0 naming the prescribed-motion group that drives it.
Dof ``2 s + c`` is component ``c`` (0 = x or r, 1 = y or z) of site ``s``.
"""

from __future__ import annotations

import numpy as np

#: Free, no load on it.
DOF_FREE = -1
#: Held at its displacement: a symmetry plane, the axis r = 0, or a site without mass.
DOF_FIXED = -2
#: Free, with a nodal load (its work is booked).
DOF_LOADED = -3


def site_dofs(site_of_node: np.ndarray) -> np.ndarray:
    """Site dof of every node dof: ``2 site[n] + c`` at ``2 n + c``, shape (2 n_nodes,).

    Examples
    --------
    >>> site_dofs(np.array([0, 0, 2])).tolist()
    [0, 1, 0, 1, 4, 5]
    """
    site = np.asarray(site_of_node, dtype=np.int64)
    return np.column_stack([2 * site, 2 * site + 1]).ravel()


def dof_codes(site_of_node: np.ndarray, site_mass: np.ndarray, *, loaded: np.ndarray | None = None,
              fixed: np.ndarray | None = None, group: np.ndarray | None = None) -> np.ndarray:
    """The code of every site dof, shape (2 n_sites,), int32.

    A site dof takes the code of its nodes' dofs, in this order of precedence (a later
    one wins): :data:`DOF_FREE`; :data:`DOF_LOADED` where a node's dof carries a nodal load;
    :data:`DOF_FIXED` where a node's dof is held; the group index where a prescribed motion
    drives a node's dof; and :data:`DOF_FIXED` for both dofs of a site without mass (frozen:
    no live cell touches it, or the id names no site at all).

    Parameters
    ----------
    site_of_node : numpy.ndarray of int
        Site of each mesh node (n_nodes,), compact or not: ``n_sites = len(site_mass)``.
    site_mass : numpy.ndarray
        Lumped mass of each site (n_sites,).
    loaded, fixed : numpy.ndarray of bool, optional
        Node dofs with a nodal load, and node dofs held (symmetry planes, the axis), shape
        (n_nodes, 2) or (2 n_nodes,).
    group : numpy.ndarray of int, optional
        Prescribed-motion group of each node dof (-1: none), same shapes.

    Examples
    --------
    Two nodes tied into site 0, a third node alone on site 1, a site id 2 without mass:

    >>> codes = dof_codes(np.array([0, 0, 1]), np.array([1.0, 1.0, 0.0]),
    ...                   loaded=np.array([[False, False], [True, True], [False, False]]),
    ...                   fixed=np.array([[False, True], [False, False], [False, False]]),
    ...                   group=np.array([[-1, -1], [-1, -1], [0, -1]]))
    >>> codes.tolist()          # site 0: x loaded, y held; site 1: x driven by group 0; site 2 frozen
    [-3, -2, 0, -1, -2, -2]
    """
    n_sites = len(site_mass)
    code = np.full(2 * n_sites, DOF_FREE, dtype=np.int32)
    node_to_site = site_dofs(site_of_node)
    if loaded is not None:
        code[node_to_site[np.asarray(loaded, dtype=bool).ravel()]] = DOF_LOADED
    if fixed is not None:
        code[node_to_site[np.asarray(fixed, dtype=bool).ravel()]] = DOF_FIXED
    if group is not None:
        group = np.asarray(group).ravel()
        driven = group >= 0
        code[node_to_site[driven]] = group[driven]
    frozen = np.flatnonzero(np.asarray(site_mass) <= 0)
    code[2 * frozen] = DOF_FIXED
    code[2 * frozen + 1] = DOF_FIXED
    return code


def free_dofs(code: np.ndarray) -> np.ndarray:
    """The dofs that move by the equations of motion (free or loaded), bool of the shape of ``code``."""
    code = np.asarray(code)
    return (code == DOF_FREE) | (code == DOF_LOADED)


def cell_free_dofs(cell_sites: np.ndarray, code: np.ndarray) -> np.ndarray:
    """Free dofs of each cell, (n_cells, 2 nen) bool, interleaved per node as the element matrices.

    ``cell_sites`` holds the site of each node of each cell (n_cells, nen).

    Examples
    --------
    >>> cell_free_dofs(np.array([[0, 1, 1]]), np.array([-1, -2, -3, -1])).tolist()
    [[True, False, True, True, True, True]]
    """
    cell_sites = np.asarray(cell_sites, dtype=np.int64)
    dofs = (2 * cell_sites[:, :, None] + np.arange(2)).reshape(len(cell_sites), -1)
    return free_dofs(code)[dofs]
