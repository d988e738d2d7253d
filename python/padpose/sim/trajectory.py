"""Simulated flights: a descent from 30 m to touchdown with wind-like drift and attitude oscillation.

``descent(...)`` gives the vehicle's state at every frame time (a pure function of its seed);
``render_descent(...)`` renders each state with ``padpose.sim.render.render_frame`` and yields
``(image, truth)``; ``write_descent(...)`` writes the frames as a video (the core's ``VideoWriter``,
MJPG in .avi) or as PNG files, plus a JSON-lines truth file, one object per frame:

    {"index": i, "t": seconds, "position_m": [x, y, z], "R_pad_cam": [[..]x3],
     "attitude_deg": [roll, pitch, yaw], "corners_px": [[u, v]x4] (pad order TL TR BR BL),
     "bbox": [x, y, w, h] | null, "visible": bool, "pad_px": width of the pad in pixels}

The motion model (all seeded):
- height: 30 m down to the touchdown height (the camera above the ground on its legs), fast at
  first and slowing near the ground (a ``(1 - s)^1.4`` profile);
- lateral: the vehicle starts a few metres off the pad and converges over it in proportion to the
  height, plus gusts: a sum of low-frequency sines of random phase (0.05-0.4 Hz) scaled by the height;
- attitude: the vehicle leans into the gust (roll/pitch follow the lateral acceleration, a
  multirotor's kinematics) plus a 0.6-1.5 Hz oscillation of 1-3 deg; yaw drifts slowly.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass

import numpy as np

from .. import _core
from .composite import pad_target, render_composite
from .render import Ground, pad_truth, pose_from_attitude, render_frame

G = 9.81


@dataclass
class DescentState:
    index: int
    t: float
    position_m: np.ndarray      # camera centre in the pad frame (x right, y top, z up), metres
    R_pad_cam: np.ndarray
    roll: float                 # radians, body vs local NED (pad NED: N = pad +y, E = pad +x)
    pitch: float
    yaw: float
    velocity_m_s: np.ndarray


@dataclass
class DescentOptions:
    start_height_m: float = 30.0        # first frame's camera height above the pad
    end_height_m: float = 0.3           # touchdown: the camera's height on its legs
    seconds: float = 30.0               # descent duration
    fps: float = 30.0                   # frames per second of the output
    start_offset_m: float = 4.0         # lateral distance from the pad at the start
    gust_m_per_m: float = 0.04          # gust amplitude per metre of height (drift shrinks near the ground)
    oscillation_deg: float = 2.0        # attitude oscillation amplitude
    yaw_drift_deg_s: float = 3.0        # slow yaw drift
    max_tilt_deg: float = 20.0          # a multirotor's lean limit
    seed: int = 0


def descent(options: DescentOptions | None = None) -> list[DescentState]:
    """Vehicle states at each frame time. Deterministic in ``options.seed``."""
    o = options or DescentOptions()
    if o.seconds <= 0 or o.fps <= 0:
        raise ValueError("descent: seconds and fps must be positive")
    if not (o.start_height_m > o.end_height_m > 0):
        raise ValueError("descent: need start_height_m > end_height_m > 0")
    rng = np.random.default_rng(o.seed)
    n = max(2, int(round(o.seconds * o.fps)) + 1)
    t = np.arange(n) / o.fps
    s = np.clip(t / o.seconds, 0, 1)
    h = o.end_height_m + (o.start_height_m - o.end_height_m) * (1 - s) ** 1.4
    # Lateral: start offset converging with the height, plus height-scaled gusts.
    a0 = rng.uniform(-math.pi, math.pi)
    start = o.start_offset_m * np.array([math.cos(a0), math.sin(a0)])
    frac = (h - o.end_height_m) / (o.start_height_m - o.end_height_m)
    xy = start[None, :] * frac[:, None] ** 1.2
    freqs = rng.uniform(0.05, 0.4, (2, 4))
    phases = rng.uniform(0, 2 * math.pi, (2, 4))
    amps = rng.uniform(0.4, 1.0, (2, 4))
    gust = np.stack([(amps[k][None, :] * np.sin(2 * math.pi * freqs[k][None, :] * t[:, None] + phases[k][None, :])).sum(1)
                     for k in range(2)], 1) / 2.0
    xy = xy + gust * (o.gust_m_per_m * h)[:, None]
    pos = np.c_[xy, h]
    # Velocity and acceleration by central differences (analytic enough at 30 fps).
    vel = np.gradient(pos, t, axis=0)
    acc = np.gradient(vel, t, axis=0)
    # Attitude: lean with the lateral acceleration (in NED: a_N = a_y, a_E = a_x), then the oscillation.
    yaw0 = rng.uniform(-math.pi, math.pi)
    yaw = yaw0 + math.radians(o.yaw_drift_deg_s) * t * rng.choice([-1.0, 1.0])
    f_osc = rng.uniform(0.6, 1.5, 2)
    ph_osc = rng.uniform(0, 2 * math.pi, 2)
    osc = math.radians(o.oscillation_deg)
    states = []
    for i in range(n):
        aN, aE = acc[i, 1], acc[i, 0]
        cy, sy = math.cos(yaw[i]), math.sin(yaw[i])
        a_fwd = cy * aN + sy * aE     # body forward
        a_right = -sy * aN + cy * aE  # body right
        pitch = -math.atan2(a_fwd, G) + osc * math.sin(2 * math.pi * f_osc[0] * t[i] + ph_osc[0])
        roll = math.atan2(a_right, G) + osc * math.sin(2 * math.pi * f_osc[1] * t[i] + ph_osc[1])
        lim = math.radians(o.max_tilt_deg)
        pitch, roll = min(lim, max(-lim, pitch)), min(lim, max(-lim, roll))
        R, C = pose_from_attitude(h[i], pos[i, 0], pos[i, 1], float(yaw[i]), pitch, roll)
        states.append(DescentState(i, float(t[i]), C, R, roll, pitch, float(yaw[i]), vel[i].copy()))
    return states


def _truth_record(state: DescentState, truth: dict) -> dict:
    return {
        "index": state.index,
        "t": round(state.t, 6),
        "position_m": [float(v) for v in state.position_m],
        "R_pad_cam": np.asarray(state.R_pad_cam).tolist(),
        "attitude_deg": [math.degrees(state.roll), math.degrees(state.pitch), math.degrees(state.yaw)],
        "velocity_m_s": [float(v) for v in state.velocity_m_s],
        "corners_px": truth["corners_px"],
        "bbox": truth["bbox"],
        "visible": truth["visible"],
        "pad_px": truth["pad_px"],
    }


def render_descent(states, camera=None, pad=None, *, ground=None, supersample=3, noise_sigma=1.5, blur_sigma=0.5,
                   jpeg_quality=None, exposure_s=1.0 / 250, fast=True, sensor=None):
    """Yields ``(image, truth record)`` for each state. Motion blur follows the pad centre's image speed
    times the exposure time. ``fast``: ``composite.render_composite`` (ground at one sample per pixel,
    the pad supersampled) instead of ``render.render_frame`` (everything supersampled). ``sensor``: the
    camera's ``SensorModel`` (its motion blur set per frame); without it, noise_sigma, blur_sigma and
    jpeg_quality in the camera's order (``sensor.model_from_effects``)."""
    camera = camera or _core.camera_preset("rpi_v2_640x480")
    pad = pad or _core.pad_preset("paper")
    ground = ground or Ground("procedural", seed=7)
    from .render import project_points

    prev_c = None
    prev_t = None
    for st in states:
        c = project_points(camera, st.R_pad_cam, st.position_m, np.zeros((1, 3)))[0]
        mb_len, mb_ang = 0.0, 0.0
        if prev_c is not None and np.isfinite(c).all() and np.isfinite(prev_c).all() and st.t > prev_t:
            d = (c - prev_c) / (st.t - prev_t) * exposure_s
            mb_len = float(np.hypot(*d))
            mb_ang = math.degrees(math.atan2(d[1], d[0]))
        prev_c, prev_t = c, st.t
        if sensor is not None:
            fx = dict(seed=1000 + st.index, sensor=dataclasses.replace(sensor, motion_blur_px=mb_len,
                                                                       motion_angle_deg=mb_ang))
        else:
            fx = dict(seed=1000 + st.index, noise_sigma=noise_sigma, blur_sigma=blur_sigma,
                      motion_blur_px=mb_len if mb_len >= 1 else 0.0, motion_angle_deg=mb_ang, jpeg_quality=jpeg_quality)
        if fast:
            img = render_composite(camera, st.R_pad_cam, st.position_m, pad_target(pad, seed=st.index), ground=ground,
                                   supersample=supersample, **fx)
            truth = pad_truth(camera, pad, st.R_pad_cam, st.position_m)
        else:
            img, truth = render_frame(camera, pad, st.R_pad_cam, st.position_m, ground=ground,
                                      supersample=supersample, **fx)
        yield img, _truth_record(st, truth)


def has_video_writer() -> bool:
    return hasattr(_core, "VideoWriter")


class FrameWriter:
    """Writes frames to ``path``: a video file when it ends in .avi/.mp4/.mkv and the core has a
    VideoWriter, else PNG files ``frame_%05d.png`` in the folder ``path``."""

    def __init__(self, path, fps, width, height):
        self.path = str(path)
        self.count = 0
        ext = os.path.splitext(self.path)[1].lower()
        self.video = None
        if ext in (".avi", ".mp4", ".mkv") and has_video_writer():
            os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
            fourcc = "MJPG" if ext == ".avi" else "mp4v"
            self.video = _core.VideoWriter(self.path, float(fps), int(width), int(height), fourcc)
            if not self.video.is_open():
                self.video = None
        if self.video is None:
            if ext:
                self.path = os.path.splitext(self.path)[0] + "_frames"
            os.makedirs(self.path, exist_ok=True)

    @property
    def kind(self) -> str:
        return "video" if self.video is not None else "png"

    def write(self, img) -> None:
        img = np.ascontiguousarray(img)
        if self.video is not None:
            self.video.write(img)
        else:
            _core.imwrite(os.path.join(self.path, f"frame_{self.count:05d}.png"), img, 95)
        self.count += 1

    def close(self) -> None:
        if self.video is not None:
            self.video.release()


def write_descent(out_dir, options: DescentOptions | None = None, camera=None, pad=None, video=True,
                  progress=None, **render_kw):
    """Renders a descent into ``out_dir``: ``descent.avi`` (or ``frames/``) and ``truth.jsonl``.
    Returns (frames path, truth path, number of frames)."""
    options = options or DescentOptions()
    os.makedirs(out_dir, exist_ok=True)
    camera = camera or _core.camera_preset("rpi_v2_640x480")
    states = descent(options)
    writer = FrameWriter(os.path.join(out_dir, "descent.avi" if video else "frames"), options.fps, camera.width,
                         camera.height)
    truth_path = os.path.join(out_dir, "truth.jsonl")
    with open(truth_path, "w") as f:
        for k, (img, rec) in enumerate(render_descent(states, camera, pad, **render_kw)):
            writer.write(img)
            f.write(json.dumps(rec) + "\n")
            if progress:
                progress(k + 1, len(states))
    writer.close()
    return writer.path, truth_path, writer.count


def read_truth(path) -> list[dict]:
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


__all__ = ["DescentOptions", "DescentState", "descent", "render_descent", "write_descent", "read_truth", "main",
           "FrameWriter", "has_video_writer"]


def main(argv=None):
    """``python -m padpose.sim.trajectory --out DIR [--seconds 30] [--fps 30] [--seed 0] [--png]``:
    renders a descent as DIR/descent.avi (or DIR/frames/*.png) plus DIR/truth.jsonl."""
    import argparse

    from ..train.progress import Progress

    ap = argparse.ArgumentParser(prog="python -m padpose.sim.trajectory", description=main.__doc__)
    ap.add_argument("--out", required=True)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--png", action="store_true", help="PNG frames instead of a video")
    a = ap.parse_args(argv)
    opts = DescentOptions(seconds=a.seconds, fps=a.fps, seed=a.seed)
    bar = Progress(int(round(a.seconds * a.fps)) + 1, "descent")
    path, truth, n = write_descent(a.out, opts, video=not a.png, progress=lambda k, total: bar.update(1))
    bar.close()
    print(f"wrote {n} frames to {path} and their truth to {truth}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
