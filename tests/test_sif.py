"""K_I from the dynamic J domain integral, checked against closed-form fields.

Static checks impose exact elastostatic fields at the nodes (the mode-I Williams
field of a semi-infinite crack, Westergaard's pressurised Griffith crack); a
dynamic check without a solver imposes an exact standing-wave solution (no crack,
so J must vanish); the Freund history is computed with the numpy backend.
"""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest

from icrit.criterion.jintegral import JIntegral
from icrit.criterion.lefm import effective_poisson, freund_k, plane_modulus, universal_function_a_i
from icrit.errors import InputError, UnknownNameError
from icrit.model.materials import get_material
from icrit.model.mesh import Mesh, rectangle

MATERIAL = get_material("homalite-100")
ANALYSES = ("plane_strain", "plane_stress")


# ------------------------------------------------------------------ closed-form fields
def plane_constants(analysis):
    """Lamé constants of the in-plane Hooke law and Kolosov's κ, from E and ν."""
    E, nu = MATERIAL.E, MATERIAL.nu
    mu = E / (2 * (1 + nu))
    if analysis == "plane_strain":
        lam = E * nu / ((1 + nu) * (1 - 2 * nu))
        kappa = 3 - 4 * nu
    else:  # σ_zz = 0 eliminates ε_zz: λ' = 2μλ/(λ + 2μ) = Eν/(1 − ν²)
        lam = E * nu / (1 - nu**2)
        kappa = (3 - nu) / (1 + nu)
    return lam, mu, kappa


def williams_displacement(points, k_i, analysis, tip=(0.0, 0.0), lower=None):
    """Mode-I near-tip displacement field (Williams, leading term) for a given K_I.

    ``lower`` marks nodes of the lower crack face (θ = −π instead of +π).
    """
    lam, mu, kappa = plane_constants(analysis)
    dx, dy = points[:, 0] - tip[0], points[:, 1] - tip[1]
    r = np.hypot(dx, dy)
    theta = np.arctan2(dy, dx)
    if lower is not None:
        theta = np.where(lower, -np.pi, theta)
    amp = k_i / (2 * mu) * np.sqrt(r / (2 * np.pi))
    ux = amp * np.cos(theta / 2) * (kappa - 1 + 2 * np.sin(theta / 2) ** 2)
    uy = amp * np.sin(theta / 2) * (kappa + 1 - 2 * np.cos(theta / 2) ** 2)
    return np.column_stack([ux, uy])


def griffith_displacement(points, p, a, analysis):
    """Griffith crack |x| < a on y = 0, faces under pressure p, no load at infinity.

    Westergaard's mode-I function Z = σ z / sqrt(z² − a²) with its primitive
    Zbar = σ sqrt(z² − a²) gives the crack under remote biaxial tension σ:
    2μ u_x = (κ−1)/2 Re Zbar − y Im Z, 2μ u_y = (κ+1)/2 Im Zbar − y Re Z.
    Subtracting the uniform biaxial state σ (ε_xx = ε_yy = σ(κ−1)/(4μ)) leaves the
    faces under pressure σ = p and no stress at infinity. K_I = p sqrt(π a).
    sqrt(z − a) sqrt(z + a) has its branch cut on the crack only; on y = 0 it takes
    the upper-face value.
    """
    lam, mu, kappa = plane_constants(analysis)
    z = points[:, 0] + 1j * points[:, 1]
    root = np.sqrt(z - a) * np.sqrt(z + a)
    zbar = p * root
    y = points[:, 1]
    # y Z → 0 at the tips (Z ~ r^-1/2); evaluate it only off the crack line
    off = y != 0
    y_zw = np.zeros_like(z)
    y_zw[off] = y[off] * p * z[off] / root[off]
    ux = ((kappa - 1) / 2 * zbar.real - y_zw.imag) / (2 * mu)
    uy = ((kappa + 1) / 2 * zbar.imag - y_zw.real) / (2 * mu)
    strain = p * (kappa - 1) / (4 * mu)
    return np.column_stack([ux - strain * points[:, 0], uy - strain * y])


def stress_by_differences(field, points, analysis, step=1e-7):
    """(σ_xx, σ_yy, σ_xy) of a displacement field, by central differences."""
    lam, mu, _ = plane_constants(analysis)
    ex = np.array([step, 0.0])
    ey = np.array([0.0, step])
    du_dx = (field(points + ex) - field(points - ex)) / (2 * step)
    du_dy = (field(points + ey) - field(points - ey)) / (2 * step)
    trace = du_dx[:, 0] + du_dy[:, 1]
    return (lam * trace + 2 * mu * du_dx[:, 0], lam * trace + 2 * mu * du_dy[:, 1],
            mu * (du_dy[:, 0] + du_dx[:, 1]))


def half_plane_mesh(n, size=1.0, cell_type="quad"):
    """[−size/2, size/2] × [0, size/2] with n cells along x; the tip at the origin."""
    return rectangle(size, size / 2, nx=n, ny=n // 2, x0=-size / 2, cell_type=cell_type)


def crack_groups(mesh, x_tip, y_line=0.0):
    """Split the bottom edge group into crack-face edges (x < x_tip) and ligament nodes (x >= x_tip)."""
    bottom = mesh.edges_of("bottom")
    x_right = mesh.points[bottom, 0].max(axis=1)
    tol = 1e-9 * (mesh.points[:, 0].max() - mesh.points[:, 0].min())
    faces = bottom[x_right <= x_tip + tol]
    ligament_edges = bottom[x_right > x_tip + tol]
    return faces, ligament_edges


def full_mesh_with_crack(n, size=1.0, x_tip=0.0):
    """[−size/2, size/2]² with the crack y = 0, x < x_tip: lower cells get their own face nodes.

    Returns the mesh, a mask of the lower-face nodes, and the upper and lower face edges
    (body on the left of each edge).
    """
    base = rectangle(size, size, nx=n, ny=n, x0=-size / 2, y0=-size / 2)
    pts = base.points
    tol = 1e-9 * size
    on_face = (np.abs(pts[:, 1]) < tol) & (pts[:, 0] < x_tip - tol)
    face_nodes = np.flatnonzero(on_face)
    copies = {int(node): base.n_nodes + i for i, node in enumerate(face_nodes)}
    cells = base.cells.copy()
    below = base.centroids()[:, 1] < 0
    for c in np.flatnonzero(below):
        cells[c] = [copies.get(int(node), int(node)) for node in cells[c]]
    points = np.vstack([pts, pts[face_nodes]])
    lower = np.zeros(len(points), dtype=bool)
    lower[base.n_nodes:] = True
    upper_faces, lower_faces = [], []
    for c in range(len(cells)):
        nodes = cells[c]
        for a, b in zip(nodes, np.roll(nodes, -1), strict=True):
            pa, pb = points[a], points[b]
            if abs(pa[1]) < tol and abs(pb[1]) < tol and max(pa[0], pb[0]) <= x_tip + tol:
                (lower_faces if below[c] else upper_faces).append((a, b))
    mesh = Mesh(points, cells, "quad", edge_groups={}, cell_groups={"all": np.arange(len(cells))})
    return mesh, lower, np.array(upper_faces), np.array(lower_faces)


def relative_k_error(mesh, analysis, radius, plateau=0.5, k_exact=1.0e6):
    u = williams_displacement(mesh.points, k_exact, analysis)
    jint = JIntegral(mesh, MATERIAL, analysis, tip=(0.0, 0.0), radius=radius, plateau=plateau)
    return jint.k_I(u) / k_exact - 1.0


# ------------------------------------------------------------------ the imposed fields themselves
@pytest.mark.parametrize("analysis", ANALYSES)
def test_williams_field_is_the_mode_i_field(analysis):
    k_i = 1.0e6
    field = lambda pts: williams_displacement(pts, k_i, analysis)  # noqa: E731
    r = np.array([1e-3, 4e-3, 1.6e-2])
    ahead = np.column_stack([r, np.zeros_like(r)])
    s_xx, s_yy, s_xy = stress_by_differences(field, ahead, analysis, step=1e-9)
    # σ_yy = K/sqrt(2πr) ahead of the tip; 1e-5: central differences of a smooth field
    np.testing.assert_allclose(s_yy, k_i / np.sqrt(2 * np.pi * r), rtol=1e-5)
    # σ_xx = σ_yy ahead of the tip for the leading term
    np.testing.assert_allclose(s_xx, s_yy, rtol=1e-5)
    # just above the faces (θ → π) the tractions σ_yy, σ_xy vanish relative to K/sqrt(2πr)
    behind = np.column_stack([-r, 1e-7 * r])
    _, s_yy, s_xy = stress_by_differences(field, behind, analysis, step=1e-11)
    scale = k_i / np.sqrt(2 * np.pi * r)
    assert np.all(np.abs(s_yy) < 1e-3 * scale) and np.all(np.abs(s_xy) < 1e-3 * scale)


@pytest.mark.parametrize("analysis", ANALYSES)
def test_griffith_field_has_pressurised_faces(analysis):
    p, a = 1.0e6, 1.0
    field = lambda pts: griffith_displacement(pts, p, a, analysis)  # noqa: E731
    face = np.column_stack([np.array([-0.5, 0.0, 0.7]), np.full(3, 1e-6)])
    _, s_yy, s_xy = stress_by_differences(field, face, analysis)
    # the faces carry σ_yy = −p, σ_xy = 0 (1e-4 p: differences 1e-6 off the face)
    np.testing.assert_allclose(s_yy, -p, atol=1e-4 * p)
    np.testing.assert_allclose(s_xy, 0.0, atol=1e-4 * p)
    far = np.array([[30.0, 40.0]])
    s_xx, s_yy, s_xy = stress_by_differences(field, far, analysis, step=1e-4)
    # stress decays like (a/r)² far away: below 1e-2 p at r = 50 a
    assert max(abs(s_xx[0]), abs(s_yy[0]), abs(s_xy[0])) < 1e-2 * p


# ------------------------------------------------------------------ static J
@pytest.mark.parametrize("analysis", ANALYSES)
def test_static_k_from_williams_field_on_fine_mesh(analysis):
    mesh = half_plane_mesh(80)
    # 1 %: the accuracy asked of K on a fine mesh (80 cells across, R = 0.2 m: 16 cells;
    # measured 2e-7 in plane strain, 8e-8 in plane stress)
    assert abs(relative_k_error(mesh, analysis, radius=0.2)) < 0.01


@pytest.mark.parametrize("analysis", ANALYSES)
@pytest.mark.parametrize("plateau, min_order", [(0.0, 0.9), (0.5, 3.0)])
def test_static_k_converges_under_refinement(analysis, plateau, min_order):
    ns = np.array([10, 20, 40, 80])
    errors = np.array([abs(relative_k_error(half_plane_mesh(n), analysis, 0.2, plateau)) for n in ns])
    order = np.polyfit(np.log(1.0 / ns), np.log(errors), 1)[0]     # error ~ h^order
    assert np.all(np.diff(errors) < 0)
    # A cone q (plateau 0) puts its gradient on the tip cells, where the interpolated
    # sqrt(r) field is worst: first order (measured 1.00). With q = 1 over the inner half
    # the gradient only sees the smooth field of the annulus (measured order ≈ 6);
    # the bounds leave room below the measured orders, not above.
    assert order > min_order


@pytest.mark.parametrize("analysis", ANALYSES)
def test_static_k_is_domain_independent(analysis):
    mesh = half_plane_mesh(80)
    k_small = relative_k_error(mesh, analysis, radius=0.1)
    k_large = relative_k_error(mesh, analysis, radius=0.4)
    # 1 %: the domain-independence asked of the method (measured difference < 2e-5)
    assert abs(k_small - k_large) < 0.01


def test_static_k_on_triangles():
    mesh = half_plane_mesh(80, cell_type="tri")
    # 1 %: the same target as for Q4 (one-point T3 cells, measured 0.06 %)
    assert abs(relative_k_error(mesh, "plane_strain", radius=0.2)) < 0.01


def test_static_k_after_moving_the_tip():
    mesh = half_plane_mesh(80)
    x_new = 0.1                                   # a grid line: the tip stays on a node
    u = williams_displacement(mesh.points, 1.0e6, "plane_strain", tip=(x_new, 0.0))
    jint = JIntegral(mesh, MATERIAL, "plane_strain", tip=(0.0, 0.0), radius=0.2)
    jint.move_tip(x_new)
    # 1 %: as on the fixed tip
    assert abs(jint.k_I(u) / 1.0e6 - 1) < 0.01


def test_k_takes_the_sign_of_the_opening():
    mesh = half_plane_mesh(40)
    jint = JIntegral(mesh, MATERIAL, "plane_strain", tip=(0.0, 0.0), radius=0.2)
    u = williams_displacement(mesh.points, 1.0e6, "plane_strain")
    assert jint.opening(u) > 0
    # J is even in K: a closing (interpenetrating) field gives the opposite K, to round-off
    assert jint.k_I(-u) == pytest.approx(-jint.k_I(u), rel=1e-12)


def test_full_model_with_split_faces_matches_half_model():
    mesh, lower, _, _ = full_mesh_with_crack(80)
    u = williams_displacement(mesh.points, 1.0e6, "plane_strain", lower=lower)
    jint = JIntegral(mesh, MATERIAL, "plane_strain", tip=(0.0, 0.0), radius=0.2, symmetric=False)
    # 1 %: the target of the half model; the two halves of the full model are its mirror images
    assert abs(jint.k_I(u) / 1.0e6 - 1) < 0.01
    half = relative_k_error(half_plane_mesh(80), "plane_strain", radius=0.2)
    # the same cells above and below the crack: the same error as the half model, to round-off
    assert jint.k_I(u) / 1.0e6 - 1 == pytest.approx(half, abs=1e-9)


# ------------------------------------------------------------------ face pressure (Griffith crack)
@pytest.mark.parametrize("analysis", ANALYSES)
def test_face_pressure_term_on_griffith_crack(analysis):
    p, a = 1.0e6, 1.0
    n = 120
    mesh = rectangle(1.2, 0.6, nx=n, ny=n // 2, x0=a - 0.6)   # the right tip x = a on a grid line
    faces, _ = crack_groups(mesh, x_tip=a)
    u = griffith_displacement(mesh.points, p, a, analysis)
    jint = JIntegral(mesh, MATERIAL, analysis, tip=(a, 0.0), radius=0.3, face_edges=faces)
    k_exact = p * math.sqrt(math.pi * a)
    parts = jint.parts(u, face_pressure=p)
    # 1 %: the accuracy target of K (measured 3e-6)
    assert abs(jint.k_I(u, face_pressure=p) / k_exact - 1) < 0.01
    # the face term matters: without it K would be off by 55 %, far more than the tolerance
    assert abs(math.sqrt(parts.static * plane_modulus(MATERIAL, analysis)) / k_exact - 1) > 0.05


def test_face_pressure_on_both_faces_of_a_full_model():
    p, a = 1.0e6, 1.0
    mesh, lower, upper_faces, lower_faces = full_mesh_with_crack(120, size=1.2, x_tip=0.0)
    # shift the mesh so that its tip (the origin) is the right tip x = a of the Griffith crack
    shifted = mesh.points + np.array([a, 0.0])
    mesh = Mesh(shifted, mesh.cells, "quad", cell_groups={"all": np.arange(mesh.n_cells)})
    u = griffith_displacement(shifted, p, a, "plane_strain")
    # the lower face: mirror image of the upper one (u_y odd in y)
    mirrored = griffith_displacement(shifted * np.array([1.0, -1.0]), p, a, "plane_strain")
    u[lower] = mirrored[lower] * np.array([1.0, -1.0])
    faces = np.vstack([upper_faces, lower_faces])
    jint = JIntegral(mesh, MATERIAL, "plane_strain", tip=(a, 0.0), radius=0.3, face_edges=faces,
                     symmetric=False)
    # 1 %: the accuracy target of K
    assert abs(jint.k_I(u, face_pressure=p) / (p * math.sqrt(math.pi * a)) - 1) < 0.01


# ------------------------------------------------------------------ inertia terms (exact wave, no crack)
def test_j_vanishes_for_a_standing_wave_without_crack():
    # u_x = A sin(k_d x) cos(ω_d t) and u_y = B sin(k_s x) cos(ω_s t) are exact solutions
    # (ω = c k); with no crack in the domain, the dynamic J must vanish. The static term
    # alone does not: the kinetic and inertia terms cancel it, with the signs derived in
    # icrit.criterion.jintegral (a W − T form would leave 2∫T q_,1 dA).
    analysis = "plane_strain"
    c_d, c_s = MATERIAL.c_d(analysis), MATERIAL.c_s(analysis)
    k_d, k_s = 2 * math.pi / 0.8, 2 * math.pi / 0.6
    w_d, w_s = c_d * k_d, c_s * k_s
    t = 0.3 / w_d + 0.1 / w_s                    # neither wave at a node of its time history
    amp_d, amp_s = 1e-4, 2e-4
    residuals = []
    for n in (40, 80):
        mesh = rectangle(1.0, 1.0, nx=n, ny=n, x0=-0.5, y0=-0.5)
        x = mesh.points[:, 0]
        u = np.column_stack([amp_d * np.sin(k_d * x) * np.cos(w_d * t),
                             amp_s * np.sin(k_s * x) * np.cos(w_s * t)])
        v = np.column_stack([-w_d * amp_d * np.sin(k_d * x) * np.sin(w_d * t),
                             -w_s * amp_s * np.sin(k_s * x) * np.sin(w_s * t)])
        a = -np.column_stack([w_d**2 * u[:, 0], w_s**2 * u[:, 1]])
        jint = JIntegral(mesh, MATERIAL, analysis, tip=(0.1, 0.0), radius=0.35, symmetric=False)
        parts = jint.parts(u, v, a)
        scale = max(abs(parts.static), abs(parts.kinetic), abs(parts.inertia))
        residuals.append(abs(parts.total) / scale)
    # every term is a sizeable part of the scale: a wrong sign of T (W − T) or of the
    # inertia term would leave a residual of at least 2 × 0.05 of it
    assert abs(parts.static) > 0.05 * scale and abs(parts.kinetic) > 0.05 * scale
    assert abs(parts.inertia) > 0.05 * scale
    # the residual is the interpolation error of the fields: second order in h
    # (measured 1.4e-2 and 3.4e-3 of the scale, order 2.0); bounds below the measured order
    # and well under the 0.1 a sign error would leave
    assert math.log2(residuals[0] / residuals[1]) > 1.5
    assert residuals[1] < 1e-2


# ------------------------------------------------------------------ closed forms
@pytest.mark.parametrize("analysis", ANALYSES)
def test_freund_k_in_wave_speed_form(analysis):
    # With ν̄ the plane-strain-like Poisson ratio, k = c_s/c_d satisfies
    # k² = (1 − 2ν̄)/(2(1 − ν̄)) and 1/(1 − ν̄) = 2(1 − k²), so Freund's
    # 2p sqrt(c_d t (1 − 2ν̄)/π)/(1 − ν̄) is 4 p k sqrt(c_d t (1 − k²)/π).
    p, t = 2.0e6, np.array([0.0, 1e-6, 5e-6])
    c_d, c_s = MATERIAL.c_d(analysis), MATERIAL.c_s(analysis)
    k = c_s / c_d
    expected = 4 * p * k * np.sqrt(c_d * t * (1 - k**2) / math.pi)
    np.testing.assert_allclose(freund_k(p, t, MATERIAL, analysis), expected, rtol=1e-12)
    assert freund_k(p, -1e-6, MATERIAL, analysis) == 0.0


def test_plane_stress_substitution():
    nu = MATERIAL.nu
    assert effective_poisson(MATERIAL, "plane_stress") == pytest.approx(nu / (1 + nu))
    assert plane_modulus(MATERIAL, "plane_strain") == pytest.approx(MATERIAL.E / (1 - nu**2))
    assert plane_modulus(MATERIAL, "plane_stress") == MATERIAL.E


def direct_a_i(v, analysis):
    """A_I = v² α_d / ((1 − ν̄) c_s² D(v)), D = 4 α_d α_s − (1 + α_s²)², straight from the definition."""
    nu = MATERIAL.nu if analysis == "plane_strain" else MATERIAL.nu / (1 + MATERIAL.nu)
    mu = MATERIAL.E / (2 * (1 + MATERIAL.nu))
    c_s = math.sqrt(mu / MATERIAL.rho)
    c_d = c_s * math.sqrt(2 * (1 - nu) / (1 - 2 * nu))
    alpha_d = math.sqrt(1 - v**2 / c_d**2)
    alpha_s = math.sqrt(1 - v**2 / c_s**2)
    rayleigh = 4 * alpha_d * alpha_s - (1 + alpha_s**2) ** 2
    return v**2 * alpha_d / ((1 - nu) * c_s**2 * rayleigh)


@pytest.mark.parametrize("analysis", ANALYSES)
def test_universal_function_a_i(analysis):
    c_r = MATERIAL.c_R(analysis)
    assert universal_function_a_i(0.0, MATERIAL, analysis) == 1.0
    # at v = 0.5 c_R the rationalised form equals the definition (1e-10: round-off of D)
    assert universal_function_a_i(0.5 * c_r, MATERIAL, analysis) == pytest.approx(
        direct_a_i(0.5 * c_r, analysis), rel=1e-10)
    # v → 0: A_I − 1 = O(v²); at 1e-3 c_R it is below 1e-5
    assert abs(universal_function_a_i(1e-3 * c_r, MATERIAL, analysis) - 1) < 1e-5
    # increasing, and unbounded as v → c_R (D has a simple zero there)
    speeds = np.linspace(0.0, 0.999 * c_r, 50)
    values = universal_function_a_i(speeds, MATERIAL, analysis)
    assert np.all(np.diff(values) > 0)
    assert universal_function_a_i((1 - 1e-9) * c_r, MATERIAL, analysis) > 1e3
    with pytest.raises(InputError, match="crack_speed"):
        universal_function_a_i(c_r, MATERIAL, analysis)


def test_moving_crack_k_uses_a_i():
    mesh = half_plane_mesh(40)
    u = williams_displacement(mesh.points, 1.0e6, "plane_strain")
    jint = JIntegral(mesh, MATERIAL, "plane_strain", tip=(0.0, 0.0), radius=0.2)
    v = 0.5 * MATERIAL.c_R("plane_strain")
    ratio = jint.k_I(u, crack_speed=v) / jint.k_I(u)
    # same J: K² scales as 1/A_I (to round-off)
    assert ratio == pytest.approx(1 / math.sqrt(universal_function_a_i(v, MATERIAL)), rel=1e-12)


# ------------------------------------------------------------------ input errors
def test_input_errors_name_the_field():
    mesh = half_plane_mesh(20)
    with pytest.raises(InputError, match="analysis"):
        JIntegral(mesh, MATERIAL, "axisymmetric", tip=(0.0, 0.0), radius=0.2)
    with pytest.raises(InputError, match="analysis"):
        freund_k(1e6, 1e-6, MATERIAL, "axisymmetric")
    with pytest.raises(UnknownNameError):
        JIntegral(mesh, MATERIAL, "plain_strain", tip=(0.0, 0.0), radius=0.2)
    with pytest.raises(InputError, match="radius"):
        JIntegral(mesh, MATERIAL, "plane_strain", tip=(0.0, 0.0), radius=0.6)   # leaves the mesh
    with pytest.raises(InputError, match="radius"):
        JIntegral(mesh, MATERIAL, "plane_strain", tip=(0.0, 0.0), radius=-1.0)
    with pytest.raises(InputError, match="plateau"):
        JIntegral(mesh, MATERIAL, "plane_strain", tip=(0.0, 0.0), radius=0.2, plateau=1.0)
    faces, ligament = crack_groups(mesh, 0.0)
    with pytest.raises(InputError, match="face_edges"):
        JIntegral(mesh, MATERIAL, "plane_strain", tip=(0.0, 0.0), radius=0.2, face_edges=ligament)
    full = rectangle(1.0, 1.0, nx=20, ny=20, x0=-0.5, y0=-0.5)
    with pytest.raises(InputError, match="symmetric"):
        JIntegral(full, MATERIAL, "plane_strain", tip=(0.0, 0.0), radius=0.2)
    jint = JIntegral(mesh, MATERIAL, "plane_strain", tip=(0.0, 0.0), radius=0.2)
    with pytest.raises(InputError, match="u"):
        jint.j(np.zeros((3, 2)))


# ------------------------------------------------------------------ Freund's problem with the numpy backend
def numpy_backend_class():
    """The backend registered as "numpy"; skip only if its module does not exist at all."""
    from pathlib import Path

    from icrit.run.backend import get_backend

    source = Path(__file__).resolve().parents[1] / "adapters" / "numpy_backend.py"
    try:
        installed = importlib.util.find_spec("icrit.adapters.numpy_backend") is not None
    except ModuleNotFoundError:           # icrit.adapters itself not importable
        installed = False
    if not installed and not source.exists():
        pytest.skip("the numpy backend module (adapters/numpy_backend.py) does not exist")
    return get_backend("numpy")


def test_freund_k_history(tmp_path):
    from icrit.model.loads import Pressure, Step, Symmetry
    from icrit.model.problem import Problem

    backend_class = numpy_backend_class()
    analysis = "plane_strain"
    size, n = 0.1, 100                          # L = 0.1 m, h = L/100 = 1 mm
    h = size / n
    x_tip = 0.0
    base = rectangle(size, size / 2, nx=n, ny=n // 2, x0=-size / 2)
    faces, ligament = crack_groups(base, x_tip)
    mesh = Mesh(base.points, base.cells, "quad",
                edge_groups={**base.edge_groups, "face": faces, "ligament": ligament},
                cell_groups=base.cell_groups)
    p = 1.0e6
    # The roller on the left edge (u_x = 0) is the plane-wave state the face pressure
    # drives (uniaxial strain), so that edge sends nothing to the tip before the mirror
    # image of the tip's own diffracted wave: 2 (L/2)/c_d. The top edge (2 (L/2)/c_d)
    # and the right edge (2 (L/2)/c_d) return their reflections at the same time.
    problem = Problem(mesh, (MATERIAL,), analysis, loads=(
        Pressure("face", Step(p)), Symmetry("ligament", 1), Symmetry("left", 0)))
    c_d = MATERIAL.c_d(analysis)
    t_reflection = size / c_d
    jint = JIntegral(mesh, MATERIAL, analysis, tip=(x_tip, 0.0), radius=size / 4, face_edges=faces)
    backend = backend_class(problem, tmp_path)
    try:
        dt = 0.9 * backend.critical_dt()
        backend.start(dt)
        times, k_values = [], []
        # stop at 0.9 of the reflection time: the explicit scheme lets a small precursor run
        # one cell per substep, ahead of c_d
        while backend.time < 0.9 * t_reflection:
            backend.advance(1)
            t = backend.time
            k = jint.k_I(backend.nodal_field("displacement"), backend.nodal_field("velocity"),
                         backend.nodal_field("acceleration"), face_pressure=p)
            times.append(t)
            k_values.append(k)
    finally:
        backend.close()
    times, k_values = np.array(times), np.array(k_values)
    # Skip the first 5 transit times h/c_d: K grows as sqrt(t) from a field of size c_d t,
    # which the mesh cannot represent while it spans only a few cells. The error depends on
    # c_d t/h alone (the same at h = L/100 and L/200): > 5 % before 3 transits, ≈ 2 % at 4-5.
    window = times > 5 * h / c_d
    assert window.sum() > 50                   # the window holds most of the run
    ratio = k_values[window] / freund_k(p, times[window], MATERIAL, analysis)
    # 3 %: the accuracy asked of K_I(t) from the dynamic J of the stepped fields
    assert np.all(np.abs(ratio - 1) < 0.03)
