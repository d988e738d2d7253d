"""Closed-loop landings against the real ArduPilot SITL in ../shared/sitl (padpose.sitl, ``padpose sitl``).

The landing test starts the real arducopter binary, flies padpose's own flight loop on its companion port
with ArduPilot's default stream rates, and asserts the touchdown, that ArduPilot accepted the targets, and
that padpose's stream requests raised ATTITUDE within 2 s. It skips, saying why, where the binary or
pymavlink is absent. The geometry and bad-input tests need no SITL.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import padpose
from padpose.sitl.autopilot import SitlError, find_sitl, ne_offset_m, offset_latlon
from padpose.sitl.camera import PadSite
from padpose.sitl.scenarios import SCENARIOS, float32_exact_degrees, parse_scenarios, plan

# on the wall clock: `make test` runs these alone, after the tests that run in parallel
pytestmark = pytest.mark.realtime

HERE = Path(__file__).resolve().parent


def _sitl_or_skip():
    try:
        import pymavlink  # noqa: F401
    except ImportError:
        pytest.skip("pymavlink is not installed (pip install pymavlink)")
    try:
        return find_sitl()
    except SitlError as exc:
        pytest.skip(f"no ArduPilot SITL binary: {exc} (../shared/sitl/arducopter is absent outside this workplace)")


def _cli(*args, timeout=120):
    env = dict(os.environ)
    return subprocess.run([sys.executable, "-m", "padpose", *args], capture_output=True, text=True, timeout=timeout,
                          env=env)


# ----------------------------------------------------------------------------- geometry, no SITL
def test_pad_site_pose_matches_the_render_convention():
    """A vehicle 2 m north and 1 m east of a pad whose +y edge faces east (yaw 90 deg; +x, 90 deg clockwise
    from +y, then faces south), 8 m above it, level, heading east. In the pad frame the camera is at
    x = -2, y = +1, z = 8, looking straight down with the image top toward the pad's +y; the pad's centre is
    2 m right and 1 m down the image from the camera: t_cam_pad = (2, 1, 8)."""
    from padpose.sitl.autopilot import TruthSample
    from padpose.sim.render import pad_truth

    site = PadSite(-35.0, 149.0, 100.0, yaw_deg=90.0)
    lat, lon = offset_latlon(-35.0, 149.0, 2.0, 1.0)
    s = TruthSample(0.0, lat, lon, 108.0, 0.0, 0.0, math.radians(90.0), 0, 0, 0)
    R, C = site.camera_pose(s)
    assert np.allclose(C, [-2.0, 1.0, 8.0], atol=1e-3)
    assert np.allclose(R, [[1, 0, 0], [0, -1, 0], [0, 0, -1]], atol=1e-9)
    truth = pad_truth(padpose.camera_preset("rpi_v2_640x480"), padpose.pad_preset("paper"), R, C)
    assert np.allclose(truth["t_cam_pad"], [2.0, 1.0, 8.0], atol=1e-3)


def test_float32_exact_degrees_survive_sitls_float_arithmetic():
    for v in (-35.3631706, 149.1651611, 47.397742, 8.545594, -122.0123456):
        d = float32_exact_degrees(v)
        assert abs(d - v) < 2e-5                       # within 2 m of the asked-for point
        assert int(np.float32(np.float32(d) * np.float32(1e7))) == round(d * 1e7)
    assert np.allclose(ne_offset_m(*offset_latlon(-35.0, 149.0, 12.0, -5.0), -35.0, 149.0) * -1, [12.0, -5.0],
                       atol=1e-6)


def test_scenarios_plan_the_same_pad_for_every_baseline():
    a, b, c = (plan(SCENARIOS["gps-offset"], base, 4) for base in ("padpose", "perfect", "none"))
    assert a.pad_lat == b.pad_lat == c.pad_lat and np.allclose(a.start_ne_m, c.start_ne_m)
    assert 2.0 <= float(np.hypot(*a.gps_error_ne_m)) <= 3.0
    assert a.params["PLND_TYPE"] == 1 and b.params["PLND_TYPE"] == 4 and c.params["PLND_ENABLED"] == 0
    assert abs(float(np.hypot(*(a.start_ne_m - a.pad_ne_m))) - 3.0) < 1e-9
    with pytest.raises(ValueError, match="unknown scenario nope"):
        parse_scenarios("calm,nope")


def test_plane_render_corners_are_where_the_truth_says():
    """The closed loop's renderer (sim.plane) against the analytic truth: the scene in linear light, a 0.5 px
    optics blur on that light, then the sRGB curve (sensor.expose, the camera's order): the corner stage,
    which undoes the camera's response before it locates edges, finds the corners 0.032 px from the truth
    (mean; worst view 0.068 px) on 10 views at 3-25 m."""
    from padpose.pipeline import estimate_frame
    from padpose.sim.plane import PlaneCamera, PlaneScene
    from padpose.sim.render import Ground, pose_from_attitude
    from padpose.sim.sensor import model_from_effects

    cam = padpose.camera_preset("rpi_v2_640x480")
    pad = padpose.pad_preset("paper")
    scene = PlaneScene(pad, Ground("procedural", seed=5), seed=2, colour_jitter=0.0)
    pc = PlaneCamera(cam, scene)
    model = model_from_effects(blur_sigma=0.5)
    rng = np.random.default_rng(11)
    errs = []
    for k in range(10):
        h = rng.uniform(3, 25)
        R, C = pose_from_attitude(h, rng.uniform(-.2, .2) * h, rng.uniform(-.15, .15) * h, rng.uniform(-3, 3),
                                  rng.uniform(-.2, .2), rng.uniform(-.2, .2))
        img, tr = pc.capture(R, C, seed=k, sensor=model)
        assert tr["visible"]
        r = estimate_frame(img, tr["bbox"], cam, pad)
        assert r.found, r.reason
        errs.append(np.linalg.norm(np.asarray(r.observation.corners) - np.asarray(tr["corners_px"]), axis=1).mean())
    assert np.mean(errs) < 0.05 and max(errs) < 0.1, errs


# ----------------------------------------------------------------------------- bad input, CLI
def test_cli_bad_sitl_and_scenario_are_one_line_and_exit_2(tmp_path):
    r = _cli("sitl", "--sitl", str(tmp_path / "missing"), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "not found" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    f = tmp_path / "notexec"
    f.write_text("#!/bin/sh\n")
    r = _cli("sitl", "--sitl", str(f), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "not executable" in r.stderr
    r = _cli("sitl", "--scenario", "calm,moon", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "unknown scenario moon" in r.stderr
    assert not (tmp_path / "o").exists()


def test_cli_a_sitl_that_never_sends_a_heartbeat(tmp_path):
    """A binary that takes the connection and never says anything: one line and exit 2, quickly."""
    _sitl_or_skip()  # needs pymavlink
    fake = tmp_path / "fake_sitl"
    fake.write_text("#!" + sys.executable + "\n"
                    "import socket, sys, time\n"
                    "i = int(sys.argv[sys.argv.index('-I') + 1])\n"
                    "s = socket.socket(); s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)\n"
                    "s.bind(('127.0.0.1', 5760 + 10 * i)); s.listen(4)\n"
                    "conns = []\n"
                    "while True:\n"
                    "    c, _ = s.accept(); conns.append(c)\n")
    fake.chmod(0o755)
    (tmp_path / "copter.parm").write_text("")
    t0 = time.time()
    r = _cli("sitl", "--sitl", str(fake), "--connect-timeout", "3", "--out", str(tmp_path / "o"), timeout=60)
    assert r.returncode == 2, r.stderr
    assert "sent no HEARTBEAT" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert time.time() - t0 < 30


# ----------------------------------------------------------------------------- the real SITL
def _tlog_touchdown(path: Path, pad_lat: float, pad_lon: float) -> float:
    """The touchdown error recomputed from the tlog alone: the last SIM_STATE before the first disarmed
    HEARTBEAT that follows an armed one."""
    from pymavlink import mavutil

    mlog = mavutil.mavlink_connection(str(path))
    armed_seen = False
    last = None
    while True:
        m = mlog.recv_match(type=["SIM_STATE", "HEARTBEAT"])
        if m is None:
            break
        if m.get_type() == "SIM_STATE":
            last = m
        elif m.get_srcComponent() == 1:
            armed = bool(m.base_mode & 128)
            if armed:
                armed_seen = True
            elif armed_seen and last is not None:
                break
    mlog.close()
    ne = ne_offset_m(pad_lat, pad_lon, last.lat_int * 1e-7, last.lon_int * 1e-7)
    return float(np.hypot(*ne))


def test_closed_loop_landing_on_the_pad(tmp_path):
    """The full pad from 10 m, 3 m off in the GPS sense: the real ArduPilot lands on it with padpose's
    targets; default stream rates on the companion port."""
    binary = _sitl_or_skip()
    from padpose.sitl.landing import FlyOptions, fly

    p = plan(SCENARIOS["short"], "padpose", 3)
    t0 = time.time()
    r = fly(p, binary, tmp_path, 0, FlyOptions())
    print({k: r.get(k) for k in ("failed", "touchdown", "landing_time_s", "precland_status", "wall_s")})
    print({k: v for k, v in r["vision"].items() if k != "target_error"})
    assert r["failed"] is None
    assert r["touchdown"]["error_m"] <= 0.3
    # ArduPilot took the targets: its precision-landing estimator initialised on them.
    assert "PrecLand: Init Complete" in r["precland_status"]
    v = r["vision"]
    assert v["sent"] > 100 and v["loop_error"] is None and v["camera_error"] is None
    # padpose asked for its streams: ATTITUDE at its rate within 2 s of link-up, with the port's defaults.
    assert v["streams"]["reached_s"]["ATTITUDE"] <= 2.0
    assert v["target_error_m"]["median"] < 0.1
    # The tlog holds the truth: the touchdown recomputed from it is the report's.
    assert abs(_tlog_touchdown(tmp_path / "landing_0.tlog", p.pad_lat, p.pad_lon) - r["touchdown"]["error_m"]) < 0.02
    assert (tmp_path / "landing_0_log" / "frames.jsonl").exists()
    assert time.time() - t0 < 180


def test_a_sitl_that_dies_fails_that_landing_and_the_campaign_goes_on(tmp_path):
    binary = _sitl_or_skip()
    from padpose.sitl import campaign
    from padpose.sitl.landing import FlyOptions

    def killer():
        # The first landing's SITL, once it is flying: its command line names its own folder, in this test's
        # (so no other SITL on the machine is touched).
        end = time.time() + 60
        while time.time() < end:
            out = subprocess.run(["pgrep", "-f", str(tmp_path / "padpose-sitl-")], capture_output=True,
                                 text=True).stdout.split()
            if out:
                time.sleep(3.0)
                subprocess.run(["kill", "-9", out[0]])
                return
            time.sleep(0.1)
    th = threading.Thread(target=killer, daemon=True)
    th.start()
    summary = campaign.run([SCENARIOS["short"]], ["none"], 2, 5, tmp_path, binary, FlyOptions(work_root=tmp_path),
                           video=False, stream=sys.stdout)
    th.join()
    first, second = summary["landings"]
    assert first["failed"] and "SITL exited" in first["failed"] or "did not" in (first["failed"] or "")
    assert second["failed"] is None and second["touchdown"]["error_m"] > 1.0  # GPS alone: metres off
    assert (tmp_path / "summary.json").exists() and (tmp_path / "summary.md").exists()
    res = summary["results"]["short"]["none"]
    assert res["landings"] == 2 and res["failed"] == 1


def test_stream_requests_after_link_up_and_after_an_autopilot_restart(tmp_path):
    """SITL's companion port at ArduPilot's default stream rates (nothing but HEARTBEAT): padpose's link asks
    for its streams and gets ATTITUDE at >= 50 Hz and positions at >= 10 Hz within 2 s of link-up, and again
    within 2 s of the restarted autopilot's first HEARTBEAT (rates over the last half second of what padpose
    receives; the restarted SITL itself streams nothing for about 1.4 s after its first HEARTBEAT)."""
    binary = _sitl_or_skip()
    from padpose.mavlink import MavLink
    from padpose.sitl.autopilot import GroundStation, Sitl, SitlOptions, free_instance

    def rates_reached(link, since, names=("ATTITUDE", "GLOBAL_POSITION_INT"), need=(50.0, 10.0), timeout=6.0):
        """Seconds after `since` at which every stream's rate over the last half second met its need."""
        end = time.time() + timeout
        while time.time() < end:
            r = link.stream_rates(0.5)
            if all(r[n] >= k for n, k in zip(names, need)):
                return time.time() - since
            time.sleep(0.02)
        return None

    with Sitl(SitlOptions(binary=binary, workdir=tmp_path / "sitl", instance=free_instance(70))) as sitl:
        gcs = GroundStation(sitl.gcs_port, sitl=sitl)
        gcs.connect(30)
        time.sleep(3.0)  # let it boot: the first link-up should not be SITL's own start-up
        events = []
        link = MavLink(f"tcp:127.0.0.1:{sitl.companion_port}", "ardupilot", link_timeout_s=1.0,
                       on_event=lambda what, **kw: events.append((time.time(), what)))
        try:
            t0 = time.time()
            assert gcs.wait(lambda: link.connected, 5.0)
            first = rates_reached(link, t0)
            assert first is not None and first <= 2.0, (first, link.stream_rates())
            # The autopilot restarts (its TCP ports close and reopen); the link comes up again by itself.
            gcs.reboot(30)
            t_hb = time.time()  # the restarted SITL's first HEARTBEAT has reached the ground station
            again = rates_reached(link, t_hb, timeout=8.0)
            print(f"streams at rate {first:.2f} s after link-up, {again} s after the restarted autopilot's first HEARTBEAT;"
                  f" events {[w for _, w in events]}")
            assert again is not None and again <= 2.0, (again, link.stream_rates(), events)
            assert any(w == "link up" for t, w in events if t >= t_hb - 5.0)
        finally:
            link.close()
            gcs.close()


def test_touchdown_point_in_the_pad_frame():
    from padpose.sitl.scenarios import pad_frame_to_ne

    # Pad +y faces east (yaw 90): +x faces south. 0.45 m right and 0.35 m below the centre: 0.45 m south, 0.35 m west.
    assert np.allclose(pad_frame_to_ne((0.45, -0.35), 90.0), [-0.45, -0.35])
    assert np.allclose(pad_frame_to_ne((0.0, 1.0), 0.0), [1.0, 0.0])
    for seed in range(20):
        p = plan(SCENARIOS["offset"], "perfect", seed)
        ne = ne_offset_m(p.pad_lat, p.pad_lon, p.touchdown_lat, p.touchdown_lon)
        # the pad file's touchdown_m names exactly the point SITL's own sensor aims at, on the pad, >= 0.3 m out
        assert np.allclose(ne, pad_frame_to_ne(p.touchdown_xy, p.pad_yaw_deg), atol=1e-4)
        assert p.params["SIM_PLD_LAT"] == p.touchdown_lat and p.params["SIM_PLD_LON"] == p.touchdown_lon
        assert 0.3 <= float(np.hypot(*p.touchdown_xy)) and abs(p.touchdown_xy[0]) <= 0.6 and abs(p.touchdown_xy[1]) <= 0.5
    pad = padpose.pad_preset("paper")
    pad.touchdown_m = [0.45, -0.35]
    assert list(pad.touchdown_m) == [0.45, -0.35]
    with pytest.raises(ValueError, match="touchdown_m"):
        pad.touchdown_m = [100.0, 0.0]
        pad.validate()


def test_closed_loop_landing_on_a_touchdown_point_off_the_centre(tmp_path):
    """The pad file's touchdown_m: the vehicle lands on that point, not on the pad's centre."""
    binary = _sitl_or_skip()
    from padpose.sitl.landing import FlyOptions, fly

    p = plan(SCENARIOS["offset"], "padpose", 3)
    r = fly(p, binary, tmp_path, 0, FlyOptions())
    print({k: r.get(k) for k in ("failed", "touchdown", "landing_time_s", "wall_s")})
    assert r["failed"] is None
    assert r["touchdown"]["error_m"] <= 0.3                     # from the touchdown point
    # and so not on the centre (the touchdown point is at least 0.3 m from it)
    assert float(np.hypot(*r["touchdown"]["ne_from_pad_m"])) > float(np.hypot(*p.touchdown_xy)) - 0.2


def test_closed_loop_landing_with_a_gimbal_camera_from_outside_the_fixed_view(tmp_path):
    """The gimbal scenario: LAND from 12 m up and 16 m to the side. ArduPilot's mount library
    (MNT1_TYPE 6) manages the simulated MAVLink gimbal (padpose.sitl.gimbal) on SERIAL2; padpose asks for its
    attitude, points it (MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW) at the GPS landing point, then at the pad it
    tracks, takes the camera's rotation at each capture from the relayed GIMBAL_DEVICE_ATTITUDE_STATUS, and
    the vehicle lands on the pad."""
    binary = _sitl_or_skip()
    from padpose.sitl.landing import FlyOptions, fly

    p = plan(SCENARIOS["gimbal"], "padpose", 3)
    # Where LAND starts, all of the pad is outside the fixed downward camera's view (beyond its half-diagonal).
    cam = padpose.camera_preset("rpi_v2_640x480")
    true_start = np.asarray(p.start_ne_m) - np.asarray(p.gps_error_ne_m)
    nearest = float(np.hypot(*(true_start - p.pad_ne_m))) - math.hypot(1.42, 1.12) / 2
    off_nadir = math.degrees(math.atan2(nearest, p.scenario.start_alt_m))
    half_diag = math.degrees(math.atan2(math.hypot(cam.width / 2, cam.height / 2), cam.fx))
    assert off_nadir > half_diag + 3, (off_nadir, half_diag)
    r = fly(p, binary, tmp_path, 0, FlyOptions())
    print({k: r.get(k) for k in ("failed", "touchdown", "landing_time_s", "gimbal", "wall_s")})
    print({k: v for k, v in r["vision"].items() if k != "target_error"})
    assert r["failed"] is None
    assert r["touchdown"]["error_m"] <= 0.15
    v = r["vision"]
    assert r["gimbal"]["set_attitude"] > 100 and r["gimbal"]["error"] is None  # ArduPilot drove the gimbal
    assert v["gimbal"]["commands"] > 50
    # The camera's rotation at capture (the relayed gimbal attitude and the EKF's) against the render's, on
    # the frames whose pose the loop used (those taken while the gimbal slewed are gated).
    used = v["gimbal"]["mount_error_used_deg"]
    assert used["n"] > 200 and used["median"] <= 0.5 and used["p95"] <= 1.0
    # the gimbal's relayed attitude alone against the simulated gimbal's truth at capture
    gim = v["gimbal"]["gimbal_error_used_deg"]
    assert gim["median"] <= 0.3 and gim["p95"] <= 0.6
    assert v["streams"]["reached_s"]["GIMBAL_DEVICE_ATTITUDE_STATUS"] <= 2.0
    assert v["target_error_m"]["median"] < 0.1


def test_the_deck_moves_with_the_ships_reports():
    """padpose.sitl.ship: the pad's position between the ship's 5 Hz reports is interpolated (and carried on
    with the ship's velocity up to 0.5 s past the last), its yaw follows the ship's heading, and the camera's
    pose over the deck is the fixed pad's at that point."""
    from padpose.sitl.autopilot import TruthSample
    from padpose.sitl.ship import DeckSite, ShipTruth

    ship = ShipTruth()
    lat0, lon0 = -35.36, 149.16
    for k in range(6):  # 1.5 m/s north-east, heading 45 deg turning 1 deg/s
        t = 100.0 + 0.2 * k
        lat, lon = offset_latlon(lat0, lon0, 1.5 * 0.2 * k / math.sqrt(2), 1.5 * 0.2 * k / math.sqrt(2))
        ship.samples.append((t, lat, lon, 45.0 + 0.2 * k, 1.5 / math.sqrt(2), 1.5 / math.sqrt(2)))
    for t in (100.1, 100.5, 101.2, 101.4):  # between reports, and 0.2-0.4 s past the last
        lat, lon, hdg, vn, ve = ship.at(t)
        ne = ne_offset_m(lat0, lon0, lat, lon)
        assert ne == pytest.approx([1.5 * (t - 100) / math.sqrt(2)] * 2, abs=1e-3)
        assert hdg == pytest.approx(45.0 + min(t - 100.0, 1.0), abs=1e-6)
    assert ship.at(99.0) is None and ship.at(102.0) is None
    deck = DeckSite(ship, 584.0, yaw_offset_deg=30.0)
    s = TruthSample(100.5, *offset_latlon(lat0, lon0, 2.0, -1.0), 594.0, 0.02, -0.01, 1.0, 1.5, 0.0, 0.3)
    site = deck.at(100.5)
    assert site.yaw_deg == pytest.approx(45.0 + 0.5 + 30.0)
    R, C = deck.camera_pose(s)
    R2, C2 = PadSite(site.lat, site.lon, 584.0, site.yaw_deg).camera_pose(s)
    assert np.allclose(R, R2) and np.allclose(C, C2) and C[2] == pytest.approx(10.0)


def test_closed_loop_landing_on_a_moving_deck(tmp_path):
    """The pad on SITL's ship sailing at 1-2 m/s: the vehicle follows it, LANDs with AC_PrecLand's
    moving-target option on padpose's targets, and touches down on the pad, on the deck."""
    binary = _sitl_or_skip()
    from padpose.sitl.landing import FlyOptions, fly

    p = plan(SCENARIOS["moving-deck"], "padpose", 3)
    assert 1.0 <= p.params["SIM_SHIP_SPEED"] <= 2.0 and p.params["PLND_OPTIONS"] == 1
    r = fly(p, binary, tmp_path, 0, FlyOptions())
    print({k: r.get(k) for k in ("failed", "touchdown", "on_deck", "ship_speed_m_s", "landing_time_s", "wall_s")})
    print({k: v for k, v in r["vision"].items() if k != "target_error"})
    assert r["failed"] is None
    assert r["on_deck"] is True
    # The 10-run campaign (README): 0.046 m median, 0.078 m at most; the last target at 0.2-0.3 m of camera height
    # (the inner lines and the range once the pad overfills the view).
    assert r["touchdown"]["error_m"] <= 0.15
    assert r["vision"]["last_target_height_m"] <= 0.5
    assert "PrecLand: Init Complete" in r["precland_status"]
    assert r["vision"]["sent"] > 100 and r["vision"]["target_error_m"]["median"] < 0.1
