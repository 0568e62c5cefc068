"""Generated encounters: seeded, reproducible conflicts of the families a user would fly.

:func:`generate` draws ``n`` encounters of one family. Every encounter is a scenario (a dict of
scenario keys, validated by :func:`swarmguard.scenario.parse_scenario`) in its own frame: the
conflict point at the origin, routes through it. Encounter ``i`` of a family depends only on
``(seed, family, i)``, so the first 20 of 1,000 are the 20 of a run of 20.

Every parameter is drawn from a wide, stated range (the ``RANGES`` table, in docs/model.md too); no
value is tuned to a case. What makes each encounter a real conflict is the geometry, not the luck of
the draw: every swarm's route passes through the conflict point, its centroid arriving at the same
time up to the drawn offset, and the drawn lateral and arrival-time offsets are at most half the
smaller swarm's half-width (in m, or in s at its speed), so the undisturbed swarms overlap. Each
route goes on past the conflict for as long as it took to reach it, so the swarms end as far
apart as they started (beyond detection of each other, up to the 100 s cap): an encounter, not a
destination shared within detection, where the swarms would loiter in conflict for good.

The families:

- ``converging``: k = 2–5 swarms of 8–20 with random bearings (any two at least 30° apart).
- ``sizes``: two swarms of 8–100 each crossing at 30–180°.
- ``intruders``: one or two swarms of 8–30 and 0–3 non-cooperative intruders (at least one when
  there is one swarm) from any bearing, including from behind, at 0.6–2.5× the swarm's speed
  (1.3–2.5× when they come from behind), flying a waypoint path (entry point, the conflict point,
  exit) through the swarm.
- ``speeds``: two swarms of 8–20 at 12–30 m/s, speeds at least 6 m/s apart; half of them overtaking
  on the same track, the others crossing at 30–180°.
- ``3d``: two or three swarms of 8–20 in 3-D (``simulation.planar = false``), each starting and
  ending 40–150 m above or below the conflict altitude (climbing and descending routes through it),
  and 0–2 intruders climbing or descending through it.
- ``turns``: two swarms of 8–20; the first turns 45–150° (either way) at a waypoint 0–300 m before
  the conflict point, the second crosses its new leg at 30–150°.
- ``alone``: one swarm flying alone, the sizes 8, 12, 20, 35, 50, 75, 100 in turn (the control case).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["ALONE_SIZES", "FAMILIES", "RANGES", "GeneratedEncounter", "generate"]

FAMILIES = ("converging", "sizes", "intruders", "speeds", "3d", "turns", "alone")
#: the swarm sizes of the ``alone`` family, in turn
ALONE_SIZES = (8, 12, 20, 35, 50, 75, 100)
#: member spacing of a swarm's initial formation [m] (spread = spacing * sqrt(count))
SPACING = 60.0
#: default swarm speed [m/s] (the default airframe's)
SPEED = 20.0
#: the conflict altitude [m]
ALTITUDE = 300.0
#: the detection distance the routes are laid out against [m] (DistancesConfig's default)
DETECTION = 500.0
#: track following (docs/model.md "Returning to the planned track"), as the built-in encounters
LOOKAHEAD = 400.0
#: a member farther from its swarm's centroid than this many times the half-width of the swarm's
#: initial formation (spread / 2) steers back toward it on the track (``rejoin_radius``)
REJOIN = 1.5

#: the stated ranges of every drawn parameter (uniform unless noted)
RANGES = {
    "swarm size": "8-20 (sizes: 8-100; intruders: 8-30), integers",
    "swarms": "converging 2-5; intruders 1-2; 3d 2-3; sizes, speeds, turns 2; alone 1",
    "bearing": "any (uniform on the circle); converging: any two at least 30 deg apart",
    "crossing angle": "30-180 deg (turns: 30-150 deg)",
    "lateral offset": "+-0.5 x the smaller swarm's half-width (its spread / 2)",
    "arrival-time offset": "+-0.5 x the smaller swarm's half-width / its speed",
    "time to the conflict": "40 s, longer where the swarms would start within detection + "
    "their spreads of each other (at most 100 s)",
    "route past the conflict": "as long in time as the approach (each swarm at its speed): the "
    "swarms end as far apart as they started",
    "speed": "20 m/s; speeds: 12-30 m/s, at least 6 m/s apart",
    "intruders": "0-3 (at least 1 with one swarm); 3d: 0-2",
    "intruder speed": "0.6-2.5 x the swarm's (1.3-2.5 x from behind)",
    "intruder approach": "any bearing relative to the swarm's track",
    "intruder turn-rate bound": "10-25 deg/s; climb rate 5 deg/s, path angle <= 20 deg",
    "altitude offsets (3d)": "start and end 40-150 m above or below the conflict altitude",
    "route turn (turns)": "45-150 deg either way, 0-300 m before the conflict point",
}


@dataclass(frozen=True)
class GeneratedEncounter:
    """One generated encounter: its family, index, the drawn parameters and its scenario keys.

    ``swarms`` and ``intruders`` are lists of scenario tables (``[[swarms]]``, ``[[intruders]]``)
    in the encounter's frame; ``duration`` [s] is 1.5× the longest route at its speed, + 10 s.
    """

    family: str
    index: int
    swarms: list[dict]
    intruders: list[dict]
    planar: bool
    duration: float
    drawn: dict = field(default_factory=dict)

    def scenario(self, mechanism: str = "none", safety: str = "off", dt: float = 0.05) -> dict:
        """The encounter as a scenario dict with every swarm on ``mechanism`` and ``safety``."""
        swarms = [{**s, "mechanism": mechanism, "safety": safety} for s in self.swarms]
        return {
            "name": f"{self.family}-{self.index}",
            "description": f"generated encounter {self.index} of family {self.family}",
            "simulation": {
                "duration": self.duration, "dt": dt, "planar": self.planar,
                "record_interval": self.duration,
            },
            "swarms": swarms,
            "intruders": [dict(i) for i in self.intruders],
        }  # fmt: skip


def _unit(bearing: float) -> np.ndarray:
    return np.array([math.cos(bearing), math.sin(bearing), 0.0])


def _spread(count: int) -> float:
    return SPACING * math.sqrt(count)


def _swarm(name, count, speed, start, waypoints, heading) -> dict:
    return {
        "name": name, "count": int(count), "spread": round(_spread(count), 3),
        "center": [float(v) for v in start], "heading_deg": math.degrees(heading),
        "waypoints": [[float(v) for v in w] for w in waypoints], "uav": {"speed": float(speed)},
        "lookahead": LOOKAHEAD, "rejoin_radius": round(REJOIN * _spread(count) / 2.0, 3),
        "hold": True,  # loiter at the destination: stragglers can find the swarm again
    }  # fmt: skip


def _lead_time(bearings, speeds, counts) -> float:
    """Seconds before the conflict the swarms start: 40 s, or more so that every pair, closing at
    its relative velocity, starts beyond detection + their spreads of each other (at most 100 s)."""
    lead = 40.0
    for i in range(len(bearings)):
        for j in range(i):
            closing = float(np.linalg.norm(
                speeds[i] * _unit(bearings[i]) - speeds[j] * _unit(bearings[j])
            ))  # fmt: skip
            need = DETECTION + _spread(counts[i]) + _spread(counts[j])
            lead = max(lead, need / max(closing, 1e-9))
    return float(min(100.0, lead))


def _offsets(rng, counts, speed):
    half = 0.5 * min(_spread(c) for c in counts)
    return rng.uniform(-0.5, 0.5) * half, rng.uniform(-0.5, 0.5) * half / speed


def _through(
    name, count, speed, bearing, lateral, arrive, past, z0=ALTITUDE, z_start=None, z_end=None
):  # fmt: skip
    """A swarm whose route passes the conflict point (shifted ``lateral`` m to its left) at time
    ``arrive`` [s] on ``bearing``, and goes on for ``past`` seconds at its speed."""
    u = _unit(bearing)
    n = np.array([-u[1], u[0], 0.0])
    p = n * lateral + np.array([0.0, 0.0, z0])
    start = p - u * speed * arrive
    end = p + u * speed * past
    if z_start is not None:
        start[2] = z_start
        end[2] = z_end
        wps = [p, end]  # through the conflict point's altitude, then on
    else:
        wps = [end]
    return _swarm(name, count, speed, start, wps, bearing)


def _route_time(s: dict) -> float:
    pts = [np.asarray(s["center"])] + [np.asarray(w) for w in s["waypoints"]]
    length = sum(float(np.linalg.norm(b - a)) for a, b in itertools.pairwise(pts))
    return length / s["uav"]["speed"]


def _intruder(rng, k, swarm_speed, swarm_bearing, arrive, climb: bool, half: float) -> dict:
    """An intruder through the conflict point (aimed within ``half``/2 of it) from any bearing."""
    rel = rng.uniform(-math.pi, math.pi)  # where it comes from, relative to the swarm's track
    behind = abs(rel) < math.pi / 3  # flying nearly the swarm's way: it comes from behind
    speed = swarm_speed * (rng.uniform(1.3, 2.5) if behind else rng.uniform(0.6, 2.5))
    bearing = swarm_bearing + rel
    u = _unit(bearing)
    aim = np.array([*(rng.uniform(-0.5, 0.5, 2) * half), ALTITUDE])
    through = aim.copy()
    entry = through - u * 600.0
    exit_ = through + u * 1500.0
    dz = 0.0
    if climb:
        dz = rng.choice([-1.0, 1.0]) * rng.uniform(40.0, 150.0)
        entry[2] -= dz * 0.4
        exit_[2] += dz
    # the approach leg meets the entry point at up to 45 deg
    approach = bearing + rng.uniform(-math.pi / 4, math.pi / 4)
    lead = max(speed * arrive + rng.uniform(-0.5, 0.5) * half - 600.0, 200.0)
    start = entry - _unit(approach) * lead
    start[2] = entry[2] - (dz * 0.6 if climb else 0.0)
    return {
        "name": f"intruder{k}", "start": [float(v) for v in start],
        "heading_deg": math.degrees(approach), "speed": float(speed),
        "turn_rate_deg_s": float(rng.uniform(10.0, 25.0)),
        "waypoints": [[float(v) for v in w] for w in (entry, through, exit_)],
    }  # fmt: skip


#: no member starts within this distance [m] of another swarm's disc (the evasion distance,
#: DistancesConfig's default): a swarm never starts inside or against another one
START_GAP = 150.0
#: the pre-roll grows in these steps [s], up to PRE_ROLL_MAX
PRE_ROLL_STEP, PRE_ROLL_MAX = 5.0, 60.0


def _start_gap(swarms) -> float:
    """The smallest gap [m] between two swarms' starting discs (centre distance less spreads)."""
    gap = math.inf
    for a, b in itertools.combinations(swarms, 2):
        d = math.dist(a["center"][:2], b["center"][:2])
        gap = min(gap, d - a["spread"] - b["spread"])
    return gap


def _intruder_gap(swarms, intruders) -> float:
    """The smallest gap [m] between an intruder's start and a swarm's starting disc (centre
    distance less spread; 3-D distance: an intruder may start above or below). Traced at
    `intruders`, seed 11, n = 1,000: encounter 653 started an intruder 3.3 m from a member."""
    gap = math.inf
    for s in swarms:
        for i in intruders:
            gap = min(gap, math.dist(s["center"], i["start"]) - s["spread"])
    return gap


def _pre_roll(swarms: list[dict], intruders: list[dict]) -> float | None:
    """Start every UAV earlier by the same time Δ [s] until no two swarms' starting discs lie
    within :data:`START_GAP` of each other; returns Δ (0 for almost every draw), or None if no Δ
    up to :data:`PRE_ROLL_MAX` does it (routes side by side from the start).

    Each swarm's start moves back along its first leg, and each intruder's along its initial
    heading, by speed × Δ, so every UAV reaches its route's first waypoint Δ later and the
    encounter's geometry and timing after that are unchanged. Only the start was wrong: in the
    ``turns`` family the lead time is laid out for straight routes, and a first leg toward the
    turn waypoint could start a swarm inside the other one (26 of 300 draws at seed 5, centres
    50 m apart: members within the collision radius at t = 0). Where the first legs run side by
    side no pre-roll separates them, and the draw is not an encounter."""
    if len(swarms) < 2 or _start_gap(swarms) >= START_GAP:
        return 0.0
    base = [(list(s["center"]), s) for s in swarms]
    firsts = [np.asarray(s["waypoints"][0], float) - np.asarray(s["center"], float) for s in swarms]
    back = [-(f / np.linalg.norm(f)) if np.linalg.norm(f) > 0 else np.zeros(3) for f in firsts]
    starts = [(list(i["start"]), i) for i in intruders]
    delta = 0.0
    while _start_gap(swarms) < START_GAP:
        if delta >= PRE_ROLL_MAX:
            return None
        delta += PRE_ROLL_STEP
        for (c0, s), u in zip(base, back, strict=True):
            s["center"] = [float(v) for v in np.asarray(c0) + u * s["uav"]["speed"] * delta]
        for p0, it in starts:
            h = math.radians(it["heading_deg"])
            shift = it["speed"] * delta * np.array([math.cos(h), math.sin(h), 0.0])
            it["start"] = [float(v) for v in np.asarray(p0) - shift]
    return delta


def _bearings(rng, k: int, min_gap: float) -> np.ndarray:
    while True:
        b = rng.uniform(-math.pi, math.pi, k)
        gaps = np.abs(np.angle(np.exp(1j * (b[:, None] - b[None, :]))))
        if k < 2 or gaps[np.triu_indices(k, 1)].min() >= min_gap:
            return b


def _draw(family: str, rng: np.random.Generator, index: int) -> GeneratedEncounter:
    """One encounter: the first draw whose swarms can start apart (:func:`_pre_roll`); the next
    draw of the same generator otherwise (a draw that starts apart is the one drawn before)."""
    for _ in range(100):
        e = _draw_once(family, rng, index)
        if e is not None:
            return e
    raise RuntimeError(f"no {family} encounter {index} with swarms that start apart")  # unreachable


def _draw_once(family: str, rng: np.random.Generator, index: int) -> GeneratedEncounter | None:
    swarms: list[dict] = []
    intruders: list[dict] = []
    planar = True
    drawn: dict = {}
    if family == "converging":
        k = int(rng.integers(2, 6))
        counts = rng.integers(8, 21, k)
        bearings = _bearings(rng, k, math.radians(30))
        lead = _lead_time(bearings, [SPEED] * k, counts)
        for i in range(k):
            lat, dt = _offsets(rng, counts, SPEED)
            swarms.append(
                _through(f"swarm{i}", counts[i], SPEED, bearings[i], lat, lead + dt, lead)
            )
        drawn = {"k": k, "counts": counts.tolist(), "bearings_deg": np.degrees(bearings).tolist()}
    elif family in ("sizes", "speeds"):
        if family == "sizes":
            counts = rng.integers(8, 101, 2)
            speeds = np.array([SPEED, SPEED])
        else:
            counts = rng.integers(8, 21, 2)
            while True:
                speeds = rng.uniform(12.0, 30.0, 2)
                if abs(speeds[0] - speeds[1]) >= 6.0:
                    break
        overtake = family == "speeds" and rng.uniform() < 0.5
        b0 = rng.uniform(-math.pi, math.pi)
        angle = 0.0 if overtake else rng.uniform(math.radians(30), math.pi)
        side = rng.choice([-1.0, 1.0])
        pair = (b0, b0 + side * angle)
        lead = _lead_time(pair, speeds, counts)
        for i, bearing in enumerate(pair):
            lat, dt = _offsets(rng, counts, speeds[i])
            swarms.append(
                _through(f"swarm{i}", counts[i], speeds[i], bearing, lat, lead + dt, lead)
            )
        drawn = {"counts": counts.tolist(), "speeds": speeds.tolist(),
                 "angle_deg": math.degrees(angle), "overtake": bool(overtake)}  # fmt: skip
    elif family == "intruders":
        k = int(rng.integers(1, 3))
        counts = rng.integers(8, 31, k)
        m = int(rng.integers(1 if k == 1 else 0, 4))
        b0 = rng.uniform(-math.pi, math.pi)
        bearings = [b0, b0 + rng.choice([-1.0, 1.0]) * rng.uniform(math.radians(30), math.pi)]
        lead = _lead_time(bearings[:k], [SPEED] * k, counts)
        for i in range(k):
            lat, dt = _offsets(rng, counts, SPEED)
            swarms.append(
                _through(f"swarm{i}", counts[i], SPEED, bearings[i], lat, lead + dt, lead)
            )
        half = 0.5 * _spread(int(counts[0]))
        for j in range(m):
            intruders.append(_intruder(rng, j, SPEED, b0, lead, False, half))
        drawn = {"counts": counts.tolist(), "intruders": m}
    elif family == "3d":
        planar = False
        k = int(rng.integers(2, 4))
        counts = rng.integers(8, 21, k)
        bearings = _bearings(rng, k, math.radians(30))
        lead = _lead_time(bearings, [SPEED] * k, counts)
        for i in range(k):
            lat, dt = _offsets(rng, counts, SPEED)
            z = [ALTITUDE + rng.choice([-1.0, 1.0]) * rng.uniform(40.0, 150.0) for _ in range(2)]
            swarms.append(_through(f"swarm{i}", counts[i], SPEED, bearings[i], lat, lead + dt,
                                   lead, z_start=z[0], z_end=z[1]))  # fmt: skip
        m = int(rng.integers(0, 3))
        half = 0.5 * _spread(int(counts.min()))
        for j in range(m):
            intruders.append(_intruder(rng, j, SPEED, bearings[0], lead, True, half))
        drawn = {"counts": counts.tolist(), "intruders": m}
    elif family == "turns":
        counts = rng.integers(8, 21, 2)
        b0 = rng.uniform(-math.pi, math.pi)
        turn = rng.choice([-1.0, 1.0]) * rng.uniform(math.radians(45), math.radians(150))
        before = rng.uniform(0.0, 300.0)  # the turn waypoint lies this far before the conflict
        after = b0 + turn
        cross = after + rng.choice([-1.0, 1.0]) * rng.uniform(math.radians(30), math.radians(150))
        lead = _lead_time((b0, cross), [SPEED] * 2, counts)
        lat, dt = _offsets(rng, counts, SPEED)
        p = np.array([0.0, 0.0, ALTITUDE])
        w = p - _unit(after) * before
        start = w - _unit(b0) * (SPEED * lead - before)
        end = p + _unit(after) * SPEED * lead
        swarms.append(_swarm("swarm0", counts[0], SPEED, start, [w, end], b0))
        swarms.append(_through("swarm1", counts[1], SPEED, cross, lat, lead + dt, lead))
        drawn = {"counts": counts.tolist(), "turn_deg": math.degrees(turn),
                 "crossing_deg": math.degrees(cross - after)}  # fmt: skip
    elif family == "alone":
        count = ALONE_SIZES[index % len(ALONE_SIZES)]
        b0 = rng.uniform(-math.pi, math.pi)
        swarms.append(_through("swarm0", count, SPEED, b0, 0.0, 40.0, 40.0))
        drawn = {"counts": [count]}
    else:
        raise ValueError(f"expected a family in {FAMILIES}, got {family!r}")
    if _pre_roll(swarms, intruders) is None:
        return None  # the routes run side by side from the start: not an encounter, draw again
    if _intruder_gap(swarms, intruders) < START_GAP:
        return None  # an intruder starts inside or against a swarm: not an encounter
    longest = max(_route_time(s) for s in swarms)
    duration = float(math.ceil(1.5 * longest + 10.0))
    return GeneratedEncounter(family, index, swarms, intruders, planar, duration, drawn)


def generate(family: str, n: int, seed: int = 0, start: int = 0) -> list[GeneratedEncounter]:
    """Encounters ``start .. start + n - 1`` of ``family``; encounter ``i`` is drawn from its own
    generator seeded with ``(seed, family, i)``, so it does not depend on ``n`` or ``start``."""
    if family not in FAMILIES:
        raise ValueError(f"expected a family in {FAMILIES}, got {family!r}")
    if n < 0 or seed < 0 or start < 0:
        raise ValueError(f"expected n, seed, start >= 0, got {n}, {seed}, {start}")
    fam = FAMILIES.index(family)
    return [
        _draw(family, np.random.default_rng([seed, fam, i]), i) for i in range(start, start + n)
    ]
