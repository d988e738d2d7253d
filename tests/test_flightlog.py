"""The flight log under kill -9 (issue 15): a ``padpose run`` killed mid-flight keeps every record up to the
last 0.5 s of capture time, and its log folder never holds a frame image without its record."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import padpose
from padpose.flightlog import FlightLog, read_records

FPS = 20.0
N_FRAMES = 400  # 20 s of frames: the run is killed long before the end


def _frames(folder: Path, t0: float):
    from padpose.sim.render import pose_from_attitude, render_frame

    cam, pad = padpose.camera_preset("rpi_v2_640x480"), padpose.pad_preset("paper")
    folder.mkdir()
    renders = []
    for k in range(3):
        R, C = pose_from_attitude(6.0 + k, 0.3, -0.2, 0.4 + 0.1 * k)
        img, _ = render_frame(cam, pad, R, C, supersample=1, seed=k)
        renders.append(padpose.imencode(img, ".jpg", 90))
    for i in range(N_FRAMES):
        (folder / f"frame{i:05d}_{t0 + i / FPS:.6f}.jpg").write_bytes(renders[i % 3])


@pytest.mark.realtime
def test_kill_9_mid_flight_loses_at_most_half_a_second_and_no_image_is_without_its_record(tmp_path):
    t0 = 1700000000.0
    _frames(tmp_path / "frames", t0)
    logs = tmp_path / "logs"
    env = dict(os.environ)
    p = subprocess.Popen([sys.executable, "-m", "padpose", "run", "--source", str(tmp_path / "frames"), "--mavlink", "none",
                          "--no-attitude", "--log", str(logs), "--save-frames", "jpg"],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    rows = []  # (wall time printed, frame index) of each table row

    def read():
        for line in p.stdout:
            parts = line.split()
            if parts and parts[0].isdigit():
                rows.append((time.monotonic(), int(parts[0])))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    deadline = time.monotonic() + 120
    while len(rows) < 40 and time.monotonic() < deadline and p.poll() is None:  # 2 s of flight
        time.sleep(0.01)
    assert len(rows) >= 40, "the run did not get going"
    t_kill = time.monotonic()
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)
    reader.join(timeout=5)
    p.stdout.close()
    assert p.returncode == -signal.SIGKILL

    folder = next(logs.iterdir())
    recs = read_records(folder)
    # The source is paced at its capture times: the frame captured when the kill came is the first row's plus
    # the wall time between; everything captured up to 0.5 s before it is in the log.
    first_wall, first_index = rows[0]
    captured_at_kill = first_index + (t_kill - first_wall) * FPS
    last = max(r["index"] for r in recs)
    lost_s = (captured_at_kill - last) / FPS
    assert lost_s <= 0.5, (lost_s, last, captured_at_kill)
    assert last >= rows[-1][1]  # every frame printed was logged first
    assert [r["index"] for r in recs] == list(range(first_index, last + 1))  # none missing in between
    images = sorted(f.name for f in (folder / "frames").iterdir() if not f.name.startswith("."))
    named = {Path(r["frame_file"]).name for r in recs if r.get("frame_file")}
    orphans = [n for n in images if n not in named]
    assert not orphans, orphans[:5]
    assert len(images) >= len(recs) - 2 * FPS  # and the images do follow their records (within the 1 s of flushes)
    # The killed run's log replays: the frames written are compared, the few not yet written are counted.
    r = subprocess.run([sys.executable, "-m", "padpose", "replay", str(folder), "--json"], capture_output=True, text=True,
                       env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.splitlines()[-1])
    assert summary["frames"] == len(named) and summary["missing_frame_files"] == len(named) - len(images)
    assert summary["compared"] > 0
    print(f"kill -9 after {len(rows)} printed frames: {len(recs)} records (the last {lost_s:+.2f} s before the kill), "
          f"{len(images)} images, 0 without a record")


def test_a_frame_image_is_written_only_after_its_record_is_on_disk(tmp_path):
    import numpy as np

    log = FlightLog(tmp_path / "log", save_frames="png", flush_interval_s=60)
    img = np.zeros((48, 64, 3), np.uint8)
    for i in range(3):
        log.record({"index": i, "t_capture": 100.0 + i}, img)
    time.sleep(0.2)
    assert log.n_synced == 0 and not list((tmp_path / "log" / "frames").iterdir())  # records not yet fsync-ed
    log.flush()
    log.close()
    names = sorted(p.name for p in (tmp_path / "log" / "frames").iterdir())
    assert names == [Path(r["frame_file"]).name for r in read_records(tmp_path / "log")]
    assert len(names) == 3 and log.n_synced == 3


def test_several_pads_run_lands_on_the_one_in_view_and_replays(tmp_path):
    """--pad sharp_squares,paper over frames of the paper pad: every result is of the paper pad, the log says
    which pad the loop chose (once), and replay re-estimates each frame with that pad, to the micrometre. The
    folder plays as fast as it can (`--fast`): paced, a loaded machine would drop frames, which is not this test's
    concern."""
    from padpose.sim.render import pose_from_attitude, render_frame

    cam, pad = padpose.camera_preset("rpi_v2_640x480"), padpose.pad_preset("paper")
    (tmp_path / "frames").mkdir()
    t0, truth = 1700000000.0, {}
    for i in range(10):
        R, C = pose_from_attitude(5.0 - 0.1 * i, 0.3, -0.2, 0.4)
        img, _ = render_frame(cam, pad, R, C, supersample=1, seed=i)
        (tmp_path / "frames" / f"frame{i:05d}_{t0 + i / FPS:.6f}.png").write_bytes(padpose.imencode(img, ".png"))
        truth[i] = 5.0 - 0.1 * i
    r = subprocess.run([sys.executable, "-m", "padpose", "run", "--source", str(tmp_path / "frames"), "--mavlink", "none",
                        "--no-attitude", "--pad", "sharp_squares,paper", "--log", str(tmp_path / "logs"),
                        "--save-frames", "png", "--quiet", "--fast"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    folder = next((tmp_path / "logs").iterdir())
    recs = read_records(folder)
    assert len(recs) == 10 and all(rec["pad"] == "paper" for rec in recs)
    heights = [rec["pose"]["position_m"][2] for rec in recs]
    assert max(abs(h - truth[rec["index"]]) for h, rec in zip(heights, recs)) < 0.02  # the right pad's size
    events = [json.loads(line) for line in (folder / "events.jsonl").read_text().splitlines()]
    assert [e["pad"] for e in events if e["event"] == "landing on pad"] == ["paper"]
    assert sum(1 for rec in recs if rec.get("landing_on")) == 1
    r = subprocess.run([sys.executable, "-m", "padpose", "replay", str(folder), "--json"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.splitlines()[-1])
    assert summary["compared"] == 10 and summary["max_difference_m"] < 1e-5
