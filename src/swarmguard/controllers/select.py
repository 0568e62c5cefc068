"""Which controller flies a run: the ``controller`` key of a scenario, and the object for it."""

from __future__ import annotations

from ..params import FlightParams
from ..scenario.schema import PeersConfig
from ..state import SwarmState
from . import mpc

__all__ = ["CONTROLLERS", "PEERS", "from_scenario", "make_controller"]

#: the peer methods on the rules' command (``controllers/heading.py``)
PEERS = ("orca", "mvp", "cbf")
#: the ``controller`` values a scenario accepts
CONTROLLERS = (*mpc.CONTROLLERS, *PEERS)


def make_controller(name: str, options, params: FlightParams, state: SwarmState):
    """The controller called ``name`` (``CONTROLLERS``) for this run; None for ``"rules"``.

    ``options``: a validated ``scenario.Scenario`` (its ``[mpc]`` or ``[peers]`` table is used),
    or the table itself (``MPCSettings`` for an MPC, ``PeersConfig`` for a peer method).
    """
    if name not in CONTROLLERS:
        raise ValueError(f"expected controller in {CONTROLLERS}, got {name!r}")
    if name in mpc.CONTROLLERS:
        return mpc.make_controller(name, getattr(options, "mpc", options), params, state)
    sc = getattr(options, "peers", options)
    if not isinstance(sc, PeersConfig):
        raise ValueError(f"controller {name!r} takes a PeersConfig, got {type(sc).__name__}")
    if name == "orca":
        from .orca import ORCAController

        return ORCAController(sc, params, state)
    if name == "mvp":
        from .mvp import MVPController

        return MVPController(sc, params, state)
    if name == "cbf":
        from .cbf import CBFController

        return CBFController(sc, params, state)
    raise AssertionError(name)  # every name of CONTROLLERS is handled above


def from_scenario(sc, state: SwarmState, params: FlightParams):
    """The controller a validated ``scenario.Scenario`` asks for (None: the rules fly)."""
    return make_controller(sc.controller, sc, params, state)
