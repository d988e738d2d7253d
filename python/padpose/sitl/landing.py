"""One closed-loop landing against ArduPilot SITL.

:func:`fly` starts SITL from a clean state (``--wipe``) with the plan's parameters, takes off in GUIDED,
flies to the start point (``start_offset_m`` from where GPS says the pad is), and for the ``padpose``
baseline starts the camera (:class:`padpose.sitl.camera.SimCamera`, rendered from SITL's true state) and
**padpose's own flight loop** (``padpose.loop.FlightLoop``, the one ``padpose run`` flies: detector,
tracker, corners, pose with the autopilot's ATTITUDE as prior, filter, gates) on SITL's companion port.
Once targets have flowed for ``targets_before_land_s`` (ArduPilot's estimator needs about 2 s) it switches to
LAND and waits for the vehicle to land and disarm. The touchdown error is the horizontal distance from
the vehicle's true position at disarm (SIM_STATE) to the pad's true centre.

The boot and the climb run sped up (``boot_speedup``, SITL's ``SIM_SPEEDUP``); a landing with the camera
runs at 1x from the start point on, so the loop's clock (the wall clock, mapped to the autopilot's by
TIMESYNC) is the simulator's.
"""
from __future__ import annotations

import math
import shutil
import statistics
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .autopilot import GroundStation, Sitl, SitlError, SitlOptions, free_instance, ne_offset_m, offset_latlon
from .scenarios import LandingPlan

MSG_SIM_STATE, MSG_GLOBAL_POSITION_INT, MSG_SYS_STATUS, MSG_SYSTEM_TIME = 108, 33, 1, 2


@dataclass
class FlyOptions:
    boot_speedup: float = 10.0          # SIM_SPEEDUP while booting and climbing (and the whole landing without a camera)
    baseline_speedup: float = 10.0      # SIM_SPEEDUP of the LAND itself for the baselines that need no camera
    fps: float = 20.0                   # the camera's frame rate
    latency_s: float = 0.04             # capture to delivery of a frame
    targets_before_land_s: float = 3.0  # targets sent for this long before LAND
    wait_targets_s: float = 20.0        # at most this long waiting for them
    land_timeout_s: float = 150.0       # sim seconds from LAND to disarm before the landing counts as failed
    connect_timeout_s: float = 30.0
    ground_seed: int | None = None      # the procedural ground's seed (default: the landing's seed)
    save_frames: str = "none"           # the flight log's frames: none, jpg, png or video
    video: bool = False                 # write landing_<i>_annotated.avi (the camera's frames, annotated)
    keep_sitl_dir: bool = False
    sitl_cpus: tuple | None = None      # pin SITL to these CPUs (padpose sitl --pin)
    work_root: Path | None = None       # where SITL's own folder goes (default: the system's temporary folder)
    ship_port_wait_s: float = 300.0     # a moving deck waits this long for TCP 5762 while another ship landing holds it


class _Recorder:
    """The flight loop's log: forwards to a FlightLog, keeps every record for the landing's report, and
    optionally hands each frame with its record to an annotated video (on a thread of its own)."""

    def __init__(self, log, video=None):
        self.log = log
        self.records: list[dict] = []
        self.events: list[dict] = []
        self.video = video

    def record(self, rec, image=None):
        self.records.append(rec)
        if self.log is not None:
            self.log.record(rec, image)
        if self.video is not None and image is not None:
            self.video.put(rec, image)

    def event(self, what, **kw):
        self.events.append({"t": time.time(), "event": what, **kw})
        if self.log is not None:
            self.log.event(what, **kw)

    def close(self):
        if self.log is not None:
            self.log.close()
        if self.video is not None:
            self.video.close()


class _AnnotatedVideo:
    """Frames with the loop's box, corners and decision and the true height drawn on them, as MJPG."""

    def __init__(self, path: Path, fps: float, truth: dict):
        import queue

        self.path = path
        self.truth = truth
        self.fps = fps
        self.q: queue.Queue = queue.Queue(maxsize=64)
        self.writer = None
        self.thread = threading.Thread(target=self._run, name="padpose-sitl-video", daemon=True)
        self.thread.start()

    def put(self, rec, image):
        try:
            self.q.put_nowait((rec, image))
        except Exception:  # noqa: BLE001 - a full queue drops a video frame, never a flight-loop frame
            pass

    def _run(self):
        from ..eval import plot
        from ..sim.trajectory import FrameWriter

        while True:
            item = self.q.get()
            if item is None:
                break
            rec, img = item
            out = np.array(img, copy=True)
            if self.writer is None:
                self.writer = FrameWriter(self.path, self.fps, out.shape[1], out.shape[0])
            b = (rec.get("box") or {}).get("box")
            if b:
                plot.box(out, b, (0, 255, 255) if (rec.get("box") or {}).get("source") == "detector" else (255, 160, 0))
            if rec.get("corners"):
                plot.polyline(out, np.asarray(rec["corners"]), (0, 255, 0), thickness=1, closed=True)
            tr = self.truth.get(rec["index"], {})
            what = "SENT" if rec.get("sent") else ((rec.get("gates") or ["-"])[0][:40].upper())
            plot.text(out, f"TRUE H {tr.get('height_m', float('nan')):5.2f} M", 6, 6, (255, 255, 255), bg=(0, 0, 0))
            plot.text(out, what, 6, 18, (0, 255, 0) if rec.get("sent") else (0, 0, 255), bg=(0, 0, 0))
            self.writer.write(out)

    def close(self):
        self.q.put(None)
        self.thread.join(timeout=30)
        if self.writer is not None:
            self.writer.close()


def _wait_hover(gcs: GroundStation, lat: float, lon: float, alt_rel: float, home_alt: float, timeout_s: float) -> bool:
    """Until the vehicle (its EKF, as a GCS sees it) is within 0.3 m of the point and nearly still."""
    def there():
        g = gcs.gpi
        if g is None:
            return False
        ne = ne_offset_m(lat, lon, g.lat * 1e-7, g.lon * 1e-7)
        speed = math.sqrt(g.vx ** 2 + g.vy ** 2 + g.vz ** 2) * 0.01
        return float(np.hypot(*ne)) < 0.3 and abs(g.relative_alt * 1e-3 - alt_rel) < 0.5 and speed < 0.25
    return gcs.wait(there, timeout_s, poll_s=0.1)


def _track(gcs: GroundStation, plan: LandingPlan, t_land: float, t_down: float, speed: float, hz: float = 5.0,
           pad_at=None) -> list:
    """The vehicle's true path from 2 s before LAND to touchdown (local times) at ``hz`` of sim time: rows
    of (sim seconds from LAND, north and east of the pad m, height above the pad m)."""
    with gcs._truth_lock:  # noqa: SLF001 - the ground station's own history
        samples = [s for s in gcs.truth if t_land - 2.0 / speed <= s.t <= t_down]
    out, last = [], -1e9
    for s in samples:
        sim_t = (s.t - t_land) * speed
        if sim_t - last < 1.0 / hz:
            continue
        last = sim_t
        pad = pad_at(s.t) if pad_at is not None else (plan.pad_lat, plan.pad_lon)
        if pad is None:
            continue
        ne = ne_offset_m(pad[0], pad[1], s.lat, s.lon)
        out.append([round(sim_t, 3), round(float(ne[0]), 4), round(float(ne[1]), 4), round(s.alt - plan.home[2], 3)])
    return out


class _Contact:
    """Whether the vehicle has rested on the ground or deck for ``hold_s`` (local seconds): its true height
    above ``ground_alt`` under 0.15 m and its sink rate under 0.15 m/s; ``since``: when that began."""

    def __init__(self, gcs: GroundStation, ground_alt: float, hold_s: float):
        self.gcs, self.ground_alt, self.hold_s = gcs, ground_alt, hold_s
        self.since: float | None = None

    def __call__(self) -> bool:
        s = self.gcs.latest_truth()
        if s is None:
            return False
        if s.alt - self.ground_alt < 0.15 and abs(s.vd) < 0.15:
            if self.since is None:
                self.since = s.t
            return s.t - self.since >= self.hold_s
        self.since = None
        return False


class _ShipFollower:
    """Keeps the vehicle (GUIDED) at ``offset_ne`` metres from SITL's ship, matching its velocity: a position
    and velocity target 20 times a second (wall clock) until stopped."""

    def __init__(self, gcs: GroundStation, ship, offset_ne, alt_rel_m: float):
        self.gcs, self.ship = gcs, ship
        self.offset = np.asarray(offset_ne, float)
        self.alt = float(alt_rel_m)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="padpose-sitl-follow", daemon=True)

    def start(self):
        self.thread.start()

    def stop(self):
        self._stop.set()
        if self.thread.is_alive() and threading.current_thread() is not self.thread:
            self.thread.join(timeout=2)

    def _point(self, t):
        st = self.ship.at(t)
        if st is None:
            return None
        lat, lon = offset_latlon(st[0], st[1], *self.offset)
        return lat, lon, st[3], st[4]

    def _run(self):
        mav = self.gcs.mav
        mask = 0b110111000000  # position and velocity; no acceleration, yaw or yaw rate
        while not self._stop.is_set():
            p = self._point(time.time())
            if p is not None:
                try:
                    self.gcs.conn.mav.set_position_target_global_int_send(
                        0, 1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask, int(round(p[0] * 1e7)),
                        int(round(p[1] * 1e7)), self.alt, p[2], p[3], 0, 0, 0, 0, 0, 0)
                except Exception:  # noqa: BLE001 - the link closed: the landing reports it
                    return
            self._stop.wait(0.05)

    def wait_settled(self, timeout_s: float) -> bool:
        """Until the vehicle's true position is within 0.5 m of its place beside the ship, at the ship's speed
        (within 0.3 m/s), and 1 m of the height."""
        def settled():
            s = self.gcs.latest_truth()
            p = self._point(time.time())
            g = self.gcs.gpi
            if s is None or p is None or g is None:
                return False
            d = float(np.hypot(*ne_offset_m(p[0], p[1], s.lat, s.lon)))
            dv = math.hypot(s.vn - p[2], s.ve - p[3])
            return d < 0.5 and dv < 0.3 and abs(g.relative_alt * 1e-3 - self.alt) < 1.0
        return self.gcs.wait(settled, timeout_s, poll_s=0.1)


def fly(plan: LandingPlan, binary: Path, out_dir: Path, index: int, opts: FlyOptions | None = None,
        progress=None) -> dict:
    """Flies one landing; returns its report (also written to ``out_dir/landing_<index>.json`` by the
    campaign). A landing that cannot be flown (SITL dies, refuses, times out) has ``failed`` set and no
    touchdown; it never raises for that."""
    opts = opts or FlyOptions()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda *_: None)
    home_lat, home_lon, home_alt, _ = plan.home
    pad_lat, pad_lon = plan.pad_lat, plan.pad_lon
    start_lat, start_lon = offset_latlon(home_lat, home_lon, *plan.start_ne_m)
    report: dict = {
        "index": index, "scenario": plan.scenario.name, "baseline": plan.baseline, "seed": plan.seed,
        "pad": {"lat": pad_lat, "lon": pad_lon, "alt_m": home_alt, "yaw_deg": plan.pad_yaw_deg,
                "touchdown_m": list(plan.touchdown_xy), "touchdown_lat": plan.touchdown_lat,
                "touchdown_lon": plan.touchdown_lon,
                "ned_from_home_m": [float(plan.pad_ne_m[0]), float(plan.pad_ne_m[1]), 0.0],
                "preset": plan.scenario.pad},
        "gps_error_ne_m": [float(v) for v in plan.gps_error_ne_m],
        "start_ne_from_home_m": [float(v) for v in plan.start_ne_m],
        "start_alt_m": plan.scenario.start_alt_m, "params": plan.params, "failed": None,
    }
    tmp = Path(tempfile.mkdtemp(prefix="padpose-sitl-", dir=opts.work_root))
    ship = deck = None
    if plan.scenario.ship_speed_m_s[1] > 0:
        from .ship import DeckSite, ShipTruth

        ship = ShipTruth()
        deck = DeckSite(ship, home_alt, plan.pad_yaw_deg)
    # Instance 0's SERIAL1 is TCP 5762, where SITL's ship reports: a ship landing never uses instance 0.
    inst = free_instance(max(1, int(plan.seed) % 50) if ship is not None else int(plan.seed) % 50)
    sitl = Sitl(SitlOptions(binary=Path(binary), workdir=tmp, home=plan.home, speedup=opts.boot_speedup,
                            instance=inst, params=plan.params, cpus=opts.sitl_cpus))
    gcs = GroundStation(sitl.gcs_port, tlog=out_dir / f"landing_{index}.tlog", sitl=sitl)
    vision = None
    gim = None
    follow = None
    t_land = None
    t_wall0 = time.time()
    try:
        if ship is not None:
            ship.start(wait_s=opts.ship_port_wait_s, progress=say)
        sitl.start()
        say("boot")
        gcs.connect(opts.connect_timeout_s)
        # AC_PrecLand reads PLND_TYPE, and the rangefinder its type, when they start: both set and stored,
        # then a restart (SITL's README), for every baseline alike.
        for k, v in plan.params.items():
            if k.startswith(("PLND_", "RNGFND")):
                gcs.set_param(k, v)
        say("reboot")
        gcs.reboot(opts.connect_timeout_s)
        if plan.scenario.gimbal:
            from .gimbal import SimGimbal

            def true_yaw():
                s = gcs.latest_truth()
                return s.yaw if s is not None else 0.0
            gim = SimGimbal(sitl.companion_port + 1, vehicle_yaw=true_yaw, seed=plan.seed).start(opts.connect_timeout_s)
        for mid, hz in ((MSG_SIM_STATE, 50), (MSG_GLOBAL_POSITION_INT, 10), (MSG_SYS_STATUS, 2), (MSG_SYSTEM_TIME, 5)):
            gcs.request_interval(mid, hz)
        gcs.arm(timeout_s=120.0 / max(1.0, opts.boot_speedup) + 60.0)
        say("take-off")
        alt = plan.scenario.start_alt_m
        gcs.takeoff(alt)
        if not gcs.wait(lambda: gcs.gpi is not None and gcs.gpi.relative_alt * 1e-3 > alt - 1.0, 120.0):
            raise SitlError(f"the take-off to {alt:g} m did not finish")
        if ship is not None:
            say("following the ship")
            follow = _ShipFollower(gcs, ship, plan.start_ne_m, alt)
            follow.start()
            if not follow.wait_settled(120.0):
                raise SitlError("the vehicle did not settle beside the ship")
        else:
            say("to the start point")
            gcs.goto(start_lat, start_lon, alt)
            if not _wait_hover(gcs, start_lat, start_lon, alt, home_alt, 120.0):
                raise SitlError("the vehicle did not settle at the start point")
        if plan.baseline == "padpose":
            gcs.set_param("SIM_SPEEDUP", 1.0)
            time.sleep(0.5)
            say("camera on")
            vision = _Vision(plan, gcs, sitl.companion_port, out_dir, index, opts, gimbal=gim, deck=deck)
            vision.start()
            t_first = vision.wait_first_target(opts.wait_targets_s)
            if t_first is None:
                report["warning"] = f"no target sent in {opts.wait_targets_s:g} s before LAND"
            else:
                gcs.wait(lambda: time.time() >= t_first + opts.targets_before_land_s, opts.targets_before_land_s + 1)
        elif opts.baseline_speedup != opts.boot_speedup:
            gcs.set_param("SIM_SPEEDUP", opts.baseline_speedup)
        say("LAND")
        t_land = time.time()
        boot_land = gcs.boot_ms
        gcs.set_mode("LAND")
        if follow is not None:
            follow.stop()
        speed = 1.0 if plan.baseline == "padpose" else opts.baseline_speedup
        if deck is None:
            if not gcs.wait(lambda: not gcs.armed, opts.land_timeout_s / speed, poll_s=0.1):
                raise SitlError(f"no touchdown (still armed) {opts.land_timeout_s:g} s after LAND")
            t_down = time.time()
        else:
            # On a moving deck ArduPilot's land detector does not finish (the position controller keeps
            # working against the deck that carries the vehicle), so the touchdown is the contact: the
            # vehicle resting on the deck (its true height within 0.15 m, sinking under 0.15 m/s) for 0.5 s of
            # sim time. The landing then ends with a disarm, as the pilot's would.
            contact = _Contact(gcs, home_alt, 0.5 / speed)
            if not gcs.wait(lambda: not gcs.armed or contact(), opts.land_timeout_s / speed, poll_s=0.05):
                raise SitlError(f"no touchdown on the deck {opts.land_timeout_s:g} s after LAND")
            t_down = contact.since or time.time()
            gcs.command(gcs.mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196, timeout_s=2.0, tries=2)
        boot_down = gcs.boot_ms
        pad_at = None
        if deck is not None:
            def pad_at(t):
                site = deck.at(t)
                return None if site is None else (site.lat, site.lon)
        report["track"] = _track(gcs, plan, t_land, t_down, speed, pad_at=pad_at)
        s = gcs.truth_at(t_down) or gcs.latest_truth()
        if deck is not None:  # from where the pad is on the ship at touchdown
            where = pad_at(s.t) or pad_at(t_down)
            if where is None:
                raise SitlError("no report from SITL's ship at touchdown")
            ne = miss = ne_offset_m(where[0], where[1], s.lat, s.lon)
            report["on_deck"] = bool(np.hypot(*ne) <= plan.params.get("SIM_SHIP_DSIZE", 5.0))
            report["ship_speed_m_s"] = plan.params["SIM_SHIP_SPEED"]
        else:
            ne = ne_offset_m(pad_lat, pad_lon, s.lat, s.lon)
            miss = ne_offset_m(plan.touchdown_lat, plan.touchdown_lon, s.lat, s.lon)  # from the point to land on
        report["touchdown"] = {"lat": s.lat, "lon": s.lon, "alt_m": s.alt, "ne_from_pad_m": [float(ne[0]), float(ne[1])],
                               "error_m": float(np.hypot(*miss))}
        report["landing_time_s"] = (boot_down - boot_land) * 1e-3 if boot_land and boot_down else (t_down - t_land) * speed
        texts = [t for _, _, t in gcs.statustexts]
        report["precland_status"] = [t for t in texts if t.startswith("PrecLand")]
    except SitlError as exc:
        report["failed"] = str(exc)
    except Exception as exc:  # noqa: BLE001 - one landing must never end the campaign
        report["failed"] = f"internal error: {type(exc).__name__}: {exc}"
    finally:
        if vision is not None:
            report["vision"] = vision.stop(t_land)
        if gim is not None:
            report["gimbal"] = {**gim.counts, "error": gim.error}
            gim.stop()
        if follow is not None:
            follow.stop()
        if ship is not None:
            ship.stop()
        gcs.close()
        sitl.stop()
        report["wall_s"] = round(time.time() - t_wall0, 1)
        if report["failed"] and (tmp / "sitl.log").exists():  # what SITL printed, kept beside the report
            shutil.copy(tmp / "sitl.log", out_dir / f"landing_{index}_sitl.log")
            report["failed"] = report["failed"].replace(str(tmp / "sitl.log"), str(out_dir / f"landing_{index}_sitl.log"))
        if opts.keep_sitl_dir:
            report["sitl_dir"] = str(tmp)
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    return report


class _Vision:
    """The camera and padpose's flight loop, on a thread of their own."""

    def __init__(self, plan: LandingPlan, gcs: GroundStation, port: int, out_dir: Path, index: int, opts: FlyOptions,
                 gimbal=None, deck=None):
        import padpose
        from padpose import config as config_mod
        from padpose.cmd_run import open_link
        from padpose.flightlog import FlightLog
        from padpose.loop import FlightLoop
        from padpose.sim.plane import PlaneCamera, PlaneScene
        from padpose.sim.render import Ground

        from .camera import PadSite, SimCamera

        self.plan = plan
        self.gcs = gcs
        self.site = deck if deck is not None else PadSite(plan.pad_lat, plan.pad_lon, plan.home[2], plan.pad_yaw_deg)
        self.camera = padpose.camera_preset("rpi_v2_640x480")
        from padpose.resources import load_pad_arg

        self.pad = load_pad_arg(plan.scenario.pad)  # a preset or a pad file (any kind)
        self.pad.touchdown_m = list(plan.touchdown_xy)
        seed = plan.seed if opts.ground_seed is None else opts.ground_seed
        scene = PlaneScene(self.pad, Ground("procedural", seed=seed), seed=seed)
        self.gimbal = gimbal
        mount_at = None
        if gimbal is not None:
            from .gimbal import true_mount

            def mount_at(s):
                g = gimbal.truth_at(s.t)
                return None if g is None else true_mount((s.roll, s.pitch, s.yaw), g)
        self.source = SimCamera(gcs, self.site, PlaneCamera(self.camera, scene), fps=opts.fps,
                                latency_s=opts.latency_s, seed=plan.seed, mount_at=mount_at)
        self.cfg = config_mod.validate({
            "mavlink.url": f"tcp:127.0.0.1:{port}", "mavlink.autopilot": "ardupilot",
            "camera": "rpi_v2_640x480", "pad": plan.scenario.pad,
            "activation.mode": "gps_or_mode", "activation.land_at": [plan.pad_lat, plan.pad_lon],
            "activation.within_m": max(15.0, plan.scenario.start_offset_m + 10.0), "print_every": 0, "log.save_frames": opts.save_frames,
            **({"gimbal.enabled": True, "gimbal.point": "track"} if gimbal is not None else {}),
            # A marker or template pad: the bundled detector knows the quadrant pad only; the whole frame is searched.
            **({"detector.model": "whole-frame"} if self.pad.kind != padpose._core.PadKind.quadrant else {}),
            **({"activation.mode": "always", "activation.land_at": None, "filter.pad_moves": True}
               if deck is not None else {})})
        folder = out_dir / f"landing_{index}_log"
        if folder.exists():
            shutil.rmtree(folder)
        video = _AnnotatedVideo(out_dir / f"landing_{index}_annotated.avi", opts.fps, self.source.truth) \
            if opts.video else None
        self.rec = _Recorder(FlightLog(folder, meta={"config": self.cfg, "plan": {"scenario": plan.scenario.name,
                                                                                  "seed": plan.seed}},
                                       save_frames=opts.save_frames), video)
        self.link = open_link(self.cfg, self.rec)
        self.loop = FlightLoop(self.cfg, self.source, self.camera, self.pad, link=self.link, log=self.rec)
        self.thread = threading.Thread(target=self._run, name="padpose-sitl-vision", daemon=True)
        self.error = None

    def _run(self):
        try:
            self.loop.run()
        except Exception as exc:  # noqa: BLE001
            self.error = f"{type(exc).__name__}: {exc}"

    def start(self):
        self.thread.start()

    def wait_first_target(self, timeout_s: float) -> float | None:
        end = time.time() + timeout_s
        while time.time() < end:
            for r in self.rec.records:
                if r.get("sent"):
                    return float(r.get("t_send", time.time()))
            if self.error:
                raise SitlError(f"the flight loop stopped: {self.error}")
            time.sleep(0.05)
        return None

    def stop(self, t_land: float | None) -> dict:
        self.source.close()
        self.thread.join(timeout=10)
        self.link.close()
        rates = self.link.streams.summary()
        self.rec.close()
        return self.summary(rates, t_land)

    def target_error(self, rec) -> float | None:
        """How far the target sent in ``rec`` (body FRD, the instant it describes) is from the truth then, m."""
        s = self.gcs.truth_at(rec["t_ref"])
        if s is None:
            return None
        mount = self.source.mount_for(s)
        if mount is None or (hasattr(self.site, "at") and self.site.at(s.t) is None):
            return None
        R, C = self.site.camera_pose(s, mount)
        body = mount @ (-np.asarray(R).T @ np.asarray(C))
        sent = np.array([rec["sent"]["x"], rec["sent"]["y"], rec["sent"]["z"]])
        return float(np.linalg.norm(sent - body))

    def summary(self, rates, t_land: float | None) -> dict:
        recs = self.rec.records
        truth = self.source.truth
        sent = [r for r in recs if r.get("sent")]
        terr = [(r["t_ref"], self.target_error(r)) for r in sent if "t_ref" in r]
        terr = [(t, e) for t, e in terr if e is not None]
        lat = [r["t_send"] - r["t_capture"] for r in sent if "t_send" in r]
        heights = [truth[r["index"]]["height_m"] for r in sent if r["index"] in truth]
        # Position error of each accepted pose against the truth at its capture: the pad in the camera frame.
        perr = []
        for r in recs:
            p = r.get("pose")
            tr = truth.get(r["index"])
            if p and tr and p.get("t_cam_pad"):
                e = np.asarray(p["t_cam_pad"]) - np.asarray(tr["t_cam_pad"])
                perr.append(float(np.linalg.norm(e[:2]) / max(tr["height_m"], 1e-3)))
        stats = self.loop.stats
        gimbal = None
        if self.gimbal is not None:
            from padpose.gimbal import angle_between, camera_mount
            from padpose.targets import rotation_zyx

            # The camera's rotation the loop used (the gimbal's reported attitude and the autopilot's, at
            # capture) against the one the frame was rendered with.
            def stats_of(e):
                return {"median": round(statistics.median(e), 3), "p95": round(float(np.percentile(e, 95)), 3),
                        "max": round(max(e), 3), "n": len(e)} if e else None
            from padpose.gimbal import euler_to_quat, quat_to_matrix

            errs, used_errs, gim_errs = [], [], []
            for r in recs:
                tr = truth.get(r["index"])
                a = r.get("attitude")
                g_true = self.gimbal.truth_at(r["t_capture"]) if r.get("gimbal_q") else None
                if g_true is not None and r.get("pose"):
                    # the gimbal's own attitude (horizon and nose frame) at capture against its truth
                    gim_errs.append(angle_between(quat_to_matrix(r["gimbal_q"]), quat_to_matrix(euler_to_quat(*g_true))))
                if tr and a and r.get("gimbal_q"):
                    used = camera_mount(rotation_zyx(a["yaw"], a["pitch"], a["roll"]), r["gimbal_q"])
                    errs.append(angle_between(used, tr["mount"]))
                    if r.get("pose") and not any(g.startswith("gimbal slewing") for g in r.get("gates") or []):
                        used_errs.append(errs[-1])
            # every frame with a gimbal attitude, and the frames whose pose the loop used
            gimbal = {"commands": stats.gimbal_commands, "mount_error_deg": stats_of(errs),
                      "mount_error_used_deg": stats_of(used_errs), "gimbal_error_used_deg": stats_of(gim_errs)}
        return {
            "gimbal": gimbal,
            "frames": stats.frames, "sent": stats.sent, "gated": stats.gated, "inactive": stats.inactive,
            "reasons": stats.reasons, "loop_error": self.error, "camera_error": self.source.error,
            "frames_dropped": self.source.stats.missing,
            "last_target_height_m": min(heights) if heights else None,
            "latency_ms": {"median": round(1e3 * statistics.median(lat), 1), "p95": round(1e3 * float(np.percentile(lat, 95)), 1)}
            if lat else None,
            "lateral_error_pct_of_height": {"median": round(100 * statistics.median(perr), 3),
                                            "p95": round(100 * float(np.percentile(perr, 95)), 3)} if perr else None,
            "render_ms_median": round(statistics.median(self.source.render_ms), 1) if self.source.render_ms else None,
            "fps": round(stats.frames / max(1e-3, (recs[-1]["t_capture"] - recs[0]["t_capture"])), 1) if len(recs) > 1 else None,
            "streams": rates, "tracker": dict(self.loop.tracker.stats) if self.loop.tracker is not None else None,
            "target_error_m": {"median": round(statistics.median([e for _, e in terr]), 4),
                               "p95": round(float(np.percentile([e for _, e in terr], 95)), 4)} if terr else None,
            # (seconds from LAND, error m) of every target sent, for the plots
            "target_error": [[round(t - (t_land or recs[0]["t_capture"]), 3), round(e, 4)] for t, e in terr],
        }


__all__ = ["FlyOptions", "fly"]
