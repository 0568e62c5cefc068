"""What ``swarmguard stability`` prints and writes: the JSON record, the eigenvalue table and the
sweep table."""

from __future__ import annotations

from .dynamics import ANALYSED_RULES, StabilityCase, _size
from .numeric import StabilityResult

__all__ = ["report_lines", "summary", "sweep_lines"]


def summary(c: StabilityCase, res: StabilityResult) -> dict:
    """JSON-ready record of one analysis: the case, the equilibrium, the verdict."""
    eq = res.equilibrium
    out = {
        "n": c.n,
        "planar": c.planar,
        "speed_m_s": c.speed,
        "k_psi": c.k_psi,
        "k_gamma": c.k_gamma,
        "weights": {r: c.weight(r) for r in ANALYSED_RULES},
        "min_interval_m": float(c.params.min_interval[0]),
        "verdict": res.verdict,
        "slowest_decay_rate_1_s": res.decay_rate,
        "equilibrium": {
            "turn_rate_rad_s": eq.omega,
            "size_m": _size(c, eq.x),
            "residual": eq.residual,
            "converged": eq.converged,
        },
        "symmetry_modes": list(res.symmetry),
        "margins_m": res.margins,
        "notes": list(res.notes),
    }
    if c.n == 2 and c.weight("cohesion") + c.weight("following") > 0:
        pa = c.pair()
        out["closed_form"] = {
            "valid": pa.valid,
            "distance_m": pa.distance,
            "eigenvalues": [[m.real, m.imag] for m in pa.eigenvalues],
            "conditions": {k: {"holds": ok, "text": t} for k, (ok, t) in pa.conditions.items()},
        }
    return out


def report_lines(c: StabilityCase, res: StabilityResult) -> list[str]:
    """The eigenvalue table, the slowest decay rate and the verdict, as printed by the command."""
    w = ", ".join(f"{r} {c.weight(r):g}" for r in ANALYSED_RULES)
    lines = [
        f"{c.n} members, V = {c.speed:g} m/s, k_psi = {c.k_psi:g}, k_gamma = {c.k_gamma:g} 1/s, "
        f"{'planar' if c.planar else '3-D'}; weights: {w}",
    ]
    eq = res.equilibrium
    if eq.converged:
        lines.append(
            f"relative equilibrium: turning at {eq.omega:+.4g} rad/s, radius {_size(c, eq.x):.4g} m"
            f" (residual {eq.residual:.1e})"
        )
        lines.append(f"  {'mode':<14} {'Re [1/s]':>12} {'Im [1/s]':>12}  kind")
        for row in res.rows():
            lines.append(
                f"  {row['mode']:<14} {row['real']:>12.6g} {row['imag']:>12.6g}  {row['kind']}"
            )
        lines.append(f"slowest decay rate: {res.decay_rate:.6g} 1/s")
        if res.decay_rate < 0:
            lines[-1] += f" (it grows: e-folding time {-1 / res.decay_rate:.3g} s)"
    lines.append(f"verdict: {res.verdict}")
    lines += [f"note: {n}" for n in res.notes]
    return lines


def sweep_lines(rows: list[dict], key: str) -> list[str]:
    """The sweep as a small table."""
    out = [f"  {key:>12} {'max Re [1/s]':>14}  verdict"]
    for r in rows:
        out.append(f"  {r[key]:>12.4g} {r['max_real']:>14.6g}  {r['verdict']}")
    return out
