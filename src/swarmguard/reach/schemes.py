"""Spatial derivatives, numerical Hamiltonian and time integrators for level-set PDEs.

Each scheme is a function chosen by name in :class:`~.solver.SolverSettings`; the solver calls it
without knowing which it is. References: Osher & Fedkiw, *Level Set Methods* (2003), §3.3 (ENO/WENO),
§5.3 (Lax–Friedrichs); Shu & Osher (1988) for TVD Runge–Kutta.
"""

from __future__ import annotations

from collections.abc import Callable

import numba
import numpy as np

from .grid import Grid

__all__ = [
    "DERIVATIVES",
    "FUSED",
    "INTEGRATORS",
    "lax_friedrichs",
    "lax_friedrichs_compiled",
    "one_sided",
    "upwind1",
    "weno5",
    "weno5_reference",
]

_GHOST = 3
#: the fused kernel's line loops run over a multiple of this many lanes (AVX2: four doubles)
_LANES = 4


def _pad(v: np.ndarray, axis: int, periodic: bool) -> np.ndarray:
    """Three ghost cells each side: wrapped if periodic, else linearly extrapolated."""
    if periodic:
        return np.concatenate(
            [np.take(v, range(-_GHOST, 0), axis), v, np.take(v, range(_GHOST), axis)], axis
        )
    lo0, lo1 = np.take(v, [0], axis), np.take(v, [1], axis)
    hi0, hi1 = np.take(v, [-1], axis), np.take(v, [-2], axis)
    left = [lo0 + (k + 1) * (lo0 - lo1) for k in reversed(range(_GHOST))]
    right = [hi0 + (k + 1) * (hi0 - hi1) for k in range(_GHOST)]
    return np.concatenate([*left, v, *right], axis)


def _diffs(v: np.ndarray, axis: int, h: float, periodic: bool) -> tuple[np.ndarray, int]:
    """Backward differences D⁻ on the padded array: ``d[j] = (P[j+1] - P[j]) / h``."""
    p = _pad(v, axis, periodic)
    return np.diff(p, axis=axis) / h, v.shape[axis]


def _window(d: np.ndarray, axis: int, start: int, n: int) -> np.ndarray:
    idx = [slice(None)] * d.ndim
    idx[axis] = slice(start, start + n)
    return d[tuple(idx)]


def upwind1(v: np.ndarray, axis: int, h: float, periodic: bool) -> tuple[np.ndarray, np.ndarray]:
    """First-order one-sided derivatives (left, right)."""
    d, n = _diffs(v, axis, h, periodic)
    # d[j] is the difference between padded points j and j+1; point i sits at padded index i+3
    return _window(d, axis, _GHOST - 1, n), _window(d, axis, _GHOST, n)


def _weno(v1, v2, v3, v4, v5):
    p1 = v1 / 3 - 7 * v2 / 6 + 11 * v3 / 6
    p2 = -v2 / 6 + 5 * v3 / 6 + v4 / 3
    p3 = v3 / 3 + 5 * v4 / 6 - v5 / 6
    s1 = 13 / 12 * (v1 - 2 * v2 + v3) ** 2 + 0.25 * (v1 - 4 * v2 + 3 * v3) ** 2
    s2 = 13 / 12 * (v2 - 2 * v3 + v4) ** 2 + 0.25 * (v2 - v4) ** 2
    s3 = 13 / 12 * (v3 - 2 * v4 + v5) ** 2 + 0.25 * (3 * v3 - 4 * v4 + v5) ** 2
    eps = 1e-6 * np.maximum.reduce([v1 * v1, v2 * v2, v3 * v3, v4 * v4, v5 * v5]) + 1e-30
    a1, a2, a3 = 0.1 / (s1 + eps) ** 2, 0.6 / (s2 + eps) ** 2, 0.3 / (s3 + eps) ** 2
    return (a1 * p1 + a2 * p2 + a3 * p3) / (a1 + a2 + a3)


def weno5_reference(v, axis: int, h: float, periodic: bool) -> tuple[np.ndarray, np.ndarray]:
    """NumPy oracle of :func:`weno5`."""
    d, n = _diffs(v, axis, h, periodic)
    # D⁻ at point i is d[i + 2]; the left stencil uses D⁻ at i-2..i+2, the right one D⁺ = D⁻ at i+1
    w = [_window(d, axis, s, n) for s in range(6)]  # w[s][i] = D⁻ at point i + s - 2
    left = _weno(w[0], w[1], w[2], w[3], w[4])
    right = _weno(w[5], w[4], w[3], w[2], w[1])
    return left, right


@numba.njit(cache=True, nogil=True, inline="always")
def _weno1(v1, v2, v3, v4, v5):
    """:func:`_weno` for scalars, with one division: the weights a_k = c_k / q_k are brought to a
    common denominator (q_k = (s_k + eps)², at least 1e-60, so the products cannot underflow), and
    the constant divisions are multiplications. Divisions dominated the cost of the solver."""
    p1 = v1 * (1 / 3) - v2 * (7 / 6) + v3 * (11 / 6)
    p2 = -v2 * (1 / 6) + v3 * (5 / 6) + v4 * (1 / 3)
    p3 = v3 * (1 / 3) + v4 * (5 / 6) - v5 * (1 / 6)
    e1, e2, e3 = v1 - 2 * v2 + v3, v2 - 2 * v3 + v4, v3 - 2 * v4 + v5
    f1, f2, f3 = v1 - 4 * v2 + 3 * v3, v2 - v4, 3 * v3 - 4 * v4 + v5
    s1 = (13 / 12) * e1 * e1 + 0.25 * f1 * f1
    s2 = (13 / 12) * e2 * e2 + 0.25 * f2 * f2
    s3 = (13 / 12) * e3 * e3 + 0.25 * f3 * f3
    big = v1 * v1
    big = v2 * v2 if v2 * v2 > big else big  # selects, not max(): they vectorise
    big = v3 * v3 if v3 * v3 > big else big
    big = v4 * v4 if v4 * v4 > big else big
    big = v5 * v5 if v5 * v5 > big else big
    eps = 1e-6 * big + 1e-30
    q1, q2, q3 = (s1 + eps) ** 2, (s2 + eps) ** 2, (s3 + eps) ** 2
    a1, a2, a3 = 0.1 * q2 * q3, 0.6 * q1 * q3, 0.3 * q1 * q2
    return (a1 * p1 + a2 * p2 + a3 * p3) / (a1 + a2 + a3)


@numba.njit(cache=True, nogil=True, parallel=True)
def _weno_rows(rows, h, periodic, left, right):
    """WENO5 along the last axis of ``rows`` [M, n], ghost values as in :func:`_pad`."""
    m, n = rows.shape
    for r in numba.prange(m):
        p = np.empty(n + 2 * _GHOST)
        for i in range(n):
            p[i + _GHOST] = rows[r, i]
        for k in range(_GHOST):
            if periodic:
                p[_GHOST - 1 - k] = rows[r, n - 1 - k]
                p[n + _GHOST + k] = rows[r, k]
            else:
                p[_GHOST - 1 - k] = rows[r, 0] + (k + 1) * (rows[r, 0] - rows[r, 1])
                p[n + _GHOST + k] = rows[r, n - 1] + (k + 1) * (rows[r, n - 1] - rows[r, n - 2])
        d = np.empty(n + 2 * _GHOST - 1)
        for j in range(d.shape[0]):
            d[j] = (p[j + 1] - p[j]) / h
        for i in range(n):
            left[r, i] = _weno1(d[i], d[i + 1], d[i + 2], d[i + 3], d[i + 4])
            right[r, i] = _weno1(d[i + 5], d[i + 4], d[i + 3], d[i + 2], d[i + 1])


def weno5(v: np.ndarray, axis: int, h: float, periodic: bool) -> tuple[np.ndarray, np.ndarray]:
    """Fifth-order WENO one-sided derivatives (left, right), Osher & Fedkiw eqs (3.28)–(3.35).

    Compiled along rows: the axis is moved last, each row is padded with three ghost cells
    (wrapped, or linearly extrapolated) and differenced once.
    """
    rows = np.ascontiguousarray(np.moveaxis(v, axis, -1))
    shape = rows.shape
    flat = rows.reshape(-1, shape[-1])
    left, right = np.empty_like(flat), np.empty_like(flat)
    _weno_rows(flat, float(h), bool(periodic), left, right)
    return (
        np.moveaxis(left.reshape(shape), -1, axis),
        np.moveaxis(right.reshape(shape), -1, axis),
    )


#: spatial derivative schemes by name
DERIVATIVES: dict[str, Callable] = {"upwind1": upwind1, "weno5": weno5}


def one_sided(grid: Grid, v: np.ndarray, scheme: str) -> tuple[list, list]:
    """Left and right derivatives along every axis."""
    f = DERIVATIVES[scheme]
    pairs = [f(v, a, float(grid.spacing[a]), grid.periodic[a]) for a in range(grid.ndim)]
    return [p[0] for p in pairs], [p[1] for p in pairs]


def lax_friedrichs(hamiltonian, left, right, alpha) -> np.ndarray:
    """Lax–Friedrichs right-hand side of ``∂V/∂τ = H(x, ∇V)``: H(x, (p⁻+p⁺)/2) + Σ α_i (p⁺_i − p⁻_i)/2.

    This is Osher & Fedkiw's (5.3) written for the time-to-go form: with ``φ_t + Ĥ = 0`` and
    ``Ĥ = −H``, the dissipation enters with a plus sign. ``alpha`` ``[..., D]`` bounds |∂H/∂p_i|
    (from the dynamics), which makes the scheme monotone. ``hamiltonian(p)`` is evaluated on the
    grid's states (``ControlAffineDynamics.on_grid``).
    """
    pm = np.stack([(a + b) / 2 for a, b in zip(left, right, strict=True)], -1)
    dp = np.stack([(b - a) / 2 for a, b in zip(left, right, strict=True)], -1)
    return hamiltonian(pm) + (alpha * dp).sum(-1)


@numba.njit(cache=True, nogil=True, parallel=True)
def _lf_kernel(left, right, f, gu, gd, su, sd, alpha, out):
    """Lax–Friedrichs right-hand side on flattened points: ``left``/``right`` are ``[D, M]``."""
    d, m = left.shape
    for j in numba.prange(m):
        h = 0.0
        diss = 0.0
        for i in range(d):
            h += 0.5 * (left[i, j] + right[i, j]) * f[j, i]
            diss += alpha[j, i] * 0.5 * (right[i, j] - left[i, j])
        for k in range(gu.shape[2]):
            acc = 0.0
            for i in range(d):
                acc += 0.5 * (left[i, j] + right[i, j]) * gu[j, i, k]
            h += su[k] * abs(acc)
        for k in range(gd.shape[2]):
            acc = 0.0
            for i in range(d):
                acc += 0.5 * (left[i, j] + right[i, j]) * gd[j, i, k]
            h += sd[k] * abs(acc)
        out[j] = h + diss


def lax_friedrichs_compiled(terms, left, right, alpha_flat) -> np.ndarray:
    """Compiled :func:`lax_friedrichs` for control-affine dynamics (``on_grid_terms``)."""
    shape = left[0].shape
    lf = np.stack([a.reshape(-1) for a in left])
    rt = np.stack([a.reshape(-1) for a in right])
    out = np.empty(lf.shape[1])
    _lf_kernel(lf, rt, *terms, alpha_flat, out)
    return out.reshape(shape)


@numba.njit(cache=True, nogil=True, parallel=True)
def _pad3(v, periodic, out):
    """Copy ``v`` [n0, n1, n2] into ``out`` [n0+6, n1+6, >= n2+6] with the ghost cells of :func:`_pad`
    along each axis (corners are left unset: no stencil reads them)."""
    n0, n1, n2 = v.shape
    g = _GHOST
    for i in numba.prange(n0):
        for j in range(n1):
            for k in range(n2):
                out[i + g, j + g, k + g] = v[i, j, k]
            for m in range(g):  # axis 2
                if periodic[2]:
                    out[i + g, j + g, g - 1 - m] = v[i, j, n2 - 1 - m]
                    out[i + g, j + g, n2 + g + m] = v[i, j, m]
                else:
                    out[i + g, j + g, g - 1 - m] = v[i, j, 0] + (m + 1) * (v[i, j, 0] - v[i, j, 1])
                    out[i + g, j + g, n2 + g + m] = v[i, j, n2 - 1] + (m + 1) * (
                        v[i, j, n2 - 1] - v[i, j, n2 - 2]
                    )
        for k in range(n2):
            for m in range(g):  # axis 1
                if periodic[1]:
                    out[i + g, g - 1 - m, k + g] = v[i, n1 - 1 - m, k]
                    out[i + g, n1 + g + m, k + g] = v[i, m, k]
                else:
                    out[i + g, g - 1 - m, k + g] = v[i, 0, k] + (m + 1) * (v[i, 0, k] - v[i, 1, k])
                    out[i + g, n1 + g + m, k + g] = v[i, n1 - 1, k] + (m + 1) * (
                        v[i, n1 - 1, k] - v[i, n1 - 2, k]
                    )
    for j in numba.prange(n1):
        for k in range(n2):
            for m in range(g):  # axis 0
                if periodic[0]:
                    out[g - 1 - m, j + g, k + g] = v[n0 - 1 - m, j, k]
                    out[n0 + g + m, j + g, k + g] = v[m, j, k]
                else:
                    out[g - 1 - m, j + g, k + g] = v[0, j, k] + (m + 1) * (v[0, j, k] - v[1, j, k])
                    out[n0 + g + m, j + g, k + g] = v[n0 - 1, j, k] + (m + 1) * (
                        v[n0 - 1, j, k] - v[n0 - 2, j, k]
                    )


@numba.njit(cache=True, nogil=True, inline="always")
def _ratio(q0, q1, q2, a2, b2):
    """Half the weighted part of Jiang & Peng's (2000) WENO correction Φ of one side: with the
    weights ``w = (q1 q2, 6 q0 q2, 3 q0 q1) / S`` over one common denominator (as :func:`_weno1`),
    ``Φ = (w0 A / 3 + w2 B / 6) / S − B / 12``; this returns the first term halved, ``a2`` and
    ``b2`` being the two third differences ``A`` and ``B`` of the side."""
    return q1 * (q2 * a2 * (1 / 6) + q0 * b2 * 0.25) / (q1 * q2 + q0 * (6.0 * q2 + 3.0 * q1))


@numba.njit(cache=True, nogil=True, inline="always")
def _weno_ms(d0, d1, d2, d3, d4, d5, floor):
    """Half the sum and half the difference of the left and right WENO5 derivatives of one point,
    ``m = (left + right) / 2`` and ``s = (right − left) / 2``, times h, from its six undivided
    backward differences ``d0 … d5`` (h · D⁻ at i−2 … i+3): :func:`_weno1` ``(d0 … d4)`` and
    ``(d5 … d1)`` in Jiang & Peng's form ``central ∓ Φ(second differences)``, whose central part,
    second differences and third difference ``B`` the two sides share (the same values in exact
    arithmetic).

    The two corrections are not formed: their weighted parts ``rL``, ``rR`` (:func:`_ratio`) give
    ``m = central + rR − rL`` and ``s = rR + rL − B / 12``, the sum and difference the
    Lax–Friedrichs Hamiltonian needs. The indicators are Jiang & Peng's divided by 3 (and ε with
    them: the weights are the same), so that each is one multiply-add on its squares, and the two
    sides share two of their six squares. Undivided differences: every indicator and ε scale by h²
    (ε's floor ``floor`` = 4e-30 h²: 4 × 10⁻⁶ max d² + floor is Osher & Fedkiw's ε × 4 h²), the
    derivatives by h, which the caller folds into the terms they multiply."""
    central = (7.0 * (d2 + d3) - d1 - d4) * (1 / 12)
    a, b, c, d, e = d1 - d0, d2 - d1, d3 - d2, d4 - d3, d5 - d4
    b3 = b - 2.0 * c + d  # the third difference both sides use
    x_ab, x_bc = (13 / 3) * (a - b) * (a - b), (13 / 3) * (b - c) * (b - c)
    x_cd, x_de = (13 / 3) * (c - d) * (c - d), (13 / 3) * (d - e) * (d - e)
    s1, s2, s3, s4 = d1 * d1, d2 * d2, d3 * d3, d4 * d4
    mid = s1 if s1 > s2 else s2
    mid = mid if mid > s3 else s3
    mid = mid if mid > s4 else s4
    s0, s5 = d0 * d0, d5 * d5
    lo = mid if mid > s0 else s0
    hi = mid if mid > s5 else s5
    el, er = 4e-6 * lo + floor, 4e-6 * hi + floor
    u0, u1, u2 = a - 3.0 * b, b + c, 3.0 * c - d  # left: Φ(a, b, c, d)
    q0, q1, q2 = x_ab + u0 * u0 + el, x_bc + u1 * u1 + el, x_cd + u2 * u2 + el
    rl = _ratio(q0 * q0, q1 * q1, q2 * q2, a - 2.0 * b + c, b3)
    u0, u1, u2 = e - 3.0 * d, d + c, 3.0 * c - b  # right: Φ(e, d, c, b)
    q0, q1, q2 = x_de + u0 * u0 + er, x_cd + u1 * u1 + er, x_bc + u2 * u2 + er
    rr = _ratio(q0 * q0, q1 * q1, q2 * q2, e - 2.0 * d + c, b3)
    return central + (rr - rl), (rr + rl) - b3 * (1 / 12)


@numba.njit(cache=True, nogil=True, inline="always")
def _weno_line(am3, am2, am1, a0, ap1, ap2, ap3, floor, m, s):
    """:func:`_weno_ms` along a line of points, from seven rows of padded values shifted by
    −3 … +3 along the differenced axis (each ``[n]``), into ``m`` and ``s``. An elementwise loop,
    so the compiler can vectorise it."""
    for k in range(m.shape[0]):
        m[k], s[k] = _weno_ms(
            am2[k] - am3[k], am1[k] - am2[k], a0[k] - am1[k],
            ap1[k] - a0[k], ap2[k] - ap1[k], ap3[k] - ap2[k], floor,
        )  # fmt: skip


@numba.njit(cache=True, nogil=True, inline="always")
def _term(data, table, q, i, j, n):
    """Term ``q`` along the line ``(i, j)``: a view of ``n`` values of its store
    (:func:`_line_terms`)."""
    start = table[q, 0] + i * table[q, 1] + j * table[q, 2]
    return data[start : start + n]


@numba.njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _weno_lf_3d(p, floor, data, table, su, sd, out):
    """Fused WENO5 + Lax–Friedrichs right-hand side on a 3-D grid.

    ``p`` is the padded value array (:func:`_pad3`); ``floor`` ``[3]`` ε's floor per axis
    (:func:`_weno_ms`); ``out`` ``[n0, n1, n2]``. The terms are :func:`_line_terms`' ``data``
    and ``table``: term ``q`` at node ``(i, j, k)`` is
    ``data[table[q, 0] + i table[q, 1] + j table[q, 2] + k]``, the terms in the order
    f ``[D]``, alpha ``[D]``, G_u ``[U, D]``, G_d ``[W, D]``, each divided by the spacing of its
    axis (the derivatives come undivided). Line by line along the last axis, the half sums and
    half differences of the left and right WENO5 derivatives of the three axes go into six short
    buffers, and the numerical Hamiltonian of :func:`lax_friedrichs` is formed from them and the
    terms' lines; no derivative array of the grid's size is stored.
    """
    for i in numba.prange(out.shape[0]):
        _weno_lf_plane(p, i, floor, data, table, su, sd, out)


@numba.njit(cache=True, nogil=True, fastmath=True)
def _weno_lf_plane(p, i, floor, data, table, su, sd, out):
    """One plane ``out[i]`` of :func:`_weno_lf_3d` (a plain function, so that the parallel loop
    around it does not turn its inner loops into nested parallel regions).

    The line loops run over ``p.shape[2] - 6`` lanes, the line's length rounded up to a multiple
    of the vector width (:data:`_LANES`): no scalar remainder iteration (about a seventh of the
    kernel's time at 51 points a line). The lanes past the line read the buffer's extra columns
    and ghost cells (finite values), and their results are dropped."""
    n1, n2 = out.shape[1], out.shape[2]
    nv = p.shape[2] - 2 * _GHOST
    nu, nw = su.shape[0], sd.shape[0]
    buf = np.empty((6, nv))
    ham = np.empty(nv)
    a = i + 3
    for j in range(n1):
        b = j + 3
        c = slice(3, nv + 3)
        _weno_line(
            p[a - 3, b, c], p[a - 2, b, c], p[a - 1, b, c], p[a, b, c],
            p[a + 1, b, c], p[a + 2, b, c], p[a + 3, b, c], floor[0], buf[0], buf[1],
        )  # fmt: skip
        _weno_line(
            p[a, b - 3, c], p[a, b - 2, c], p[a, b - 1, c], p[a, b, c],
            p[a, b + 1, c], p[a, b + 2, c], p[a, b + 3, c], floor[1], buf[2], buf[3],
        )  # fmt: skip
        row = p[a, b]
        _weno_line(
            row[0:nv], row[1 : nv + 1], row[2 : nv + 2], row[3 : nv + 3],
            row[4 : nv + 4], row[5 : nv + 5], row[6 : nv + 6], floor[2], buf[4], buf[5],
        )  # fmt: skip
        # the terms along this line are views of their store (:func:`_line_terms`), not copies;
        # one loop per term, not the terms' loops inside one loop over the line: each is then a
        # plain elementwise loop the compiler vectorises
        f0, f1 = _term(data, table, 0, i, j, nv), _term(data, table, 1, i, j, nv)
        f2, c0 = _term(data, table, 2, i, j, nv), _term(data, table, 3, i, j, nv)
        c1, c2 = _term(data, table, 4, i, j, nv), _term(data, table, 5, i, j, nv)
        for k in range(nv):
            ham[k] = (buf[0, k] * f0[k] + buf[2, k] * f1[k] + buf[4, k] * f2[k]
                      + (c0[k] * buf[1, k] + c1[k] * buf[3, k] + c2[k] * buf[5, k]))  # fmt: skip
        for q in range(nu + nw):
            sq = su[q] if q < nu else sd[q - nu]
            g0 = _term(data, table, 6 + 3 * q, i, j, nv)
            g1 = _term(data, table, 7 + 3 * q, i, j, nv)
            g2 = _term(data, table, 8 + 3 * q, i, j, nv)
            for k in range(nv):
                ham[k] += sq * abs(buf[0, k] * g0[k] + buf[2, k] * g1[k] + buf[4, k] * g2[k])
        row_out = out[i, j]
        for k in range(n2):
            row_out[k] = ham[k]


def _line_terms(shape, terms, lanes: int) -> tuple[np.ndarray, np.ndarray]:
    """Each term (an array over the grid, ``shape`` [n0, n1, n2]) stored for
    :func:`_weno_lf_3d` once along each of the first two axes it does not vary on (exactly
    equal values), always in full along the last one, and padded there with zeros to ``lanes``
    values: ``(data, table)``, term ``q``'s line ``(i, j)`` is ``data[s : s + lanes]``,
    ``s = table[q] · (1, i, j)``.

    Air3D's terms depend on one or two of the three coordinates (f on the heading, G_u on x or
    y, G_d on none): read in full, the twelve ``[M]`` arrays were about a tenth of the fused
    kernel's time in memory traffic. The kernel reads the lines as views, without copying them
    (copies into line buffers were a sixth of its time). The values read are the same, so the
    result is too."""
    parts, table, off = [], np.zeros((len(terms), 3), np.int64), 0
    for q, term in enumerate(terms):
        c = np.asarray(term, dtype=float).reshape(shape)
        for ax in range(c.ndim - 1):
            first = np.take(c, [0], axis=ax)
            if c.shape[ax] > 1 and np.array_equal(c, np.broadcast_to(first, c.shape)):
                c = first
        padded = np.zeros((*c.shape[:-1], lanes))
        padded[..., : c.shape[-1]] = c
        steps = [padded.strides[ax] // padded.itemsize if c.shape[ax] > 1 else 0 for ax in (0, 1)]
        table[q] = [off, *steps]
        parts.append(padded.reshape(-1))
        off += padded.size
    return np.concatenate(parts), table


def weno5_lax_friedrichs_3d(grid: Grid, terms, alpha_flat):
    """A right-hand side ``rhs(v)`` for 3-D grids that fuses :func:`weno5` along the three axes with
    :func:`lax_friedrichs_compiled` in one parallel pass (same numbers to rounding; the tests compare
    the two). The padded buffer is allocated once and reused by every call; the terms are stored
    compactly (:func:`_line_terms`)."""
    if grid.ndim != 3:
        raise ValueError(f"expected a 3-D grid, got {grid.ndim}-D")
    # the last axis rounded up to whole vectors (:func:`_weno_lf_plane`); zeros, so that the
    # columns no ghost cell fills hold finite values
    n0, n1, n2 = grid.shape
    lanes = -(-n2 // _LANES) * _LANES
    buf = np.zeros((n0 + 2 * _GHOST, n1 + 2 * _GHOST, lanes + 2 * _GHOST))
    f, gu, gd, su, sd = terms
    # each term divided by the spacing of the axis whose derivative it multiplies: the kernel's
    # derivatives are undivided (:func:`_weno_ms`)
    inv_h = 1.0 / np.asarray(grid.spacing, dtype=float)
    data, table = _line_terms(grid.shape, (
        [f[:, d] * inv_h[d] for d in range(3)] + [alpha_flat[:, d] * inv_h[d] for d in range(3)]
        + [gu[:, d, q] * inv_h[d] for q in range(gu.shape[2]) for d in range(3)]
        + [gd[:, d, q] * inv_h[d] for q in range(gd.shape[2]) for d in range(3)]
    ), lanes)  # fmt: skip
    su, sd = np.ascontiguousarray(su, dtype=float), np.ascontiguousarray(sd, dtype=float)
    periodic = np.array(grid.periodic, dtype=np.bool_)
    floor = 4e-30 * np.asarray(grid.spacing, dtype=float) ** 2

    def rhs(v: np.ndarray) -> np.ndarray:
        _pad3(np.ascontiguousarray(v), periodic, buf)
        out = np.empty(grid.shape)
        _weno_lf_3d(buf, floor, data, table, su, sd, out)
        return out

    return rhs


#: fused right-hand sides by (scheme, number of dimensions); other cases use the generic path
FUSED: dict[tuple[str, int], Callable] = {("weno5", 3): weno5_lax_friedrichs_3d}


@numba.njit(cache=True, nogil=True, parallel=True)
def _lincomb(a, x, b, y, c, z, out):
    """``out = a x + b y + c z`` over flat arrays, in one pass (NumPy would make four)."""
    for i in numba.prange(out.shape[0]):
        out[i] = a * x[i] + b * y[i] + c * z[i]


def _comb(a, x, b, y, c, z):
    out = np.empty(x.shape)
    _lincomb(float(a), x.reshape(-1), float(b), y.reshape(-1), float(c), z.reshape(-1),
             out.reshape(-1))  # fmt: skip
    return out


def euler(rhs, v, dt):
    """Forward Euler: ``v + dt·L(v)``."""
    return _comb(1.0, v, 0.0, v, dt, rhs(v))


def rk2(rhs, v, dt):
    """TVD RK2 (Shu & Osher 1988): Heun's method as a convex combination of Euler steps."""
    v1 = _comb(1.0, v, 0.0, v, dt, rhs(v))
    return _comb(0.5, v, 0.5, v1, 0.5 * dt, rhs(v1))


def rk3(rhs, v, dt):
    """TVD RK3 (Shu & Osher 1988), three Euler stages combined convexly."""
    v1 = _comb(1.0, v, 0.0, v, dt, rhs(v))
    v2 = _comb(0.75, v, 0.25, v1, 0.25 * dt, rhs(v1))
    return _comb(1 / 3, v, 2 / 3, v2, 2 / 3 * dt, rhs(v2))


#: TVD time integrators by name
INTEGRATORS: dict[str, Callable] = {"euler": euler, "rk2": rk2, "rk3": rk3}
