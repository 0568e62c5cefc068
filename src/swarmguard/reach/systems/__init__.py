"""Example systems for the HJI library, kept out of its core (as hj_reachability keeps its
``systems/``): each is a :class:`~swarmguard.reach.dynamics.ControlAffineDynamics`."""

from .air3d import Air3D, Air3DBands, straight_line_conflict

__all__ = ["Air3D", "Air3DBands", "straight_line_conflict"]
