"""The conflict measures (conflicts.py) on hand geometry: CPA, detection, LoS, NMAC, routes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmguard.conflicts import ConflictLog, ConflictSettings, cpa, detect, route_lengths


def test_cpa_and_detection_of_a_head_on_pair():
    # 200 m apart, closing at 40 m/s, 10 m lateral miss: CPA at 5 s, 10 m
    dp = np.array([[200.0, 10.0]])
    dv = np.array([[-40.0, 0.0]])
    t, d = cpa(dp, dv)
    assert t[0] == pytest.approx(5.0) and d[0] == pytest.approx(10.0)
    # the straight paths are within 20 m for t in 5 -+ sqrt(400 - 100) / 40 = [4.567, 5.433] s
    t_in = 5.0 - math.sqrt(300.0) / 40.0
    assert detect(dp, dv, 20.0, t_in + 0.01)[0][0]
    assert not detect(dp, dv, 20.0, t_in - 0.01)[0][0]
    assert not detect(dp, dv, 9.9, 60.0)[0][0]  # misses a 9.9 m zone
    # opening pairs and pairs past their CPA are not in conflict, unless inside the zone
    assert not detect(-dp, dv, 20.0, 60.0)[0][0]
    assert detect(np.array([[5.0, 0.0]]), np.array([[40.0, 0.0]]), 20.0, 1.0)[0][0]


def _pass(miss: float, speed: float = 20.0, dt: float = 0.05, n: int = 400):
    """Two UAVs passing head-on at ``miss`` m, sampled every ``dt`` s: (times, pos, vel)."""
    t = np.arange(n) * dt
    x = -200.0 + speed * t
    pos = np.zeros((n, 2, 3))
    pos[:, 0, 0], pos[:, 1, 0], pos[:, 1, 1] = x, -x, miss
    vel = np.zeros((n, 2, 3))
    vel[:, 0, 0], vel[:, 1, 0] = speed, -speed
    return t, pos, vel


def test_log_counts_one_los_and_one_nmac_with_depth_duration_and_cpa():
    t, pos, vel = _pass(8.0)
    log = ConflictLog(ConflictSettings(separation=20.0, nmac=10.0), np.array([0, 1]))
    for k in range(t.size):
        log.update(t[k], pos[k], vel[k])
    s = log.summary()
    assert s["los_events"] == 1 and s["nmac_events"] == 1 and s["conflicts_detected"] == 1
    assert s["los_max_depth_m"] == pytest.approx(12.0, abs=1e-9)
    # in LoS while |40 (t - 10)| < sqrt(400 - 64): 2 * 18.33 / 40 = 0.917 s, to one sample
    assert s["los_time_s"] == pytest.approx(2.0 * math.sqrt(336.0) / 40.0, abs=0.05 + 1e-9)
    (pair,) = log.pairs()
    assert (pair["i"], pair["j"], pair["cross"]) == (0, 1, True)
    assert pair["dcpa_m"] == pytest.approx(8.0) and pair["tcpa_s"] == pytest.approx(10.0)
    assert s["encounter_pairs"] == 1 and s["dcpa_min_m"] == pytest.approx(8.0)


def test_log_of_a_clear_pass_has_no_los_and_two_passes_count_twice():
    t, pos, vel = _pass(30.0)
    log = ConflictLog(ConflictSettings(), np.array([0, 1]))
    for k in range(t.size):
        log.update(t[k], pos[k], vel[k])
    s = log.summary()
    assert s["los_events"] == s["nmac_events"] == s["conflicts_detected"] == 0
    assert s["dcpa_min_m"] == pytest.approx(30.0)
    # the same pair losing separation twice is two events; two intruders never count
    t, pos, vel = _pass(5.0)
    twice = ConflictLog(ConflictSettings(), np.array([0, 1]))
    for rep in range(2):
        for k in range(t.size):
            twice.update(rep * 100.0 + t[k], pos[k], vel[k])
    assert twice.summary()["los_events"] == 2
    none = ConflictLog(ConflictSettings(), np.array([0, 1]), counted=np.array([False, False]))
    for k in range(t.size):
        none.update(t[k], pos[k], vel[k])
    assert none.summary()["los_events"] == 0


def test_route_lengths_follow_the_waypoints_to_the_capture_circle():
    wps = np.array([[300.0, 0.0, 0.0], [300.0, 400.0, 0.0]])
    got = route_lengths(
        np.zeros((2, 3)), wps, np.array([0, -1]), np.array([1, -1]), np.array([50.0, 50.0])
    )
    assert got[0] == pytest.approx(300.0 + 400.0 - 50.0) and np.isnan(got[1])
