"""Simulation 3 of the seed (§5.3, Fig. 7): decision time against the number of UAVs, rules vs MPC.

One swarm of N UAVs flies east to a far waypoint on a lattice of constant density (start spacing
``SPACING`` m); a non-cooperative intruder crosses its path at 90°, through the middle of the swarm
at about ``CROSS_TIME`` s, so every controller has a threat to avoid and mates to keep apart from.
The same encounter is flown under four controllers, in one process on one machine:

- ``overall`` and ``member``: the rules with the seed's two evasion mechanisms; one decision cycle
  is the decision part of one simulator step for the whole swarm (``simulate.step``'s ``clock``:
  the mechanisms, the rules, the blend and the safety filter);
- ``mpc-central`` and ``mpc-distributed``: the CasADi/IPOPT baselines (``controllers.mpc``); one
  decision cycle is one re-plan for the whole swarm (all its NLPs, solved one after the other).

Both start from the same inputs, the sensed neighbours and threats and the route target, and end
at the commanded turn rates; neither includes the sensing, the route or the motion. The rules' whole
simulator step (sensing and motion included) is measured too (``step_median_ms``, and
:func:`speed_ratio` with ``whole_step=True``), so the comparison can be read either way.

Every decision cycle of the flight is timed (the median over them is the cycle time, the 10th–90th
percentile range its spread), and the same runs give each controller's safety (smallest separation,
collisions) and track cost, so speed is never bought with collisions.
"""

from __future__ import annotations

import math
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..controllers import from_scenario
from ..scenario import Scenario, build, parse_scenario, schedule
from ..simulate import simulate

__all__ = [
    "CONTROLLERS",
    "DEFAULT_SIZES",
    "RULE_ONLY_SIZES",
    "Measurement",
    "fit_exponent",
    "machine",
    "measure",
    "run_all",
    "scenario_for",
]

#: the controllers compared, in table order
CONTROLLERS = ("overall", "member", "mpc-central", "mpc-distributed")
DEFAULT_SIZES = tuple(range(2, 21, 2))
#: further sizes flown by the rule mechanisms only
RULE_ONLY_SIZES = (100, 1_000, 10_000)
SPACING = 70.0  # start lattice spacing [m]
SPEED = 20.0  # m/s
CROSS_TIME = 12.0  # s: when the intruder crosses the swarm's track, through its middle
DURATION = 24.0  # s: the intruder has passed the whole swarm


def scenario_for(n: int, controller: str, duration: float = DURATION, seed: int = 0) -> Scenario:
    """The encounter with a swarm of ``n`` UAVs flown by ``controller`` (one of ``CONTROLLERS``)."""
    if controller not in CONTROLLERS:
        raise ValueError(f"expected controller in {CONTROLLERS}, got {controller!r}")
    spread = SPACING * math.ceil(math.sqrt(n))
    cross_x = SPEED * CROSS_TIME
    raw = {
        "name": f"runtime-{n}",
        "description": f"A swarm of {n} crossed at 90 degrees by a non-cooperative intruder.",
        "controller": controller if controller.startswith("mpc") else "rules",
        "simulation": {
            "duration": float(duration),
            "dt": 0.05,
            "seed": int(seed),
            "planar": True,
            "record_interval": 0.5,
        },
        "swarms": [
            {
                "name": "swarm",
                "count": int(n),
                "center": [0.0, 0.0, 100.0],
                "spread": spread,
                "heading_deg": 0.0,
                "waypoints": [[50_000.0 + spread, 0.0, 100.0]],
                "lookahead": 400.0,
                "mechanism": controller if not controller.startswith("mpc") else "member",
            }
        ],
        "intruders": [
            {
                "name": "intruder",
                "start": [cross_x, -SPEED * CROSS_TIME, 100.0],
                "heading_deg": 90.0,
                "speed": SPEED,
            }
        ],
    }
    return parse_scenario(raw, f"runtime-{n}")


@dataclass
class Measurement:
    """One (controller, N) flight: its decision-cycle times [s] and its run summary."""

    controller: str
    n: int
    cycle_times: np.ndarray
    summary: dict
    wall_s: float
    step_times: np.ndarray | None = None  # the rules' whole simulator steps [s]

    def row(self) -> dict:
        """The table row (times in ms)."""
        t = self.cycle_times * 1e3
        s = self.summary
        ctrl = s.get("controller", {})
        within = s["min_separation_within_m"][0]
        return {
            "controller": self.controller,
            "n": self.n,
            "cycles": int(t.size),
            "median_ms": float(np.median(t)),
            "p10_ms": float(np.percentile(t, 10)),
            "p90_ms": float(np.percentile(t, 90)),
            "step_median_ms": math.nan
            if self.step_times is None
            else float(np.median(self.step_times) * 1e3),
            "max_ms": float(t.max()),
            "min_sep_within_m": math.nan if within is None else float(within),
            "min_sep_intruder_m": math.nan
            if s["min_separation_across_m"] is None
            else float(s["min_separation_across_m"]),
            "collision_pair_samples": int(s["collision_pair_samples"]),
            "track_cost_rad_s": float(s["mean_track_cost_rad_s"]),
            "peak_turn_rate_rad_s": float(s["peak_turn_rate_rad_s"]),
            "solver_failures": int(ctrl.get("solver_failures", 0)),
            "solves": int(ctrl.get("solves", 0)),
        }


def measure(n: int, controller: str, duration: float = DURATION, seed: int = 0) -> Measurement:
    """Fly the encounter of ``n`` UAVs under ``controller`` and time every decision cycle."""
    sc = scenario_for(n, controller, duration, seed)
    state, params = build(sc)
    ctrl = from_scenario(sc, state, params)
    n_steps, record_every, metrics_every = schedule(sc)
    if n > 1000:  # the metrics' pair search dominates a huge run; sample them every 0.5 s
        metrics_every = 10
    t0 = time.perf_counter()
    run = simulate(
        state, params, n_steps, record_every, metrics_every, controller=ctrl,
        time_steps=ctrl is None,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    times = np.asarray(run.decision_time if ctrl is None else ctrl.cycle_times, dtype=float)
    summary = run.summary()  # over the members (the intruders are not summarised)
    steps = np.asarray(run.step_time, dtype=float) if ctrl is None else None
    return Measurement(controller, n, times, summary, wall, steps)


def _merge(ms: Sequence[Measurement]) -> Measurement:
    """One measurement from flights of several seeds: all their cycles, the worst safety."""
    if len(ms) == 1:
        return ms[0]

    def low(key, i=None):
        vals = [m.summary[key] if i is None else m.summary[key][i] for m in ms]
        vals = [v for v in vals if v is not None]
        return min(vals) if vals else None

    s = dict(ms[0].summary)
    s["min_separation_within_m"] = [low("min_separation_within_m", 0)]
    s["min_separation_across_m"] = low("min_separation_across_m")
    s["collision_pair_samples"] = sum(m.summary["collision_pair_samples"] for m in ms)
    s["mean_track_cost_rad_s"] = float(np.mean([m.summary["mean_track_cost_rad_s"] for m in ms]))
    s["peak_turn_rate_rad_s"] = max(m.summary["peak_turn_rate_rad_s"] for m in ms)
    if "controller" in s:
        s["controller"] = dict(s["controller"])
        for key in ("solves", "solver_failures", "cycles"):
            s["controller"][key] = sum(m.summary["controller"][key] for m in ms)
    times = np.concatenate([m.cycle_times for m in ms])
    steps = None if ms[0].step_times is None else np.concatenate([m.step_times for m in ms])
    return Measurement(ms[0].controller, ms[0].n, times, s, sum(m.wall_s for m in ms), steps)


def warm_up() -> None:
    """Load the compiled kernels (and CasADi) once, so no measurement pays for it."""
    measure(2, "member", duration=1.0)
    measure(2, "mpc-distributed", duration=1.0)


def run_all(
    sizes: Sequence[int] = DEFAULT_SIZES,
    rule_sizes: Sequence[int] = RULE_ONLY_SIZES,
    controllers: Sequence[str] = CONTROLLERS,
    max_n_mpc: int = 20,
    duration: float = DURATION,
    seed: int = 0,
    repeats: int = 1,
    progress: Callable[[int, int, str], None] | None = None,
) -> list[Measurement]:
    """Measure every controller at every size (MPC up to ``max_n_mpc``; the rule mechanisms also
    at ``rule_sizes``), each flown ``repeats`` times (seeds ``seed``, ``seed + 1``, ...);
    ``progress(done, total, label)`` after each flight."""
    jobs = []
    for c in controllers:
        mpc = c.startswith("mpc")
        ns = [n for n in sizes if not mpc or n <= max_n_mpc]
        if not mpc:
            ns += [n for n in rule_sizes if n not in ns]
        jobs += [(c, n) for n in ns]
    warm_up()
    out, done = [], 0
    for c, n in jobs:
        flights = []
        for k in range(repeats):
            flights.append(measure(n, c, duration, seed + k))
            done += 1
            if progress is not None:
                progress(done, len(jobs) * repeats, f"{c} N={n}")
        out.append(_merge(flights))
    return out


def fit_exponent(ns: Sequence[int], times: Sequence[float]) -> float:
    """Slope of log(time) against log(N) by least squares: time ~ N^slope."""
    x, y = np.log(np.asarray(ns, float)), np.log(np.asarray(times, float))
    if x.size < 2:
        return math.nan
    return float(np.polyfit(x, y, 1)[0])


def exponents(measurements: Sequence[Measurement], max_n: int = 20) -> list[dict]:
    """Per controller: the fitted exponent of the median cycle time over 2 <= N <= ``max_n`` (and,
    for the rules, over all N), and the time at N = 10."""
    out = []
    for c in dict.fromkeys(m.controller for m in measurements):
        ms = [m for m in measurements if m.controller == c]
        small = [m for m in ms if m.n <= max_n]
        med = {m.n: float(np.median(m.cycle_times)) for m in ms}
        out.append(
            {
                "controller": c,
                "exponent_small_n": fit_exponent([m.n for m in small], [med[m.n] for m in small]),
                "n_range_small": f"{min(m.n for m in small)}-{max(m.n for m in small)}"
                if small
                else "",
                "exponent_all_n": fit_exponent(list(med), list(med.values())),
                "n_max": max(med),
                "median_ms_at_10": med.get(10, math.nan) * 1e3,
            }
        )
    return out


def speed_ratio(measurements: Sequence[Measurement], n: int = 10, whole_step: bool = False) -> dict:
    """mpc-central's median cycle time over each other controller's, at ``n`` UAVs; with
    ``whole_step``, over the rules' whole simulator step instead of their decision."""

    def median(m: Measurement) -> float:
        use_step = whole_step and m.step_times is not None
        return float(np.median(m.step_times if use_step else m.cycle_times))

    med = {m.controller: median(m) for m in measurements if m.n == n}
    ref = med.get("mpc-central")
    return {
        f"{c}_vs_mpc_central_at_{n}": (ref / med[c] if ref is not None and c in med else math.nan)
        for c in ("overall", "member", "mpc-distributed")
    }


def machine() -> dict:
    """Where the numbers were measured."""
    import casadi
    import numba

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import os

    return {
        "cpu": cpu,
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "casadi": casadi.__version__,
        "numba_threads": numba.get_num_threads(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }


def results(measurements: Sequence[Measurement], options: dict) -> tuple[list[dict], dict]:
    """The table rows and the JSON extras (exponents, speed ratios, machine, options)."""
    rows = [m.row() for m in measurements]
    extra = {
        "exponents": exponents(measurements),
        "speed_ratio": speed_ratio(measurements),
        "speed_ratio_whole_step": speed_ratio(measurements, whole_step=True),
        "machine": machine(),
        "options": options,
        "mpc_status": {
            f"{m.controller} N={m.n}": m.summary["controller"]
            for m in measurements
            if "controller" in m.summary
        },
    }
    return rows, extra


def __getattr__(name: str):
    # ``save_figure`` (Fig. 7) is :func:`swarmguard.plots.runtime.save_runtime_figure`, imported
    # when asked for, so the measurements never need matplotlib
    if name == "save_figure":
        from ..plots.runtime import save_runtime_figure

        return save_runtime_figure
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
