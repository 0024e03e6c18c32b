"""The 3-D HTML viewer: self-contained, holds the frames of the run, renders in Chromium."""

from __future__ import annotations

import base64
import re
import shutil
import subprocess
import sys
import tempfile

import numpy as np
import pytest
from numpy.testing import assert_allclose

import casroll as cr
from casroll.cli.driver import main
from casroll.control.law import OUTPUT_II, Tracker
from casroll.io.recording import load_recording
from casroll.model.layout import LAMBDA
from casroll.model.rigid import rot_rpy
from casroll.scenario.tasks import grasp_adaptation_task
from casroll.sim.simulator import Simulator

pytest.importorskip("meshcat")
umsgpack = pytest.importorskip("umsgpack")

FRAMES = 25


@pytest.fixture(scope="module")
def html(tmp_path_factory):
    from casroll.show.viewer import write_html

    system = cr.paper_system()
    task = grasp_adaptation_task(system)
    res = Simulator(Tracker(system, OUTPUT_II), dt=1e-3).run(task.x0, task.reference, 1.0)
    folder = tmp_path_factory.mktemp("viewer")
    rec = load_recording(res.save(folder / "ga.npz"))
    return rec, write_html(system, rec, folder / "ga_3d", frames=FRAMES)


def _commands(path):
    text = path.read_text()
    blobs = re.findall(r'^"([A-Za-z0-9+/=]+)",?$', text, flags=re.M)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def test_html_is_self_contained(html):
    _, path = html
    text = path.read_text()
    # Nothing that would load a resource: no src/href attributes, no fetch or XHR of a URL,
    # no CSS url(), no module import from elsewhere.
    for pattern in (
        r"<script[^>]*\bsrc\s*=",
        r"<link\b",
        r"<img\b",
        r"<iframe\b",
        r"\bhref\s*=\s*[\"']?(https?:)?//",
        r"fetch\(\s*[\"'](https?:)?//",
        r"url\(\s*[\"']?(https?:)?//",
        r"\bimport\s*\(\s*[\"'](https?:)?//",
    ):
        assert not re.search(pattern, text), pattern
    assert "MeshCat.Viewer" in text and 0.3e6 < len(text) < 3e6


def test_html_holds_the_frames_of_the_run(html):
    rec, path = html
    cmds = _commands(path)
    paths = {c["path"] for c in cmds if c["type"] == "set_object"}
    for p in (
        "object/surface",
        "effector1/surface",
        "effector2/surface",
        "object/locus1",
        "object/locus2",
        "effector1/locus",
        "effector2/locus",
        "contact1",
        "contact2",
        "force1/shaft",
        "force2/shaft",
    ):
        assert f"/meshcat/casroll/{p}" in paths, p
    # The object's surface is the ball of radius 0.1 (vertices in its frame).
    obj = next(c for c in cmds if c["path"] == "/meshcat/casroll/object/surface")
    geom = obj["object"]["geometries"][0]["data"]["attributes"]["position"]
    v = np.frombuffer(geom["array"].data, dtype=np.float32).reshape(-1, 3)  # msgpack Ext
    assert_allclose(np.linalg.norm(v, axis=1), 0.1, rtol=1e-6)
    # The animation: FRAMES key frames per track; the object at the run's positions.
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    tracks = {t["name"]: t for t in clips["/meshcat/casroll/object"]["tracks"]}
    idx = np.unique(np.linspace(0, rec.t.size - 1, FRAMES).round().astype(int))
    pos = np.array([k["value"] for k in tracks[".position"]["keys"]])
    assert pos.shape == (FRAMES, 3)
    Lx = cr.paper_system().layout.x  # the system the fixture ran
    assert_allclose(pos, rec.x[idx, Lx["X2"]], atol=1e-12)
    quat = np.array([k["value"] for k in tracks[".quaternion"]["keys"]])  # x y z w
    for q, k in zip(quat, idx, strict=True):
        x, y, z, w = q
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        import casadi as ca

        assert_allclose(R, np.array(rot_rpy(ca.DM(rec.x[k, Lx["Phi2"]]))), atol=1e-9)
    # Force arrows: length proportional to |F|; the largest has the default 0.15 m.
    Lam = LAMBDA
    c1, c2 = rec.lam[:, Lam["contact1"]], rec.lam[:, Lam["contact2"]]  # [Fx, Fy, Fz, Mz]
    fn = np.hypot(np.hypot(c1[:, 0], c1[:, 1]), c1[:, 2])
    arrow = {t["name"]: t for t in clips["/meshcat/casroll/force1"]["tracks"]}
    length = np.array([k["value"][1] for k in arrow[".scale"]["keys"]])
    fmax = max(fn.max(), np.hypot(np.hypot(*c2[:, 0:2].T), c2[:, 2]).max())
    assert_allclose(length, 0.15 * fn[idx] / fmax, rtol=1e-9)


@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs Debian's chromium")
def test_html_renders_in_headless_chromium(html, tmp_path):
    from PIL import Image

    _, path = html
    shot = tmp_path / "shot.png"
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run(
            [
                "chromium",
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--host-resolver-rules=MAP * ~NOTFOUND",  # no network at all
                f"--user-data-dir={profile}",
                f"--screenshot={shot}",
                "--window-size=800,600",
                "--virtual-time-budget=2000",
                path.as_uri(),
            ],
            check=True,
            capture_output=True,
            timeout=120,
        )
    img = np.asarray(Image.open(shot).convert("RGB")).astype(float)
    assert img.std() > 10  # not a blank page
    # The ball (grey: R = G = B) is drawn at the centre, on meshcat's blue background.
    centre = img[250:350, 350:450]
    grey = (np.ptp(centre, axis=2) < 25) & (centre.mean(axis=2) > 80)
    assert grey.mean() > 0.5
    corner = img[:50, :50]
    assert np.mean(np.ptp(corner, axis=2) < 25) < 0.1  # the background is not grey


def test_cli_viewer_html_is_written_beside_the_run(tmp_path):
    out = tmp_path / "sim"
    rc = main(
        [
            "simulate",
            "centering",
            "--no-figures",
            "--viewer",
            "html",
            "--set",
            "simulate.T=0.2",
            "--out",
            str(out),
            "-q",
        ]
    )
    assert rc == 0
    assert (out / "centering_3d.html").is_file() and (out / "centering.npz").is_file()


def test_viewer_without_meshcat_is_bad_input(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "meshcat", None)  # import meshcat -> ImportError
    out = tmp_path / "sim"
    rc = main(["simulate", "centering", "--viewer", "html", "--out", str(out), "-q"])
    assert rc == 2 and not out.exists()  # refused before anything ran or was written
    assert "install'casroll[viewer]'" in "".join(capsys.readouterr().err.split())
