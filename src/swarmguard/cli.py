"""The ``swarmguard`` command: parse -> load scenario -> simulate -> write results.

User mistakes (bad scenario, bad option, an output folder that must not or cannot be written, a job
too large for the memory) print one line naming what was wrong and exit with status 2; nothing is
written in that case. Internal bugs still end in a traceback.

Each command is thin: parse -> load -> check the budget and claim the output folder -> compute ->
write. The output folder is claimed (checked and locked, see :mod:`swarmguard.io`) before anything
is computed and held until it is written.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
from pathlib import Path

from . import __version__

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse exits 2 too; keep its wording, add ours, one line
        self.exit(2, f"swarmguard: error: {message} (see: {self.prog} --help)\n")


def _number(kind, strict: bool = True):
    """An argparse type: a finite ``kind`` (never inf or NaN) > 0 (``strict``) or >= 0."""
    word = "an integer" if kind is int else "a number"

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {word}, got {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if not (v > 0 if strict else v >= 0):
            raise argparse.ArgumentTypeError(
                f"expected a value {'>' if strict else '>='} 0, got {text!r}"
            )
        return v

    return parse


def _positive(kind):
    return _number(kind, strict=True)


_nonneg_float = _number(float, strict=False)


def _nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return v


_OVERWRITE = "replace an existing swarmguard results folder (never any other folder)"

_EPILOG = """\
Output folders: every folder swarmguard writes holds a marker file .swarmguard-run.json; --overwrite
replaces only such a folder (or an older swarmguard's run folder). --out may not be the current
folder or a parent of it, the home folder, a filesystem root, a symlink, or under /proc, /sys or
/dev. A folder is written to a hidden sibling and renamed into place, so it is written whole or not
at all; an flock on .NAME.lock beside it keeps a second swarmguard off it. Jobs too large for the
memory are refused before they start (limit: 80 % of the available memory, or
SWARMGUARD_MAX_MEMORY, e.g. 8G). User mistakes exit with status 2."""


def _engine_options(p: argparse.ArgumentParser, what: str) -> None:
    """``--workers`` and ``--scheduler`` of a command whose cases run on the sweep engine in a
    plain loop unless told otherwise."""
    p.add_argument(
        "--workers", type=_positive(int),
        help=f"run the {what} on a local Dask cluster of this many one-thread workers (default: "
        "a plain loop here)",
    )  # fmt: skip
    p.add_argument(
        "--scheduler", metavar="URL",
        help=f"run the {what} on an existing Dask cluster (tcp://HOST:8786)",
    )  # fmt: skip


def _engine(args) -> tuple[str | None, int | None]:
    """(scheduler, workers) for the engine from ``_engine_options``: the plain loop by default."""
    from .sweep import SERIAL, check_scheduler

    check_scheduler(args.scheduler)
    if args.scheduler is not None:
        return args.scheduler, None
    return (None, args.workers) if args.workers else (SERIAL, None)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="swarmguard", description="UAV-swarm flight and anticollision simulator.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    p.add_argument("--version", action="version", version=f"swarmguard {__version__}")
    p.add_argument(
        "--threads", type=_positive(int), metavar="N",
        help="threads of the compiled kernels (default: the cores this process may use, or "
        "SWARMGUARD_THREADS); 1 runs them serial",
    )  # fmt: skip
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser(
        "run", help="simulate a scenario and write a run folder", epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    r.add_argument(
        "scenario", nargs="?", default="crossing",
        help="built-in scenario name or TOML file (default: crossing)",
    )  # fmt: skip
    r.add_argument(
        "--mechanism", choices=["none", "overall", "member"],
        help="set the evasion mechanism of every swarm of more than one member (one-member "
        "'threat swarms' keep their own)",
    )  # fmt: skip
    r.add_argument(
        "--safety", choices=["off", "filter"],
        help="set the safety filter of every swarm of more than one member (one-member 'threat "
        "swarms' keep their own)",
    )  # fmt: skip
    r.add_argument(
        "--out", type=str,
        help="run folder to write (default: results/<scenario name>; the name must be a plain "
        "folder name)",
    )  # fmt: skip
    r.add_argument(
        "--controller", choices=["rules", "mpc-central", "mpc-distributed", "orca", "mvp", "cbf"],
        help="who flies the swarms: the rules, a model-predictive baseline (CasADi/IPOPT), or a "
        "peer method on the rules' command (ORCA, MVP, a CBF filter)",
    )  # fmt: skip
    r.add_argument("--seed", type=_nonneg_int, help="override simulation.seed")
    r.add_argument("--duration", type=_positive(float), help="override simulation.duration [s]")
    r.add_argument("--csv", action="store_true", help="also write trajectories.csv")
    r.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    r.add_argument(
        "--overwrite", action="store_true",
        help="replace an existing swarmguard run folder (one holding .swarmguard-run.json); "
        "other folders are never replaced",
    )  # fmt: skip
    r.add_argument("--quiet", action="store_true", help="no progress bar and no summary")

    sub.add_parser("scenarios", help="list the built-in scenarios")

    an = sub.add_parser("animate", help="animate a run folder (GIF or MP4)")
    an.add_argument("run_dir", help="a run folder written by `swarmguard run`")
    an.add_argument("--out", required=True, help="the animation file: NAME.gif or NAME.mp4")
    an.add_argument("--every", type=_positive(int), default=1, help="show every n-th frame")
    an.add_argument(
        "--max-frames", type=_positive(int), default=600, help="at most this many frames"
    )
    an.add_argument("--fps", type=_positive(float), default=10.0, help="frames per second")
    an.add_argument("--no-radius", action="store_true", help="do not draw the collision radius")
    an.add_argument("--no-safety", action="store_true", help="do not draw the safety classes")
    an.add_argument("--overwrite", action="store_true", help="replace an existing file")
    an.add_argument("--quiet", action="store_true", help="no progress bar")

    vw = sub.add_parser("view", help="write an interactive HTML viewer of a run folder")
    vw.add_argument("run_dir", help="a run folder written by `swarmguard run`")
    vw.add_argument("--out", required=True, help="the viewer file: NAME.html")
    vw.add_argument(
        "--max-frames", type=_positive(int), default=200, help="at most this many frames"
    )
    vw.add_argument("--overwrite", action="store_true", help="replace an existing file")

    dm = sub.add_parser(
        "domain", help="compute and draw a UAV pair's security domain (HJI reachability)"
    )
    dm.add_argument("--speed-a", type=_positive(float), default=5.0, help="UAV speed [m/s]")
    dm.add_argument("--speed-b", type=_positive(float), default=5.0, help="other's speed [m/s]")
    dm.add_argument(
        "--turn-a", type=_positive(float), default=1.0, help="UAV turn-rate bound [rad/s]"
    )
    dm.add_argument(
        "--turn-b", type=_positive(float), default=1.0, help="other's turn-rate bound [rad/s]"
    )
    dm.add_argument("--radius", type=_positive(float), default=5.0, help="collision radius [m]")
    dm.add_argument("--horizon", type=_positive(float), default=2.8, help="time horizon T [s]")
    dm.add_argument("--grid", type=_positive(int), default=41, help="points per axis")
    dm.add_argument("--preset", choices=["low", "medium", "high"], default="medium")
    dm.add_argument("--headings", default="0,90,180", help="relative headings of the slices [deg]")
    dm.add_argument(
        "--dt", type=_nonneg_float, default=0.1,
        help="control period of the safe-interval condition V + dt·min_d ∇V·f >= 0 [s]",
    )  # fmt: skip
    dm.add_argument("--plot", action="store_true", help="write the PNG figures")
    dm.add_argument("--out", type=str, default=Path("results/domain"), help="results folder")
    dm.add_argument("--overwrite", action="store_true", help=_OVERWRITE)
    dm.add_argument("--quiet", action="store_true", help="no progress and no summary")

    sb = sub.add_parser(
        "stability",
        help="eigenvalue stability of a swarm's formation (seed 4.3), from the simulator",
    )
    sb.add_argument(
        "scenario", nargs="?", default="single-swarm",
        help="built-in scenario name or TOML file (default: single-swarm)",
    )  # fmt: skip
    sb.add_argument("--swarm", type=_nonneg_int, default=0, help="index of the swarm to analyse")
    sb.add_argument("--count", type=_positive(int), help="number of members (default: the swarm's)")
    sb.add_argument(
        "--sweep", metavar="KEY=START:STOP:COUNT",
        help="draw the largest real part against a weight (or k_psi, k_gamma, speed, min_interval)",
    )  # fmt: skip
    _engine_options(sb, "sweep points")
    sb.add_argument("--out", type=str, default=Path("results/stability"), help="results folder")
    sb.add_argument("--overwrite", action="store_true", help=_OVERWRITE)
    sb.add_argument("--quiet", action="store_true", help="no table and no progress")

    sw = sub.add_parser(
        "sweep",
        help="run every case of a study (scenario x grid of overrides x seeds) on Dask into a "
        "Parquet store; a restart skips the finished cases",
    )
    sw.add_argument("study", help="the study file (TOML; see docs/model.md, 'Studies')")
    sw.add_argument("--out", type=str, required=True, help="the store folder")
    sw.add_argument(
        "--scheduler", metavar="URL",
        help="an existing Dask cluster's scheduler (tcp://HOST:8786), or 'serial' for a plain "
        "loop here (default: a local cluster on this machine)",
    )  # fmt: skip
    sw.add_argument(
        "--workers", type=_positive(int),
        help="local-cluster workers, one thread each (default: one per usable core); one worker "
        "runs in this process, two or more are processes",
    )  # fmt: skip
    sw.add_argument(
        "--overwrite", action="store_true",
        help="start again: replace the store (or any swarmguard folder) instead of resuming",
    )  # fmt: skip
    sw.add_argument("--quiet", action="store_true", help="no progress bar and no summary")

    x = sub.add_parser("experiment", help="run one of the seed's simulations")
    xs = x.add_subparsers(dest="experiment", required=True, parser_class=_Parser)
    e = xs.add_parser(
        "encounter",
        help="simulation 1: every encounter under none / overall / member; Figs 3-5 and a table",
    )
    e.add_argument("--out", type=str, default=Path("results/encounter"), help="results folder")
    e.add_argument("--seed", type=_nonneg_int, help="override every scenario's seed")
    e.add_argument(
        "--encounters", default="head-on,crossing,crossing-135,intruder",
        help="comma-separated built-in encounters (default: all four)",
    )  # fmt: skip
    e.add_argument("--overwrite", action="store_true", help=_OVERWRITE)
    e.add_argument("--quiet", action="store_true", help="no progress and no table")
    c = xs.add_parser(
        "campaign",
        help="Monte-Carlo safety campaign: pair encounters against adversarial pursuers, "
        "filter against off, through the simulator",
    )
    c.add_argument("--out", type=str, default=Path("results/campaign"), help="results folder")
    c.add_argument("--n", type=_positive(int), default=1000, help="encounters per campaign")
    c.add_argument(
        "--pursuers", default="victory,conflict,pursuit",
        help="comma-separated pursuer policies (default: all three)",
    )  # fmt: skip
    c.add_argument("--seed", type=_nonneg_int, default=0, help="seed of the encounter draw")
    c.add_argument("--duration", type=_positive(float), default=20.0, help="seconds per encounter")
    c.add_argument(
        "--altitude-gap", type=_nonneg_float, default=0.0,
        help="fly in 3-D with altitude offsets uniform in +-this [m] (default 0: planar)",
    )  # fmt: skip
    _engine_options(c, "campaigns")
    c.add_argument("--overwrite", action="store_true", help=_OVERWRITE)
    c.add_argument("--quiet", action="store_true", help="no progress and no table")
    ge = xs.add_parser(
        "encounters",
        help="generated encounters of one family, flown under each mechanism and safety setting: "
        "collision rate (95 % Wilson), completion, stranded members, re-forming",
    )
    ge.add_argument(
        "--family", required=True,
        help="converging, sizes, intruders, speeds, 3d, turns or alone (see docs/model.md)",
    )  # fmt: skip
    ge.add_argument("--n", type=_positive(int), default=200, help="encounters to generate")
    ge.add_argument("--out", type=str, default=Path("results/encounters"), help="results folder")
    ge.add_argument(
        "--mechanisms", default="overall,member,none", help="comma-separated mechanisms"
    )
    ge.add_argument("--safety", default="off,filter", help="comma-separated safety settings")
    ge.add_argument("--seed", type=_nonneg_int, default=0, help="seed of the encounter draw")
    _engine_options(ge, "settings (one case each, and one for the undisturbed flights)")
    ge.add_argument("--overwrite", action="store_true", help=_OVERWRITE)
    ge.add_argument("--quiet", action="store_true", help="no progress and no table")
    rt = xs.add_parser(
        "runtime",
        help="simulation 3 (Fig. 7): decision time vs N, rule mechanisms vs MPC (CasADi/IPOPT)",
    )
    rt.add_argument("--out", type=str, default=Path("results/runtime"), help="results folder")
    rt.add_argument(
        "--sizes", default="2,4,6,8,10,12,14,16,18,20", help="swarm sizes for every controller"
    )
    rt.add_argument(
        "--rule-sizes", default="100,1000,10000", help="further sizes for the rule mechanisms only"
    )
    rt.add_argument(
        "--max-n-mpc", type=_positive(int), default=8, help="largest swarm the MPCs fly"
    )
    rt.add_argument(
        "--controllers", default="overall,member,mpc-central,mpc-distributed",
        help="comma-separated controllers (default: all four)",
    )  # fmt: skip
    rt.add_argument(
        "--duration", type=_positive(float), default=24.0, help="seconds flown per measurement"
    )
    rt.add_argument(
        "--repeats", type=_positive(int), default=1,
        help="flights (seeds) per controller and size; every decision cycle of each is timed",
    )  # fmt: skip
    rt.add_argument("--seed", type=_nonneg_int, default=0, help="seed of the first flight")
    rt.add_argument("--overwrite", action="store_true", help=_OVERWRITE)
    rt.add_argument("--quiet", action="store_true", help="no progress and no table")
    sc2 = xs.add_parser(
        "scale",
        help="simulation 2 (Fig. 6): the stable scale against the cohesion weight, families (a) "
        "and (b), on the sweep engine; a restart resumes",
    )
    sc2.add_argument("--out", type=str, default=Path("results/scale"), help="results folder")
    sc2.add_argument("--seeds", type=_positive(int), default=6, help="seeds per point")
    sc2.add_argument(
        "--duration", type=_positive(float), default=120.0, help="seconds flown per run"
    )
    sc2.add_argument(
        "--window", type=_positive(float), default=40.0, help="the steady window: the last s"
    )
    sc2.add_argument(
        "--tolerance", type=_positive(float), default=0.1,
        help="settled: the scale stays within this fraction of its window mean",
    )  # fmt: skip
    sc2.add_argument(
        "--cohesion", default="0,0.25,0.5,1,1.5,2,3,4,6,8", help="cohesion weights (x axis)"
    )
    sc2.add_argument("--dispersions", default="5,10,20", help="family (a): dispersion weights")
    sc2.add_argument("--homings", default="0.5,1,2", help="family (b): homing weights")
    sc2.add_argument(
        "--scheduler", metavar="URL",
        help="a Dask cluster's scheduler (tcp://HOST:8786), or 'serial' (default: local cluster)",
    )  # fmt: skip
    sc2.add_argument(
        "--workers", type=_positive(int), help="local-cluster workers (default: one per core)"
    )
    sc2.add_argument("--overwrite", action="store_true", help="start again instead of resuming")
    sc2.add_argument("--quiet", action="store_true", help="no progress and no table")
    bl = xs.add_parser(
        "baselines",
        help="every method (rules + HJI filter, MPC, ORCA, MVP, CBF) on the same encounters: "
        "collisions, LoS, NMAC, conflicts, extra path, decision time",
    )
    bl.add_argument("--out", type=str, default=Path("results/baselines"), help="results folder")
    bl.add_argument(
        "--methods", default="rules+hji/overall,rules+hji/member,mpc,orca,mvp,cbf",
        help="comma-separated methods (default: all six)",
    )  # fmt: skip
    bl.add_argument(
        "--builtin", default="head-on,crossing,crossing-135,intruder",
        help="comma-separated built-in encounters ('' for none)",
    )  # fmt: skip
    bl.add_argument(
        "--max-duration", type=_positive(float),
        help="cut every flight to at most this many seconds (default: each case's own)",
    )  # fmt: skip
    bl.add_argument(
        "--families", default="converging,intruders",
        help="comma-separated planar families of generated encounters ('' for none)",
    )  # fmt: skip
    bl.add_argument(
        "--n-generated", type=_positive(int), default=3, help="generated encounters per family"
    )
    bl.add_argument(
        "--sizes", default="2,4,8,16,32,64,100",
        help="super-conflict sizes N ('' for none)",
    )  # fmt: skip
    bl.add_argument(
        "--max-n", type=_positive(int), default=128, help="largest super-conflict N flown"
    )
    bl.add_argument(
        "--max-n-mpc", type=_positive(int), default=8,
        help="the MPC flies only the cases of at most this many UAVs",
    )  # fmt: skip
    bl.add_argument("--seed", type=_nonneg_int, default=0, help="seed of every encounter")
    bl.add_argument(
        "--safety-radius", type=_positive(float),
        help="the separation the HJI filter protects [m] (simulation.safety_radius; default: the "
        "NMAC threshold, 10 m)",
    )  # fmt: skip
    bl.add_argument("--overwrite", action="store_true", help=_OVERWRITE)
    bl.add_argument("--quiet", action="store_true", help="no progress and no table")
    return p


#: the truncation counts of ``Run.summary`` the summary shows when they are not 0
_TRUNCATIONS = (
    ("knn_truncated_max", "most UAVs that saw only k neighbours in one sample"),
    ("knn_truncated_samples", "samples with a k-NN truncation"),
    ("off_table_pair_samples", "pair-samples off the safety tables (classed free)"),
)


def _summary_table(summary: dict, names: list[str]) -> str:
    """The printed summary of a run: per-swarm lines for the member swarms only (the first
    ``n_member_swarms`` groups; intruders are not swarms), and the truncation counts not 0."""
    members = int(summary.get("n_member_swarms", len(names)))
    swarms = names[:members]
    rows = [("UAVs", str(summary["n_uav"])), ("simulated", f"{summary['duration_s']:.1f} s")]
    for name, v in zip(swarms, summary["min_separation_within_m"], strict=False):
        rows.append((f"min separation in {name}", "-" if v is None else f"{v:.1f} m"))
    if summary["min_separation_across_m"] is not None:
        rows.append(("min separation across swarms", f"{summary['min_separation_across_m']:.1f} m"))
    rows.append(("collision pair-samples", str(summary["collision_pair_samples"])))
    # final_scale_m lists every group or (newer) the member swarms only: zip stops at the members
    for name, v in zip(swarms, summary["final_scale_m"], strict=False):
        rows.append((f"final scale of {name}", "-" if v is None else f"{v:.1f} m"))
    rows.append(("mean heading change", f"{summary['mean_heading_change_rad']:.2f} rad"))
    for key, label in _TRUNCATIONS:
        if summary.get(key):
            rows.append((label, str(summary[key])))
    rows.append(("wall time", f"{summary['wall_time_s']:.2f} s"))
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{w}}  {v}" for k, v in rows)


def _hji_progress(quiet: bool, horizon: float, desc: str):
    """A time-based progress bar (with an estimate) for HJI solves that report
    ``progress(tau, horizon)``; a new solve starts when tau falls back. None when ``quiet``."""
    if quiet:
        return contextlib.nullcontext(None)
    from tqdm import tqdm

    @contextlib.contextmanager
    def bar_context():
        bar = tqdm(
            total=2 * horizon, unit="s", delay=1.0, file=sys.stderr, leave=False, desc=desc,
            bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s of horizon [{elapsed}<{remaining}]",
        )  # fmt: skip
        seen = {"offset": 0.0, "last": 0.0}

        def progress(tau: float, total: float) -> None:
            if tau < seen["last"]:
                seen["offset"] += seen["last"]
            seen["last"] = tau
            done = seen["offset"] + tau
            bar.total = max(bar.total, done, seen["offset"] + total)
            bar.update(done - bar.n)  # tqdm draws at most every 0.1 s

        try:
            yield progress
        finally:
            bar.close()

    return bar_context()


def _note_time(cost, quiet: bool) -> None:
    if not quiet and cost.seconds > 60:
        print(f"swarmguard: note: this takes roughly {cost.seconds / 60:.0f} min", file=sys.stderr)


def _cmd_run(args, claim) -> int:
    import time

    from tqdm import tqdm

    from .budget import check_run
    from .io import default_out, write_run
    from .scenario import build, load_scenario, schedule
    from .scenario.world import table_specs
    from .simulate import simulate

    overrides = {}
    if args.seed is not None:
        overrides["simulation.seed"] = args.seed
    if args.duration is not None:
        overrides["simulation.duration"] = args.duration
    if args.controller is not None:
        overrides["controller"] = args.controller
    flying = {"mechanism": args.mechanism, "safety": args.safety}
    if any(v is not None for v in flying.values()):
        # only the flying swarms (more than one member): one-member threat swarms keep theirs
        loaded = load_scenario(args.scenario, dict(overrides))
        indices = [i for i, s in enumerate(loaded.swarms) if s.count > 1]
        for key, value in flying.items():
            for i in indices if value is not None else ():
                overrides[f"swarms[{i}].{key}"] = value
    sc = load_scenario(args.scenario, overrides)
    out = args.out if args.out is not None else default_out(sc.name)
    cost = check_run(sc)
    claim(out)
    _note_time(cost, args.quiet)
    specs, labels = table_specs(sc)
    if specs:  # solve (or load) every pair's tables here, with progress; build() loads them
        from .safety.tables import table_set

        horizon = max(spec.horizon for spec in specs.values())
        with _hji_progress(args.quiet, horizon, "safety tables") as progress:
            table_set(specs, len(labels), tuple(labels), progress=progress)
    from .plots import save_run_figures

    state, params = build(sc)
    n_steps, record_every, metrics_every = schedule(sc)
    bar = (
        None
        if args.quiet
        else tqdm(total=n_steps, unit="step", delay=1.0, file=sys.stderr, desc=sc.name, leave=False)
    )

    def progress(done: int, total: int) -> None:
        bar.update(done - bar.n)

    t0 = time.perf_counter()
    controller = None
    if sc.controller != "rules":
        from .controllers import from_scenario

        controller = from_scenario(sc, state, params)
    try:
        from .conflicts import ConflictSettings

        run = simulate(
            state, params, n_steps, record_every, metrics_every,
            progress=None if bar is None else progress, controller=controller,
            conflicts=ConflictSettings(**sc.conflicts.model_dump()),
        )  # fmt: skip
    finally:
        if bar is not None:
            bar.close()
    summary = {"scenario": sc.name, "seed": sc.simulation.seed, **run.summary()}
    summary["wall_time_s"] = time.perf_counter() - t0
    figures = None if args.no_figures else (lambda folder: save_run_figures(folder, run, sc))
    write_run(out, run, sc, summary, csv=args.csv, overwrite=args.overwrite, figures=figures)
    if not args.quiet:
        print(f"{sc.name}: {sc.description}")
        print(_summary_table(summary, sc.group_names))
        if controller is not None:
            c = summary["controller"]
            print(
                f"  {c['controller']}: {c['solves']} solves, {c['solver_failures']} failed "
                f"(fallback), median decision cycle {c['cycle_time_median_ms']:.1f} ms"
            )
        print(f"results: {out}/")
    return 0


@contextlib.contextmanager
def _experiment_progress(quiet: bool, unit: str):
    """A progress bar on stderr behind an experiment's ``progress(done, total, label)`` callback
    (None when ``quiet``), closed however the experiment ends."""
    if quiet:
        yield None
        return
    from tqdm import tqdm

    bar = tqdm(total=1, unit=unit, file=sys.stderr, leave=False)

    def progress(done: int, total: int, label: str) -> None:
        bar.total = total
        bar.set_description(label)
        bar.update(done - bar.n)

    try:
        yield progress
    finally:
        bar.close()


def _write_experiment(args, stem, rows, figures, extra=None, digits=2, tables=()) -> int:
    """Write an experiment's folder atomically (table, JSON, figures) and print its table."""
    from .io import markdown_table, write_rows

    write_rows(args.out, stem, rows, extra=extra, overwrite=args.overwrite, figures=figures)
    if not args.quiet:
        print(markdown_table(rows, digits=digits))
        for text in tables:
            print(text)
        print(f"results: {args.out}/")
    return 0


def _cmd_experiment(args, claim) -> int:
    if args.experiment == "campaign":
        return _cmd_campaign(args, claim)
    if args.experiment == "runtime":
        return _cmd_runtime(args, claim)
    if args.experiment == "encounters":
        return _cmd_encounters(args, claim)
    if args.experiment == "baselines":
        return _cmd_baselines(args, claim)
    if args.experiment == "scale":
        return _cmd_scale(args, claim)
    from .budget import check_run
    from .experiments import encounter as enc
    from .plots import save_encounter_figures
    from .scenario import load_scenario

    names = tuple(n.strip() for n in args.encounters.split(",") if n.strip())
    unknown = [n for n in names if n not in enc.ENCOUNTERS]
    if unknown or not names:
        from .scenario import ScenarioError

        raise ScenarioError(
            "--encounters",
            args.encounters,
            f"a comma-separated subset of {', '.join(enc.ENCOUNTERS)}",
        )
    seed = {} if args.seed is None else {"simulation.seed": args.seed}
    for name in names:
        check_run(load_scenario(name, seed))
    claim(args.out)
    with _experiment_progress(args.quiet, "run") as progress:
        results = enc.run_all(names, seed=args.seed, progress=progress)
    rows = [enc.row(e) for e in results]
    return _write_experiment(
        args, "encounter", rows, lambda folder: save_encounter_figures(folder, results), digits=1
    )


def _cmd_encounters(args, claim) -> int:
    from . import budget
    from .encounters import FAMILIES, generate
    from .experiments import encounters as ge
    from .plots import save_encounters_figures
    from .scenario import ScenarioError

    if args.family not in FAMILIES:
        raise ScenarioError("--family", args.family, f"one of {', '.join(FAMILIES)}")

    def subset(key, text, allowed):
        out = tuple(v.strip() for v in text.split(",") if v.strip())
        if not out or any(v not in allowed for v in out) or len(set(out)) < len(out):
            raise ScenarioError(key, text, f"a comma-separated subset of {', '.join(allowed)}")
        return out

    mechanisms = subset("--mechanisms", args.mechanisms, ge.MECHANISMS)
    safeties = subset("--safety", args.safety, ge.SAFETY)
    scheduler, workers = _engine(args)
    units = generate(args.family, args.n, args.seed)
    n_uav = sum(sum(s["count"] for s in e.swarms) + len(e.intruders) for e in units)
    duration = max(e.duration for e in units)
    budget.check(budget.flights_cost(
        n_uav, duration, len(mechanisms) * len(safeties) + 1, 1, "--n", args.n,
        record_interval=ge.FRAME_EVERY * 0.05,
    ))  # fmt: skip
    claim(args.out)
    with _experiment_progress(args.quiet, "step") as progress:
        flights = ge.run(
            args.family, args.n, mechanisms, safeties, args.seed, progress=progress,
            scheduler=scheduler, workers=workers,
        )  # fmt: skip
    rows = ge.rows(flights)
    extra = {
        "family": args.family, "n": args.n, "seed": args.seed,
        "stranded_distance_m": ge.STRANDED_M, "completion_factor": ge.COMPLETION_FACTOR,
        "per_encounter": [r for f in flights for r in f.encounter_rows()],
    }  # fmt: skip
    return _write_experiment(
        args, "encounters", rows, lambda folder: save_encounters_figures(folder, flights, rows),
        extra, 3,
    )  # fmt: skip


def _cmd_baselines(args, claim) -> int:
    from . import budget
    from .experiments import baselines as bl
    from .io import markdown_table
    from .scenario import ScenarioError

    def subset(key, text, allowed, empty=True):
        out = tuple(v.strip() for v in text.split(",") if v.strip())
        if (
            (not out and not empty)
            or any(v not in allowed for v in out)
            or len(set(out)) < len(out)
        ):
            raise ScenarioError(key, text, f"a comma-separated subset of {', '.join(allowed)}")
        return out

    methods = subset("--methods", args.methods, tuple(bl.METHODS), empty=False)
    builtin = subset("--builtin", args.builtin, bl.BUILTIN)
    families = subset("--families", args.families, bl.FAMILIES)
    try:
        sizes = [float(v) for v in args.sizes.split(",") if v.strip()]
    except ValueError:
        sizes = [math.nan]
    if any(not (math.isfinite(v) and v == int(v) and v >= 2) for v in sizes):
        raise ScenarioError("--sizes", args.sizes, "comma-separated whole sizes N >= 2")
    sizes = [int(v) for v in sizes if v <= args.max_n]
    if not (builtin or families or sizes):
        raise ScenarioError("--builtin", args.builtin, "at least one encounter set")
    largest = max([*sizes, 1])
    budget.check(budget.flights_cost(largest, 300.0, len(sizes) + 1, len(methods), "--sizes"))
    if args.safety_radius is not None:  # checked on a probe before the folder is claimed
        try:
            bl.scenario_for(bl.super_conflict(2), "rules+hji/member", args.safety_radius)
        except ScenarioError as exc:
            raise ScenarioError("--safety-radius", args.safety_radius, exc.expected) from None
    claim(args.out)
    with _experiment_progress(args.quiet, "flight") as progress:
        flights = bl.run_all(
            methods, builtin, families, args.n_generated, sizes, args.max_n_mpc, args.seed,
            args.max_duration, progress=progress, safety_radius=args.safety_radius,
        )  # fmt: skip
    rows, totals = bl.rows(flights), bl.totals(flights)
    options = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    extra = {"totals": totals, "options": options, "conflict_settings": flights[0].conflicts}
    return _write_experiment(
        args, "baselines", rows, lambda folder: bl.save_figures(folder, flights, totals), extra,
        2, (markdown_table(totals, digits=2),),
    )  # fmt: skip


def _cmd_runtime(args, claim) -> int:
    from . import budget
    from .experiments import runtime as rt
    from .io import markdown_table
    from .scenario import ScenarioError

    def sizes(key, text, required=True):
        try:
            values = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise ScenarioError(key, text, "comma-separated swarm sizes") from None
        if (required and not values) or any(
            not (math.isfinite(v) and v == int(v) and v >= 1) for v in values
        ):
            raise ScenarioError(key, text, "comma-separated whole swarm sizes >= 1")
        return [int(v) for v in values]

    ctrls = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if not ctrls or any(c not in rt.CONTROLLERS for c in ctrls):
        raise ScenarioError("--controllers", args.controllers, f"a subset of {rt.CONTROLLERS}")
    ns, big = sizes("--sizes", args.sizes), sizes("--rule-sizes", args.rule_sizes, False)
    key, largest = (
        ("--rule-sizes", max(big)) if big and max(big) > max(ns) else ("--sizes", max(ns))
    )
    budget.check(budget.flights_cost(largest, args.duration, len(ns) + len(big), args.repeats, key))
    claim(args.out)
    with _experiment_progress(args.quiet, "flight") as progress:
        ms = rt.run_all(
            ns, big, ctrls, args.max_n_mpc, args.duration, args.seed, args.repeats,
            progress=progress,
        )  # fmt: skip
    options = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    rows, extra = rt.results(ms, options)
    ratios = "  ".join(f"{k}: {v:.0f}x" for k, v in extra["speed_ratio"].items())
    tables = (markdown_table(extra["exponents"], digits=2), ratios)
    return _write_experiment(
        args, "runtime", rows, lambda folder: rt.save_figure(folder, ms), extra, 3, tables
    )


def _run_study(args, study, cluster=None) -> dict:
    """Run ``study`` into the store ``args.out`` with a progress bar (cases done, failed, time
    left); on Ctrl-C or SIGTERM say that the finished cases are kept, and exit 130. ``cluster``:
    a local cluster already starting (``sweep.LocalStart``), or None."""
    from . import sweep

    sweep.check_scheduler(args.scheduler)
    notes: list[str] = []
    bar = None

    def progress(done: int, failed: int, total: int) -> None:
        nonlocal bar
        if bar is None:  # first call: the store is open and the study checked against it
            from tqdm import tqdm

            bar = tqdm(
                total=total, initial=done, unit="case", file=sys.stderr, desc=study.name,
                leave=False,
            )  # fmt: skip
        bar.set_postfix_str(f"{failed} failed", refresh=False)
        bar.update(done - bar.n)

    try:
        return sweep.run_study(
            study, args.out, args.scheduler, args.workers, args.overwrite,
            None if args.quiet else progress, notes, cluster=cluster,
        )  # fmt: skip
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
            bar = None
        print(
            f"swarmguard: interrupted; the finished cases are kept in {args.out}; run the same "
            "command to compute the rest",
            file=sys.stderr,
        )
        raise SystemExit(130) from None
    finally:
        if bar is not None:
            bar.close()
        for note in notes:
            print(f"swarmguard: note: {note}", file=sys.stderr)


def _counts_line(study, counts: dict) -> str:
    return (
        f"{study.name}: {len(study)} cases ({counts['cases']} distinct): {counts['skipped']} "
        f"finished before, {counts['computed']} computed, {counts['failed']} failed"
    )


def _cmd_sweep(args, claim) -> int:
    from . import sweep

    raw, text = sweep.read_study(args.study)
    cluster = None
    out = Path(args.out)
    if (
        args.scheduler is None
        and (out.is_dir() or not out.exists())
        and (args.overwrite or not sweep.is_store(out))
    ):
        # a new store on a local cluster: the cluster starts (its workers spawn and import)
        # while this process validates every case's scenario
        cluster = sweep.LocalStart(args.workers)
    try:
        study = sweep.study_from_dict(raw, Path(args.study).parent, str(args.study), text)
        counts = _run_study(args, study, cluster)
    finally:
        if cluster is not None:
            cluster.close()  # a no-op after the study ran; a bad study stops it here
    if not args.quiet:
        print(_counts_line(study, counts))
        print(f"results: {args.out}/ (swarmguard.sweep.load_results / load_dataset)")
    return 1 if counts["failed"] else 0


def _floats(key: str, text: str, low: float = 0.0) -> list[float]:
    """Comma-separated finite numbers >= ``low``, without repeats (ScenarioError otherwise)."""
    from .scenario import ScenarioError

    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        values = []
    if (
        not values
        or not all(math.isfinite(v) and v >= low for v in values)
        or len(set(values)) < len(values)
    ):
        raise ScenarioError(key, text, f"comma-separated distinct numbers >= {low:g}")
    return values


def _cmd_scale(args, claim) -> int:
    import tempfile

    from . import sweep
    from .experiments import scale as xs
    from .io import markdown_table
    from .plots import save_scale_figures
    from .scenario import ScenarioError

    if args.window > args.duration:
        raise ScenarioError("--window", args.window, f"at most --duration ({args.duration:g} s)")
    study = xs.scale_study(
        _floats("--cohesion", args.cohesion), args.seeds, args.duration, args.window,
        args.tolerance, _floats("--dispersions", args.dispersions),
        _floats("--homings", args.homings),
    )  # fmt: skip
    counts = _run_study(args, study)
    df = sweep.load_results(args.out)
    rows = xs.curve_rows(df)
    best = xs.best_rows(rows)
    trend = xs.trend(rows)
    options = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    xs.write_tables(Path(args.out), rows, best, {"trend": trend, "options": options})
    with tempfile.TemporaryDirectory(dir=Path(args.out), prefix=".figures-") as tmp:
        for p in save_scale_figures(Path(tmp), rows):
            os.replace(p, Path(args.out) / p.name)
    if not args.quiet:
        print(_counts_line(study, counts))
        print(markdown_table(best, digits=2))
        print(f"falls then rises: {trend['falls_then_rises']}")
        print(
            f"scale rises with homing at {trend.get('homing_rises_points', '-')} cohesion weights"
        )
        print(f"results: {args.out}/ (fig6a.png, fig6b.png, scale.md, best_cohesion.md)")
    return 1 if counts["failed"] else 0


def _cmd_campaign(args, claim) -> int:
    from . import budget
    from .experiments import campaign as cp
    from .plots import save_campaign_figures
    from .scenario import ScenarioError
    from .scenario.schema import MAX_LENGTH

    pursuers = tuple(n.strip() for n in args.pursuers.split(",") if n.strip())
    if not pursuers or any(p not in cp.PURSUERS for p in pursuers):
        raise ScenarioError(
            "--pursuers", args.pursuers, f"a comma-separated subset of {', '.join(cp.PURSUERS)}"
        )
    if not 0 <= args.altitude_gap <= MAX_LENGTH:
        raise ScenarioError(
            "--altitude-gap", args.altitude_gap, f"a value in [0, {MAX_LENGTH:g}] m"
        )
    runs = 2 * len(pursuers) * args.n
    budget.check(budget.flights_cost(2, args.duration, runs, 1, "--n", args.n))
    engine = _engine(args)
    claim(args.out)
    with _experiment_progress(args.quiet, "campaign") as progress:
        results = cp.run_campaigns(
            args.n, pursuers, args.seed, args.duration, args.altitude_gap, progress, *engine
        )
    rows = [r.row() for r in results]
    extra = {"seed": args.seed, "duration_s": args.duration, "altitude_gap_m": args.altitude_gap}
    return _write_experiment(
        args, "campaign", rows, lambda folder: save_campaign_figures(folder, results), extra
    )


#: each ``swarmguard domain`` option's own bounds: (option, attribute, low, high, unit); a low bound
#: of 0 is exclusive. Checked first, so every message names the option that is out of bounds.
_DOMAIN_BOUNDS = (
    ("--speed-a", "speed_a", 0.0, 1e4, "m/s"),
    ("--speed-b", "speed_b", 0.0, 1e4, "m/s"),
    ("--turn-a", "turn_a", 0.0, 1e2, "rad/s"),
    ("--turn-b", "turn_b", 0.0, 1e2, "rad/s"),
    ("--radius", "radius", 1e-3, 1e5, "m"),
    ("--horizon", "horizon", 0.0, 1e4, "s"),
)


def _check_domain_options(args) -> list[float]:
    """Refuse out-of-bounds ``domain`` options (ScenarioError, naming the option) before any
    derived size is computed; return the headings [deg]."""
    from .scenario import ScenarioError

    for option, attr, lo, hi, unit in _DOMAIN_BOUNDS:
        v = getattr(args, attr)
        if not (math.isfinite(v) and (v > lo if lo == 0 else v >= lo) and v <= hi):
            low = f"(0, {hi:g}]" if lo == 0 else f"[{lo:g}, {hi:g}]"
            raise ScenarioError(option, v, f"a value in {low} {unit}")
    if not (math.isfinite(args.dt) and 0 <= args.dt <= args.horizon):
        raise ScenarioError(
            "--dt", args.dt, f"a control period in [0, --horizon = {args.horizon:g}] s"
        )
    try:
        headings = [float(h) for h in args.headings.split(",") if h.strip()]
    except ValueError:
        headings = []
    if not headings or not all(math.isfinite(h) for h in headings):
        raise ScenarioError("--headings", args.headings, "comma-separated degrees")
    return headings


def _cmd_domain(args, claim) -> int:
    from . import budget
    from .experiments import domain as dm
    from .io import write_rows
    from .plots import save_domain_figures
    from .reach import Air3D
    from .scenario import ScenarioError

    headings = _check_domain_options(args)
    if args.grid < dm.MIN_GRID:
        raise ScenarioError("--grid", args.grid, f"at least {dm.MIN_GRID} points per axis")
    dyn = Air3D(va=args.speed_a, vb=args.speed_b, u_bound=args.turn_a, d_bound=args.turn_b)
    rate = dm.solver_rate(dyn, args.radius, args.grid)
    cost = budget.check(budget.domain_cost(args.grid, horizon=args.horizon, rate=rate))
    claim(args.out)
    _note_time(cost, args.quiet)
    with _hji_progress(args.quiet, args.horizon, "HJI solve") as progress:
        d = dm.compute(
            args.speed_a, args.speed_b, args.turn_a, args.turn_b, args.radius, args.horizon,
            args.grid, args.preset, args.dt, progress=progress,
        )  # fmt: skip
    options = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    extra = {"options": options, "cache_hit": d.cache_hit, "wall_time_s": d.wall_time_s}
    figures = None
    if args.plot:

        def figures(folder):
            save_domain_figures(
                folder, d.grid, d.values, headings, d.radius, (*d.line, args.turn_a, d.label)
            )

    write_rows(args.out, "domain", d.rows, extra=extra, overwrite=args.overwrite, figures=figures)
    if not args.quiet:
        for row in d.rows:
            print(f"  {row['set']:<26} {100 * row['volume_fraction']:6.2f} % of the box")
        hit = " (tables from the cache)" if d.cache_hit else ""
        print(f"  computed in {d.wall_time_s:.1f} s{hit}")
        print(f"results: {args.out}/")
    return 0


def _sweep_points(text: str) -> int:
    """COUNT of ``KEY=START:STOP:COUNT`` (1 when it does not parse: parse_sweep says why)."""
    try:
        return max(1, int(text.rsplit(":", 1)[1]))
    except (IndexError, ValueError):
        return 1


def _check_sweep_points(sc, swarm: int, text: str, key: str, values) -> None:
    """Every point of a sweep through the scenario's validation (its bounds and relations), as one
    ScenarioError naming ``--sweep``. The ends suffice: the points lie between them, and the
    scenario's bounds and relations in one value are intervals."""
    from .scenario import ScenarioError
    from .stability.sweep import with_value

    for v in (values[0], values[-1]):
        try:
            with_value(sc, swarm, key, float(v))
        except ScenarioError as exc:
            raise ScenarioError(
                "--sweep",
                text,
                f"values the scenario accepts ({key} = {v:g}: {exc.key}: expected {exc.expected})",
            ) from None


def _cmd_stability(args, claim) -> int:
    from . import budget
    from . import stability as st
    from .io import write_rows
    from .scenario import load_scenario

    sc = load_scenario(args.scenario)
    points = 1 if args.sweep is None else _sweep_points(args.sweep)
    count = args.count
    if count is None and 0 <= args.swarm < len(sc.swarms):
        count = sc.swarms[args.swarm].count
    key = "--count" if args.count is not None else f"swarms[{args.swarm}].count"
    cost = budget.check(budget.stability_cost(count or 1, sc.simulation.planar, points, key))
    sweep = st.parse_sweep(args.sweep) if args.sweep is not None else None
    if sweep is not None and 0 <= args.swarm < len(sc.swarms):
        _check_sweep_points(sc, args.swarm, args.sweep, *sweep)
    engine = _engine(args)
    claim(args.out)
    _note_time(cost, args.quiet)
    case = st.case_from_scenario(sc, args.swarm, args.count)
    if sweep is not None:
        key, values = sweep
        rows = st.sweep(sc, key, values, args.swarm, args.count, None, *engine)
        extra = {"scenario": sc.name, "sweep": args.sweep, "notes": list(case.notes)}
        write_rows(
            args.out, "sweep", rows, extra=extra, overwrite=args.overwrite,
            figures=lambda folder: st.save_sweep_figure(folder, rows, key, sc.name),
        )  # fmt: skip
        if not args.quiet:
            print("\n".join(st.sweep_lines(rows, key)))
            print(f"results: {args.out}/")
        return 0
    res = st.stability(case)
    write_rows(
        args.out, "stability", res.rows(), extra=st.summary(case, res), overwrite=args.overwrite,
        figures=lambda folder: st.save_eigenvalue_figure(folder, res, sc.name),
    )  # fmt: skip
    if not args.quiet:
        print("\n".join(st.report_lines(case, res)))
        print(f"results: {args.out}/")
    return 0


def _run_folder(run_dir: str):
    """The dataset, group names and per-UAV collision radii of a run folder."""
    from .data import load_dataset
    from .scenario import load_scenario

    ds = load_dataset(run_dir)
    sc = load_scenario(Path(run_dir) / "scenario.toml")
    radii = [s.distances.collision_radius for s in sc.swarms] + [
        i.collision_radius for i in sc.intruders
    ]
    return ds, sc.group_names, [radii[int(g)] for g in ds["swarm"].to_numpy()]


def _cmd_animate(args, claim) -> int:
    from .io import OutputError, atomic_file
    from .plots.animate import FORMATS, animate_run

    if Path(args.out).suffix not in FORMATS:
        raise OutputError(f"--out {args.out!r}: expected a file name ending in .gif or .mp4")
    ds, names, radius = _run_folder(args.run_dir)
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=0, unit="frame", desc="animate", leave=False)

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    with atomic_file(args.out, args.overwrite) as tmp:
        n = animate_run(
            ds, tmp, names, None if args.no_radius else radius, not args.no_safety,
            args.every, args.max_frames, args.fps, progress=None if bar is None else progress,
        )  # fmt: skip
    if bar is not None:
        bar.close()
    print(f"animation: {args.out} ({n} frames)")
    return 0


def _cmd_view(args, claim) -> int:
    from .io import OutputError, atomic_file
    from .plots.viewer import write_viewer

    if Path(args.out).suffix != ".html":
        raise OutputError(f"--out {args.out!r}: expected a file name ending in .html")
    ds, names, radius = _run_folder(args.run_dir)
    with atomic_file(args.out, args.overwrite) as tmp:
        n = write_viewer(ds, tmp, names, max(radius) if radius else None, args.max_frames)
    print(f"viewer: {args.out} ({n} frames; opens offline in a browser)")
    return 0


def _cmd_scenarios(args, claim) -> int:
    from .scenario import builtin_scenarios

    items = builtin_scenarios()
    w = max(len(k) for k in items)
    for name, desc in items.items():
        print(f"{name:<{w}}  {desc}")
    return 0


#: seconds before an interrupt that arrived inside llvmlite is delivered again
REDELIVER_S = 0.05


def _interrupt(signum, frame):
    """SIGINT and SIGTERM: raise KeyboardInterrupt, unless the signal arrived inside llvmlite
    (Numba compiling or loading a kernel). Its object-cache hooks are ctypes callbacks, and ctypes
    swallows an exception raised in one ("Exception ignored on calling ctypes callback"): the run
    went on as if never interrupted. There the signal is sent again a moment later, until it
    lands outside."""
    import os
    import threading

    f = frame
    while f is not None:
        if "llvmlite" in f.f_code.co_filename:
            threading.Timer(REDELIVER_S, os.kill, (os.getpid(), signum)).start()
            return
        f = f.f_back
    raise KeyboardInterrupt


@contextlib.contextmanager
def _terminate_as_interrupt():
    """SIGTERM (``kill``, ``timeout``) unwinds like Ctrl-C, so locks and half-written folders are
    removed on the way out; both go through :func:`_interrupt`."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signal.SIGTERM: signal.signal(signal.SIGTERM, _interrupt)}
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not an inherited ignore
        previous[signal.SIGINT] = signal.signal(signal.SIGINT, _interrupt)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``swarmguard`` command; returns the exit status."""
    args = _parser().parse_args(argv)
    from . import threads

    try:  # before any kernel runs; a bad SWARMGUARD_THREADS is reported here too
        if args.threads is not None or threads.ENV_ERROR is not None:
            threads.set_threads(args.threads)
    except ValueError as exc:
        print(f"swarmguard: error: {exc}", file=sys.stderr)
        return 2
    from .data import RunFolderError
    from .io import OutputError, reserve
    from .scenario import ScenarioError
    from .sweep.engine import SchedulerError

    commands = {
        "run": _cmd_run,
        "scenarios": _cmd_scenarios,
        "experiment": _cmd_experiment,
        "domain": _cmd_domain,
        "stability": _cmd_stability,
        "sweep": _cmd_sweep,
        "animate": _cmd_animate,
        "view": _cmd_view,
    }
    try:
        with contextlib.ExitStack() as stack:
            stack.enter_context(_terminate_as_interrupt())

            def claim(out: str | Path) -> Path:
                """Check ``out`` and hold its lock until the command ends; print what io noted
                (leftovers of a killed run cleaned or restored, a lock taken over)."""
                notes: list[str] = []
                try:
                    return stack.enter_context(reserve(out, args.overwrite, notes))
                finally:
                    for note in notes:
                        print(f"swarmguard: note: {note}", file=sys.stderr)

            return commands[args.command](args, claim)
    except (ScenarioError, OutputError, RunFolderError, FileExistsError, SchedulerError) as exc:
        print(f"swarmguard: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError as exc:  # numpy's ArrayMemoryError too: a size the budget did not foresee
        what = str(exc).splitlines()[0] if str(exc) else "an allocation failed"
        print(
            f"swarmguard: error: out of memory ({what}); use smaller sizes (nothing was written)",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print("swarmguard: interrupted; nothing was written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
