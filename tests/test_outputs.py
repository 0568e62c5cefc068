"""A run as data, as an animation and as an interactive viewer: ``swarmguard.load_run`` /
``load_dataset`` / ``Run.to_xarray``, ``swarmguard animate`` and ``swarmguard view`` (opened in
headless Chromium with the network off)."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

import swarmguard as sg
from swarmguard.cli import main
from swarmguard.scenario import schedule

DURATION, RECORD = 20.0, 0.5  # the built-in crossing records a frame every 0.5 s: 41 frames


@pytest.fixture(scope="module")
def crossing(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "crossing"
    assert main(["run", "crossing", "--duration", str(DURATION), "--out", str(out), "--quiet",
                 "--no-figures"]) == 0  # fmt: skip
    return out


def test_load_run_as_dataframe_and_dataset(crossing):
    df = sg.load_run(crossing)
    frames = round(DURATION / RECORD) + 1
    assert len(df) == frames * 16 and {"t", "uav", "swarm", "x", "y", "z"} <= set(df.columns)
    assert df.attrs["summary"]["n_uav"] == 16
    ds = sg.load_dataset(crossing)
    assert dict(ds.sizes) == {"time": frames, "uav": 16}
    assert list(np.unique(ds["swarm_name"].to_numpy())) == ["swarm 1", "swarm 2"]
    # the same values as the run itself, through Run.to_xarray
    sc = sg.load_scenario("crossing", {"simulation.duration": DURATION})
    run = sg.simulate(*sg.build(sc), *schedule(sc))
    direct = run.to_xarray(sc.group_names)
    assert np.array_equal(direct["x"].to_numpy(), ds["x"].to_numpy())
    assert np.array_equal(direct["time"].to_numpy(), ds["time"].to_numpy())
    assert json.loads(direct.attrs["summary"])["n_uav"] == 16
    back = run.to_dataframe(sc.group_names)
    assert np.array_equal(back["x"].to_numpy(), df["x"].to_numpy())


def test_load_run_refuses_a_folder_that_is_not_a_run(tmp_path):
    with pytest.raises(ValueError, match=r"expected trajectories\.parquet"):
        sg.load_run(tmp_path)
    assert main(["view", str(tmp_path), "--out", str(tmp_path / "v.html")]) == 2
    assert not (tmp_path / "v.html").exists()


def test_filtering_run_records_the_safety_class(tmp_path, monkeypatch):
    monkeypatch.setenv("SWARMGUARD_CACHE", str(tmp_path / "cache"))
    sc = sg.load_scenario("head-on", {"simulation.duration": 2.0, "swarms[*].safety": "filter",
                                      "simulation.safety_grid": 15,
                                      "simulation.safety_preset": "low"})  # fmt: skip
    run = sg.simulate(*sg.build(sc), *schedule(sc))
    ds = run.to_xarray(sc.group_names)
    assert ds["safety"].shape == (run.frames_t.size, 16) and ds["safety"].dtype == np.int8


def test_animation_of_the_crossing_has_every_frame(crossing, tmp_path):
    from PIL import Image

    out = tmp_path / "crossing.gif"
    assert main(["animate", str(crossing), "--out", str(out), "--quiet"]) == 0
    with Image.open(out) as im:
        assert im.n_frames == round(DURATION / RECORD) + 1
    # every 10th frame (0, 10, ..., 40), and a refused second write without --overwrite
    assert main(["animate", str(crossing), "--out", str(out), "--every", "10", "--quiet"]) == 2
    assert main(["animate", str(crossing), "--out", str(out), "--every", "10", "--quiet",
                 "--overwrite"]) == 0  # fmt: skip
    with Image.open(out) as im:
        assert im.n_frames == 5
    assert main(["animate", str(crossing), "--out", str(tmp_path / "a.avi")]) == 2


def test_animation_as_mp4(crossing, tmp_path):
    import imageio_ffmpeg

    out = tmp_path / "crossing.mp4"
    assert main(["animate", str(crossing), "--out", str(out), "--max-frames", "12", "--quiet"]) == 0
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert frames == 12


_PROBE = """<script>
window.__errors = [];
window.addEventListener('error', function (e) { window.__errors.push(String(e.message)); });
window.addEventListener('load', function () {
  setTimeout(function () {
    var gd = document.getElementById('swarmguard-viewer');
    var out = {
      errors: window.__errors,
      traces: gd && gd._fullData ? gd._fullData.length : -1,
      frames: gd && gd._transitionData ? gd._transitionData._frames.length : -1,
      canvases: document.querySelectorAll('#swarmguard-viewer canvas').length,
      lines: document.querySelectorAll('#swarmguard-viewer .scatterlayer .trace').length
    };
    var pre = document.createElement('pre'); pre.id = 'probe';
    pre.textContent = JSON.stringify(out); document.body.appendChild(pre);
  }, 1500);
});
</script>"""


def _chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("chromium is not installed (make test installs Debian's chromium)")
    try:
        subprocess.run([exe, "--version"], check=True, capture_output=True, timeout=30)
    except (OSError, subprocess.SubprocessError) as exc:
        pytest.skip(f"chromium cannot run here: {exc}")
    return exe


def _headless(exe: str, *args: str) -> subprocess.CompletedProcess:
    offline = ["--proxy-server=127.0.0.1:9", "--proxy-bypass-list=<-loopback>"]  # no network
    gl = ["--enable-unsafe-swiftshader", "--use-angle=swiftshader"]  # software WebGL, no GPU
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", *offline, *gl,
             "--virtual-time-budget=5000", "--enable-logging=stderr", "--v=0"]  # fmt: skip
    return subprocess.run([exe, *flags, *args], capture_output=True, text=True, timeout=120)


def test_viewer_renders_offline_in_headless_chromium(crossing, tmp_path):
    from PIL import Image

    exe = _chromium()
    html = tmp_path / "view.html"
    assert main(["view", str(crossing), "--out", str(html)]) == 0
    text = html.read_text()
    assert "<script src=" not in text  # Plotly's JavaScript is embedded, nothing is fetched
    probe = tmp_path / "probe.html"
    probe.write_text(text.replace("<head>", "<head>" + _PROBE, 1))
    dom = _headless(exe, "--dump-dom", probe.as_uri())
    assert dom.returncode == 0, dom.stderr[-2000:]
    report = json.loads(dom.stdout.split('<pre id="probe">', 1)[1].split("</pre>", 1)[0])
    assert report["errors"] == []
    assert "Uncaught" not in dom.stderr
    # 2 tracks + 2 swarms' markers in the scene, the distance line and its cursor
    assert report["traces"] == 6 and report["frames"] == round(DURATION / RECORD) + 1
    assert report["canvases"] >= 1 and report["lines"] >= 2  # WebGL scene and SVG plot drawn
    shot = tmp_path / "shot.png"
    res = _headless(exe, "--window-size=1280,800", "--hide-scrollbars",
                    f"--screenshot={shot}", html.as_uri())  # fmt: skip
    assert res.returncode == 0 and shot.is_file(), res.stderr[-2000:]
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    scene = img[:, : img.shape[1] // 2]
    blue = (np.abs(scene - [31, 119, 180]).sum(axis=2) < 60).sum()
    red = (np.abs(scene - [214, 39, 40]).sum(axis=2) < 60).sum()
    assert blue > 50 and red > 50  # both swarms drawn in the 3-D scene: not a blank page
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 100


def test_library_logs_through_logging(crossing, tmp_path, caplog):
    import logging

    from swarmguard.plots.animate import animate_run

    assert any(isinstance(h, logging.NullHandler) for h in logging.getLogger("swarmguard").handlers)
    with caplog.at_level(logging.INFO, logger="swarmguard"):
        n = animate_run(sg.load_dataset(crossing), tmp_path / "a.gif", max_frames=3)
    assert n == 3
    assert any(r.name == "swarmguard.plots.animate" and "3 frames" in r.getMessage()
               for r in caplog.records)  # fmt: skip
