"""The flight loop against a real pymavlink peer on loopback playing the autopilot.

Frames are the simulator's renders of the descent in tests/mavpeer.py (truth known exactly). Most tests
take the pad's box from the simulator's truth (TruthBoxes: everything *but* the detector);
test_cli_run_with_the_onnx_detector runs the bundled ONNX detector and the tracker instead.
"""
from __future__ import annotations

import importlib.util
import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import padpose
from padpose import config as config_mod
from padpose.flightlog import FlightLog, read_records
from padpose.loop import FlightLoop, TruthBoxes
from padpose.mavlink import MavLink
from padpose.sources import FolderSource

# on the wall clock: `make test` runs these alone, after the tests that run in parallel
pytestmark = pytest.mark.realtime

needs_pymavlink = pytest.mark.skipif(importlib.util.find_spec("pymavlink") is None,
                                     reason="pymavlink is not installed (pip install pymavlink)")

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("mavpeer", HERE / "mavpeer.py")
mavpeer = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mavpeer)

N_FRAMES = 24
FPS = mavpeer.FPS


def free_port(kind=socket.SOCK_DGRAM) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


FPS_FAST = 20.0           # the detector test's camera rate
N_FAST = 60               # frames of it (3 s of the descent)


def render_descent20():
    """N_FAST rendered frames of the descent at FPS_FAST (320x240) and their truth. Supersampled 2 x 2: at
    one sample a pixel each edge is quantised to the pixel grid, which moves a 35 px pad's corners by up to
    0.3 px together (the pose then errs by more than the noise its residuals show). Rendered once a session:
    the fixtures ``descent20`` and ``descent`` (every other frame) are in conftest.py."""
    from padpose.sim import render

    cam = padpose.camera_preset("rpi_v2_640x480").scaled(0.5)
    pad = padpose.pad_preset("paper")
    frames = []
    for i in range(N_FAST):
        tr = mavpeer.truth_frame(i / FPS_FAST)
        img, truth = render.render_frame(cam, pad, tr["R_pad_cam"], tr["position_m"], supersample=2, seed=i,
                                         blur_sigma=0.5, noise_sigma=1.5)
        frames.append((img, truth, tr))
    return cam, pad, frames


def every_other(descent20):
    """N_FRAMES frames of the descent at FPS (every other frame of descent20) and their truth."""
    cam, pad, frames = descent20
    step = int(round(FPS_FAST / FPS))
    return cam, pad, frames[::step][:N_FRAMES]


def write_frames(folder: Path, frames, t0: float, corrupt=()):
    folder.mkdir(parents=True, exist_ok=True)
    truth = []
    for i, (img, tr, _) in enumerate(frames):
        name = f"frame{i:04d}_{t0 + i / FPS:.6f}.jpg"
        if i in corrupt:
            (folder / name).write_bytes(b"\xff\xd8\xff\xe0 this is not a jpeg")
        else:
            padpose.imwrite(str(folder / name), img, 95)
        truth.append({"index": i, "name": name, "bbox": tr["bbox"]})
    (folder.parent / "truth.jsonl").write_text("\n".join(json.dumps(r) for r in truth) + "\n")
    return folder.parent / "truth.jsonl"


def restamp_frames(folder: Path, t0: float):
    """Frames written by write_frames (stamped from 0) renamed to capture times from t0 on; the truth file too."""
    truth_file = folder.parent / "truth.jsonl"
    truth = [json.loads(x) for x in truth_file.read_text().splitlines() if x.strip()]
    for r in truth:
        name = f"frame{r['index']:04d}_{t0 + r['index'] / FPS:.6f}.jpg"
        (folder / r["name"]).rename(folder / name)
        r["name"] = name
    truth_file.write_text("\n".join(json.dumps(r) for r in truth) + "\n")
    return truth_file


def wait_peer_t0(path, timeout=30.0):
    """The trajectory's time 0 a ``--t0 auto`` peer chose (None if it has not within the timeout)."""
    end = time.time() + timeout
    while time.time() < end:
        t0 = next((h["t0"] for h in read_peer(path)[0] if h.get("event") == "t0"), None)
        if t0 is not None:
            return t0
        time.sleep(0.01)
    return None


def start_peer(url, t0, out, *extra):
    t0 = t0 if isinstance(t0, str) else repr(t0)
    return subprocess.Popen([sys.executable, str(HERE / "mavpeer.py"), "--url", url, "--t0", t0, "--out", str(out),
                             "--duration", "25", *extra], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def read_peer(path):
    """(the peer's own lines: its boot time first, then its events; the LANDING_TARGETs it received)."""
    lines = [json.loads(x) for x in Path(path).read_text().splitlines() if x.strip()]
    heads = [x for x in lines if "peer_boot0" in x or "event" in x]
    return heads, [x for x in lines if x.get("mavpackettype") == "LANDING_TARGET"]


def wait_peer_up(path, timeout=60.0) -> bool:
    """True once the peer process has started (its first line is written; on a loaded machine that takes seconds)."""
    end = time.time() + timeout
    while time.time() < end:
        if Path(path).exists() and "peer_boot0" in Path(path).read_text():
            return True
        time.sleep(0.05)
    return False


def stop_peer(peer, link=None, timeout=10.0):
    """SIGTERM: the peer writes what it sent (its "sent" line) and exits; then, with ``link``, the link drains
    what is still on its way (until nothing more has come for 0.3 s)."""
    peer.terminate()
    try:
        peer.wait(timeout)
    except subprocess.TimeoutExpired:
        peer.kill()
        peer.wait()
    if link is not None:
        end = time.time() + timeout
        n = -1
        while time.time() < end and link.counts["received"] != n:
            n = link.counts["received"]
            time.sleep(0.3)


def peer_gaps(path):
    """The peer's own stalls: (from, to) Unix times between two of its ATTITUDE sends more than 0.1 s apart."""
    heads, _ = read_peer(path)
    return [(h["from"], h["to"]) for h in heads if h.get("event") == "attitude_gap"]


def attitude_late(r, gaps, hold_s=0.1):
    """Whether a frame refused for "no attitude at capture time" had none because the stream was late, as
    measured: captured while the peer (which plays the autopilot in real time on the same machine) itself sent
    no ATTITUDE for more than the hold (its log), or when the loop gave up waiting nothing had even reached
    the link from within the hold of the capture (the frame's ``attitude_wait``: the newest sample heard, before
    the link judged it, more than the hold before the capture; the peer, loopback or this process was late).
    A sample heard but held back by the link is not excused."""
    if (r["gates"] or [""])[0] != "no attitude at capture time":
        return False
    if any(a - hold_s < r["t_capture"] < b for a, b in gaps):
        return True
    w = r.get("attitude_wait") or {}
    return "heard_s" in w and (w["heard_s"] is None or w["heard_s"] < -hold_s)


def unsent_by_load(recs, gaps):
    """The frames not sent because the machine was loaded: "too old" and "dropped" (the loop fell behind the
    camera: the lateness is measured and logged), and "no attitude at capture time" where the stream was
    measured late (``attitude_late``)."""
    out = []
    for r in recs:
        g = (r["gates"] or [""])[0]
        if not r["sent"] and (g.startswith(("too old: ", "dropped: ")) or attitude_late(r, gaps)):
            out.append(r["index"])
    return out


def unsent_unexplained(recs, gaps):
    """The frames not sent for a reason the loop's load does not explain. Explained: the track's confirmation
    (its first frame), "too old" and "dropped" (the loop fell behind the camera: the lateness is measured and
    logged), and "no attitude at capture time" where the stream was measured late (``attitude_late``)."""
    out = []
    for r in recs:
        if r["sent"]:
            continue
        g = (r["gates"] or [""])[0]
        if g.startswith(("too old: ", "dropped: ", "confirming new track (1/")):
            continue
        if attitude_late(r, gaps):
            continue
        out.append((r["index"], r["gates"]))
    return out


def is_dropped(r) -> bool:
    """A frame the source dropped because the loop was behind it (a loaded machine): logged, never processed."""
    return bool(r["gates"]) and r["gates"][0].startswith("dropped: ")


def udp_receive_buffer_drops() -> int:
    """The machine's UDP datagrams dropped for a full receive buffer so far (/proc/net/snmp RcvbufErrors)."""
    rows = [line.split() for line in Path("/proc/net/snmp").read_text().splitlines() if line.startswith("Udp:")]
    return int(rows[1][rows[0].index("RcvbufErrors")])


def wait_link(link, timeout=8.0, need_mode=False):
    end = time.time() + timeout
    while time.time() < end:
        if link.connected and link.counts["timesync"] >= 5 and len(link.attitude) > 5 and (link.mode or not need_mode):
            return True
        time.sleep(0.05)
    return False


def make_loop(tmp, cam, pad, link, autopilot, truth_file, t0, log_dir, **cfg_extra):
    values = {"mavlink.autopilot": autopilot, "print_every": 0}
    values.update(cfg_extra)
    cfg = config_mod.validate(values)
    log = FlightLog(log_dir, meta={"test": True})
    src_holder = {}

    def on_bad(i, name, reason):
        src_holder["loop"].bad_frame(i, name, reason)

    source = FolderSource(tmp / "frames", fps=FPS, on_bad_frame=on_bad)
    loop = FlightLoop(cfg, source, cam, pad, link=link, log=log, box_source=TruthBoxes(truth_file))
    src_holder["loop"] = loop
    return loop, log


def ref_time(msg, autopilot, boot0):
    """The local Unix time a LANDING_TARGET describes (its time_usec on the right clock)."""
    return msg["time_usec"] * 1e-6 + (boot0 if autopilot == "ardupilot" else 0.0)


def assert_time_within_bound(t_ref, recs):
    """The record a LANDING_TARGET's time (t_ref, on our clock through the true offset) belongs to, the nearest
    sent one: its t_ref within the clock bound the loop logged for it (and the microsecond of time_usec)."""
    rec = min((r for r in recs if r["sent"]), key=lambda r: abs(r["t_ref"] - t_ref))
    bound = rec["t_ref_bound_s"]
    assert abs(t_ref - rec["t_ref"]) <= bound + 1.5e-6, (rec["index"], abs(t_ref - rec["t_ref"]), bound)
    return bound


def check_targets(got, recs, autopilot, boot0, t0):
    """Every LANDING_TARGET field against the simulator's truth at the time the message describes."""
    errs = []
    ang = []
    for m in got:
        t_ref = ref_time(m, autopilot, boot0)
        # time_usec is the instant the loop logged for it, within the bound the loop logged with it (ardupilot:
        # through TIMESYNC, half the round trips it rests on; px4: our own clock, to the microsecond)
        assert_time_within_bound(t_ref, recs)
        tr = mavpeer.truth_frame(t_ref - t0)
        assert m["position_valid"] == 1
        assert m["type"] == 2  # LANDING_TARGET_TYPE_VISION_FIDUCIAL
        dist = float(np.linalg.norm(tr["t_body"]))
        assert m["distance"] == pytest.approx(dist, rel=0.03)
        # angles to 0.02 rad on every frame (2 % of the distance sideways, inside the 3 % position bound: a
        # frame delayed by a load spike is predicted further ahead), 0.005 rad in the median (below)
        d_ax = m["angle_x"] - math.atan2(tr["t_body"][1], tr["t_body"][2])
        d_ay = m["angle_y"] - math.atan2(-tr["t_body"][0], tr["t_body"][2])
        assert abs(d_ax) < 0.02 and abs(d_ay) < 0.02, (d_ax, d_ay, round(t_ref - t0, 3),
                                                       [(r["index"], round(r["t_capture"] - t0, 3)) for r in recs
                                                        if r["sent"] and abs(r["t_ref"] - t_ref) < 0.005])
        ang.append(max(abs(d_ax), abs(d_ay)))
        if autopilot == "ardupilot":
            assert m["frame"] == 12  # MAV_FRAME_BODY_FRD
            err = np.linalg.norm(np.array([m["x"], m["y"], m["z"]]) - tr["t_body"])
        else:
            assert m["frame"] == 1  # MAV_FRAME_LOCAL_NED
            err = np.linalg.norm(np.array([m["x"], m["y"], m["z"]]) - mavpeer.PAD_NED)
        errs.append(err / dist)
    assert errs, "no LANDING_TARGET to check (every frame went unsent)"
    print(f"{autopilot}: {len(got)} targets, error / distance max {max(errs):.4f} median {np.median(errs):.4f}, "
          f"angle error max {max(ang):.4f} median {np.median(ang):.4f} rad")
    assert float(np.median(ang)) < 0.005
    # Target position within 3 % of the distance on every frame, 1.5 % in the median.
    assert max(errs) < 0.03, max(errs)
    assert float(np.median(errs)) < 0.015, float(np.median(errs))


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
@needs_pymavlink
def test_landing_target_matches_truth(tmp_path, descent, autopilot):
    stats, recs, got, boot0, t0, link = fly(tmp_path, descent, autopilot)
    assert stats is not None, "the loop's link never came up against the peer"
    # TIMESYNC: our estimate of the peer's clock offset (its boot clock minus our Unix clock) within the bound
    # its round trips give (half the best one's duration: under a millisecond on an idle loopback)
    off, bound = link.clock.map(time.time())
    print(f"clock offset error {abs(off + boot0) * 1e3:.3f} ms, bound {bound * 1e3:.3f} ms, last round trip "
          f"{link.rtt_s * 1e3:.3f} ms")
    assert off is not None and abs(off - (-boot0)) <= bound
    assert len(recs) == N_FRAMES
    assert stats.sent == sum(1 for r in recs if r["sent"])
    # All but the frames a new track needs to confirm are sent (confirm = 2: frame 0 waits).
    # (and but those the machine's load kept back: see unsent_by_load)
    by_load = unsent_by_load(recs, peer_gaps(tmp_path / "peer.jsonl"))
    assert stats.sent >= N_FRAMES - 2 - len(by_load), (stats.reasons, [r["gates"] for r in recs[:3]])
    assert len(got) == stats.sent
    check_targets(got, recs, autopilot, boot0, t0)


@needs_pymavlink
def test_reconnect_after_peer_restart(tmp_path, descent):
    """TCP link; the autopilot process is killed at 1.0 s and a new one started 0.7 s later (past the
    loop's 0.4 s link timeout, so some frames are surely processed with no autopilot): the loop goes on,
    reopens the link, sends again, and the log has every frame."""
    from padpose.sim import render

    cam, pad, frames = descent
    # Up to 10 s of the descent (100 frames at 10 fps, the 24 of the fixture and 76 more); the flight stops
    # 1.5 s after the new peer answered its first TIMESYNC: its process takes a second to start on an idle
    # machine and several beside CPU hogs, and a fixed 4.8 s of frames once left it too few.
    for i in range(len(frames), 100):
        tr = mavpeer.truth_frame(i / FPS)
        img, truth = render.render_frame(cam, pad, tr["R_pad_cam"], tr["position_m"], supersample=1, seed=100 + i,
                                         blur_sigma=0.5, noise_sigma=1.5)
        frames = frames + [(img, truth, tr)]
    kill = 1.0
    port = free_port(socket.SOCK_STREAM)
    write_frames(tmp_path / "frames", frames, 0.0)  # stamped once the peer has chosen time 0 (see fly)
    out1, out2 = tmp_path / "peer1.jsonl", tmp_path / "peer2.jsonl"
    peer = start_peer(f"tcpin:127.0.0.1:{port}", "auto", out1)
    assert wait_peer_up(out1), "the peer process never started"
    link_events = []
    link = MavLink(f"tcp:127.0.0.1:{port}", "ardupilot", link_timeout_s=0.4,
                   on_event=lambda what, **kw: link_events.append((time.time(), what, kw)))
    t0 = None
    import threading

    def chaos():
        while time.time() < t0 + kill:
            time.sleep(0.01)
        peer.kill()
        peer.wait()
        time.sleep(0.7)
        holder["peer2"] = start_peer(f"tcpin:127.0.0.1:{port}", t0, out2)

    holder = {}
    try:
        assert wait_link(link)
        t0 = wait_peer_t0(out1)
        assert t0 is not None, "the peer answered TIMESYNC but never chose time 0"
        truth_file = restamp_frames(tmp_path / "frames", t0)
        while time.time() < t0 + 0.15:
            time.sleep(0.01)
        th = threading.Thread(target=chaos)
        th.start()
        loop, log = make_loop(tmp_path, cam, pad, link, "ardupilot", truth_file, t0, tmp_path / "log")

        def until_resumed(source):
            for frame in source:
                yield frame
                try:
                    heads = read_peer(out2)[0] if out2.exists() else []
                except ValueError:  # a line the peer is still writing
                    heads = []
                t_sync = next((h["t"] for h in heads if h.get("event") == "first_timesync"), None)
                if t_sync is not None and time.time() > t_sync + 1.5 and frame.index >= 2 * N_FRAMES - 1:
                    return

        loop.source = until_resumed(loop.source)
        stats = loop.run()
        log.close()
        th.join()
        time.sleep(0.2)
    finally:
        link.close()
        for p in (peer, holder.get("peer2")):
            if p is not None:
                p.kill()
                p.wait()
    recs = read_records(tmp_path / "log")
    assert [r["index"] for r in recs] == list(range(len(recs))) and len(recs) >= 2 * N_FRAMES  # every frame, in order
    assert link.counts["reconnects"] >= 1
    _, got1 = read_peer(out1)
    heads2, got2 = read_peer(out2)
    assert len(got1) >= 2 and len(got2) >= 2, (len(got1), len(got2), stats.reasons)
    # frames processed while no autopilot was there sent nothing (under load a frame captured in the
    # gap may be processed after the new peer is up: then it is sent, rightly)
    dead = [r for r in recs if r.get("link") and not r["link"]["connected"]]
    assert dead and not [r for r in dead if r["sent"]], [
        (r["index"], round(r["t_capture"] - t0, 3), round(r["t_start"] - t0, 3), round(r["t_send"] - t0, 3))
        for r in dead if r["sent"]]
    # the link is seen down only after the kill at t0 + kill (a frame captured before it but processed after,
    # when the loop lags under load, is rightly one of them), or after the first peer itself stalled for longer
    # than the link's 0.4 s timeout (it plays the autopilot in real time on the loaded machine; its log says
    # so): each loss the link logged before the kill must sit in such a stall
    gaps1 = peer_gaps(out1)
    early_losses = [t for t, what, _ in link_events if what == "link lost" and t < t0 + kill]
    assert all(any(a + 0.35 <= t <= b + 0.1 for a, b in gaps1) for t in early_losses), (
        [round(t - t0, 3) for t in early_losses], [(round(a - t0, 3), round(b - t0, 3)) for a, b in gaps1])
    first_loss = min(early_losses, default=t0 + kill)
    assert all(first_loss <= r["t_start"] for r in dead), [(r["index"], round(r["t_capture"] - t0, 3),
                                                           round(r["t_start"] - t0, 3)) for r in dead]
    # no target went out on the new link before a TIMESYNC round trip confirmed the autopilot's clock
    waiting = [r for r in recs if (r["gates"] or [""])[0].startswith("link back up")]
    print(f"{len(early_losses)} link losses before the kill; {len(waiting)} frames held for the new link's TIMESYNC")
    # targets resume within 1 s of the new autopilot answering the loop's first TIMESYNC (its first
    # HEARTBEAT goes out as soon as the loop connects: earlier still), plus however long the new peer itself
    # stalled its ATTITUDE stream in that time (it plays the autopilot in real time on the loaded machine)
    t_sync2 = next(h["t"] for h in heads2 if h.get("event") == "first_timesync")
    t_resume = min(m["t_rx"] for m in got2)
    resume = t_resume - t_sync2
    assert resume > 0, "a target reached the new autopilot before it had answered a TIMESYNC"
    stalled = sum(max(0.0, min(b, t_resume) - max(a, t_sync2)) for a, b in peer_gaps(out2))
    print(f"targets resumed {resume:.2f} s after the new autopilot's first TIMESYNC (its stream stalled "
          f"{stalled:.2f} s of that)")
    assert resume <= 1.0 + stalled, (resume, stalled)
    # after the restart the new peer's clock is used (its boot time restarted): each target's time within the
    # bound the loop logged for it (from the new peer's round trips)
    boot2 = heads2[0]["peer_boot0"]
    sent2 = [r for r in recs if r["sent"] and r["t_send"] > t0 + kill + 0.1]
    bounds = [assert_time_within_bound(ref_time(m, "ardupilot", boot2), sent2) for m in got2]
    print(f"clock bound after the restart: max {max(bounds) * 1e3:.2f} ms, median {np.median(bounds) * 1e3:.2f} ms")


@needs_pymavlink
def test_corrupt_frames_and_bad_attitude_send_nothing(tmp_path, descent):
    """Frames 5 and 6 are corrupt files; between 1.2 s and 1.8 s the autopilot streams NaN attitude.
    Nothing is sent for those frames, every frame is logged with its reason, the others are sent."""
    kept: dict = {}
    stats, recs, got, _, _, link = fly(tmp_path, descent, "ardupilot", ("--bad-attitude", "1.2,1.8"),
                                       corrupt=(5, 6), keep=kept)
    assert stats is not None, "the loop's link never came up against the peer"
    loop = kept["loop"]
    recs = {r["index"]: r for r in recs}
    assert sorted(recs) == list(range(N_FRAMES))
    # (a corrupt frame the source dropped unread on a loaded machine is logged as dropped instead)
    n_dropped = sum(is_dropped(recs[i]) for i in (5, 6))
    assert stats.bad_frames == loop.source.stats.corrupt == 2 - n_dropped
    for i in (5, 6):
        assert not recs[i]["sent"] and (recs[i]["gates"][0].startswith("bad frame") or is_dropped(recs[i]))
    # frames whose capture time is inside the NaN window by more than the hold time (0.1 s), and before its
    # end: frame 18 is captured at the end itself, where the first good sample after the window is stamped
    # within the clock sync's few ms of it (before or after the capture, by chance: sent or not, both right)
    bad_att = [i for i in range(N_FRAMES) if 1.2 + 0.1 < i / FPS < 1.8]
    assert bad_att == [14, 15, 16, 17]
    for i in bad_att:
        assert not recs[i]["sent"], recs[i]
        # (or, on a loaded machine, the frame reached the loop too late to be estimated at all)
        assert "attitude" in recs[i]["gates"][0] or recs[i]["gates"][0].startswith(("too old: ", "dropped: ")), recs[i]
    # every NaN sample the peer sent (50 Hz for 0.6 s, fewer when it stalls) was refused, and no other
    sent = next(h for h in read_peer(tmp_path / "peer.jsonl")[0] if h.get("event") == "sent")
    lost = sent["attitude"] - link.counts["attitude"]
    for r in link.refused_attitude:
        print("refused", r)
    assert sent["bad_attitude"] >= 10 and lost >= 0
    # (a sample dropped because no second one agreed with it within 1 s, after the peer stalled, is not known to
    # be bad: counted apart, and it may have been one of the bad ones)
    assert link.counts["bad_attitude"] <= sent["bad_attitude"] <= (
        link.counts["bad_attitude"] + link.counts["unconfirmed_attitude"] + lost), \
        (sent, link.counts, list(link.refused_attitude))
    assert len(got) == stats.sent
    by_load = unsent_by_load(list(recs.values()), peer_gaps(tmp_path / "peer.jsonl"))
    ok_frames = [i for i in range(N_FRAMES) if i not in (0, 5, 6, 7) and not (1.2 <= i / FPS <= 1.9) and i not in by_load]
    assert all(recs[i]["sent"] for i in ok_frames), [(i, recs[i]["gates"]) for i in ok_frames if not recs[i]["sent"]]
    # the frames the load kept back were each logged with their measured cause (the loop's lateness, or the peer's
    # own stall); at least a third of the 12 frames outside the faults are still judged, so the test keeps its power
    assert len(ok_frames) >= 4, [(i, recs[i]["gates"]) for i in by_load]


def proxy_forwards(p_master: int, p_out: int, timeout: float) -> bool:
    """True once a HEARTBEAT sent to MAVProxy's master port comes out of its output port."""
    from pymavlink import mavutil

    tx = mavutil.mavlink_connection(f"udpout:127.0.0.1:{p_master}", source_system=1, source_component=1)
    rx = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p_out}")
    try:
        end = time.time() + timeout
        while time.time() < end:
            tx.mav.heartbeat_send(2, 3, 0, 0, 0)  # MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA
            if rx.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2) is not None:
                return True
        return False
    finally:
        tx.close()
        rx.close()


@needs_pymavlink
def test_through_mavproxy(tmp_path, descent):
    """The same descent with MAVProxy (PyPI) routing between the autopilot and the loop, headless."""
    import shutil

    exe = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
    if not Path(exe).exists():
        pytest.skip("MAVProxy is not installed (pip install MAVProxy)")
    cam, pad, frames = descent
    p_master, p_out = free_port(), free_port()
    proxy = subprocess.Popen([sys.executable, exe, f"--master=udpin:127.0.0.1:{p_master}",
                              f"--out=udpout:127.0.0.1:{p_out}", "--daemon", "--non-interactive"],
                             cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # MAVProxy takes seconds to start (more on a loaded machine): the descent's clock starts only once it
    # forwards, or the first frames would be stale before the loop could see them.
    peer = None
    link = None
    try:
        assert proxy_forwards(p_master, p_out, timeout=60.0), "MAVProxy never forwarded a HEARTBEAT"
        write_frames(tmp_path / "frames", frames, 0.0)  # stamped once the peer has chosen time 0 (see fly)
        peer_out = tmp_path / "peer.jsonl"
        peer = start_peer(f"udpout:127.0.0.1:{p_master}", "auto", peer_out)
        link = MavLink(f"udpin:127.0.0.1:{p_out}", "ardupilot", link_timeout_s=2.0)
        assert wait_link(link, timeout=30.0), "no autopilot traffic through MAVProxy"
        t0 = wait_peer_t0(peer_out)
        assert t0 is not None, "the peer answered TIMESYNC but never chose time 0"
        truth_file = restamp_frames(tmp_path / "frames", t0)
        while time.time() < t0 + 0.15:
            time.sleep(0.01)
        loop, log = make_loop(tmp_path, cam, pad, link, "ardupilot", truth_file, t0, tmp_path / "log")
        stats = loop.run()
        log.close()
        time.sleep(0.3)
    finally:
        if link is not None:
            link.close()
        for p in (peer, proxy):
            if p is not None:
                p.kill()
                p.wait()
    heads, got = read_peer(peer_out)
    recs = read_records(tmp_path / "log")
    assert len(recs) == N_FRAMES and stats.sent >= N_FRAMES - 2 - len(unsent_by_load(recs, peer_gaps(peer_out))), \
        stats.reasons
    assert len(got) == stats.sent  # every target reached the autopilot through the router
    check_targets(got, recs, "ardupilot", heads[0]["peer_boot0"], t0)


def test_cli_run_log_and_replay(tmp_path, descent, capsys):
    """`padpose run` end to end without a link (bench mode), frames saved; `padpose replay` re-estimates
    them (PNG, lossless) with the logged boxes and attitude and reproduces the logged poses exactly."""
    from padpose.cli import main

    cam, pad, frames = descent
    sub = frames[:8]
    truth_file = write_frames(tmp_path / "frames", sub, 1700000000.0)
    cam_file = tmp_path / "cam.yaml"
    padpose.save_camera(cam, str(cam_file))
    argv = ["run", "--source", str(tmp_path / "frames"), "--fast", "--camera", str(cam_file), "--pad", "paper",
            "--mavlink", "none", "--no-attitude", "--model", f"truth:{truth_file}", "--log", str(tmp_path / "logs"),
            "--save-frames", "png", "--quiet", "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["frames"] == 8 and summary["sent"] == 0
    assert summary["reasons"].get("no MAVLink link") == 7  # frame 0 confirms the track; nothing to send to
    log = Path(summary["log"])
    recs = read_records(log)
    assert len(recs) == 8 and all(r.get("frame_file") for r in recs)
    for r, (_, truth, tr) in zip(recs, sub):
        # no attitude prior on the bench: a 50 px pad at 9 m gives the plain PnP's few-percent error (up to 5.3 %
        # on these frames with their points 0.13 px off on average: the tilt of so small a pad is poorly fixed)
        assert np.linalg.norm(np.array(r["pose"]["position_m"]) - tr["position_m"]) < 0.06 * tr["position_m"][2]
    assert main(["replay", str(log), "--json"]) == 0
    out = [json.loads(x) for x in capsys.readouterr().out.strip().splitlines()]
    assert out[-1]["compared"] == 8 and out[-1]["max_difference_m"] < 1e-4  # the log rounds to 0.01 mm


def test_bad_config_is_a_clear_error(tmp_path, capsys):
    from padpose.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("gates:\n  min_pad_pix: 20\n")
    assert main(["run", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "gates.min_pad_pix" in err and "did you mean 'gates.min_pad_px'" in err
    bad.write_text("mavlink:\n  autopilot: inav\n")
    assert main(["run", "--config", str(bad)]) == 2
    assert "must be one of ardupilot, px4" in capsys.readouterr().err
    bad.write_text("filter: [1, 2\n")
    assert main(["run", "--config", str(bad)]) == 2
    assert "not valid YAML" in capsys.readouterr().err
    assert main(["run", "--activate", "gps", "--source", "x"]) == 2
    assert "activation.land_at" in capsys.readouterr().err
    assert main(["run", "--land-at", "north", "--source", "x"]) == 2
    assert "'activation.land_at': expected LAT,LON" in capsys.readouterr().err
    assert main(["run", "--land-at", "47.1,8.2", "--within", "-3", "--source", "x"]) == 2
    assert "'activation.within_m': must be >= 0.1" in capsys.readouterr().err
    assert main(["run", "--signing-key", str(tmp_path / "no-such.key"), "--source", "x", "--no-attitude"]) == 2
    assert "signing key file" in capsys.readouterr().err
    # --land-at alone means activation by GPS
    from padpose.cli import build_parser
    from padpose.cmd_run import overrides_from_args

    args = build_parser().parse_args(["run", "--land-at", "47.1,8.2", "--within", "5", "--method", "sharp"])
    cfg = config_mod.load(None, overrides_from_args(args))
    assert cfg["activation.mode"] == "gps" and cfg["activation.land_at"] == [47.1, 8.2]
    assert cfg["activation.within_m"] == 5.0 and cfg["method"] == "sharp"
    # The shipped example holds every key at its default.
    assert config_mod.load(HERE.parent / "tools" / "padpose.example.yaml") == config_mod.defaults()
    assert (HERE.parent / "tools" / "padpose.example.yaml").read_text() == config_mod.example_yaml()


def test_flight_log_survives_a_power_cut(tmp_path):
    """Each record reaches the operating system as it is made (a killed process loses none) and is fsync-ed
    within the flush interval (a power cut loses at most that); a torn last line is skipped."""
    log = FlightLog(tmp_path / "log", flush_interval_s=0.2)
    for i in range(5):
        log.record({"index": i, "t_capture": float(i)})
    assert log.n_synced == 0 and [r["index"] for r in read_records(tmp_path / "log")] == [0, 1, 2, 3, 4]
    time.sleep(0.25)
    log.record({"index": 5, "t_capture": 5.0})  # this one triggers the fsync of all six
    log.record({"index": 6, "t_capture": 6.0})  # in the file, not yet fsync-ed: a power cut may lose it
    assert log.n_synced == 6
    with open(tmp_path / "log" / "frames.jsonl", "a") as f:
        f.write('{"index": 7, "t_cap')          # a torn last line is skipped
    assert [r["index"] for r in read_records(tmp_path / "log")] == [0, 1, 2, 3, 4, 5, 6]
    log.close()


# ----------------------------------------------------------------------------- detector, activation, signing, methods
def fly(tmp_path, frames, autopilot="ardupilot", peer_args=(), link_kwargs=None, link_timeout=8.0,
        corrupt=(), keep=None, **cfg):
    """The descent against a fresh peer: frames written stamped (those in ``corrupt`` as broken files),
    the loop run on them with truth boxes (starting 0.15 s after frame 0's capture time). Returns
    (stats, records, LANDING_TARGETs the peer received, the peer's boot time, t0, link); ``keep``, a
    dict, also gets the loop."""
    cam, pad, fr = frames
    port = free_port()
    write_frames(tmp_path / "frames", fr, 0.0, corrupt=corrupt)  # stamped once the peer has chosen time 0
    peer_out = tmp_path / "peer.jsonl"
    # the peer chooses frame 0's capture time once it has answered the link's first TIMESYNC: a loaded machine
    # can take seconds to start it, and frames captured before its stream began would have no attitude
    peer = start_peer(f"udpin:127.0.0.1:{port}", "auto", peer_out, *peer_args)
    link = MavLink(f"udpout:127.0.0.1:{port}", autopilot, link_timeout_s=2.0, **(link_kwargs or {}))
    t0 = None
    try:
        assert wait_peer_up(peer_out), "the peer process never started"
        up = wait_link(link, timeout=link_timeout, need_mode=cfg.get("activation.mode") == "autopilot_mode")
        if up:
            t0 = wait_peer_t0(peer_out)
            assert t0 is not None, "the peer answered TIMESYNC but never chose time 0"
            truth_file = restamp_frames(tmp_path / "frames", t0)
            while time.time() < t0 + 0.15:
                time.sleep(0.01)
            loop, log = make_loop(tmp_path, cam, pad, link, autopilot, truth_file, t0, tmp_path / "log", **cfg)
            if keep is not None:
                keep["loop"] = loop
            stats = loop.run()
            log.close()
            time.sleep(0.3)
        stop_peer(peer, link)
    finally:
        link.close()
        if peer.poll() is None:
            peer.kill()
            peer.wait()
    heads, got = read_peer(peer_out)
    if not up:
        return None, [], got, heads[0]["peer_boot0"] if heads else None, t0, link
    return stats, read_records(tmp_path / "log"), got, heads[0]["peer_boot0"], t0, link


@needs_pymavlink
def test_cli_run_with_the_onnx_detector(tmp_path, descent20, capsys):
    """`padpose run` end to end with the bundled ONNX detector and the tracker (no truth boxes): 60 frames
    at 640x480, 20 Hz, ArduPilot convention; every LANDING_TARGET against the simulator's truth.

    The 640x480 frames are the 320x240 renders upscaled 2x with the matching camera (the renderer takes about
    1 s per 640x480 frame on this machine); the frames play at their camera rate (not --fast), because the
    peer streams the autopilot's attitude in real time and a frame must not arrive before its attitude."""
    from padpose.cli import main

    cam_half, pad, frames = descent20
    cam = cam_half.scaled(2.0)
    assert (cam.width, cam.height) == (640, 480)
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, (img, _, _) in enumerate(frames):
        padpose.imwrite(str(folder / f"frame{i:04d}.jpg"), padpose.resize(img, 640, 480), 95)
    cam_file = tmp_path / "cam.yaml"
    padpose.save_camera(cam, str(cam_file))
    port = free_port()
    peer_out = tmp_path / "peer.jsonl"
    # frame 0's capture time, chosen once the peer runs (a loaded machine takes seconds to start it), then
    # handed to it: the link has 3.5 s from then to come up
    t0_file = tmp_path / "t0.txt"
    peer = start_peer(f"udpin:127.0.0.1:{port}", f"@{t0_file}", peer_out)
    assert wait_peer_up(peer_out), "the peer process never started"
    t0 = time.time() + 3.5
    t0_file.write_text(repr(t0))
    assert wait_peer_t0(peer_out) == t0
    argv = ["run", "--source", str(folder), "--fps", str(FPS_FAST), "--start-time", repr(t0), "--camera", str(cam_file),
            "--pad", "paper", "--mavlink", f"udpout:127.0.0.1:{port}", "--autopilot", "ardupilot",
            "--log", str(tmp_path / "logs"), "--save-frames", "png", "--quiet", "--json"]
    try:
        assert main(argv) == 0
    finally:
        time.sleep(0.2)
        peer.kill()
        peer.wait()
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["detector"].startswith("ONNX") and summary["method"] == "lines"
    recs = read_records(summary["log"])
    assert [r["index"] for r in recs] == list(range(N_FAST))
    # Frames the loop could not keep up with (a loaded machine): dropped by the source, or too old when they
    # reached the loop; neither is estimated. The rest went through the detector or the tracker.
    skipped = [r for r in recs if not r.get("box")]
    assert all(r["gates"][0].startswith("dropped: ") or r["gates"][0].endswith("before it was estimated (the loop is "
                                                                               "behind the camera)") for r in skipped)
    assert sum(1 for r in skipped if r["gates"][0].startswith("dropped: ")) == summary["dropped"]
    done = [r for r in recs if r.get("box")]
    assert len(done) >= N_FAST // 4, summary["reasons"]  # all 60 on an idle machine
    # The tracker's state per frame: the detector on the first frame, then the held ROI while the pad is held.
    sources = [r["box"]["source"] for r in done]
    # a held box that lost the pad sends the same frame to the detector: counted as tracked and as detector
    fallbacks = sum(1 for r in done if r["box"].get("fallback_from") == "tracked")
    assert sources[0] == "detector" and done[0]["box"]["score"] > 0.5
    assert sources.count("tracked") + fallbacks == summary["tracker"]["tracked"] >= len(done) - 10, summary["tracker"]
    assert sources.count("detector") + sources.count("none") == summary["tracker"]["detector"] + \
        summary["tracker"]["none"] >= 1
    for r in done:
        truth = frames[r["index"]][1]
        if r["box"]["source"] == "detector":  # the detector's box against the truth (2x: the upscale)
            tb = padpose.Box(*[2 * v + (0.5 if k < 2 else 0.0) for k, v in enumerate(truth["bbox"])])
            assert padpose.iou(padpose.Box(*r["box"]["box"]), tb) > 0.6
    print(f"detector loop: {summary['sent']} of {N_FAST} sent, tracker {summary['tracker']}, reasons {summary['reasons']}")
    heads, got = read_peer(peer_out)
    by_load = unsent_by_load(recs, peer_gaps(peer_out))
    assert summary["sent"] >= N_FAST - 3 - len(by_load), summary["reasons"]
    assert len(got) == summary["sent"]
    check_targets(got, recs, "ardupilot", heads[0]["peer_boot0"], t0)
    # The flight replays from its log: the tracker's boxes and the attitude it used give the same poses
    # (every frame with a pose; a frame near a stall of the loaded peer may have had no attitude, so no pose).
    assert main(["replay", summary["log"], "--json"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rep["compared"] == sum(1 for r in recs if r.get("pose")) >= len(done) - 3 - len(by_load), \
        (rep, [(r["index"], r["gates"]) for r in done if not r.get("pose")])
    assert rep["max_difference_m"] < 1e-4, rep


@needs_pymavlink
def test_sharp_method_in_the_loop(tmp_path, descent):
    """--method sharp (Sharp, Shakernia & Sastry corners) through the whole loop, PX4 convention."""
    stats, recs, got, boot0, t0, _ = fly(tmp_path, descent, "px4", method="sharp")
    assert stats is not None, "the loop's link never came up against the peer"
    assert len(recs) == N_FRAMES and stats.sent >= N_FRAMES - 3 - len(unsent_by_load(
        recs, peer_gaps(tmp_path / "peer.jsonl"))), stats.reasons
    assert len(got) == stats.sent
    check_targets(got, recs, "px4", boot0, t0)


@needs_pymavlink
def test_activation_by_flight_mode(tmp_path, descent):
    """--activate autopilot_mode on the wire: a PX4 peer flies LOITER, switches to RTL (main mode AUTO = 4,
    sub-mode RTL = 5) at 0.85 s and back to LOITER at 1.65 s. Nothing is sent before or after, targets between;
    each frame is judged by the mode announced before its capture, and the HEARTBEAT's lag is bounded.
    (Each autopilot's mode numbers and the activation logic frame by frame: tests/test_loop_unit.py.)"""
    autopilot, mode = "px4", "RTL"
    stats, recs, got, boot0, t0, link = fly(
        tmp_path, descent, autopilot, peer_args=("--autopilot", autopilot, "--mode", f"LOITER,0.85,{mode},1.65,LOITER"),
        **{"activation.mode": "autopilot_mode"})
    assert stats is not None
    assert len(recs) == N_FRAMES
    # The loop knows a mode from when its HEARTBEAT arrived (the peer sends it at once on a switch). On a
    # loaded machine that has been 150 ms after the switch (CI at 1e35458: frame 22, 2.2 s, was still
    # LAND), so the frames are judged against the arrival times the link recorded, and the lag is bounded.
    changes = list(link._mode_changes)
    assert [m for _, m in changes] == ["LOITER", mode, "LOITER"], changes
    (t_first_mode, _), (t_on_rx, _), (t_off_rx, _) = changes  # a slow start can put the first after t0
    t_on, t_off = t0 + 0.85, t0 + 1.65
    # within 0.5 s of the switch, or of the end of a stall of the peer's own loop (logged) that spans it
    gaps = peer_gaps(tmp_path / "peer.jsonl")

    def free_at(t):
        return max([t] + [b for a, b in gaps if a <= t < b])
    assert t_on <= t_on_rx < free_at(t_on) + 0.5 and t_off <= t_off_rx < free_at(t_off) + 0.5, \
        (t_on_rx - t_on, t_off_rx - t_off, gaps)
    before = [r for r in recs if r["t_capture"] < t_on_rx]
    during = [r for r in recs if t_on_rx <= r["t_capture"] < t_off_rx]
    after = [r for r in recs if r["t_capture"] >= t_off_rx]
    # (a frame the source dropped on a loaded machine was never processed: judged are the others, at least a
    # frame before and after the mode, and two in it, the track's first and one to send)
    before, during, after = ([r for r in x if not is_dropped(r)] for x in (before, during, after))
    assert len(before) >= 1 and len(during) >= 2 and len(after) >= 1, (len(before), len(during), len(after))
    for r in before + after:
        why = ("inactive (mode LOITER, starts in LAND or RTL)" if r["t_capture"] >= t_first_mode else
               "inactive (no flight mode from the autopilot's HEARTBEAT yet)")
        assert not r["sent"] and r["gates"] == [why], r
    assert all(r["active"] for r in during) and not any(r["active"] for r in before + after)
    assert during[0]["activated"] == f"mode {mode}" and not during[0]["sent"]  # a new track: confirmed on its 2nd
    # After that every frame is sent, but for the staleness gate (processed more than 0.5 s after capture on
    # a loaded machine: its lateness is logged), and at least one is.
    unsent = [(r["index"], r["gates"]) for r in during[1:] if not r["sent"]]
    assert len(unsent) < len(during) - 1 and all(g and g[0].startswith("too old: ") for _, g in unsent), unsent
    assert link.mode == "LOITER"
    t_refs = [ref_time(m, autopilot, boot0) for m in got]  # a target is predicted to its send time
    assert got and t_on_rx - 0.02 < min(t_refs) and max(t_refs) < t_off_rx + 0.5, (min(t_refs) - t_on_rx,
                                                                                  max(t_refs) - t_off_rx)
    assert len(got) == stats.sent == len(during) - 1 - len(unsent)
    check_targets(got, recs, autopilot, boot0, t0)


def _signature_ok(raw: bytes, key: bytes) -> bool:
    """MAVLink 2 signature check: the last 6 bytes are SHA-256(key + packet up to them)[:6]."""
    import hashlib

    return hashlib.sha256(key + raw[:-6]).digest()[:6] == raw[-6:]


@needs_pymavlink
def test_signed_landing_target(tmp_path, descent):
    """--signing-key with a passphrase file: the peer, holding SHA-256(passphrase) as MAVProxy would and
    rejecting anything unsigned, receives every target signed; the signatures verify with that key and
    not with another."""
    import hashlib

    from padpose.mavlink import load_signing_key

    key_file = tmp_path / "key.txt"
    key_file.write_text("correct horse battery staple\n")
    key = hashlib.sha256(b"correct horse battery staple").digest()
    assert load_signing_key(str(key_file)) == key
    hex_file = tmp_path / "key.hex"
    hex_file.write_text(key.hex() + "\n")
    assert load_signing_key(str(hex_file)) == key
    raw_file = tmp_path / "key.bin"
    raw_file.write_bytes(key)
    assert load_signing_key(str(raw_file)) == key
    with pytest.raises(ValueError, match="empty"):
        (tmp_path / "empty").write_text("")
        load_signing_key(str(tmp_path / "empty"))
    stats, recs, got, boot0, t0, _ = fly(tmp_path, descent, "ardupilot", peer_args=("--signing-key", key.hex()),
                                         link_kwargs={"signing_key": load_signing_key(str(key_file))})
    assert stats is not None, "no link: the loop and the signing peer did not accept each other"
    # (the peer signs each message in Python: on a loaded machine it stalls more than the others)
    assert len(got) == stats.sent >= N_FRAMES - 2 - len(unsent_by_load(recs, peer_gaps(tmp_path / "peer.jsonl"))), \
        (stats.reasons, peer_gaps(tmp_path / "peer.jsonl"))
    assert all(m["signed"] for m in got) and len({m["link_id"] for m in got}) == 1
    wrong = hashlib.sha256(b"wrong horse").digest()
    raws = [bytes.fromhex(m["raw"]) for m in got]
    assert all(r[0] == 0xFD and r[2] & 0x01 for r in raws)  # MAVLink 2, MAVLINK_IFLAG_SIGNED
    assert all(_signature_ok(r, key) for r in raws)
    assert not any(_signature_ok(r, wrong) for r in raws)
    check_targets(got, recs, "ardupilot", boot0, t0)


@needs_pymavlink
def test_unsigned_loop_is_refused_by_a_signing_autopilot(tmp_path):
    """The same signing peer, the loop without a key: the loop reads the peer's signed packets (without a
    key it does not check them), but the peer drops every unsigned message of the loop, so its TIMESYNC
    requests are never answered (with the key, test_signed_landing_target gets them answered)."""
    key = bytes(range(32))
    port = free_port()
    out = tmp_path / "peer.jsonl"
    peer = start_peer(f"udpin:127.0.0.1:{port}", time.time(), out, "--signing-key", key.hex())
    link = MavLink(f"udpout:127.0.0.1:{port}", "ardupilot", link_timeout_s=2.0)
    try:
        assert wait_peer_up(out), "the peer process never started"
        # until the peer has refused five of the loop's TIMESYNC requests and its own stream has come in
        end = time.time() + 60.0
        refused = []
        while time.time() < end:
            refused = [h for h in read_peer(out)[0] if h.get("event") == "rejected_unsigned"]
            if len(refused) >= 5 and link.counts["received"] > 50:
                break
            time.sleep(0.05)
        assert len(refused) >= 5 and link.counts["received"] > 50, (len(refused), link.counts)
        assert len(link.attitude) > 0  # the peer's signed stream is read (without a key it is not checked)
        assert link.counts["timesync"] == 0 and not link.clock.synced  # but no request was ever answered
        assert not wait_link(link, timeout=0.5)  # so the loop would not start
    finally:
        link.close()
        peer.kill()
        peer.wait()
    assert read_peer(out)[1] == []


@needs_pymavlink
def test_attitude_spike_after_a_stall_is_refused_and_a_real_jump_is_taken():
    """ATTITUDE samples fed to the link's own handler (its socket bound, no peer): a 90 deg pitch spike right
    after a 60 ms stall in the stream is refused (2000 deg/s over 60 ms would allow it; a one-sample change is
    judged over at most 20 ms), and the history reads through it; a real change of the estimate (the yaw
    moving 1 rad and staying there: an EKF reset) starts a new history after three agreeing samples."""
    events = []
    link = MavLink("udpin:127.0.0.1:0", on_event=lambda what, **kw: events.append(what))
    try:
        t0 = time.time()
        boot = 0

        def feed(dt, rpy):
            nonlocal boot
            boot += int(round(dt * 1000))
            link._add_attitude(boot, t0 + boot * 1e-3, rpy)  # noqa: SLF001 - the handler the receive thread calls

        for _ in range(50):
            feed(0.01, (0.0, 0.02, 0.5))
        bad = link.counts["bad_attitude"]
        feed(0.06, (0.0, 1.55, 0.5))        # the spike, after a stall
        t_spike = t0 + boot * 1e-3
        for _ in range(5):
            feed(0.01, (0.0, 0.02, 0.5))
        assert link.counts["bad_attitude"] == bad + 1
        a = link.attitude_at(t_spike)
        assert a is not None and abs(a.pitch - 0.02) < 1e-6, a
        assert "attitude jumped" not in events
        for _ in range(5):
            feed(0.01, (0.0, 0.02, 1.5))    # the estimate moved for good
        t_new = t0 + boot * 1e-3
        a = link.attitude_at(t_new)
        assert a is not None and abs(a.yaw - 1.5) < 1e-6, a
        assert events.count("attitude jumped") == 1
        assert link.counts["bad_attitude"] == bad + 1 + 3   # the three samples that agreed, each a jump when it came
    finally:
        link.close()


@needs_pymavlink
def test_a_spike_as_the_first_sample_never_starts_the_history():
    """The first ATTITUDE after link-up (or after a second without one) has nothing to be judged by: it waits for
    the next sample to agree with it. A 90 deg spike arriving first is refused (counted once) and the history
    starts at the good samples after it; a good first sample is kept once the next one agrees."""
    link = MavLink("udpin:127.0.0.1:0")
    try:
        t0 = time.time()
        link._add_attitude(0, t0, (0.0, 0.02, 0.5 + math.pi / 2))  # noqa: SLF001 - a spike, first
        assert link.attitude_at(t0) is None
        for k in range(1, 6):
            link._add_attitude(10 * k, t0 + 0.01 * k, (0.0, 0.02, 0.5))  # noqa: SLF001
        assert link.counts["bad_attitude"] == 1
        assert link.attitude_at(t0) is None                               # the spike is not in the history
        a = link.attitude_at(t0 + 0.01)                                   # the first good sample is
        assert a is not None and abs(a.yaw - 0.5) < 1e-9, a
        # after a 1.5 s gap the first sample waits again; a good one is kept when the next agrees
        link._add_attitude(1550, t0 + 1.55, (0.0, 0.03, 0.5))  # noqa: SLF001
        assert link.attitude.latest()[0] == pytest.approx(t0 + 0.05)
        link._add_attitude(1560, t0 + 1.56, (0.0, 0.03, 0.5))  # noqa: SLF001
        a = link.attitude_at(t0 + 1.55)
        assert a is not None and abs(a.pitch - 0.03) < 1e-9 and link.counts["bad_attitude"] == 1
    finally:
        link.close()


@needs_pymavlink
@pytest.mark.parametrize("kind", ["huge", "inf"])
def test_faults_on_the_link_send_nothing_wrong(tmp_path, descent, kind):
    """Garbage datagrams, ATTITUDE packets with a broken CRC (their values far off) and single samples whose yaw
    jumps 90 deg all along; between 1.2 and 1.8 s a yaw of 1e30 (roll and pitch fine) or an infinite roll. No
    target comes from a refused sample: the frames in that window send nothing, every target sent matches
    the truth, and the others are sent."""
    drops0 = udp_receive_buffer_drops()
    stats, recs, got, boot0, t0, link = fly(tmp_path, descent, "ardupilot", ("--bad-attitude", f"1.2,1.8,{kind}",
                                                                              "--faults"))
    drops = udp_receive_buffer_drops() - drops0
    assert stats is not None, "the loop's link never came up against the peer"
    recs = {r["index"]: r for r in recs}
    bad_att = [i for i in range(N_FRAMES) if 1.2 + 0.1 < i / FPS < 1.8]
    for i in bad_att:
        assert not recs[i]["sent"], (i, recs[i]["gates"])
    # every refused sample was counted, and no other: the peer's window samples (50 Hz for 0.6 s) and its jumps
    # (two a second), all it sent but those the kernel dropped (a loaded link thread lets its socket's buffer
    # fill: dropped = the ATTITUDE packets the peer sent and the link never received)
    sent = next(h for h in read_peer(tmp_path / "peer.jsonl")[0] if h.get("event") == "sent")
    lost = sent["attitude"] - link.counts["attitude"]
    print(f"{kind}: peer sent {sent}, link received {link.counts['attitude']} ATTITUDE, refused "
          f"{link.counts['bad_attitude']}")
    for r in link.refused_attitude:
        print("refused", r)
    assert lost >= 0 and sent["bad_attitude"] >= len(bad_att)
    # every ATTITUDE lost was a datagram the kernel dropped (this machine's count, any socket): none was taken
    # by the parser as the rest of a garbage datagram's cut packet
    assert lost <= drops, (lost, drops, link.counts.get("cut_packets"))
    # (a sample dropped because no second one agreed with it within 1 s, after the peer stalled, is not known to
    # be bad: counted apart, and it may have been one of the bad ones)
    assert link.counts["bad_attitude"] <= sent["bad_attitude"] <= (
        link.counts["bad_attitude"] + link.counts["unconfirmed_attitude"] + lost), \
        (sent, link.counts, list(link.refused_attitude))
    by_load = [i for i in unsent_by_load(list(recs.values()), peer_gaps(tmp_path / "peer.jsonl")) if i not in bad_att]
    assert len(got) == stats.sent >= N_FRAMES - len(bad_att) - 6 - len(by_load), (stats.sent, stats.reasons)
    check_targets(got, [r for r in recs.values()], "ardupilot", boot0, t0)


@needs_pymavlink
def test_samples_waiting_at_the_first_clock_sync_are_not_refused():
    """Before the first TIMESYNC round trip a sample is stamped on the receive clock; after it, on the
    autopilot's clock mapped to ours, which sits earlier by the transport delay. A good sample waiting for a
    second one to agree when the sync arrives is not refused for that step back: the samples start again on
    the synced clock, and no good sample is counted as bad."""
    from types import SimpleNamespace

    link = MavLink("udpin:127.0.0.1:0")
    try:
        t_rx = time.time()
        delay = 0.05                                                        # sent 50 ms before it is received
        link._add_attitude(1000, t_rx, (0.0, 0.02, 0.5))  # noqa: SLF001 - waits, on the receive clock
        offset = 1.0 - (t_rx - delay)                                       # autopilot time - local time
        link._handle_timesync(SimpleNamespace(tc1=int((t_rx + 0.009 + offset) * 1e9),  # noqa: SLF001
                                              ts1=int((t_rx + 0.008) * 1e9)), t_rx + 0.010)
        assert link.clock.synced
        for k in range(1, 5):
            link._add_attitude(1000 + 20 * k, t_rx + 0.020 * k + delay, (0.0, 0.02, 0.5))  # noqa: SLF001
        assert link.counts["bad_attitude"] == 0, list(link.refused_attitude)
        a = link.attitude_at(t_rx - delay + 0.05)                           # boot 1050 ms on our clock
        assert a is not None and abs(a.pitch - 0.02) < 1e-9, a
    finally:
        link.close()


@needs_pymavlink
def test_a_link_back_up_is_unconfirmed_until_a_timesync_round_trip():
    """The first link-up waits for nothing; after a loss with the clock synced, the link's clock is
    unconfirmed from the first message of the new connection until a TIMESYNC reply on it."""
    from types import SimpleNamespace

    link = MavLink("udpin:127.0.0.1:0")
    try:
        def message(boot_ms):
            return SimpleNamespace(get_type=lambda: "SYSTEM_TIME", get_srcSystem=lambda: link.target_system,
                                   time_boot_ms=boot_ms)

        def reply(t):
            return SimpleNamespace(tc1=int((t + 1.0) * 1e9), ts1=int((t - 0.002) * 1e9))

        t = time.time()
        link._handle(message(1000))  # noqa: SLF001 - link up, never synced: nothing to confirm
        assert link.connected and link.clock_confirmed
        link._handle_timesync(reply(t), t)  # noqa: SLF001
        assert link.clock.synced and link.clock_confirmed
        link._mark_lost("test")  # noqa: SLF001
        assert not link.connected
        link._handle(message(1500))  # noqa: SLF001 - back up: the autopilot may be another one
        assert link.connected and not link.clock_confirmed and link.counts["reconnects"] == 1
        link._handle_timesync(reply(t + 0.5), t + 0.5)  # noqa: SLF001
        assert link.clock_confirmed
    finally:
        link.close()


@needs_pymavlink
def test_samples_out_of_order_or_at_one_instant_are_judged_together():
    """At link-up a good sample, then a spike stamped 1 ms before it (a datagram overtaken), then good ones:
    the spike alone is refused. A spike at the same instant as a good sample does not agree with it."""
    for spike_dt in (-0.001, 0.0):
        link = MavLink("udpin:127.0.0.1:0")
        try:
            t0 = time.time()
            link._add_attitude(10, t0 + 0.010, (0.0, 0.02, 0.5))  # noqa: SLF001
            link._add_attitude(10 + int(spike_dt * 1e3), t0 + 0.010 + spike_dt, (0.0, 0.02, 2.0))  # noqa: SLF001
            for k in range(2, 5):
                link._add_attitude(10 * k, t0 + 0.01 * k, (0.0, 0.02, 0.5))  # noqa: SLF001
            assert link.counts["bad_attitude"] == 1 and link.counts["unconfirmed_attitude"] == 0, \
                (spike_dt, list(link.refused_attitude))
            assert link.refused_attitude[-1][2][2] == 2.0
            assert abs(link.attitude_at(t0 + 0.010).yaw - 0.5) < 1e-9
        finally:
            link.close()


@needs_pymavlink
def test_a_sample_no_other_confirmed_is_counted_apart_from_bad_ones():
    """A lone sample at link-up, then the stream stalls 1.5 s: it is dropped unconfirmed (never used), and
    counted as such, not as a bad sample; the samples after the stall start the history."""
    link = MavLink("udpin:127.0.0.1:0")
    try:
        t0 = time.time()
        link._add_attitude(0, t0, (0.0, 0.02, 0.5))  # noqa: SLF001
        for k in range(3):
            link._add_attitude(1500 + 20 * k, t0 + 1.5 + 0.02 * k, (0.0, 0.02, 0.6))  # noqa: SLF001
        assert link.counts["unconfirmed_attitude"] == 1 and link.counts["bad_attitude"] == 0, list(link.refused_attitude)
        assert link.attitude_at(t0) is None and abs(link.attitude_at(t0 + 1.52).yaw - 0.6) < 1e-9
    finally:
        link.close()


@needs_pymavlink
def test_a_good_first_sample_followed_by_a_spike_is_kept():
    """After a gap: a good sample, then a one-sample spike, then good ones: the spike alone is refused."""
    link = MavLink("udpin:127.0.0.1:0")
    try:
        t0 = time.time()
        link._add_attitude(0, t0, (0.0, 0.02, 0.5))  # noqa: SLF001
        link._add_attitude(9, t0 + 0.009, (0.0, 0.02, 0.5 + math.pi / 2))  # noqa: SLF001 - the spike
        for k in range(1, 4):
            link._add_attitude(10 * k, t0 + 0.01 * k, (0.0, 0.02, 0.5))  # noqa: SLF001
        assert link.counts["bad_attitude"] == 1 and link.refused_attitude[-1][3] == "a jump from the samples that agree"
        a = link.attitude_at(t0)
        assert a is not None and abs(a.yaw - 0.5) < 1e-9
        assert abs(link.attitude_at(t0 + 0.009).yaw - 0.5) < 1e-3  # interpolated between good samples only
    finally:
        link.close()
