"""Non-cooperative intruders: aircraft that obey no rule and fly a script.

An intruder is a one-UAV group after the swarms (``scenario.IntruderConfig``). It flies one of two
scripts:

- a turn-rate schedule: a constant rate inside a time window, straight and level flight outside it
  (:func:`scripted_rates`);
- a path of 3-D waypoints (:func:`guided_rates`), followed by a saturated proportional guidance
  law. The intruder steers its heading and its path angle toward the line of sight to its next
  waypoint::

      psi'   = sat(k_psi   * wrap(psi_los - psi),             psi_rate_max)
      gamma' = sat(k_gamma * (clip(gamma_los, +-gamma_max) - gamma), gamma_rate_max)

  with ``psi_los = atan2(dy, dx)`` and ``gamma_los = atan2(dz, |(dx, dy)|)`` of ``d = waypoint -
  position``; the kinematics keep ``|gamma| <= gamma_max`` as a hard stop. The intruder moves on to
  its next waypoint inside its capture radius (the simulator's waypoint capture, ``waypoints.py``:
  an intruder is a group of one). Past its last waypoint it flies straight on and levels off
  (``gamma' = sat(-k_gamma * gamma)``).

The simulator asks for both every step; their rates override the rules' command (NaN: the UAV is
not flown by that script).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit
from .kinematics import wrap_angle

__all__ = [
    "guided_rates",
    "guided_rates_reference",
    "scripted_rates",
    "scripted_rates_reference",
]


@jit
def _scripted_kernel(t, scripted, rate, window, out):
    for i in range(out.shape[0]):
        if not scripted[i]:
            out[i] = np.nan
        elif window[i, 0] <= t < window[i, 1]:
            out[i] = rate[i]
        else:
            out[i] = 0.0


def scripted_rates(t: float, scripted, rate, window) -> np.ndarray:
    """Turn-rate override [rad/s] ``[N]`` of the scripted intruders at time ``t`` [s]: their rate
    inside their window ``[N, 2]``, 0 outside it, NaN for every UAV that is not scripted (the rules
    fly it). :func:`scripted_rates_reference` is its NumPy twin."""
    out = np.empty(scripted.shape[0])
    _scripted_kernel(float(t), scripted, rate, window, out)
    return out


def scripted_rates_reference(t: float, scripted, rate, window) -> np.ndarray:
    """NumPy oracle of :func:`scripted_rates`."""
    on = (t >= window[:, 0]) & (t < window[:, 1])
    return np.where(scripted, np.where(on, rate, 0.0), np.nan)


@jit
def _sat(v, bound):
    return bound if v > bound else (-bound if v < -bound else v)


@jit
def _guided_kernel(
    pos, psi, gamma, target, guided, k_psi, k_gamma, psi_max, gamma_rate_max, gamma_max,
    out_psi, out_gamma,
):  # fmt: skip
    for i in range(pos.shape[0]):
        if not guided[i]:
            out_psi[i] = np.nan
            out_gamma[i] = np.nan
            continue
        if math.isnan(target[i, 0]):  # route done: straight on, level off
            out_psi[i] = 0.0
            out_gamma[i] = _sat(-k_gamma[i] * gamma[i], gamma_rate_max[i])
            continue
        dx = target[i, 0] - pos[i, 0]
        dy = target[i, 1] - pos[i, 1]
        dz = target[i, 2] - pos[i, 2]
        err = math.atan2(dy, dx) - psi[i]
        err = (err + math.pi) % (2.0 * math.pi)
        if err <= 0.0:
            err += 2.0 * math.pi
        err -= math.pi
        out_psi[i] = _sat(k_psi[i] * err, psi_max[i])
        want = _sat(math.atan2(dz, math.sqrt(dx * dx + dy * dy)), gamma_max[i])
        out_gamma[i] = _sat(k_gamma[i] * (want - gamma[i]), gamma_rate_max[i])


def guided_rates(pos, psi, gamma, target, guided, params) -> tuple[np.ndarray, np.ndarray]:
    """Heading- and path-angle-rate overrides [rad/s] ``([N], [N])`` of the intruders that follow
    waypoints (``guided``, ``[N]`` bool), steering toward ``target`` ``[N, 3]`` (their current
    waypoint; a NaN row: the route is done) with the guidance law of the module doc, saturated at
    their ``params.psi_rate_max``, ``gamma_rate_max`` and ``gamma_max``. NaN for every other UAV.
    :func:`guided_rates_reference` is its NumPy twin."""
    n = pos.shape[0]
    out_psi, out_gamma = np.empty(n), np.empty(n)
    _guided_kernel(
        pos, psi, gamma, target, guided, params.k_psi, params.k_gamma, params.psi_rate_max,
        params.gamma_rate_max, params.gamma_max, out_psi, out_gamma,
    )  # fmt: skip
    return out_psi, out_gamma


def guided_rates_reference(pos, psi, gamma, target, guided, params):
    """NumPy oracle of :func:`guided_rates`."""
    d = target - pos
    done = np.isnan(d[:, 0])
    err = wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - psi)
    rp = np.clip(params.k_psi * err, -params.psi_rate_max, params.psi_rate_max)
    want = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
    want = np.clip(want, -params.gamma_max, params.gamma_max)
    want = np.where(done, 0.0, want)
    rg = np.clip(params.k_gamma * (want - gamma), -params.gamma_rate_max, params.gamma_rate_max)
    rp = np.where(done, 0.0, rp)
    return np.where(guided, rp, np.nan), np.where(guided, rg, np.nan)
