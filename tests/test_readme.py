"""The README's promises, run: its five-minute path (the demo, then estimate and detect on the demo's own
frames, then the flight loop against the fake autopilot) and its Python and C++ examples, which the README
includes verbatim from docs/examples/."""
from __future__ import annotations

import json
import math
import os
import re
import shlex
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import padpose
from padpose.cli import main

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
EXAMPLES = ROOT / "docs" / "examples"


def _fenced_blocks(text):
    return [m.group(1) for m in re.finditer(r"```[a-z]*\n(.*?)```", text, re.S)]


@pytest.mark.parametrize("name", ["estimate.py", "cpp/main.cpp", "cpp/CMakeLists.txt"])
def test_readme_shows_the_examples_verbatim(name):
    text = (EXAMPLES / name).read_text()
    assert any(block == text for block in _fenced_blocks(README)), f"README.md does not include docs/examples/{name}"


def test_python_example_finds_the_rendered_pose():
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    out = subprocess.run([sys.executable, str(EXAMPLES / "estimate.py")], capture_output=True, text=True, env=env,
                         timeout=120, check=True).stdout
    assert "found: True" in out
    m = re.search(r"camera in the pad frame: (\S+) (\S+) (\S+) m \(truth (\S+) (\S+) (\S+)\)", out)
    est, truth = np.array(m.groups()[:3], float), np.array(m.groups()[3:], float)
    assert np.linalg.norm(est - truth) < 0.01 * truth[2]  # within 1 % of the 8 m height


@pytest.mark.skipif(not os.environ.get("PADPOSE_BUILD_DIR") or shutil.which("cmake") is None,
                    reason="needs the CMake build tree (PADPOSE_BUILD_DIR, set by make test) and cmake")
def test_cpp_example_builds_against_the_installed_library_and_solves(tmp_path):
    build, prefix = Path(os.environ["PADPOSE_BUILD_DIR"]), tmp_path / "prefix"
    subprocess.run(["cmake", "--install", str(build), "--prefix", str(prefix)], check=True, capture_output=True)
    subprocess.run(["cmake", "-S", str(EXAMPLES / "cpp"), "-B", str(tmp_path / "b"), "-DCMAKE_BUILD_TYPE=Release",
                    f"-DCMAKE_PREFIX_PATH={prefix}"], check=True, capture_output=True)
    subprocess.run(["cmake", "--build", str(tmp_path / "b")], check=True, capture_output=True)
    from padpose.sim import pose_from_attitude, render_frame

    cam, pad = padpose.camera_preset("rpi_v2_640x480"), padpose.pad_preset("paper")
    R, C = pose_from_attitude(6.0, -0.4, 0.3, 1.1, 0.02, -0.01)
    img, truth = render_frame(cam, pad, R, C, seed=5)
    padpose.imwrite(str(tmp_path / "frame.png"), img, 95)
    x, y, w, h = truth["bbox"]
    proc = subprocess.run([str(tmp_path / "b" / "pose_from_box"), str(tmp_path / "frame.png"),
                           *(f"{v:.2f}" for v in (x - 0.1 * w, y - 0.1 * h, 1.2 * w, 1.2 * h))],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    m = re.search(r"camera at (\S+) (\S+) (\S+) m", proc.stdout)
    assert np.linalg.norm(np.array(m.groups(), float) - C) < 0.02 * C[2], proc.stdout  # 2 % of the height


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The README's `padpose demo` with the bundled detector, cut to its first 4 s (40 frames, from 30 m)."""
    out = tmp_path_factory.mktemp("demo") / "demo"
    assert main(["demo", "--out", str(out), "--frames", "40", "--supersample", "2", "--no-video", "--json"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    frames = [json.loads(x) for x in (out / "frames.jsonl").read_text().splitlines()]
    return out, summary, frames


def _try(summary, word):
    return next(shlex.split(c) for c in summary["try"] if c.startswith(word))


def test_demo_leaves_its_frames_and_documents_its_files(demo):
    from padpose.cmd_demo import FRAME_KEYS, SUMMARY_KEYS

    out, summary, frames = demo
    assert len(frames) == 40 and summary["frames"] == 40
    assert sorted(p.name for p in (out / "frames").iterdir()) == [f"{i:04d}.png" for i in range(40)]
    assert set(summary) <= set(SUMMARY_KEYS), set(summary) - set(SUMMARY_KEYS)  # every key documented
    for r in frames:
        assert set(r) <= set(FRAME_KEYS), set(r) - set(FRAME_KEYS)
        assert (out / r["image"]).is_file()
        # the attitude given to the pose is the truth plus the simulated IMU's 0.5 deg noise
        assert np.all(np.abs(np.array(r["attitude_deg"]) - np.array(r["true_rpy_deg"][:2])) < 2.5)
    assert summary["found_rate"] >= 0.9


def test_estimate_on_a_demo_frame_as_the_demo_says(demo, capsys):
    out, summary, frames = demo
    argv = _try(summary, "padpose estimate")[1:]
    rec = frames[int(Path(argv[1]).stem)]
    capsys.readouterr()
    assert main(argv + ["--json"]) == 0
    est = json.loads(capsys.readouterr().out.splitlines()[0])
    assert est["found"], est
    # the detector's box and the demo's attitude: the camera within 1 % of the height
    assert math.dist(est["position_m"], rec["true"]) < 0.01 * rec["true"][2]


def test_replay_re_runs_the_demo_s_own_flight_log(demo, capsys):
    """The demo's figures come from the flight loop's own log: ``padpose replay`` re-estimates each logged frame
    with its logged box and attitude and gets the logged pose back, and the demo's found count is the log's."""
    from padpose.flightlog import read_records

    out, summary, frames = demo
    recs = read_records(out / "log")
    assert [r["index"] for r in recs] == list(range(len(frames)))
    assert sum(1 for r in recs if r.get("pose")) == summary["found_frames"]
    assert sum(1 for r in recs if r["sent"]) == summary["sent"]
    capsys.readouterr()
    assert main(["replay", str(out / "log"), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    # every logged pose but the edge tracker's (they start from the last pose, not a box: not replayed)
    with_box = sum(1 for r in recs if r.get("pose") and (r.get("box") or {}).get("box"))
    assert rep["compared"] == with_box >= 0.8 * summary["found_frames"], (rep, with_box)
    assert rep["max_difference_m"] < 1e-5, rep  # the log's positions are rounded to 10 um (<= 8.7 um apart)


def test_detect_on_a_demo_frame(demo, capsys):
    out, summary, frames = demo
    argv = _try(summary, "padpose detect")[1:]
    rec = frames[int(Path(argv[1]).stem)]
    capsys.readouterr()
    assert main(argv + ["--json"]) == 0
    boxes = json.loads(capsys.readouterr().out.splitlines()[0])["boxes"]
    assert boxes and padpose.iou(padpose.Box(*boxes[0][:4]), padpose.Box(*rec["bbox"])) > 0.7


def _free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.realtime
@pytest.mark.skipif(__import__("importlib").util.find_spec("pymavlink") is None, reason="needs pymavlink")
def test_run_on_the_demo_frames_against_the_fake_autopilot(demo, capsys, tmp_path):
    """The README's last step: the flight loop on the demo's frames, the fake autopilot playing the demo's
    vehicle; every LANDING_TARGET it receives is within 3 % of the distance of the truth (median 1 %).
    The autopilot is started with ``--t0 +3`` (frame 0 three seconds after it is up, however long a loaded
    machine takes to start it) and the loop with the T0 it prints."""
    import threading

    out, summary, frames = demo
    ap_cmd = _try(summary, "python -m padpose.sim.autopilot")
    run_cmd = _try(summary, "padpose run")
    port = _free_udp_port()
    ap_argv = [a if a != "$T0" else "+3" for a in ap_cmd[3:] if a != "&"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    peer = subprocess.Popen([sys.executable, "-m", "padpose.sim.autopilot", *ap_argv, "--url",
                             f"udpin:127.0.0.1:{port}", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    err_lines: list[str] = []
    reader = threading.Thread(target=lambda: err_lines.extend(peer.stderr), daemon=True)
    reader.start()
    try:
        end = time.time() + 60
        t0 = None
        while t0 is None and time.time() < end and peer.poll() is None:
            t0 = next((m.group(1) for m in map(re.compile(r"T0=([0-9.]+)").search, list(err_lines)) if m), None)
            time.sleep(0.02)
        assert t0 is not None, ("the fake autopilot never said its T0", err_lines)
        run_argv = [a if a != "$T0" else t0 for a in run_cmd[1:]]
        assert main(run_argv + ["--mavlink", f"udpout:127.0.0.1:{port}", "--log", str(tmp_path / "log"), "--quiet",
                                "--json"]) == 0
        run_summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        peer.wait(timeout=30)
        stdout = peer.stdout.read()
    finally:
        if peer.poll() is None:
            peer.kill()
            peer.wait()
        reader.join(timeout=5)
        peer.stdout.close()
        peer.stderr.close()
    assert peer.returncode == 0, err_lines
    got = json.loads(stdout.strip().splitlines()[-1])
    found = sum(r["found"] for r in frames)
    assert run_summary["frames"] == len(frames)
    # most found frames are sent (not the track's first, nor a few the filter takes for jumps) and all arrive;
    # what a loaded machine measurably kept from being sent is not counted: a frame the source dropped because
    # the loop was behind it, one too old when its turn came, or one refused for no attitude at its capture
    # time where the loop's log shows that no ATTITUDE had even arrived from within 0.1 s of it (the fake
    # autopilot, loopback or this process was late: test_mavlink_loop.unsent_by_load)
    from padpose.flightlog import read_records
    from test_mavlink_loop import unsent_by_load

    recs = read_records(Path(run_summary["log"]))
    assert len(recs) == run_summary["frames"]
    by_load = unsent_by_load(recs, [])
    assert got["received"] == run_summary["sent"] >= 0.8 * found - len(by_load), \
        (got, run_summary.get("reasons"), run_summary, len(by_load))
    # a loaded machine may leave the loop behind the camera for many frames (each is logged as dropped with its
    # lateness: 23 of 40 beside two hogs and three other engineers' jobs); the accuracy below is still judged
    # on at least 5 targets
    assert got["received"] >= 5, (got, run_summary)
    assert got["err_max_pct"] < 3.0 and got["err_median_pct"] < 1.0, got
