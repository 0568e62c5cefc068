"""An animation of one run, drawn from its recorded frames: ground tracks of every UAV coloured by
swarm, optionally the collision radius around each UAV and its decision-layer class, a time label
and a progress bar. Written with matplotlib's animation writers: Pillow for ``.gif``, ffmpeg (the
binary that ``imageio-ffmpeg`` ships, nothing downloaded) for ``.mp4``."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib import animation
from matplotlib.collections import EllipseCollection

from ._style import _colour, plt

__all__ = ["FORMATS", "SAFETY_COLOURS", "animate_run", "frame_indices"]

log = logging.getLogger(__name__)

FORMATS = (".gif", ".mp4")
#: edge colours of the decision layer's classes: free (none), conflict, emergency
SAFETY_COLOURS = {1: "tab:orange", 2: "black"}
_TRAIL = 20  # frames of track drawn behind each UAV


def frame_indices(n_frames: int, every: int = 1, max_frames: int | None = None) -> np.ndarray:
    """The recorded frames an animation shows: every ``every``-th, always the last, thinned
    evenly to at most ``max_frames``."""
    idx = np.arange(0, n_frames, max(1, every))
    if n_frames and idx[-1] != n_frames - 1:
        idx = np.append(idx, n_frames - 1)
    if max_frames is not None and idx.size > max_frames:
        idx = idx[np.unique(np.linspace(0, idx.size - 1, max_frames).round().astype(int))]
    return idx


def animate_run(
    ds,
    out: Path,
    names: list[str] | None = None,
    radius: np.ndarray | None = None,
    safety: bool = True,
    every: int = 1,
    max_frames: int | None = 600,
    fps: float = 10.0,
    dpi: float = 80.0,
    progress: Callable[[int, int], None] | None = None,
) -> int:
    """Write the run ``ds`` (an xarray Dataset, ``time`` x ``uav``: ``data.load_dataset``) as an
    animation to ``out`` (``.gif`` or ``.mp4``); returns the number of frames written.

    Args:
        names: group names (legend), by swarm id.
        radius: ``[N]`` collision radius per UAV [m]: drawn to scale around each UAV (None: not
            drawn).
        safety: edge each UAV with its decision-layer class (conflict, emergency) when the run
            recorded one.
        every, max_frames: which recorded frames to show (:func:`frame_indices`).
        progress: called as ``progress(frames_done, frames)``.
    """
    out = Path(out)
    if out.suffix not in FORMATS:
        raise ValueError(f"animation file {str(out)!r}: expected a name ending in {FORMATS}")
    x, y = ds["x"].to_numpy(), ds["y"].to_numpy()
    t = ds["time"].to_numpy()
    swarm = ds["swarm"].to_numpy()
    cls = ds["safety"].to_numpy() if safety and "safety" in ds else None
    frames = frame_indices(t.size, every, max_frames)
    fig, ax = plt.subplots(figsize=(7.0, 6.0))
    pad = 50.0
    ax.set_xlim(np.nanmin(x) - pad, np.nanmax(x) + pad)
    ax.set_ylim(np.nanmin(y) - pad, np.nanmax(y) + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    colours = np.array([_colour(int(s)) for s in swarm], dtype=object)
    trails = []
    for s in np.unique(swarm):
        label = names[int(s)] if names is not None and int(s) < len(names) else f"group {s}"
        ax.plot([], [], color=_colour(int(s)), label=label)  # legend entry
        trails.append(ax.plot([], [], color=_colour(int(s)), lw=0.8, alpha=0.5)[0])
    members = [np.flatnonzero(swarm == s) for s in np.unique(swarm)]
    dots = ax.scatter(x[0], y[0], s=12, c=list(colours), zorder=3)
    rings = None
    if radius is not None:
        d = 2.0 * np.asarray(radius, float) if radius is not None else None
        rings = EllipseCollection(
            d, d, np.zeros_like(d), units="xy", offsets=np.c_[x[0], y[0]],
            offset_transform=ax.transData, facecolors="none", edgecolors=list(colours), lw=0.6,
        )  # fmt: skip
        ax.add_collection(rings)
    label = ax.text(
        0.02, 0.97, "", transform=ax.transAxes, va="top", family="monospace",
        bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"}, zorder=5,
    )  # fmt: skip
    bar_bg = plt.Rectangle((0.0, -0.11), 1.0, 0.015, transform=ax.transAxes, color="0.85")
    bar = plt.Rectangle((0.0, -0.11), 0.0, 0.015, transform=ax.transAxes, color="tab:blue")
    for r in (bar_bg, bar):
        r.set_clip_on(False)
        ax.add_patch(r)
    if cls is not None:
        for c, colour in SAFETY_COLOURS.items():
            ax.scatter([], [], s=30, facecolors="none", edgecolors=colour, label=f"class {c}")
    ax.legend(loc="upper right", fontsize="small")
    fig.tight_layout()

    def draw(k: int):
        f = frames[k]
        lo = frames[max(0, k - _TRAIL)]
        for line, m in zip(trails, members, strict=True):
            # one polyline per swarm: NaN breaks it between UAVs
            seg = np.full((m.size, f - lo + 2, 2), np.nan)
            seg[:, :-1, 0], seg[:, :-1, 1] = x[lo : f + 1, m].T, y[lo : f + 1, m].T
            line.set_data(seg[..., 0].ravel(), seg[..., 1].ravel())
        dots.set_offsets(np.c_[x[f], y[f]])
        if cls is not None:
            edge = [SAFETY_COLOURS.get(int(c), "none") for c in cls[f]]
            dots.set_edgecolors(edge)
            dots.set_linewidths(np.where(cls[f] > 0, 1.5, 0.0))
        if rings is not None:
            rings.set_offsets(np.c_[x[f], y[f]])
        label.set_text(f"t = {t[f]:7.1f} s")
        bar.set_width((k + 1) / frames.size)
        if progress is not None:
            progress(k + 1, int(frames.size))
        return [dots, label, bar, *trails]

    anim = animation.FuncAnimation(fig, draw, frames=int(frames.size), blit=False)
    if out.suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    else:
        import imageio_ffmpeg

        plt.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
        writer = animation.FFMpegWriter(
            fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"]
        )
    try:
        anim.save(str(out), writer=writer, dpi=dpi)
    finally:
        plt.close(fig)
    log.info("animation: %d frames to %s", frames.size, out)
    return int(frames.size)
