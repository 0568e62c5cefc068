"""An interactive viewer of one run: one self-contained HTML file (Plotly, its JavaScript
embedded, so it opens with no network).

Left, the 3-D trajectories: each swarm's track as a faint line and its UAVs as markers that a time
slider and a play button move through the recorded frames; hovering a UAV shows its id, swarm,
decision-layer class and distance to the nearest other UAV. Right, the minimum distance between
any two UAVs over time, with the collision radius and a cursor at the shown frame. Plotly is
imported here only.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ._style import SWARM_COLOURS

__all__ = ["CLASS_NAMES", "nearest_distances", "viewer_figure", "write_viewer"]

log = logging.getLogger(__name__)

CLASS_NAMES = {0: "free", 1: "conflict", 2: "emergency"}


def nearest_distances(pos: np.ndarray) -> np.ndarray:
    """``[F, N]`` distance [m] from each UAV to its nearest other UAV, per frame (``pos``
    ``[F, N, 3]``; ``inf`` for a lone UAV)."""
    f, n = pos.shape[:2]
    out = np.full((f, n), np.inf)
    if n < 2:
        return out
    for k in range(f):  # one tree per frame: O(N log N) each
        d, _ = cKDTree(pos[k]).query(pos[k], k=2)
        out[k] = d[:, 1]
    return out


def _colour(s: int) -> str:
    named = {"tab:blue": "#1f77b4", "tab:red": "#d62728", "tab:green": "#2ca02c",
             "tab:orange": "#ff7f0e", "tab:purple": "#9467bd", "tab:brown": "#8c564b"}  # fmt: skip
    return named[SWARM_COLOURS[s % len(SWARM_COLOURS)]]


def viewer_figure(ds, names: list[str] | None = None, collision_radius: float | None = None,
                  max_frames: int = 200):  # fmt: skip
    """The viewer's Plotly figure of the run ``ds`` (``data.load_dataset``: ``time`` x ``uav``),
    over at most ``max_frames`` evenly spaced recorded frames."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    from .animate import frame_indices

    t = ds["time"].to_numpy()
    pos_all = np.stack([ds["x"].to_numpy(), ds["y"].to_numpy(), ds["z"].to_numpy()], axis=-1)
    swarm = ds["swarm"].to_numpy()
    frames = frame_indices(t.size, 1, max_frames)
    pos = pos_all[frames]
    near = nearest_distances(pos)
    cls = ds["safety"].to_numpy()[frames] if "safety" in ds else np.zeros(near.shape, np.int8)
    min_d = near.min(axis=1)
    groups = [int(s) for s in np.unique(swarm)]
    label = [names[s] if names is not None and s < len(names) else f"group {s}" for s in groups]
    members = [np.flatnonzero(swarm == s) for s in groups]
    fig = make_subplots(
        rows=1, cols=2, column_widths=[0.62, 0.38], specs=[[{"type": "scene"}, {"type": "xy"}]],
        subplot_titles=("trajectories", "minimum distance between UAVs"),
    )  # fmt: skip
    for s, lab, m in zip(groups, label, members, strict=True):  # static tracks
        seg = np.full((m.size, pos_all.shape[0] + 1, 3), np.nan)
        seg[:, :-1] = pos_all[:, m].transpose(1, 0, 2)
        seg = seg.reshape(-1, 3)
        fig.add_trace(
            go.Scatter3d(x=seg[:, 0], y=seg[:, 1], z=seg[:, 2], mode="lines", name=f"{lab} track",
                         line={"color": _colour(s), "width": 2}, opacity=0.35, hoverinfo="skip"),
            row=1, col=1,
        )  # fmt: skip

    def markers(k: int) -> list:
        out = []
        for s, lab, m in zip(groups, label, members, strict=True):
            info = np.stack(
                [m.astype(str), np.full(m.size, lab),
                 np.array([CLASS_NAMES.get(int(c), str(c)) for c in cls[k, m]]),
                 np.char.mod("%.1f", near[k, m])], axis=1,
            )  # fmt: skip
            out.append(
                go.Scatter3d(
                    x=pos[k, m, 0], y=pos[k, m, 1], z=pos[k, m, 2], mode="markers", name=lab,
                    marker={"size": 4, "color": _colour(s)}, customdata=info,
                    hovertemplate="UAV %{customdata[0]}<br>swarm %{customdata[1]}<br>"
                    "class %{customdata[2]}<br>nearest UAV %{customdata[3]} m<extra></extra>",
                )
            )  # fmt: skip
        out.append(
            go.Scatter(x=[t[frames[k]]], y=[min_d[k]], mode="markers", name="shown frame",
                       marker={"size": 10, "color": "black"}, showlegend=False)
        )  # fmt: skip
        return out

    first = len(fig.data)
    for tr in markers(0)[:-1]:
        fig.add_trace(tr, row=1, col=1)
    fig.add_trace(
        go.Scatter(x=t[frames], y=min_d, mode="lines", name="min distance",
                   line={"color": "#1f77b4"}, hovertemplate="t %{x:.1f} s<br>%{y:.1f} m<extra></extra>"),
        row=1, col=2,
    )  # fmt: skip
    if collision_radius is not None:
        fig.add_hline(y=collision_radius, line_dash="dash", line_color="#d62728", row=1, col=2,
                      annotation_text="collision radius")  # fmt: skip
    fig.add_trace(markers(0)[-1], row=1, col=2)
    moving = [*range(first, first + len(groups)), len(fig.data) - 1]
    fig.frames = [go.Frame(data=markers(k), traces=moving, name=str(k)) for k in range(frames.size)]
    # a planar run has no height: give every axis a visible depth, the vertical at least 1/5
    span = np.nanmax(pos_all.reshape(-1, 3), axis=0) - np.nanmin(pos_all.reshape(-1, 3), axis=0)
    span = np.maximum(span, 1.0)
    ratio = span / span[:2].max()
    ratio[2] = max(ratio[2], 0.2)
    finite = min_d[np.isfinite(min_d)]
    lo = min([*finite.tolist(), *([collision_radius] if collision_radius else [])], default=1.0)
    hi = max(finite.tolist(), default=10.0)
    y_range = [np.log10(max(lo, 1e-3) / 1.5), np.log10(max(hi, lo) * 1.5)]
    step_args = {"mode": "immediate", "frame": {"duration": 0, "redraw": True},
                 "transition": {"duration": 0}}  # fmt: skip
    fig.update_layout(
        height=650,
        scene={"aspectmode": "manual", "aspectratio": dict(zip("xyz", ratio.tolist(), strict=True)),
               "xaxis_title": "x east [m]", "yaxis_title": "y north [m]",
               "zaxis_title": "z up [m]"},
        xaxis={"title": "t [s]"}, yaxis={"title": "distance [m]", "type": "log", "range": y_range},
        updatemenus=[{
            "type": "buttons", "showactive": False, "x": 0.0, "y": -0.05, "xanchor": "left",
            "buttons": [
                {"label": "play", "method": "animate", "args": [None, {
                    "frame": {"duration": 80, "redraw": True}, "fromcurrent": True,
                    "transition": {"duration": 0}}]},
                {"label": "pause", "method": "animate", "args": [[None], step_args]},
            ],
        }],
        sliders=[{
            "x": 0.1, "len": 0.9, "y": -0.05, "currentvalue": {"prefix": "t = ", "suffix": " s"},
            "steps": [{"label": f"{t[f]:.1f}", "method": "animate", "args": [[str(k)], step_args]}
                      for k, f in enumerate(frames)],
        }],
    )  # fmt: skip
    return fig


def write_viewer(ds, out: Path, names=None, collision_radius=None, max_frames: int = 200) -> int:
    """Write the viewer of ``ds`` to ``out`` (one HTML file, Plotly's JavaScript embedded);
    returns the number of frames it holds."""
    fig = viewer_figure(ds, names, collision_radius, max_frames)
    fig.write_html(str(out), include_plotlyjs=True, full_html=True, auto_play=False,
                   div_id="swarmguard-viewer")  # fmt: skip
    log.info("viewer: %d frames to %s", len(fig.frames), out)
    return len(fig.frames)
