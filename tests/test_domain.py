"""Security-domain sets of a UAV pair: unavoidable, conflict, victory domain, safe controls."""

from __future__ import annotations

import numpy as np
import pytest

from swarmguard.reach import (
    Air3D,
    Grid,
    conflict,
    interpolate,
    safe_interval,
    straight_line_conflict,
    unavoidable,
    victory_domain,
)

R, T = 5.0, 2.8


@pytest.fixture(scope="module")
def grid():
    return Grid.from_bounds([-6, -10, 0], [20, 10, 2 * np.pi], (25, 25, 25), (False, False, True))


@pytest.fixture(scope="module")
def domain(grid):
    return victory_domain(grid, Air3D(), R, T, settings="medium")


def test_sets_are_nested(grid, domain):
    # unavoidable (UAV's best) ⊂ conflict (UAV straight, other worst) ⊇ nominal (both straight)
    unav = unavoidable(grid, Air3D(), R, T, "medium") < 0
    conf = conflict(grid, Air3D(), R, T, "medium") < 0
    nominal = straight_line_conflict(grid, Air3D(), R, T) < 0
    assert (unav <= conf).all()
    assert (nominal <= conf).mean() > 0.995  # grid-accurate: the closed form has no diffusion
    assert unav.sum() < conf.sum()
    np.testing.assert_array_equal(domain.values < 0, unav)


def test_discriminating_kernel_converges(grid):
    d = victory_domain(grid, Air3D(), R, 1.0, grow_until_converged=True, settings="low")
    assert d.converged and d.horizon <= 6.0
    assert all(b >= a - 1e-12 for a, b in zip(d.volumes, d.volumes[1:], strict=False))


def test_interpolation_is_exact_for_linear_functions(grid):
    x = grid.states
    v = 2.0 * x[..., 0] - 3.0 * x[..., 1]
    pts = np.array([[0.3, 1.7, 0.2], [-5.0, 9.0, 6.2], [19.9, -9.9, 3.0]])
    np.testing.assert_allclose(interpolate(grid, v, pts), 2 * pts[:, 0] - 3 * pts[:, 1], atol=1e-9)


def test_safe_interval_far_and_inside(domain):
    pts = np.array([[18.0, 8.0, 0.0], [9.0, 0.5, np.pi]])
    lo, hi, empty, _, value = safe_interval(domain, Air3D(), pts, dt=0.05)
    # far inside the victory domain every turn rate is safe
    assert not empty[0] and lo[0] == -1.0 and hi[0] == 1.0 and value[0] > 0
    # head-on at 9 m: inside the unavoidable set, nothing is safe
    assert empty[1] and value[1] < 0


def test_safe_interval_near_the_boundary_restricts_and_contains_u_star(grid, domain):
    x = grid.states.reshape(-1, 3)
    v = domain.values.reshape(-1)
    band = x[(v > 0.05) & (v < 0.3)]
    lo, hi, empty, u_star, _ = safe_interval(domain, Air3D(), band, dt=0.05)
    ok = ~empty
    assert ok.mean() > 0.9
    assert ((hi - lo)[ok] < 2.0 - 1e-9).any()  # some controls are ruled out near the boundary
    assert ((u_star[ok] >= lo[ok] - 1e-12) & (u_star[ok] <= hi[ok] + 1e-12)).all()


def test_safe_interval_needs_a_scalar_control(domain):
    class Two(Air3D):
        @property
        def u_max(self):
            return np.array([1.0, 1.0])

    with pytest.raises(ValueError, match="scalar control"):
        safe_interval(domain, Two(), np.zeros((1, 3)))


def test_cache_hits_and_rejects_bad_files(tmp_path):
    from swarmguard.reach.cache import cached_domain

    g = Grid.from_bounds([-6, -10, 0], [20, 10, 2 * np.pi], (11, 11, 11), (False, False, True))
    first, hit = cached_domain(g, Air3D(), R, 1.0, "low", cache_dir=tmp_path)
    assert not hit
    (path,) = tmp_path.glob("domain-*.npz")
    again, hit = cached_domain(g, Air3D(), R, 1.0, "low", cache_dir=tmp_path)
    assert hit and np.array_equal(again.values, first.values)
    # other parameters: another key, another file
    _, hit = cached_domain(g, Air3D(vb=6.0), R, 1.0, "low", cache_dir=tmp_path)
    assert not hit and len(list(tmp_path.glob("domain-*.npz"))) == 2
    # a corrupt file is detected, recomputed and replaced, never used
    path.write_bytes(path.read_bytes()[:100])
    fixed, hit = cached_domain(g, Air3D(), R, 1.0, "low", cache_dir=tmp_path)
    assert not hit and np.array_equal(fixed.values, first.values)
    # tampered values fail the checksum
    with np.load(path) as npz:
        data = dict(npz)
    data["values"] = data["values"] + 1.0
    np.savez(path, **data)
    _, hit = cached_domain(g, Air3D(), R, 1.0, "low", cache_dir=tmp_path)
    assert not hit
    assert not list(tmp_path.glob(".domain-*"))  # no temporary left behind
