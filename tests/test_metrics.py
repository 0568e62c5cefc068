"""Metrics on hand-built configurations."""

from __future__ import annotations

import numpy as np

from swarmguard.metrics import sample, swarm_scale


def test_hand_configuration():
    pos = np.array(
        [[0, 0, 0], [3, 0, 0], [10, 0, 0], [100, 0, 0], [104, 0, 0], [0, 50, 0]], dtype=float
    )
    swarm = np.array([0, 0, 0, 1, 1, 1])
    m = sample(pos, swarm, 2, np.full(6, 5.0))
    assert np.allclose(m.min_within, [3.0, 4.0])
    assert np.isclose(m.min_across, 50.0)  # (0,50,0) of swarm 1 vs (0,0,0) of swarm 0
    # pairs closer than 5 m: (0,1) at 3 m and (3,4) at 4 m
    assert m.collisions == 2
    c0 = pos[:3].mean(axis=0)
    assert np.isclose(m.scale[0], np.linalg.norm(pos[:3] - c0, axis=1).max())


def test_single_uav_and_single_swarm():
    m = sample(np.zeros((1, 3)), np.array([0]), 1, np.array([5.0]))
    assert np.isinf(m.min_within[0]) and np.isinf(m.min_across) and m.collisions == 0
    assert swarm_scale(np.zeros((1, 3)), np.array([0]), 1)[0] == 0.0


def test_collision_uses_larger_radius_of_the_pair():
    pos = np.array([[0, 0, 0], [6, 0, 0]], dtype=float)
    m = sample(pos, np.array([0, 1]), 2, np.array([5.0, 7.0]))
    assert m.collisions == 1
