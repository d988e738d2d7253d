"""The downward camera of a simulated flight: frames of the pad rendered from SITL's true state.

:class:`SimCamera` is a frame source (``padpose.sources.FrameSource``) like the Pi camera: the flight loop
iterates it and gets frames stamped at capture. Each frame shows the pad as SITL's *true* state (SIM_STATE,
not the EKF's estimate) had it at the capture instant, through the camera model of ``padpose.sim.plane``
(the pad on its ground as one textured plane, then ``padpose.sim.sensor``: the Pi camera v2's optics, Bayer
filter, noise, demosaic, tone curve and 4:2:0 in the order physics applies them), with motion blur from the vehicle's motion
during the exposure, and it is delivered no sooner than ``latency_s`` after capture (a camera's
capture-to-delivery time), or later when the render takes longer. What each frame showed is kept in
:attr:`SimCamera.truth`, for the landing's report.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from dataclasses import replace

from ..sim.plane import PlaneCamera, motion_blur_for
from ..sim.sensor import SensorModel
from ..sim.render import DEFAULT_MOUNT, pose_from_attitude
from ..sources import Frame, FrameSource
from .autopilot import GroundStation, TruthSample, ne_offset_m


@dataclass
class PadSite:
    """Where the pad really is: its centre (degrees), the ground's altitude there (m above sea level) and
    the heading of its +y edge (degrees from north, clockwise)."""

    lat: float
    lon: float
    alt_m: float
    yaw_deg: float = 0.0

    def pad_ne(self, lat: float, lon: float) -> np.ndarray:
        """North, east metres of (lat, lon) from the pad's centre."""
        return ne_offset_m(self.lat, self.lon, lat, lon)

    def camera_pose(self, s: TruthSample, mount=DEFAULT_MOUNT, camera_offset_m=(0.0, 0.0, 0.0)):
        """(R_pad_cam, camera centre in the pad frame) for the vehicle's true state ``s``."""
        ne = self.pad_ne(s.lat, s.lon)
        off = np.asarray(camera_offset_m, float)
        if off.any():  # the camera's offset in body FRD, rotated into NED
            from ..targets import rotation_zyx

            ned = rotation_zyx(s.yaw, s.pitch, s.roll) @ off
            ne = ne + ned[:2]
            height = s.alt - self.alt_m - ned[2]
        else:
            height = s.alt - self.alt_m
        psi = math.radians(self.yaw_deg)
        # Pad frame: +y along the pad's heading psi, +x to its right (psi + 90 deg); "pad NED" N = +y, E = +x.
        y = math.cos(psi) * ne[0] + math.sin(psi) * ne[1]
        x = -math.sin(psi) * ne[0] + math.cos(psi) * ne[1]
        return pose_from_attitude(height, x, y, s.yaw - psi, s.pitch, s.roll, mount)


class SimCamera(FrameSource):
    """Frames at ``fps`` rendered from the ground station's truth (see the module docstring).

    The camera runs on a thread of its own, as a real camera does: it captures at its rate whether or not
    the flight loop keeps up, and the loop gets the newest frame each time it asks (a frame it was too
    slow for is dropped and counted in ``stats.missing``). ``stop()`` (from any thread) ends both."""

    kind = "sitl"

    def __init__(self, gcs: GroundStation, site: PadSite, plane_camera: PlaneCamera, *, fps: float = 20.0,
                 latency_s: float = 0.04, exposure_s: float = 1 / 250, sensor: SensorModel | None = None,
                 mount=DEFAULT_MOUNT, seed: int = 0, on_bad_frame=None, mount_at=None):
        """``mount_at``: a camera on a gimbal: a function of the true state (a TruthSample) giving R_body_cam
        then (None: no frame), instead of the fixed ``mount``."""
        super().__init__(on_bad_frame)
        if not fps > 0:
            raise ValueError("fps must be > 0")
        self.gcs = gcs
        self.site = site
        self.cam = plane_camera
        self.fps = float(fps)
        self.latency_s = float(latency_s)
        self.exposure_s = float(exposure_s)
        self.sensor = sensor or SensorModel()
        self.mount = np.asarray(mount, float)
        self.mount_at = mount_at
        self.seed = int(seed)
        self.truth: dict[int, dict] = {}
        self.render_ms: list[float] = []
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self._ready: tuple | None = None  # (deliver_at, Frame): the newest frame, not yet taken
        self._thread: threading.Thread | None = None
        self.error: str | None = None

    def stop(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()

    def close(self) -> None:
        self.stop()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def mount_for(self, s: TruthSample):
        """R_body_cam at the true state ``s`` (None: a gimbal without a true attitude then)."""
        return self.mount if self.mount_at is None else self.mount_at(s)

    def _capture(self, s: TruthSample, index: int) -> Frame | None:
        t0 = time.perf_counter()
        mount = self.mount_for(s)
        if mount is None or (hasattr(self.site, "at") and self.site.at(s.t) is None):
            return None  # a gimbal without its true attitude, a moving deck without its position then
        R, C = self.site.camera_pose(s, mount)
        model = self.sensor
        prev = self.gcs.truth_at(s.t - 0.02)
        mount0 = None if prev is None else self.mount_for(prev)
        if prev is not None and hasattr(self.site, "at") and self.site.at(prev.t) is None:
            mount0 = None
        if prev is not None and mount0 is not None and self.exposure_s > 0:
            R0, C0 = self.site.camera_pose(prev, mount0)
            length, angle = motion_blur_for(self.cam.camera, R0, C0, R, C, s.t - prev.t, self.exposure_s)
            model = replace(model, motion_blur_px=length, motion_angle_deg=angle)
        img, truth = self.cam.capture(R, C, seed=self.seed * 100003 + index, sensor=model)
        self.render_ms.append((time.perf_counter() - t0) * 1e3)
        self.truth[index] = {"t_capture": s.t, "height_m": float(C[2]), "position_m": [float(v) for v in C],
                             "visible": bool(truth["visible"]), "pad_px": float(truth["pad_px"]),
                             "t_cam_pad": truth["t_cam_pad"], "bbox": truth["bbox"],
                             "mount": np.asarray(mount, float).round(7).tolist()}
        return Frame(img, s.t, index, "")

    def _run(self) -> None:
        period = 1.0 / self.fps
        next_t = time.time()
        index = 0
        last_t = None
        try:
            while not self._stop.is_set():
                now = time.time()
                if now < next_t:
                    self._stop.wait(next_t - now)
                    continue
                next_t = max(next_t + period, now - period)  # a fixed rate; after a stall, no burst
                s = self.gcs.latest_truth()
                if s is None or s.t == last_t or time.time() - s.t > 0.2:
                    continue  # no new true state (SITL not streaming): no frame
                last_t = s.t
                frame = self._capture(s, index)
                if frame is None:
                    continue
                index += 1
                with self._cond:
                    if self._ready is not None:
                        self.stats.missing += 1  # the loop did not take the previous one in time
                    self._ready = (s.t + self.latency_s, frame)
                    self._cond.notify_all()
        except Exception as exc:  # noqa: BLE001 - reported by the landing; the loop sees the source end
            self.error = f"{type(exc).__name__}: {exc}"
            self.stop()

    def _frames(self):
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="padpose-sitl-camera", daemon=True)
            self._thread.start()
        while True:
            with self._cond:
                while self._ready is None and not self._stop.is_set():
                    self._cond.wait(0.5)
                if self._ready is None:
                    return
                deliver_at, frame = self._ready
                self._ready = None
            wait = deliver_at - time.time()
            if wait > 0:
                self._stop.wait(wait)
            if self._stop.is_set():
                return
            yield frame


__all__ = ["PadSite", "SimCamera"]
