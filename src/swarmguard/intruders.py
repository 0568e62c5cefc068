"""Non-cooperative intruders: aircraft that obey no rule and fly a script.

An intruder is a one-UAV group after the swarms (``scenario.IntruderConfig``). Today's script is a
turn-rate schedule: a constant rate inside a time window, straight flight outside it. The simulator
asks :func:`scripted_rates` every step for the rates that override the rules' command.
"""

from __future__ import annotations

import numpy as np

from ._jit import jit

__all__ = ["scripted_rates", "scripted_rates_reference"]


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
