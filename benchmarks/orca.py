"""swarmguard's full rule step against ORCA (RVO2 through ``pyrvo``), same swarm, same run.

Run from the repository root::

    .venv/bin/python benchmarks/orca.py                                  # N = 10 ... 100,000
    .venv/bin/python benchmarks/orca.py --sizes 10,100 --json results/orca.json

For each N, benchmarks/step.py's workload: one swarm of the built-in ``single-swarm`` scenario
scaled to N UAVs on step.py's ``SPACING`` lattice (constant density), homing on a waypoint far
east. ORCA gets the very same start: one RVO2 agent per UAV at its (x, y), with its velocity
V (cos ψ, sin ψ), maximum speed V, neighbour distance the detection distance, at most k
neighbours (the rules' ``max_neighbors``), radius ``separation / 2`` and time horizon
``lookahead`` (the scenario's peer defaults, as ``controllers/orca.py`` sets them), and the same
dt. Three steps are timed, interleaved, so a change of load hits all three:

- ``swarmguard``: ``swarmguard.step(state, params)``, the full rule step (k-NN, route,
  mechanisms, six rules, blend, kinematics, new state) with the package's thread settings (the
  usable cores, the tuner on);
- ``swarmguard 1 thread``: the same step under ``set_threads(1)`` (RVO2 is single-threaded);
- ``ORCA``: what a user's RVO2 loop does per step (RVO2's own examples): each agent's preferred
  velocity toward its goal (the same waypoint) at speed V, then ``do_step`` (RVO2's k-d tree,
  neighbour search, one ORCA linear program per agent, the move). ``do_step`` is also timed
  alone (``ORCA do_step``): the library's own work without the binding's per-agent calls.

The four run one after the other in each round, in an order rotated from round to round (so
none always follows the same one, whose data it would find in or out of the caches), and the
medians are compared. Targets (issue 15; the ORCA step as a user runs it):

- swarmguard's step faster than the ORCA step at every N from 10 to 100,000;
- at least 2x faster at N >= 10,000.

The JSON records the machine, the load before each N, and the thread settings. Exit status 1
when a target fails (``TARGET FAILED: ...`` on stderr), 0 otherwise, 2 on bad options.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from step import _build, _loadavg, _sizes, machine_info  # benchmarks/ is the script's folder
from targets import check_line, exit_status

DEFAULT_SIZES = (10, 100, 1_000, 10_000, 100_000)
T_LO, T_HI = 10, 100_000
T_2X_N, T_2X = 10_000, 2.0
#: the goal of every UAV is this far east of the swarm, as in step.py [m]
FAR = 100_000.0


def steps_for(n: int, repeats: int) -> int:
    """Timed steps per method: ``repeats`` up to N = 1,000, then fewer (~1/N), at least 7."""
    return max(7, min(repeats, repeats * 1_000 // max(n, 1)))


class Orca:
    """RVO2 set up on a swarmguard start (see module)."""

    def __init__(self, state, params, separation: float, lookahead: float):
        import pyrvo

        n = state.n
        v = state.speed
        self.goal = np.asarray(params.waypoints[0, :2], float)
        self.sim = sim = pyrvo.RVOSimulator(
            float(params.dt), float(np.max(params.detection)), int(params.max_neighbors),
            float(lookahead), float(lookahead), 0.5 * float(separation), float(np.max(v)),
        )  # fmt: skip
        for i in range(n):
            a = sim.add_agent((float(state.pos[i, 0]), float(state.pos[i, 1])))
            sim.set_agent_max_speed(a, float(v[i]))
            sim.set_agent_neighbor_dist(a, float(params.detection[i]))
            c, s = np.cos(state.psi[i]), np.sin(state.psi[i])
            sim.set_agent_velocity(a, (float(v[i] * c), float(v[i] * s)))
        self.n, self.speed = n, [float(x) for x in v]

    def prefer(self) -> None:
        """Each agent's preferred velocity: toward the goal at its speed (RVO2's examples)."""
        sim, gx, gy = self.sim, float(self.goal[0]), float(self.goal[1])
        for i in range(self.n):
            x, y = sim.get_agent_position(i).to_tuple()
            dx, dy = gx - x, gy - y
            d = (dx * dx + dy * dy) ** 0.5
            f = self.speed[i] / d if d > 1e-9 else 0.0
            sim.set_agent_pref_velocity(i, (dx * f, dy * f))

    def step(self) -> None:
        self.prefer()
        self.sim.do_step()


def measure(n: int, repeats: int, warmup: int, separation: float, lookahead: float) -> dict:
    import swarmguard as sg

    load = _loadavg()
    state, params = _build(n)
    orca = Orca(state, params, separation, lookahead)
    sg.set_threads(None)
    for _ in range(warmup):  # loads the kernels, and the tuner's first trial at this size
        state = sg.step(state, params)
        orca.step()
    times: dict[str, list[float]] = {"sg": [], "sg1": [], "orca": [], "core": []}
    state_box = [state]

    def sg_step():
        state_box[0] = sg.step(state_box[0], params)

    def sg1_step():
        sg.set_threads(1)
        try:
            t0 = time.perf_counter()
            state_box[0] = sg.step(state_box[0], params)
            return time.perf_counter() - t0
        finally:
            sg.set_threads(None)

    methods = [("sg", sg_step), ("sg1", sg1_step), ("orca", orca.step), ("core", orca.sim.do_step)]
    for it in range(steps_for(n, repeats)):
        # each round in a rotated order: none is always the one right after another's caches
        for key, fn in methods[it % 4 :] + methods[: it % 4]:
            t0 = time.perf_counter()
            inner = fn()
            times[key].append(inner if inner is not None else time.perf_counter() - t0)
    med = {key: float(np.median(v)) * 1e3 for key, v in times.items()}
    return {
        "n": n,
        "steps": len(times["sg"]),
        "loadavg_before": load,
        "swarmguard_ms": med["sg"],
        "swarmguard_1_thread_ms": med["sg1"],
        "orca_ms": med["orca"],
        "orca_do_step_ms": med["core"],
        "ratio": med["orca"] / med["sg"],
        "ratio_1_thread": med["orca"] / med["sg1"],
        "ratio_do_step": med["core"] / med["sg"],
        "iqr_ms": {
            key: float(np.subtract(*np.percentile(v, [75, 25]))) * 1e3 for key, v in times.items()
        },
    }


def checks(rows: list[dict]) -> list[str]:
    out = []
    span = [r for r in rows if T_LO <= r["n"] <= T_HI]
    for r in span:
        out.append(
            check_line(
                f"N={r['n']:,}: swarmguard step faster than the ORCA step: {r['orca_ms']:.4g} / "
                f"{r['swarmguard_ms']:.4g} ms = {r['ratio']:.2f}x",
                r["ratio"] > 1.0,
            )
        )
        if r["n"] >= T_2X_N:
            out.append(
                check_line(
                    f"N={r['n']:,}: swarmguard step >= {T_2X:g}x faster than the ORCA step: "
                    f"{r['ratio']:.2f}x",
                    r["ratio"] >= T_2X,
                )
            )
    measured = {r["n"] for r in span}
    for n in (T_LO, T_HI):
        if n not in measured:
            out.append(check_line(f"N={n:,}: swarmguard step against the ORCA step", None))
    return out


def report(info: dict, rows: list[dict], settings: dict, check_rows: list[str]) -> str:
    lines = [
        "# swarmguard against ORCA (RVO2 through pyrvo)",
        "",
        f"- date: {info['date']}; swarmguard checkout {info['git']}; pyrvo {info['pyrvo']}",
        f"- machine: {info['cpu']}; {info['uname']}; CPUs {info['cpu_count']} "
        f"({info['cpus_usable']} usable)",
        f"- swarmguard threads: {settings}",
        "",
        "| N | load before | swarmguard ms | swarmguard 1 thread ms | ORCA step ms "
        "| ORCA do_step ms | ORCA / swarmguard | ORCA / 1 thread | do_step / swarmguard | steps |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['n']:,} | {r['loadavg_before']} | {r['swarmguard_ms']:.4g} "
            f"| {r['swarmguard_1_thread_ms']:.4g} | {r['orca_ms']:.4g} "
            f"| {r['orca_do_step_ms']:.4g} | {r['ratio']:.2f} | {r['ratio_1_thread']:.2f} "
            f"| {r['ratio_do_step']:.2f} | {r['steps']} |"
        )
    lines += ["", "## Checks", "", *check_rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=_sizes, default=list(DEFAULT_SIZES))
    ap.add_argument("--repeats", type=int, default=200, help="timed steps per method up to N=1,000")
    ap.add_argument("--warmup", type=int, default=14, help="untimed steps first (>= 1)")
    ap.add_argument("--json", metavar="PATH")
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.warmup < 1:
        ap.error("--repeats and --warmup must be >= 1")
    try:
        import pyrvo  # noqa: F401
    except ImportError:
        ap.error("needs pyrvo (a swarmguard dependency: pip install -e .)")
    from importlib.metadata import version

    import swarmguard as sg
    from swarmguard.scenario.schema import PeersConfig

    peers = PeersConfig()  # ORCA's separation and time horizon, the scenario defaults
    info = machine_info()
    info["pyrvo"] = version("pyrvo")
    rows = []
    for n in args.sizes:
        print(f"N={n:,} ...", file=sys.stderr, flush=True)
        rows.append(measure(n, args.repeats, args.warmup, peers.separation, peers.lookahead))
    info["loadavg_end"] = _loadavg()
    settings = sg.threads.settings().as_dict()
    check_rows = checks(rows)
    print(report(info, rows, settings, check_rows))
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump(
                {
                    "machine": info, "options": vars(args), "thread_settings": settings,
                    "tuner_choices": {
                        f"{k[0]}t/2^{k[1]}": v for k, v in sg.threads.TUNER.choices().items()
                    },
                    "orca": {"separation": peers.separation, "lookahead": peers.lookahead},
                    "rows": rows, "checks": check_rows,
                },
                f, indent=2,
            )  # fmt: skip
            f.write("\n")
    return exit_status(check_rows)


if __name__ == "__main__":
    raise SystemExit(main())
