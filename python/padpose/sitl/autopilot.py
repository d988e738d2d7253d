"""A real ArduPilot Copter SITL process, and the ground station's link to it.

:class:`Sitl` starts the ``arducopter`` binary (ArduPilot's software-in-the-loop build: the real
AC_PrecLand, EKF3, position controller and LAND mode with its own multicopter physics) in a folder of its
own, with the defaults file the binary comes with plus the scenario's parameters, and stops it.

:class:`GroundStation` is the operator's side on SITL's SERIAL0 (TCP 5760 + 10 x instance; SITL waits for
it before the simulation starts): it writes every message SITL sends into a tlog (pymavlink's format:
8-byte big-endian microseconds, then the raw packet), keeps SITL's true state (SIM_STATE) with the local
time it arrived, the HEARTBEAT's mode and armed flag, and every STATUSTEXT, and flies the mission:
parameters, mode changes, arming, take-off and a position target. padpose's flight loop talks to SITL on
its own port (SERIAL1), as a companion computer does on a real vehicle.
"""
from __future__ import annotations

import math
import os
import socket
import struct
import subprocess
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .threads import close_quietly, start_thread, stop_thread

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported anywhere

COPTER_MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9,
                "BRAKE": 17}
EARTH_M_PER_DEG = 111319.5  # ArduPilot's LOCATION_SCALING_FACTOR (0.011131884502145034 m per 1e-7 degree)


class SitlError(RuntimeError):
    """SITL could not be started, stopped answering, or refused the mission."""


def find_sitl(path: str | None = None) -> Path:
    """The SITL binary: ``path``, else ``$PADPOSE_SITL``, else ``shared/sitl/arducopter`` beside a folder
    above this file (the source tree and a build tree sit under the project's root, beside ``shared/``).
    Raises SitlError saying what is wrong."""
    cand = path or os.environ.get("PADPOSE_SITL")
    if cand is None:
        d = Path(__file__).resolve().parent
        for parent in [d, *d.parents]:
            p = parent / "shared" / "sitl" / "arducopter"
            if p.exists():
                cand = str(p)
                break
    if cand is None:
        raise SitlError("no ArduPilot SITL binary: pass --sitl PATH (an arducopter SITL build) or set PADPOSE_SITL")
    p = Path(cand)
    if not p.is_file():
        raise SitlError(f"SITL binary {p}: not found")
    if not os.access(p, os.X_OK):
        raise SitlError(f"SITL binary {p}: not executable (chmod +x it)")
    return p


def ports_free(instance: int) -> bool:
    for port in range(5760 + 10 * instance, 5764 + 10 * instance):
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        finally:
            s.close()
    return True


def free_instance(start: int = 0) -> int:
    """An instance number whose four TCP ports (5760 + 10 N ... 5763 + 10 N) are free."""
    for inst in range(start, start + 200):
        if ports_free(inst):
            return inst
    raise SitlError("no free SITL instance ports between 5760 and 7760")


@dataclass
class SitlOptions:
    binary: Path
    workdir: Path
    home: tuple[float, float, float, float] = (-35.363261, 149.165230, 584.0, 0.0)  # lat, lon, alt m, yaw deg
    speedup: float = 1.0
    instance: int = 0
    params: dict = field(default_factory=dict)   # written to a defaults file read after the binary's own
    defaults: Path | None = None                  # the binary's copter.parm (default: beside the binary)
    cpus: tuple | None = None                     # CPU numbers to pin the process to (None: any)


class Sitl:
    """One arducopter process; ``with Sitl(opts) as sitl: ...`` stops it on the way out."""

    def __init__(self, opts: SitlOptions):
        """A fresh ``workdir`` is a clean state: SITL keeps its parameters in ``workdir/eeprom.bin``."""
        self.opts = opts
        self.proc: subprocess.Popen | None = None
        opts.workdir.mkdir(parents=True, exist_ok=True)
        base = opts.defaults or (opts.binary.parent / "copter.parm")
        if not base.exists():
            raise SitlError(f"SITL defaults file {base}: not found (copter.parm comes with the binary)")
        self.parm = opts.workdir / "padpose.parm"
        self.parm.write_text("".join(f"{k} {v:.9g}\n" for k, v in opts.params.items()))
        lat, lon, alt, yaw = opts.home
        self.cmd = [str(opts.binary), "--model", "+", "--speedup", f"{opts.speedup:g}",
                    "--defaults", f"{base},{self.parm}", "-I", str(opts.instance),
                    "--home", f"{lat:.8f},{lon:.8f},{alt:.2f},{yaw:.1f}"]
        self.gcs_port = 5760 + 10 * opts.instance
        self.companion_port = 5762 + 10 * opts.instance

    def start(self) -> "Sitl":
        self.log = open(self.opts.workdir / "sitl.log", "wb")
        try:
            cpus = self.opts.cpus
            self.proc = subprocess.Popen(self.cmd, cwd=self.opts.workdir, stdout=self.log, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL,
                                         preexec_fn=(lambda: os.sched_setaffinity(0, set(cpus))) if cpus else None)
        except OSError as exc:
            raise SitlError(f"SITL {self.opts.binary} could not be started: {exc}") from exc
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        if getattr(self, "log", None) is not None:
            self.log.close()
            self.log = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


@dataclass
class TruthSample:
    t: float        # local (Unix) time it arrived
    lat: float      # degrees
    lon: float
    alt: float      # m above mean sea level
    roll: float     # rad
    pitch: float
    yaw: float
    vn: float       # m/s
    ve: float
    vd: float


class GroundStation:
    """The operator's MAVLink link to SITL (see the module docstring). ``connect()`` waits for it."""

    def __init__(self, port: int, tlog: Path | None = None, sitl: Sitl | None = None):
        self.port = port
        self.sitl = sitl
        self.tlog_path = tlog
        self._tlog = None
        self.conn = None
        self.truth: deque[TruthSample] = deque(maxlen=30000)
        self._truth_lock = threading.Lock()
        self.statustexts: list[tuple[float, int, str]] = []
        self.mode = ""
        self.armed = False
        self.heartbeats = 0
        self.sys_status = None
        self.gpi = None          # the latest GLOBAL_POSITION_INT (the EKF's position, as a GCS sees it)
        self.boot_ms = 0         # the autopilot's clock, from its latest SYSTEM_TIME
        self.params: dict[str, float] = {}
        self.acks: deque = deque(maxlen=100)
        self.last_rx = 0.0
        self.counts: dict[str, int] = {}
        self._stop = threading.Event()
        self._thread = None
        self._cond = threading.Condition()
        self.closed = False      # SITL closed the connection (a restart, or it died)

    # ------------------------------------------------------------------ link
    def connect(self, timeout_s: float = 30.0) -> None:
        from pymavlink import mavutil  # noqa: PLC0415

        self.mav = mavutil.mavlink
        end = time.monotonic() + timeout_s
        last_err = None
        while time.monotonic() < end:
            if self.sitl is not None and not self.sitl.alive():
                raise SitlError(f"SITL exited (code {self.sitl.proc.returncode}) before it took a connection; "
                                f"see {self.sitl.opts.workdir / 'sitl.log'}")
            try:
                # A plain connect first: pymavlink prints each refused attempt.
                socket.create_connection(("127.0.0.1", self.port), timeout=1.0).close()
                self.conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{self.port}", source_system=255,
                                                       source_component=190, autoreconnect=False, retries=0)
                break
            except OSError as exc:
                last_err = exc
                time.sleep(0.2)
        if self.conn is None:
            raise SitlError(f"no SITL on TCP port {self.port} after {timeout_s:g} s ({last_err})")
        raise_on_tcp_close(self.conn)
        if self.tlog_path is not None and self._tlog is None:
            self._tlog = open(self.tlog_path, "wb")
        self.closed = False
        self._stop.clear()
        self._thread = start_thread(self._run, "padpose-sitl-gcs")
        beats = self.heartbeats
        if not self.wait(lambda: self.heartbeats > beats, timeout_s=max(1.0, end - time.monotonic())):
            raise SitlError(f"SITL on TCP port {self.port} sent no HEARTBEAT in {timeout_s:g} s")

    def reboot(self, timeout_s: float = 30.0) -> None:
        """MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, then a new connection to the restarted SITL (which closes
        its ports and waits for this link again)."""
        self.conn.mav.command_long_send(1, 1, self.mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1, 0, 0, 0, 0, 0, 0)
        if not self.wait(lambda: self.closed, 10.0):
            raise SitlError("SITL did not restart on MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN")
        stop_thread(self._stop, self._thread)
        close_quietly(self.conn)
        self.conn = None
        self.mode, self.armed, self.gpi = "", False, None
        time.sleep(0.5)
        self.connect(timeout_s)

    def close(self) -> None:
        stop_thread(self._stop, self._thread)
        close_quietly(self.conn)
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.05)
            except Exception:  # noqa: BLE001 - the socket closed under us (SITL restarted or died)
                self.closed = True
                with self._cond:
                    self._cond.notify_all()
                return
            if msg is None:
                continue
            self._handle(msg)

    def _handle(self, msg) -> None:
        t = time.time()
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            return
        if self._tlog is not None:
            self._tlog.write(struct.pack(">Q", int(t * 1e6)) + bytes(msg.get_msgbuf()))
        if msg.get_srcSystem() != 1:
            return
        self.last_rx = t
        self.counts[mtype] = self.counts.get(mtype, 0) + 1
        if mtype == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.heartbeats += 1
            self.armed = bool(msg.base_mode & self.mav.MAV_MODE_FLAG_SAFETY_ARMED)
            self.mode = {v: k for k, v in COPTER_MODES.items()}.get(msg.custom_mode, f"MODE({msg.custom_mode})")
        elif mtype == "SIM_STATE":
            lat = msg.lat_int * 1e-7 if getattr(msg, "lat_int", 0) else msg.lat * 1e-7
            lon = msg.lon_int * 1e-7 if getattr(msg, "lon_int", 0) else msg.lon * 1e-7
            s = TruthSample(t, lat, lon, float(msg.alt), float(msg.roll), float(msg.pitch), float(msg.yaw),
                            float(msg.vn), float(msg.ve), float(msg.vd))
            with self._truth_lock:
                self.truth.append(s)
        elif mtype == "STATUSTEXT":
            self.statustexts.append((t, int(msg.severity), str(msg.text)))
        elif mtype == "PARAM_VALUE":
            self.params[str(msg.param_id)] = float(msg.param_value)
        elif mtype == "COMMAND_ACK":
            self.acks.append((t, int(msg.command), int(msg.result)))
        elif mtype == "SYS_STATUS":
            self.sys_status = msg
        elif mtype == "GLOBAL_POSITION_INT":
            self.gpi = msg
        elif mtype == "SYSTEM_TIME":
            self.boot_ms = int(msg.time_boot_ms)
        with self._cond:
            self._cond.notify_all()

    def wait(self, pred, timeout_s: float, poll_s: float = 0.05) -> bool:
        """Waits until pred() is true (checked on every message and every poll_s); False on timeout.
        Raises SitlError when SITL dies meanwhile."""
        end = time.monotonic() + timeout_s
        while True:
            if pred():
                return True
            if self.sitl is not None and not self.sitl.alive():
                raise SitlError(f"SITL exited (code {self.sitl.proc.returncode}); see {self.sitl.opts.workdir / 'sitl.log'}")
            left = end - time.monotonic()
            if left <= 0:
                return False
            with self._cond:
                self._cond.wait(min(poll_s, left))

    # ------------------------------------------------------------------ truth
    def truth_at(self, t: float) -> TruthSample | None:
        """SITL's true state interpolated at local time t (None outside the samples, or across a gap > 0.2 s)."""
        with self._truth_lock:
            if not self.truth:
                return None
            ts = self.truth
            if t >= ts[-1].t:
                return ts[-1] if t - ts[-1].t <= 0.2 else None
            # Recent times are the common case: search from the end.
            i = len(ts) - 1
            while i > 0 and ts[i - 1].t > t:
                i -= 1
            if i == 0:
                return None
            a, b = ts[i - 1], ts[i]
        if b.t - a.t > 0.2:
            return None
        w = (t - a.t) / (b.t - a.t) if b.t > a.t else 0.0

        def lerp(x, y):
            return x + w * (y - x)

        def alerp(x, y):
            return x + w * ((y - x + math.pi) % (2 * math.pi) - math.pi)

        return TruthSample(t, lerp(a.lat, b.lat), lerp(a.lon, b.lon), lerp(a.alt, b.alt), alerp(a.roll, b.roll),
                           alerp(a.pitch, b.pitch), alerp(a.yaw, b.yaw), lerp(a.vn, b.vn), lerp(a.ve, b.ve),
                           lerp(a.vd, b.vd))

    def latest_truth(self) -> TruthSample | None:
        with self._truth_lock:
            return self.truth[-1] if self.truth else None

    # ------------------------------------------------------------------ commands
    def request_interval(self, msg_id: int, hz: float) -> None:
        self.conn.mav.command_long_send(1, 1, self.mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0)

    def command(self, cmd: int, *params: float, timeout_s: float = 3.0, tries: int = 3) -> int:
        """Sends COMMAND_LONG and waits for its ACK; returns the MAV_RESULT (-1: never acknowledged)."""
        p = list(params) + [0.0] * (7 - len(params))
        for _ in range(tries):
            t0 = time.time()
            self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
            got = []

            def acked():
                got[:] = [a for a in list(self.acks) if a[0] >= t0 and a[1] == cmd]
                return bool(got)
            if self.wait(acked, timeout_s):
                return got[-1][2]
        return -1

    def set_param(self, name: str, value: float, timeout_s: float = 3.0) -> None:
        for _ in range(3):
            self.conn.mav.param_set_send(1, 1, name.encode(), float(value), self.mav.MAV_PARAM_TYPE_REAL32)
            if self.wait(lambda: name in self.params and abs(self.params[name] - value) <= 1e-6 * max(1.0, abs(value)),
                         timeout_s):
                return
        raise SitlError(f"SITL did not take parameter {name} = {value:g}")

    def get_param(self, name: str, timeout_s: float = 3.0) -> float:
        self.params.pop(name, None)
        for _ in range(3):
            self.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
            if self.wait(lambda: name in self.params, timeout_s):
                return self.params[name]
        raise SitlError(f"SITL did not report parameter {name}")

    def set_mode(self, name: str, timeout_s: float = 5.0) -> None:
        num = COPTER_MODES[name]
        for _ in range(3):
            self.conn.mav.set_mode_send(1, self.mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, num)
            if self.wait(lambda: self.mode == name, timeout_s):
                return
        raise SitlError(f"SITL did not switch to {name} (still {self.mode})")

    def arm(self, timeout_s: float = 120.0) -> None:
        """Arms in GUIDED, retrying while the pre-arm checks (EKF and GPS) are not yet passed."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.mode != "GUIDED":
                self.set_mode("GUIDED")
            self.command(self.mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=2.0, tries=1)
            if self.wait(lambda: self.armed, 2.0):
                return
            time.sleep(0.5)
        recent = [s[2] for s in self.statustexts[-5:]]
        raise SitlError(f"SITL would not arm in {timeout_s:g} s (last messages: {recent})")

    def takeoff(self, alt_m: float, timeout_s: float = 60.0) -> None:
        res = self.command(self.mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m)
        if res != 0:
            raise SitlError(f"SITL refused the take-off (MAV_RESULT {res})")

    def goto(self, lat: float, lon: float, rel_alt_m: float) -> None:
        """A GUIDED position target (global, altitude relative to home)."""
        mask = 0b0000111111111000  # position only
        self.conn.mav.set_position_target_global_int_send(0, 1, 1, self.mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask,
                                                          int(round(lat * 1e7)), int(round(lon * 1e7)), rel_alt_m,
                                                          0, 0, 0, 0, 0, 0, 0, 0)


def raise_on_tcp_close(conn) -> None:
    """Makes a pymavlink TCP connection raise ConnectionError when the peer closes it, instead of printing
    "EOF on TCP socket" on every read (pymavlink's behaviour without autoreconnect)."""
    def closed(*_):
        raise ConnectionError("the peer closed the TCP connection")
    if hasattr(conn, "handle_eof"):
        conn.handle_eof = closed
        conn.handle_disconnect = closed


def ne_offset_m(lat0: float, lon0: float, lat: float, lon: float) -> np.ndarray:
    """North and east metres of (lat, lon) from (lat0, lon0), ArduPilot's flat-earth scaling."""
    return np.array([(lat - lat0) * EARTH_M_PER_DEG,
                     (lon - lon0) * EARTH_M_PER_DEG * math.cos(math.radians(0.5 * (lat + lat0)))])


def offset_latlon(lat0: float, lon0: float, north_m: float, east_m: float) -> tuple[float, float]:
    lat = lat0 + north_m / EARTH_M_PER_DEG
    return lat, lon0 + east_m / (EARTH_M_PER_DEG * math.cos(math.radians(0.5 * (lat + lat0))))


def have_pymavlink() -> bool:
    try:
        import pymavlink  # noqa: F401, PLC0415
    except ImportError:
        return False
    return True


__all__ = ["Sitl", "SitlOptions", "SitlError", "GroundStation", "TruthSample", "find_sitl", "free_instance",
           "raise_on_tcp_close",
           "ne_offset_m", "offset_latlon", "COPTER_MODES"]
