"""The kernels' parallel builds (N >= ``PARALLEL_MIN_N``): the compiled step against the reference
step, every kernel's parallel build against its serial build on the step's own inputs, and one
thread against two.

The other tests fly at most a few hundred UAVs, so they only ever run the serial builds. Here two
swarms of 1,200 (N = 2,400) fly through each other, so mates and threats are both sensed: once with
no mechanism, once with the member mechanism (the evasion rule acts) and once with the safety
filter (21³ tables, solved into a temporary cache).
"""

from __future__ import annotations

import math
import sys

import numba
import numpy as np
import pytest

import swarmguard
from swarmguard import step
from swarmguard._jit import PARALLEL_MIN_N

PER_SWARM = 1200
N = 2 * PER_SWARM
STEPS = 3
#: (mechanism, safety) of each case
CASES = {"rules": ("none", "off"), "member": ("member", "off"), "filter": ("none", "filter")}
#: every kernel a step runs at this N: (module suffix, function name)
KERNELS = {
    ("neighbors", "_grid_kernel"),
    ("neighbors", "_bounds"),
    ("neighbors", "_cell_keys"),
    ("neighbors", "_gather"),
    ("simulate", "_any_bad"),
    ("rules.homing", "_kernel"),
    ("rules.cohesion", "_kernel"),
    ("rules.following", "_kernel"),
    ("rules.dispersion", "_kernel"),
    ("rules.alliance", "_kernel"),
    ("rules.evasion", "_kernel"),
    ("rules.blend", "_kernel"),
    ("kinematics", "_advance_kernel"),
    ("safety", "_air3d_filter"),
}


def _scenario_toml(mechanism: str, safety: str) -> str:
    """Two swarms at the benchmark's density (~60 m lattice), head-on, overlapping by a fifth of
    their width at the start."""
    spread = 60.0 * math.ceil(math.sqrt(PER_SWARM))
    text = [
        'name = "parallel"',
        "[simulation]",
        "duration = 10.0",
        "dt = 0.05",
        "seed = 7",
        "planar = true",
        "safety_grid = 21",
    ]
    for i, (cx, heading, wx) in enumerate([(0.0, 0.0, 1e5), (0.8 * spread, 180.0, -1e5)]):
        text += [
            "[[swarms]]",
            f'name = "swarm {i}"',
            f"count = {PER_SWARM}",
            f"center = [{cx}, 0.0, 100.0]",
            f"spread = {spread}",
            f"heading_deg = {heading}",
            "heading_spread_deg = 10.0",
            f"waypoints = [[{wx}, 0.0, 100.0]]",
            f'mechanism = "{mechanism}"',
            f'safety = "{safety}"',
        ]
    return "\n".join(text) + "\n"


@pytest.fixture(scope="module")
def scenarios(tmp_path_factory):
    """Case name -> a fresh ``(state, params)`` builder (tables solved once, into a tmp cache)."""
    root = tmp_path_factory.mktemp("parallel")
    built: dict = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SWARMGUARD_CACHE", str(root / "cache"))

        def get(case: str):
            if case not in built:
                path = root / f"{case}.toml"
                path.write_text(_scenario_toml(*CASES[case]))
                built[case] = swarmguard.build(swarmguard.load_scenario(path))
            return built[case]

        yield get


def _kernels():
    """Every ``_jit.kernel`` dispatcher in the imported swarmguard modules: ``[(module, name,
    dispatcher)]`` (one entry per module global that holds it)."""
    found = []
    for modname, mod in list(sys.modules.items()):
        if mod is None or not (modname == "swarmguard" or modname.startswith("swarmguard.")):
            continue
        for name, obj in list(vars(mod).items()):
            if callable(obj) and hasattr(obj, "serial") and hasattr(obj, "parallel"):
                found.append((mod, name, obj))
    return found


def _key(fn) -> tuple[str, str]:
    module = fn.__module__.removeprefix("swarmguard.")
    # a module split into a package (``safety`` -> ``safety.filter``) keeps its key
    for suffix, name in KERNELS:
        if name == fn.__name__ and (module == suffix or module.startswith(suffix + ".")):
            return suffix, name
    return module, fn.__name__


def _copy(args):
    return [a.copy() if isinstance(a, np.ndarray) else a for a in args]


@pytest.fixture(scope="module")
def flown(scenarios):
    """Case name -> ``(start, compiled states, reference states, kernel calls)``: ``STEPS`` steps
    per backend from the same start; every compiled kernel call's inputs recorded (copied before
    the call, since kernels write their outputs into their arguments)."""
    step(*scenarios("rules"))  # import (and load) everything the step uses before looking
    runs: dict = {}

    def fly(case: str):
        if case in runs:
            return runs[case]
        state, params = scenarios(case)
        calls: list = []
        with pytest.MonkeyPatch.context() as mp:
            for mod, name, fn in _kernels():

                def recorder(*args, _fn=fn):
                    calls.append((_fn, _copy(args)))
                    return _fn(*args)

                mp.setattr(mod, name, recorder)
            compiled = [state]
            for _ in range(STEPS):
                compiled.append(step(compiled[-1], params, backend="compiled"))
        reference = [state]
        for _ in range(STEPS):
            reference.append(step(reference[-1], params, backend="reference"))
        runs[case] = (state, compiled[1:], reference[1:], calls)
        return runs[case]

    return fly


def _assert_same_state(a, b, atol):
    assert a.step == b.step
    np.testing.assert_allclose(a.pos, b.pos, rtol=0, atol=atol)
    np.testing.assert_allclose(np.angle(np.exp(1j * (a.psi - b.psi))), 0.0, atol=atol)
    np.testing.assert_allclose(a.gamma, b.gamma, rtol=0, atol=atol)
    for f in ("waypoint", "partner", "mode", "safety"):
        x, y = getattr(a, f), getattr(b, f)
        assert (x is None) == (y is None), f
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=f)


@pytest.mark.parametrize("case", list(CASES))
def test_compiled_step_matches_reference_above_the_parallel_threshold(case, flown):
    start, compiled, reference, calls = flown(case)
    assert start.n == N >= PARALLEL_MIN_N
    # every kernel the step launched ran its parallel build (the dispatcher's rule)
    assert calls and all(args[0].shape[0] >= PARALLEL_MIN_N for _, args in calls)
    for a, b in zip(compiled, reference, strict=True):
        _assert_same_state(a, b, atol=1e-9)
    end = compiled[-1]
    turned = np.abs(np.angle(np.exp(1j * (end.psi - start.psi))))
    assert (turned > 1e-3).sum() > N // 10  # the rules steered: not a comparison of straight lines
    if case == "member":
        assert (end.mode != 0).sum() > N // 10  # the mechanism switched: evasion weights in force
    if case == "filter":
        assert (end.safety != 0).sum() > N // 10  # the filter classified pairs as conflicts


def test_every_kernel_was_recorded(flown):
    seen = {_key(fn) for case in CASES for fn, _ in flown(case)[3]}
    assert seen >= KERNELS, KERNELS - seen


@pytest.mark.parametrize("case", list(CASES))
def test_parallel_and_serial_builds_agree(case, flown):
    calls = flown(case)[3]
    checked = set()
    for fn, args in calls:
        assert args[0].shape[0] >= PARALLEL_MIN_N
        a, b = _copy(args), _copy(args)
        ra, rb = fn.serial(*a), fn.parallel(*b)
        where = f"{fn.__module__}.{fn.__name__}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            if isinstance(x, np.ndarray):
                # bit for bit: each UAV's loop body is the same code in both builds
                np.testing.assert_array_equal(x, y, err_msg=f"{where} argument {i}")
        assert (ra is None) == (rb is None), where
        if ra is not None:
            for x, y in zip(np.atleast_1d(ra), np.atleast_1d(rb), strict=True):
                np.testing.assert_array_equal(x, y, err_msg=f"{where} result")
        checked.add(_key(fn))
    assert len(checked) >= 8


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs 2 Numba threads")
@pytest.mark.parametrize("case", ["member", "filter"])
def test_one_and_two_threads_give_identical_runs(case, scenarios):
    state, params = scenarios(case)
    assert state.n >= PARALLEL_MIN_N
    runs = {}
    before = numba.get_num_threads()
    try:
        for threads in (2, 1):
            numba.set_num_threads(threads)
            s = state
            for _ in range(5):
                s = step(s, params, backend="compiled")
            runs[threads] = s
    finally:
        numba.set_num_threads(before)
    one, two = runs[1], runs[2]
    for f in ("pos", "psi", "gamma", "waypoint", "partner", "mode", "safety"):
        x, y = getattr(one, f), getattr(two, f)
        assert (x is None) == (y is None), f
        if x is not None:
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), f


def test_kernel_caches_go_stale_with_any_package_source(tmp_path, monkeypatch):
    # the fused step calls kernels of other files: its cache entry must not outlive their edits
    from swarmguard import _jit
    from swarmguard.rules import fused

    locator = fused._fused._cache._impl.locator
    assert getattr(locator, "_swarmguard", False)
    assert locator.get_source_stamp()[1] == _jit.source_digest()
    # the digest covers every file of the package, its path and its bytes
    (tmp_path / "rules").mkdir()
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "rules" / "b.py").write_text("y = 2\n")
    monkeypatch.setattr(_jit, "_ROOT", tmp_path)
    digests = []
    for change in (
        None,
        lambda: (tmp_path / "rules" / "b.py").write_text("y = 3\n"),
        lambda: (tmp_path / "rules" / "b.py").rename(tmp_path / "rules" / "c.py"),
    ):
        if change is not None:
            change()
        _jit.source_digest.cache_clear()
        digests.append(_jit.source_digest())
    _jit.source_digest.cache_clear()
    assert len(set(digests)) == 3
