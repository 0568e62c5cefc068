"""Constant-speed 3-D point-mass UAV: seed section 2.2, eqs (1)–(7).

Position rates (eqs 1–3)::

    x' = V cos(gamma) cos(psi),   y' = V cos(gamma) sin(psi),   z' = V sin(gamma)

Angular rates proportional to the blended deviation (eqs 6–7), bounded by the manoeuvre limits that
eqs (4)–(5) impose through the lateral and normal accelerations::

    psi'   = sat(k_psi   * dpsi,   psi_rate_max)
    gamma' = sat(k_gamma * dgamma, gamma_rate_max),   |gamma| <= gamma_max

One step integrates the rates with the midpoint angle, which is second order in ``dt`` and exact for
straight flight.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit, kernel, prange
from .params import GRAVITY

__all__ = [
    "advance",
    "advance_reference",
    "gamma_rate_limit",
    "psi_rate_limit",
    "unit_velocity",
    "wrap_angle",
]


def psi_rate_limit(
    speed: float, max_roll_deg: float, load_factor_yaw: float, min_turn_radius: float
) -> float:
    """Largest heading rate |psi'| [rad/s] the airframe allows (seed eq. 4 with its limits).

    The lateral acceleration ``V psi'`` is bounded by the coordinated-turn value ``g tan(phi_max)``,
    by the yaw-plane load factor ``g n_y`` and by the minimum turn radius ``V^2 / R_min``.
    """
    a_lat = min(GRAVITY * math.tan(math.radians(max_roll_deg)), GRAVITY * load_factor_yaw)
    return min(a_lat / speed, speed / min_turn_radius)


def gamma_rate_limit(speed: float, load_factor_pitch: float, min_turn_radius: float) -> float:
    """Largest path-angle rate |gamma'| [rad/s] (seed eq. 5 with its limits).

    The normal acceleration available beyond the 1 g that holds the UAV up is ``g (n_z - 1)``; the
    pitch-plane turn radius is bounded by the same ``R_min`` as the horizontal one.
    """
    return min(GRAVITY * (load_factor_pitch - 1.0) / speed, speed / min_turn_radius)


@jit
def _wrap(a: float) -> float:
    a = (a + math.pi) % (2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to (-pi, pi] (NumPy; the kernels use a scalar twin)."""
    a = np.asarray(a, dtype=float)
    out = np.mod(a + np.pi, 2.0 * np.pi)
    out = np.where(out <= 0.0, out + 2.0 * np.pi, out)
    return out - np.pi


@kernel(cost=2)  # three trigonometric calls per UAV
def _unit_velocity_kernel(psi, gamma, out):
    for i in prange(psi.shape[0]):
        cg = math.cos(gamma[i])
        out[i, 0] = cg * math.cos(psi[i])
        out[i, 1] = cg * math.sin(psi[i])
        out[i, 2] = math.sin(gamma[i])


def unit_velocity(psi: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """Unit flight directions ``[N, 3]``, eqs (1)–(3) with V = 1 (compiled twin of ``state.velocity``)."""
    out = np.empty((psi.shape[0], 3))
    _unit_velocity_kernel(psi, gamma, out)
    return out


@kernel(cost=6)  # the turn-rate limits and one Euler step per UAV
def _advance_kernel(
    pos, psi, gamma, speed, dpsi, dgamma, k_psi, k_gamma, psi_max, gamma_rate_max, gamma_max, dt,
    planar, override, override_gamma, out_pos, out_psi, out_gamma, out_rate_psi, out_rate_gamma,
):  # fmt: skip
    for i in prange(pos.shape[0]):
        # a scripted intruder's commanded turn rate replaces the rule command (NaN: none)
        rp = k_psi[i] * dpsi[i] if math.isnan(override[i]) else override[i]
        if rp > psi_max[i]:
            rp = psi_max[i]
        elif rp < -psi_max[i]:
            rp = -psi_max[i]
        rg = 0.0
        if not planar:
            # likewise a guided intruder's commanded path-angle rate (NaN: none)
            rg = k_gamma[i] * dgamma[i] if math.isnan(override_gamma[i]) else override_gamma[i]
            if rg > gamma_rate_max[i]:
                rg = gamma_rate_max[i]
            elif rg < -gamma_rate_max[i]:
                rg = -gamma_rate_max[i]
            # the path-angle bound is a hard stop: no rate pushes further past it
            if gamma[i] + rg * dt > gamma_max[i]:
                rg = (gamma_max[i] - gamma[i]) / dt
            elif gamma[i] + rg * dt < -gamma_max[i]:
                rg = (-gamma_max[i] - gamma[i]) / dt
        pm = psi[i] + 0.5 * rp * dt
        gm = gamma[i] + 0.5 * rg * dt
        step = speed[i] * dt
        cg = math.cos(gm)
        out_pos[i, 0] = pos[i, 0] + step * cg * math.cos(pm)
        out_pos[i, 1] = pos[i, 1] + step * cg * math.sin(pm)
        out_pos[i, 2] = pos[i, 2] + step * math.sin(gm)
        out_psi[i] = _wrap(psi[i] + rp * dt)
        out_gamma[i] = gamma[i] + rg * dt
        out_rate_psi[i] = rp
        out_rate_gamma[i] = rg


def advance(pos, psi, gamma, speed, dpsi, dgamma, params, override=None, override_gamma=None):
    """One integration step of eqs (1)–(7) for all UAVs (compiled).

    Args:
        pos: ``[N, 3]`` m; psi, gamma: ``[N]`` rad; speed: ``[N]`` m/s.
        dpsi, dgamma: blended angle deviations ``[N]`` rad (eqs 8–9).
        params: ``FlightParams``.
        override: ``[N]`` commanded heading rate [rad/s] replacing ``k_psi * dpsi`` (NaN: none);
            still bounded by ``psi_rate_max``.
        override_gamma: ``[N]`` commanded path-angle rate [rad/s] replacing ``k_gamma * dgamma``
            (NaN: none); still bounded by ``gamma_rate_max`` and the hard stop at ``gamma_max``,
            and ignored in planar runs.

    Returns:
        ``(pos, psi, gamma, psi_rate, gamma_rate)``: the new state and the applied rates [rad/s].
    """
    n = pos.shape[0]
    out_pos = np.empty((n, 3))
    out_psi, out_gamma = np.empty(n), np.empty(n)
    out_rp, out_rg = np.empty(n), np.empty(n)
    if override is None or override_gamma is None:
        none = np.full(n, np.nan)
        override = none if override is None else override
        override_gamma = none if override_gamma is None else override_gamma
    _advance_kernel(
        pos, psi, gamma, speed, dpsi, dgamma, params.k_psi, params.k_gamma, params.psi_rate_max,
        params.gamma_rate_max, params.gamma_max, float(params.dt), bool(params.planar), override,
        override_gamma, out_pos, out_psi, out_gamma, out_rp, out_rg,
    )  # fmt: skip
    return out_pos, out_psi, out_gamma, out_rp, out_rg


def advance_reference(
    pos, psi, gamma, speed, dpsi, dgamma, params, override=None, override_gamma=None
):
    """NumPy oracle of :func:`advance` (same equations, same order of operations)."""
    dt = float(params.dt)
    cmd = params.k_psi * dpsi
    if override is not None:
        cmd = np.where(np.isnan(override), cmd, override)
    rp = np.clip(cmd, -params.psi_rate_max, params.psi_rate_max)
    if params.planar:
        rg = np.zeros_like(gamma)
    else:
        cmd_g = params.k_gamma * dgamma
        if override_gamma is not None:
            cmd_g = np.where(np.isnan(override_gamma), cmd_g, override_gamma)
        rg = np.clip(cmd_g, -params.gamma_rate_max, params.gamma_rate_max)
        rg = np.where(gamma + rg * dt > params.gamma_max, (params.gamma_max - gamma) / dt, rg)
        rg = np.where(gamma + rg * dt < -params.gamma_max, (-params.gamma_max - gamma) / dt, rg)
    pm = psi + 0.5 * rp * dt
    gm = gamma + 0.5 * rg * dt
    step = speed * dt
    new_pos = pos + np.stack(
        [step * np.cos(gm) * np.cos(pm), step * np.cos(gm) * np.sin(pm), step * np.sin(gm)], axis=1
    )
    return new_pos, wrap_angle(psi + rp * dt), gamma + rg * dt, rp, rg
