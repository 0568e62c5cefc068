"""The HJI level-set solver against closed forms and the air3D game's known properties."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from swarmguard.reach import Air3D, Grid, SolverSettings, backward_reachable_tube
from swarmguard.reach.schemes import (
    FUSED,
    lax_friedrichs,
    lax_friedrichs_compiled,
    one_sided,
    upwind1,
    weno5,
    weno5_reference,
)

BOX_LO, BOX_HI = [-6.0, -10.0, 0.0], [20.0, 10.0, 2 * np.pi]
R = 5.0


def air3d_grid(n: int) -> Grid:
    return Grid.from_bounds(BOX_LO, BOX_HI, (n, n, n), (False, False, True))


def collision(g: Grid) -> np.ndarray:
    x = g.states
    return np.hypot(x[..., 0], x[..., 1]) - R


def no_manoeuvre_exact(g: Grid, horizon: float) -> np.ndarray:
    """min over t in [0, T] of |p + w t| - R, w = (-va + vb cos psi, vb sin psi): straight flight."""
    x = g.states
    w = np.stack([-5 + 5 * np.cos(x[..., 2]), 5 * np.sin(x[..., 2])], -1)
    p = x[..., :2]
    ww = (w * w).sum(-1)
    t = np.clip(-(p * w).sum(-1) / np.where(ww > 0, ww, 1.0), 0.0, horizon)
    return np.linalg.norm(p + w * t[..., None], axis=-1) - R


@pytest.mark.parametrize("scheme", [upwind1, weno5])
def test_derivatives_of_smooth_functions(scheme):
    g = Grid.from_bounds([0.0, 0.0], [1.0, 2 * np.pi], (41, 64), (False, True))
    x = g.states
    v = x[..., 0] ** 2 + np.sin(x[..., 1])
    order_tol = {upwind1: 0.06, weno5: 1e-3}[scheme]
    left, right = scheme(v, 1, float(g.spacing[1]), True)
    np.testing.assert_allclose(left, np.cos(x[..., 1]), atol=order_tol * 2)
    np.testing.assert_allclose(right, np.cos(x[..., 1]), atol=order_tol * 2)
    left, right = scheme(v, 0, float(g.spacing[0]), False)
    # away from the extrapolated ends (ghost cells are linear there, so the ends are first order)
    inner = slice(3, -3)
    np.testing.assert_allclose(left[inner], 2 * x[inner, :, 0], atol=order_tol)
    np.testing.assert_allclose(right[inner], 2 * x[inner, :, 0], atol=order_tol)
    assert np.abs(left - 2 * x[..., 0]).max() <= g.spacing[0] + 1e-12


@pytest.mark.parametrize("preset", ["low", "high"])
def test_no_manoeuvre_tube_matches_closed_form(preset):
    g = air3d_grid(25)
    _, v = backward_reachable_tube(g, Air3D(u_bound=0.0, d_bound=0.0), collision(g), 2.8, preset)
    exact = no_manoeuvre_exact(g, 2.8)
    near = np.abs(exact) < 1.0
    # to grid accuracy near the boundary of the set: within one cell
    assert np.abs(v[0] - exact)[near].max() < g.spacing[:2].max()
    assert ((v[0] < 0) != (exact < 0)).mean() < 0.01


@pytest.fixture(scope="module")
def air3d_25():
    g = air3d_grid(25)
    times, v = backward_reachable_tube(
        g, Air3D(), collision(g), 2.8, "medium", times=np.array([0.0, 1.0, 2.0, 2.8])
    )
    return g, times, v


def test_air3d_volume_near_the_known_result(air3d_25):
    _, _, v = air3d_25
    frac = (v[-1] < 0).mean()
    assert 0.20 < frac < 0.32  # about 26 % on 51^3 (Mitchell's air3D); 25^3 is coarse


def test_air3d_tube_grows_and_is_symmetric(air3d_25):
    g, _, v = air3d_25
    sets = v < 0
    for a, b in itertools.pairwise(sets):
        assert (a <= b).all()  # a tube: nested in the horizon
    # (x, y, psi) -> (x, -y, -psi): y axis reversed, psi index i -> (-i) mod n
    n = g.shape[2]
    mirror = v[-1][:, ::-1, :][:, :, (-np.arange(n)) % n]
    np.testing.assert_allclose(v[-1], mirror, atol=1e-8)


def test_air3d_tube_inside_the_no_manoeuvre_set(air3d_25):
    g, _, v = air3d_25
    _, straight = backward_reachable_tube(g, Air3D(u_bound=0.0), collision(g), 2.8, "medium")
    assert ((v[-1] < 0) <= (straight[0] < 0)).all()


def test_known_points(air3d_25):
    g, _, v = air3d_25
    ax = [g.axis(d) for d in range(3)]

    def value(x, y, psi):
        i = [int(np.argmin(np.abs(ax[d] - c))) for d, c in enumerate((x, y, psi))]
        return v[-1][tuple(i)]

    assert value(7.0, 0.0, np.pi) < 0  # head-on, on a collision course, close: unavoidable
    assert value(-5.5, 0.0, np.pi) > 0  # behind the evader and flying away: safe
    assert value(18.0, 8.0, 0.0) > 0  # far, same heading: safe


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="scheme"):
        SolverSettings(scheme="weno9")
    with pytest.raises(ValueError, match="preset"):
        backward_reachable_tube(air3d_grid(5), Air3D(), np.zeros((5, 5, 5)), 1.0, "ultra")


def test_compiled_kernels_match_their_numpy_twins():
    g = Grid.from_bounds(
        [-6.0, -10.0, 0.0], [20.0, 10.0, 2 * np.pi], (17, 19, 23), (False, False, True)
    )
    x = g.states
    rng = np.random.default_rng(4)
    v = collision(g) + 0.3 * np.sin(3 * x[..., 2]) + 0.01 * rng.normal(size=g.shape)
    for a in range(3):
        h, per = float(g.spacing[a]), g.periodic[a]
        for got, want in zip(weno5(v, a, h, per), weno5_reference(v, a, h, per), strict=True):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    left, right = one_sided(g, v, "weno5")
    for dyn in (Air3D(), Air3D(va=3.0, vb=7.0, u_bound=0.5, d_bound=1.5)):
        alpha = dyn.partial_max(x)
        want = lax_friedrichs(dyn.on_grid(x), left, right, alpha)
        got = lax_friedrichs_compiled(dyn.on_grid_terms(x), left, right, alpha.reshape(-1, 3))
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        # and the precomputed Hamiltonian is the declared one
        p = rng.normal(size=x.shape)
        np.testing.assert_allclose(dyn.on_grid(x)(p), dyn.hamiltonian(x, p), atol=1e-12)


@pytest.mark.parametrize("periodic", [(False, False, True), (True, False, False), (False,) * 3])
def test_fused_right_hand_side_matches_the_per_axis_path(periodic):
    g = Grid.from_bounds([-6.0, -10.0, 0.0], [20.0, 10.0, 2 * np.pi], (13, 17, 11), periodic)
    x = g.states
    rng = np.random.default_rng(7)
    # a kinked function (the min of two cones) plus noise exercises all three WENO stencils
    v = np.minimum(collision(g), np.abs(x[..., 1] - 2.0) - 1.0) + 0.05 * rng.normal(size=g.shape)
    dyn = Air3D(va=3.0, vb=7.0, u_bound=0.5, d_bound=1.5)
    terms = dyn.on_grid_terms(x)
    alpha = np.ascontiguousarray(dyn.partial_max(x).reshape(-1, 3))
    left, right = one_sided(g, v, "weno5")
    want = lax_friedrichs(dyn.on_grid(x), left, right, alpha.reshape(*g.shape, 3))
    got = FUSED[("weno5", 3)](g, terms, alpha)(v)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)
    # and a whole tube agrees with the unfused solver
    _, a = backward_reachable_tube(g, dyn, collision(g), 0.5, "high")
    _, b = backward_reachable_tube(g, dyn, collision(g), 0.5, "high", fuse=False)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)


@pytest.mark.parametrize(
    ("shape", "periodic"),
    [
        ((9, 10, 12), (False, False, True)),  # whole vectors along the line
        ((8, 9, 3), (True, False, False)),  # a line shorter than one vector
        ((7, 5, 13), (False, True, False)),  # padding lanes, unequal spacings
        ((6, 11, 6), (True, True, True)),
    ],
)
def test_fused_kernel_matches_the_numpy_oracle_on_rough_and_flat_fields(shape, periodic):
    """The fused kernel (whole vectors along the line, undivided differences, the spacing folded
    into the terms) against Lax–Friedrichs of the per-axis NumPy oracle, on noise and on a field
    with flat parts (ε's floor), to rounding."""
    g = Grid.from_bounds([-6.0, -10.0, 0.0], [20.0, 10.0, 2 * np.pi], shape, periodic)
    x = g.states
    rng = np.random.default_rng(11)
    dyn = Air3D(va=3.0, vb=7.0, u_bound=0.5, d_bound=1.5)
    alpha = np.ascontiguousarray(dyn.partial_max(x).reshape(-1, 3))
    rhs = FUSED[("weno5", 3)](g, dyn.on_grid_terms(x), alpha)
    for v in (rng.normal(size=g.shape), np.maximum(collision(g), 0.0), np.zeros(g.shape)):
        pairs = [weno5_reference(v, a, float(g.spacing[a]), g.periodic[a]) for a in range(3)]
        want = lax_friedrichs(
            dyn.on_grid(x), [p[0] for p in pairs], [p[1] for p in pairs], alpha.reshape(*shape, 3)
        )
        got = rhs(v)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * max(np.abs(want).max(), 1.0))


def test_library_closed_form_matches_the_independent_one():
    from swarmguard.reach import straight_line_conflict

    g = air3d_grid(15)
    np.testing.assert_allclose(
        straight_line_conflict(g, Air3D(), R, 2.8), no_manoeuvre_exact(g, 2.8), atol=1e-12
    )


def _plane():
    g = Grid.from_bounds([-6, -10, 0], [20, 10, 2 * np.pi], (14, 11, 12), (False, False, True))
    x = g.states
    return g, 2.0 * x[..., 0] - 3.0 * x[..., 1] + np.cos(x[..., 2])


def test_interpolation_off_the_box_raises_by_default():
    from swarmguard.reach.interpolate import interpolate

    g, v = _plane()
    pts = np.array([[0.0, 0.0, 1.0], [20.5, 0.0, 1.0], [0.0, -11.0, 1.0]])
    with pytest.raises(ValueError, match=r"2 of 3 points lie outside the table's box"):
        interpolate(g, v, pts)
    with pytest.raises(ValueError, match=r"2 of 3 points"):
        interpolate(g, np.stack([v, v], -1), pts)  # with channels too
    with pytest.raises(ValueError, match="expected outside in"):
        interpolate(g, v, pts, outside="wrap")


def test_interpolation_outside_policies_and_the_mask():
    from swarmguard.reach.interpolate import interpolate

    g, v = _plane()
    # on the box's faces and corners is inside; a periodic axis is never outside
    edge = np.array([[-6.0, -10.0, 0.0], [20.0, 10.0, 7.0], [20.0, -10.0, -3.0]])
    val, off = interpolate(g, v, edge, return_outside=True)
    assert not off.any() and np.isfinite(val).all()
    pts = np.array([[0.0, 0.0, 1.0], [25.0, 0.0, 1.0], [0.0, -11.0, 1.0], [np.nan, 0.0, 1.0]])
    val, off = interpolate(g, v, pts, outside="nan", return_outside=True)
    np.testing.assert_array_equal(off, [False, True, True, True])
    assert np.isfinite(val[0]) and np.isnan(val[1:]).all()
    clamped, off2 = interpolate(g, v, pts, outside="clamp", return_outside=True)
    np.testing.assert_array_equal(off, off2)
    np.testing.assert_allclose(clamped[1], interpolate(g, v, [[20.0, 0.0, 1.0]])[0])
    np.testing.assert_allclose(clamped[2], interpolate(g, v, [[0.0, -10.0, 1.0]])[0])
    assert np.isnan(clamped[3])  # a non-finite point has no nearest point of the box


def test_safe_interval_off_the_table_is_refused_unless_asked():
    from swarmguard.reach import safe_interval, victory_domain

    g = Grid.from_bounds([-6, -10, 0], [20, 10, 2 * np.pi], (15, 15, 15), (False, False, True))
    dom = victory_domain(g, Air3D(), 5.0, 1.0, settings="low")
    far = np.array([[50.0, 0.0, np.pi]])
    with pytest.raises(ValueError, match="outside the table's box"):
        safe_interval(dom, Air3D(), far, 0.05)
    *_, value = safe_interval(dom, Air3D(), far, 0.05, outside="nan")
    assert np.isnan(value).all()
    *_, clamped = safe_interval(dom, Air3D(), far, 0.05, outside="clamp")
    assert np.isfinite(clamped).all()


def test_a_grid_or_dynamics_that_is_not_finite_raises_instead_of_hanging():
    import pytest

    from swarmguard.reach import collision_region

    with pytest.raises(ValueError, match="finite bounds"):
        Grid.from_bounds(
            [-1e308, -1e308, 0], [1e308, 1e308, 6.28], (11, 11, 11), (False, False, True)
        )
    g = Grid.from_bounds([-6, -10, 0], [20, 10, 2 * np.pi], (11, 11, 11), (False, False, True))
    with pytest.raises(ValueError, match="finite dynamics"):
        backward_reachable_tube(g, Air3D(va=np.inf), collision_region(g, 5.0), 1.0)
    with pytest.raises(ValueError, match="finite horizon"):
        backward_reachable_tube(g, Air3D(), collision_region(g, 5.0), np.inf)


def test_the_generic_no_manoeuvre_system_matches_air3d_own():
    from swarmguard.reach import collision_region
    from swarmguard.reach.dynamics import HeldControl

    g = Grid.from_bounds([-6, -10, 0], [20, 10, 2 * np.pi], (21, 21, 21), (False, False, True))
    dyn = Air3D()
    target = collision_region(g, 5.0)
    own = backward_reachable_tube(g, dyn.no_manoeuvre(), target, 1.0, "low")[1]
    generic = backward_reachable_tube(g, HeldControl(dyn), target, 1.0, "low")[1]
    np.testing.assert_allclose(generic, own, atol=1e-12)
    assert HeldControl(dyn).u_max.tolist() == [0.0] and HeldControl(dyn).d_max.tolist() == [1.0]


def test_line_terms_store_each_term_once_per_axis_it_varies_on():
    from swarmguard.reach.schemes import _line_terms

    shape, lanes = (4, 5, 6), 8
    rng = np.random.default_rng(2)
    i, j, k = np.meshgrid(*(np.arange(n) for n in shape), indexing="ij")
    terms = [
        rng.normal(size=shape),  # varies everywhere: stored whole
        np.cos(0.3 * k) + 0 * i,  # on the last axis only
        2.0 * i - j,  # on the first two (and in full along the last)
        np.full(shape, -1.0),  # constant: one line
    ]
    data, table = _line_terms(shape, [t.reshape(-1) for t in terms], lanes)
    assert data.size == (20 + 1 + 20 + 1) * lanes
    assert (table[3, 1:] == 0).all() and (table[1, 1:] == 0).all() and (table[2, 1:] > 0).all()
    for q, t in enumerate(terms):  # every node reads back its exact value, the padding is zero
        start = table[q, 0] + i[..., :1] * table[q, 1] + j[..., :1] * table[q, 2]
        got = data[start + np.arange(lanes)]
        assert np.array_equal(got[..., : shape[2]], t), q
        assert (got[..., shape[2] :] == 0).all(), q
