"""The moving deck: SITL's simulated ship, and the pad on it.

With ``SIM_SHIP_ENABLE 1`` the SITL binary simulates a ship that starts at home and sails a circle
(``SIM_SHIP_PSIZE`` across) at ``SIM_SHIP_SPEED``; a vehicle standing on its deck (within ``SIM_SHIP_DSIZE``
of its centre) moves with it. The ship reports its position, velocity and heading (GLOBAL_POSITION_INT, 5 Hz,
from system ``SIM_SHIP_SYSID``) by connecting to TCP 127.0.0.1:5762, a port the binary fixes whatever its
instance. :class:`ShipTruth` listens there (so instance 0, whose SERIAL1 is 5762, is never used for a ship
landing) and keeps those reports with their arrival time: the ship's true state for the camera and the
touchdown error. :class:`DeckSite` is the pad on the deck, a :class:`padpose.sitl.camera.PadSite` that
moves with the ship: centred on it, its +y edge ``yaw_offset_deg`` from the ship's heading.
"""
from __future__ import annotations

import math
import socket
import threading
import time
from collections import deque

import numpy as np

from .autopilot import SitlError, offset_latlon
from .camera import PadSite
from .threads import start_thread, stop_thread

SHIP_PORT = 5762


class ShipTruth:
    """The ship's reports (see the module docstring). ``start()`` listens; ``at(t)`` interpolates."""

    def __init__(self, port: int = SHIP_PORT, system: int = 17):
        self.port = port
        self.system = system
        self.samples: deque = deque(maxlen=20000)  # (local time, lat, lon, heading deg, vn, ve m/s)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._srv = None
        self._thread = None
        self.error: str | None = None

    def start(self, wait_s: float = 0.0, progress=None) -> "ShipTruth":
        """Listens on the ship's port; while another ship landing holds it, waits up to ``wait_s`` for it
        (``progress``, when given, is told once)."""
        end = time.time() + wait_s
        told = False
        while True:
            srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                srv.bind(("127.0.0.1", self.port))
                break
            except OSError as exc:
                srv.close()
                if time.time() >= end:
                    raise SitlError(f"the moving deck needs TCP port {self.port} free (SITL's ship reports there; "
                                    f"another SITL of instance 0 or another ship landing holds it): {exc}") from exc
                if progress is not None and not told:
                    progress(f"waiting for TCP port {self.port} (another ship landing holds it)")
                    told = True
                time.sleep(1.0)
        srv.listen(1)
        srv.settimeout(0.2)
        self._srv = srv
        self._thread = start_thread(self._run, "padpose-sitl-ship")
        return self

    def stop(self) -> None:
        stop_thread(self._stop, self._thread)
        if self._srv is not None:
            self._srv.close()

    def _run(self) -> None:
        import os

        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil  # noqa: PLC0415

        parser = mavutil.mavlink.MAVLink(None)
        parser.robust_parsing = True
        conn = None
        try:
            while not self._stop.is_set():
                if conn is None:
                    try:
                        conn, _ = self._srv.accept()
                        conn.settimeout(0.2)
                    except socket.timeout:
                        continue
                try:
                    data = conn.recv(4096)
                except socket.timeout:
                    continue
                if not data:  # SITL restarted (a reboot): it connects again
                    conn.close()
                    conn = None
                    continue
                t = time.time()
                for m in parser.parse_buffer(data) or []:
                    if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == self.system:
                        with self._lock:
                            self.samples.append((t, m.lat * 1e-7, m.lon * 1e-7, m.hdg * 0.01, m.vx * 0.01, m.vy * 0.01))
        except Exception as exc:  # noqa: BLE001
            self.error = f"{type(exc).__name__}: {exc}"
        finally:
            if conn is not None:
                conn.close()

    def wait(self, timeout_s: float) -> bool:
        end = time.time() + timeout_s
        while time.time() < end:
            if self.samples:
                return True
            time.sleep(0.05)
        return False

    def at(self, t: float):
        """(lat, lon, heading deg, vn, ve) at local time t: interpolated between reports, extrapolated with
        the velocity up to 0.5 s past the last; None outside."""
        with self._lock:
            if not self.samples:
                return None
            s = self.samples
            if t >= s[-1][0]:
                a = s[-1]
                dt = t - a[0]
                if dt > 0.5:
                    return None
                lat, lon = offset_latlon(a[1], a[2], a[4] * dt, a[5] * dt)
                return lat, lon, a[3], a[4], a[5]
            i = len(s) - 1
            while i > 0 and s[i - 1][0] > t:
                i -= 1
            if i == 0:
                return None
            a, b = s[i - 1], s[i]
        w = (t - a[0]) / (b[0] - a[0]) if b[0] > a[0] else 0.0
        dh = (b[3] - a[3] + 180.0) % 360.0 - 180.0
        return (a[1] + w * (b[1] - a[1]), a[2] + w * (b[2] - a[2]), (a[3] + w * dh) % 360.0,
                a[4] + w * (b[4] - a[4]), a[5] + w * (b[5] - a[5]))


class DeckSite(PadSite):
    """The pad on the ship's deck (see the module docstring): where it is depends on the time of the state
    asked about."""

    def __init__(self, ship: ShipTruth, alt_m: float, yaw_offset_deg: float = 0.0):
        super().__init__(0.0, 0.0, alt_m, 0.0)
        self.ship = ship
        self.yaw_offset_deg = float(yaw_offset_deg)

    def at(self, t: float) -> PadSite | None:
        st = self.ship.at(t)
        if st is None:
            return None
        return PadSite(st[0], st[1], self.alt_m, (st[2] + self.yaw_offset_deg) % 360.0)

    def camera_pose(self, s, mount=None, camera_offset_m=(0.0, 0.0, 0.0)):
        from ..sim.render import DEFAULT_MOUNT

        site = self.at(s.t)
        if site is None:
            raise SitlError("no report from SITL's ship at the frame's time")
        return site.camera_pose(s, DEFAULT_MOUNT if mount is None else mount, camera_offset_m)


def ship_velocity_ne(ship: ShipTruth, t: float) -> np.ndarray:
    st = ship.at(t)
    return np.zeros(2) if st is None else np.array([st[3], st[4]])


def heading_rad(ship: ShipTruth, t: float) -> float:
    st = ship.at(t)
    return 0.0 if st is None else math.radians(st[2])


__all__ = ["ShipTruth", "DeckSite", "SHIP_PORT", "ship_velocity_ne", "heading_rad"]
