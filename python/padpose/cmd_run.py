"""``padpose run``: the flight loop (see :mod:`padpose.loop`)."""
from __future__ import annotations

import json
import os
import sys
import time


def register(subparsers):
    from padpose.cli import bounded

    p = subparsers.add_parser(
        "run", help="fly: camera -> pad pose -> LANDING_TARGET to the autopilot, with a flight log",
        description="Runs the frame loop: frames stamped at capture, the pad's box, corners and pose with the "
                    "autopilot's attitude at capture time, gates and a Kalman filter, LANDING_TARGET in the "
                    "autopilot's convention, and a JSON-lines flight log. Flags override --config.",
        epilog="Example: padpose run --source picam --camera camera.yaml --pad paper "
               "--mavlink /dev/serial0,921600 --autopilot ardupilot --log /var/log/padpose --land-at 47.397,8.545 --within 15")
    p.add_argument("--config", help="YAML config (every key: `padpose run --help-config`, tools/padpose.example.yaml)")
    p.add_argument("--help-config", action="store_true", help="list every config key with its default and exit")
    p.add_argument("--source", help="picam, /dev/video0 or 0, a GStreamer pipeline, a video file or an image folder")
    p.add_argument("--fast", action="store_true", default=None, help="a file source plays as fast as it can")
    p.add_argument("--fps", type=float, help="camera rate to ask for, or an unstamped image folder's rate")
    p.add_argument("--start-time", type=bounded(float, 0), help="Unix time of a video file's or unstamped folder's first "
                                                               "frame (default: now); a time in the future (at most "
                                                               f"{MAX_START_AHEAD_S:g} s) waits for it")
    p.add_argument("--camera", help="OpenCV calibration YAML or a camera preset")
    p.add_argument("--pad", help="pad YAML or a pad preset")
    p.add_argument("--mavlink", help="pymavlink URL (udpout:HOST:PORT, udpin:0.0.0.0:PORT, tcp:HOST:PORT, "
                                     "/dev/serial0,921600) or 'none' for no link")
    p.add_argument("--autopilot", choices=("ardupilot", "px4"))
    p.add_argument("--signing-key", help="MAVLink 2 signing key file: 64 hex characters, 32 raw bytes, or a passphrase "
                                         "(hashed with SHA-256 as MAVProxy's `signing setup PASSPHRASE`)")
    from padpose.pipeline import METHOD_HELP, METHODS

    p.add_argument("--method", choices=METHODS,
                   help="corner method: " + METHOD_HELP)
    p.add_argument("--model", help="ONNX detector model, or truth:FILE for simulator truth boxes")
    p.add_argument("--land-at", help="LAT,LON of the landing point: detection starts within --within metres of it")
    p.add_argument("--within", type=float, help="activation distance to --land-at, m")
    p.add_argument("--activate", choices=("always", "gps", "autopilot_mode", "gps_or_mode"),
                   help="when to look for the pad (default: gps with --land-at, else the config's)")
    p.add_argument("--no-attitude", action="store_true", help="do not require the autopilot's attitude (bench tests)")
    p.add_argument("--log", help="flight log folder (a sub-folder per run)")
    p.add_argument("--save-frames", choices=("none", "jpg", "png", "video"),
                   help="keep the frames in the log (png: lossless, replay reproduces the flight exactly)")
    p.add_argument("--max-frames", type=bounded(int, 1), help="stop after this many frames (at least 1)")
    p.add_argument("--quiet", action="store_true", help="no per-frame table")
    p.add_argument("--json", action="store_true", help="print the run's summary as JSON")
    p.set_defaults(func=run)


MAX_START_AHEAD_S = 600.0  # --start-time may lie this far in the future, s (lining a replay up with a simulation)


def overrides_from_args(args) -> dict:
    o = {"source": args.source, "fast": args.fast, "fps": args.fps, "camera": args.camera, "pad": args.pad,
         "mavlink.url": args.mavlink, "mavlink.autopilot": args.autopilot, "mavlink.signing_key": args.signing_key,
         "detector.model": args.model, "activation.land_at": args.land_at, "activation.within_m": args.within,
         "activation.mode": args.activate, "log.dir": args.log, "log.save_frames": args.save_frames,
         "method": args.method}
    if args.land_at and not args.activate:
        o["activation.mode"] = "gps"
    if args.no_attitude:
        o["attitude.require"] = False
    if args.quiet:
        o["print_every"] = 0
    return o


def load_camera_pad(cfg):
    import padpose
    from padpose.cli import UsageError

    try:
        cam = padpose.load_camera(cfg["camera"]) if os.path.exists(cfg["camera"]) else padpose.camera_preset(cfg["camera"])
    except ValueError as exc:
        raise UsageError(f"camera {cfg['camera']!r}: {exc}") from exc
    pads = []
    for name in [p.strip() for p in str(cfg["pad"]).split(",") if p.strip()] or [""]:
        try:
            pads.append(padpose.load_pad(name) if os.path.exists(name) else padpose.pad_preset(name))
        except ValueError as exc:
            raise UsageError(f"pad {name!r}: {exc}") from exc
    return cam, (pads[0] if len(pads) == 1 else pads)


def open_link(cfg, log=None):
    from padpose.cli import UsageError
    from padpose.mavlink import MavLink, load_signing_key

    url = cfg["mavlink.url"]
    if url.lower() == "none":
        return None
    try:
        import pymavlink  # noqa: F401  (a dependency of the pip package; optional in the Debian one)
    except ImportError:
        raise UsageError(f"--mavlink {url}: the MAVLink link needs pymavlink, which is not installed "
                         "(pip install pymavlink; or --mavlink none)") from None
    key = None
    if cfg["mavlink.signing_key"]:
        try:
            key = load_signing_key(cfg["mavlink.signing_key"])
        except (OSError, ValueError) as exc:
            raise UsageError(str(exc)) from exc

    def on_event(what, **kw):
        if log is not None:
            log.event("mavlink " + what, **kw)
        if what in _LOG_ONLY:
            return
        print(f"padpose run: MAVLink {event_text(what, kw)}", file=sys.stderr)

    return MavLink(url, cfg["mavlink.autopilot"], source_system=cfg["mavlink.source_system"],
                   source_component=cfg["mavlink.source_component"], target_system=cfg["mavlink.target_system"],
                   signing_key=key, link_timeout_s=cfg["mavlink.link_timeout_s"], on_event=on_event,
                   request_streams=cfg["mavlink.request_streams"], attitude_hz=cfg["mavlink.attitude_hz"],
                   required_streams=required_streams(cfg), gimbal=cfg["gimbal.enabled"],
                   gimbal_component=cfg["gimbal.component"], gimbal_latency_s=cfg["gimbal.latency_s"])


def required_streams(cfg) -> tuple[str, ...]:
    """The autopilot messages this configuration cannot fly without (warned about when they stay low)."""
    need = ["ATTITUDE"] if cfg["attitude.require"] or cfg["attitude.use_for_pose"] else []
    if cfg["mavlink.autopilot"] == "px4":
        need.append("LOCAL_POSITION_NED")
    if cfg["activation.mode"] in ("gps", "gps_or_mode"):
        need.append("GLOBAL_POSITION_INT")
    return tuple(need)


_LOG_ONLY = {"stream rates", "connect failed"}  # in the flight log's events only: periodic or repeated


def event_text(what: str, kw: dict) -> str:
    """One readable line for a link event: its own text when it has one, else ``key value`` pairs."""
    if "text" in kw:
        return f"{what}: {kw['text']}"
    if not kw:
        return what
    return what + " (" + ", ".join(f"{k} {v}" for k, v in kw.items()) + ")"


def run(args) -> int:
    from padpose import config as config_mod
    from padpose.cli import UsageError

    if args.help_config:
        print(config_mod.help_text())
        return 0
    try:
        cfg = config_mod.load(args.config, overrides_from_args(args))
    except config_mod.ConfigError as exc:
        raise UsageError(str(exc)) from exc
    if args.start_time is not None and args.start_time > time.time() + MAX_START_AHEAD_S:
        raise UsageError(f"--start-time {args.start_time:.3f} is more than {MAX_START_AHEAD_S:g} s in the future")
    return run_config(cfg, start_time=args.start_time, max_frames=args.max_frames, as_json=args.json)


def run_config(cfg: dict, start_time=None, max_frames=None, as_json=False, out=None, box_source=None) -> int:
    """Runs the loop for a validated config; returns the exit code. Used by the CLI and the tests."""
    from padpose import flightlog
    from padpose.cli import UsageError
    from padpose.loop import FlightLoop, NoDetector
    from padpose.sources import open_source

    cam, pad = load_camera_pad(cfg)
    pads = [{"name": p.name, "width_m": p.width_m, "height_m": p.height_m} for p in (pad if isinstance(pad, list) else [pad])]
    log = None
    if cfg["log.dir"]:
        folder = flightlog.new_run_folder(cfg["log.dir"])
        log = flightlog.FlightLog(folder, meta={"config": cfg, "camera": {
            "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "dist": list(cam.dist), "width": cam.width,
            "height": cam.height}, "pad": pads[0] if len(pads) == 1 else pads},
            save_frames=cfg["log.save_frames"], flush_interval_s=cfg["log.flush_s"])
        print(f"padpose run: flight log {folder}", file=sys.stderr)
    loop = None
    link = None
    try:
        link = open_link(cfg, log)
        holder = {}

        def on_bad(index, name, reason):
            print(f"padpose run: frame {index} {name}: {reason} (skipped)", file=sys.stderr)
            if "loop" in holder:
                holder["loop"].bad_frame(index, name, reason)

        try:
            source = open_source(cfg["source"], fast=cfg["fast"], start_time=start_time, fps=cfg["fps"],
                                 width=cfg["width"], height=cfg["height"], on_bad_frame=on_bad)
        except ValueError as exc:
            raise UsageError(str(exc)) from exc
        loop = FlightLoop(cfg, source, cam, pad, link=link, log=log, box_source=box_source, out=out)
        if isinstance(loop.detector, NoDetector):  # it would skip every frame: say it once and stop
            raise UsageError(f"{loop.detector.reason} (--model FILE, or --model truth:FILE for simulator boxes)")
        holder["loop"] = loop
        stats = loop.run(max_frames=max_frames)
        source.close()
        if stats.frames == stats.bad_frames and source.kind in ("file", "folder"):
            # A file or folder that opened but gave no readable frame (not a video or images OpenCV decodes): bad input.
            raise UsageError(f"source {cfg['source']!r}: no frame could be read from it "
                             "(a video or image folder OpenCV can decode?)")
    finally:
        if link is not None:
            link.close()
        if log is not None:
            log.close()
    summary = {"frames": stats.frames, "sent": stats.sent, "gated": stats.gated, "inactive": stats.inactive,
               "bad_frames": stats.bad_frames, "dropped": stats.dropped, "reasons": stats.reasons,
               "log": str(log.folder) if log is not None else None,
               "link": dict(link.counts) if link is not None else None,
               "detector": loop.box_desc, "method": cfg["method"],
               "tracker": dict(loop.tracker.stats) if loop.tracker is not None else None}
    if as_json:
        print(json.dumps(summary))
    else:
        print(f"padpose run: {stats.frames} frames, {stats.sent} targets sent, {stats.gated} gated, "
              f"{stats.inactive} inactive, {stats.bad_frames} bad frames"
              + (f", {stats.dropped} dropped (the loop was behind the camera)" if stats.dropped else ""), file=sys.stderr)
    run_config.last_summary = summary
    return 0
