"""What a job will cost before it starts: memory (bytes) and a rough time, from its derived sizes.

A scenario or option whose sizes cannot fit is refused with :class:`BudgetError` (a
:class:`~swarmguard.scenario.ScenarioError`, so the command prints one line and exits 2) before
anything is allocated, instead of the process swapping, hanging or dying with a traceback. The
message names the key, its value, and the memory needed against the limit.

The limit is 80 % of the available memory (``MemAvailable`` of ``/proc/meminfo``), or the
environment variable ``SWARMGUARD_MAX_MEMORY`` in bytes, with an optional suffix ``K``, ``M``,
``G`` or ``T`` (powers of 1024), e.g. ``SWARMGUARD_MAX_MEMORY=8G``.

The sizes counted:

- a simulation: N UAVs, steps = duration / dt, recorded frames, metric samples, k neighbours, and
  the HJI pair tables (n³ grid nodes) when a swarm filters (:func:`scenario_cost`, checked by
  ``load_scenario`` for the state and tables; :func:`run_cost` for a whole recorded run);
- a security domain: n³ grid nodes (:func:`domain_cost`);
- a stability analysis: the Jacobian ``[dim, dim]`` of the swarm and the points of a sweep
  (:func:`stability_cost`).

The constants are measured on the CI machine (benchmarks/README.md): about 1.7 µs per UAV-step
plus 0.1 ms per step, about 2 KB per UAV of state, and about 480 bytes per HJI grid node while a
table is solved (101³: 474 MB, 67.5 s; 51³: 4.8 s).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field

from .scenario.schema import ScenarioError

__all__ = [
    "BudgetError",
    "Cost",
    "check",
    "check_run",
    "check_scenario",
    "domain_cost",
    "flights_cost",
    "format_bytes",
    "memory_limit",
    "parse_size",
    "run_cost",
    "scenario_cost",
    "stability_cost",
]

#: bytes per UAV of state, parameters and per-step scratch
UAV_BYTES = 2048
#: bytes per (UAV, neighbour) of the k-NN picture (indices, distances, offsets)
NEIGHBOUR_BYTES = 48
#: bytes per UAV per recorded frame: the frame lists, their arrays, the long table, Parquet
FRAME_BYTES = 240
#: bytes per swarm per metric sample, and per sample
SAMPLE_BYTES, SAMPLE_FIXED = 64, 256
#: bytes per HJI grid node while a table is solved, and seconds per node⁴ᐟ³ (time ~ n⁴)
NODE_BYTES, NODE_SECONDS = 480, 4.76 / 51**4
#: the solver's CFL number (a lower bound over the presets) and seconds per grid node and step
CFL, NODE_STEP_SECONDS = 0.5, 3.5e-8
#: seconds per UAV-step and per step
UAV_STEP_SECONDS, STEP_SECONDS = 1.7e-6, 1.0e-4
#: the largest count of anything (steps, frames, nodes) taken seriously
MAX_COUNT = 2**53

_UNITS = {"": 1, "B": 1, "K": 1024, "M": 1024**2, "G": 1024**3, "T": 1024**4, "P": 1024**5}


class BudgetError(ScenarioError):
    """A job that cannot fit: ``key``, its ``value``, and the memory needed against the limit."""


@dataclass
class Cost:
    """Estimated peak memory [bytes] and time [s] of a job, and what dominates it (``key``,
    ``value``: the input that sized the largest part)."""

    bytes: float = 0.0
    seconds: float = 0.0
    key: str = ""
    value: object = None
    parts: dict[str, float] = field(default_factory=dict)

    def add(self, name: str, nbytes: float, seconds: float, key: str, value: object) -> None:
        self.parts[name] = nbytes
        if nbytes >= max(self.parts.values()):
            self.key, self.value = key, value
        self.bytes += nbytes
        self.seconds += seconds


def format_bytes(n: float) -> str:
    """``1536`` -> ``"1.5 KiB"``."""
    if not math.isfinite(n):
        return "an unbounded amount"
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} EiB"  # pragma: no cover


def parse_size(text: str, key: str = "SWARMGUARD_MAX_MEMORY") -> int:
    """``"8G"`` -> 8 GiB in bytes; plain numbers are bytes. Raises :class:`BudgetError`."""
    m = re.fullmatch(
        r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([KMGTP]?)(?:i?B)?\s*", text, re.I
    )
    if m is None:
        raise BudgetError(key, text, "a size in bytes, optionally with K, M, G or T (e.g. 8G)")
    value = float(m[1]) * _UNITS[m[2].upper()]
    if not (math.isfinite(value) and value > 0):
        raise BudgetError(key, text, "a size > 0")
    return int(value)


def _available() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def memory_limit() -> float:
    """The memory a job may use [bytes]: ``SWARMGUARD_MAX_MEMORY`` or 80 % of what is available
    (unbounded when neither is known)."""
    env = os.environ.get("SWARMGUARD_MAX_MEMORY")
    if env is not None and env.strip():
        return float(parse_size(env))
    avail = _available()
    return math.inf if avail is None else 0.8 * avail


def _count(key: str, value: object, count: float, what: str, source: str = "") -> int:
    """``count`` as an int, or a BudgetError when it overflows (inf, NaN, beyond 2**53)."""
    if not (math.isfinite(count) and 0 <= count <= MAX_COUNT):
        raise BudgetError(
            key, value, f"a value that gives at most {MAX_COUNT:.3g} {what} (it gives {count:.3g})",
            source,
        )  # fmt: skip
    return int(count)


def check(cost: Cost, source: str = "", limit: float | None = None) -> Cost:
    """Raise :class:`BudgetError` when ``cost`` needs more memory than ``limit`` (default
    :func:`memory_limit`); return ``cost`` otherwise."""
    limit = memory_limit() if limit is None else limit
    if not cost.bytes <= limit:
        raise BudgetError(
            cost.key, cost.value,
            f"a smaller value: the job needs about {format_bytes(cost.bytes)} of memory, the "
            f"limit is {format_bytes(limit)} (80 % of MemAvailable, or SWARMGUARD_MAX_MEMORY)",
            source,
        )  # fmt: skip
    return cost


def _steps(sc, source: str = "") -> tuple[int, int, int]:
    """Steps, recorded frames and metric samples of a scenario, overflow-checked."""
    sim = sc.simulation
    steps = _count("simulation.duration", sim.duration, sim.duration / sim.dt, "step count "
                   f"duration / dt (dt = {sim.dt} s)", source)  # fmt: skip
    steps = max(1, steps)
    rec = max(1.0, sim.record_interval / sim.dt)
    frames = _count("simulation.record_interval", sim.record_interval, steps / rec + 2, "frames")
    met = max(1.0, (sim.metrics_interval or sim.dt) / sim.dt)
    key = "simulation.metrics_interval" if sim.metrics_interval is not None else "simulation.dt"
    value = sim.metrics_interval if sim.metrics_interval is not None else sim.dt
    samples = _count(key, value, steps / met + 2, "metric samples", source)
    return steps, frames, samples


def _tables_cost(cost: Cost, n: int, key: str, passes: int = 2) -> None:
    nodes = float(n) ** 3
    cost.add("hji tables", nodes * NODE_BYTES, passes * NODE_SECONDS * float(n) ** 4, key, n)


def scenario_cost(sc, source: str = "") -> Cost:
    """What building a scenario's world costs: its state, neighbour picture and safety tables (the
    tables' time only when they are not cached). Checks the derived step counts for overflow."""
    _steps(sc, source)
    cost = Cost()
    n = sc.n_uav
    k = sc.simulation.max_neighbors
    cost.add("state", float(n) * UAV_BYTES, 0.0, "swarms[*].count", n)
    cost.add("neighbours", float(n) * k * NEIGHBOUR_BYTES, 0.0, "simulation.max_neighbors", k)
    if any(s.safety == "filter" for s in sc.swarms):
        _tables_cost(cost, sc.simulation.safety_grid, "simulation.safety_grid")
    return cost


def run_cost(sc, source: str = "") -> Cost:
    """What simulating and writing a whole run of ``sc`` costs (world, frames, metric samples)."""
    cost = scenario_cost(sc, source)
    steps, frames, samples = _steps(sc, source)
    n, groups = sc.n_uav, len(sc.swarms) + len(sc.intruders)
    cost.add(
        "frames",
        float(frames) * n * FRAME_BYTES,
        0.0,
        "simulation.duration",
        sc.simulation.duration,
    )
    cost.add(
        "metrics", float(samples) * (groups * SAMPLE_BYTES + SAMPLE_FIXED), samples * n * 1e-6,
        "simulation.duration", sc.simulation.duration,
    )  # fmt: skip
    cost.seconds += steps * (STEP_SECONDS + UAV_STEP_SECONDS * n)
    return cost


def domain_cost(
    n: int, key: str = "--grid", horizon: float | None = None, rate: float = 0.0
) -> Cost:
    """A security domain on an n³ grid: two solves (victory domain and conflict) and the slices.

    With ``horizon`` [s] and ``rate`` (the solver's CFL rate Σ α/Δx [1/s]) the solver's step count
    ``horizon · rate / CFL`` is checked for overflow and sets the time estimate.
    """
    _count(key, n, float(n) ** 3, "grid nodes")
    cost = Cost()
    _tables_cost(cost, n, key)
    if horizon is not None and rate > 0:
        steps = _count("--horizon", horizon, horizon * rate / CFL, "solver steps")
        cost.seconds = 2 * steps * float(n) ** 3 * NODE_STEP_SECONDS
    return cost


def stability_cost(count: int, planar: bool = True, points: int = 1, key: str = "--count") -> Cost:
    """A stability analysis of ``count`` members (the Jacobian ``[dim, dim]`` and its eigenvalues,
    O(dim³) time), ``points`` times for a sweep."""
    dim = (3 if planar else 5) * float(count)
    _count(key, count, dim * dim, "Jacobian size")
    _count("--sweep", points, float(points), "sweep point count")
    cost = Cost()
    cost.add("jacobian", 6 * dim * dim * 8 + count * UAV_BYTES, 0.0, key, count)
    cost.add("sweep", points * 4096.0, 0.0, "--sweep", points)
    cost.seconds = points * (dim**3 * 1e-9 + dim * 1e-3)
    return cost


def check_scenario(sc, source: str = "") -> Cost:
    """:func:`check` of :func:`scenario_cost`: called by ``load_scenario`` on every scenario."""
    return check(scenario_cost(sc, source), source)


def check_run(sc, source: str = "") -> Cost:
    """:func:`check` of :func:`run_cost`: called by ``swarmguard run`` before anything is built."""
    return check(run_cost(sc, source), source)


def flights_cost(
    n_uav: int, duration: float, flights: int, repeats: int = 1, key: str = "--sizes",
    value: object = None, dt: float = 0.05, record_interval: float = 0.5,
) -> Cost:  # fmt: skip
    """An experiment of ``flights * repeats`` flights of up to ``n_uav`` UAVs for ``duration`` s
    each (one flight in memory at a time, about 4 KB of results kept per flight)."""
    steps = _count("--duration", duration, duration / dt, f"steps (dt = {dt} s)")
    frames = steps * dt / record_interval + 2
    total = _count(key, value if value is not None else n_uav, float(flights) * repeats, "flights")
    cost = Cost()
    cost.add("flight", float(n_uav) * (UAV_BYTES + frames * FRAME_BYTES), 0.0, key,
             n_uav if value is None else value)  # fmt: skip
    cost.add("results", total * 4096.0, 0.0, key, n_uav if value is None else value)
    cost.seconds = float(total) * steps * (STEP_SECONDS + UAV_STEP_SECONDS * n_uav)
    return cost


def simulate_cost(
    n_uav: int, n_groups: int, n_steps: int, record_every: int, metrics_every: int
) -> Cost:
    """What ``simulate.simulate`` will hold in memory for a run of ``n_steps`` steps: the recorded
    frames and the metric samples (the Python API's counterpart of :func:`run_cost`)."""
    frames = n_steps / record_every + 2
    samples = n_steps / metrics_every + 2
    cost = Cost()
    cost.add("state", float(n_uav) * UAV_BYTES, 0.0, "n_uav", n_uav)
    cost.add("frames", frames * n_uav * FRAME_BYTES, 0.0, "n_steps / record_every", n_steps)
    cost.add(
        "metrics", samples * (n_groups * SAMPLE_BYTES + SAMPLE_FIXED), 0.0,
        "n_steps / metrics_every", n_steps,
    )  # fmt: skip
    return cost
