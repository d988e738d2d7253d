"""The flight loop's configuration: a YAML file whose every key is documented here and validated.

``SCHEMA`` lists each key (dotted for sections), its default, its kind and one line of help. A key that sets
an option of a stage takes its default, help and bounds from that stage's options (``option`` fields of
``GateOptions``, ``FilterOptions``, ``LinkOptions``, ``LogOptions``; the C++ ``PoseOptions`` for the mount
and the attitude's sigma; the detector's candidate constants), so each default is written once. The
example file ``tools/padpose.example.yaml`` is :func:`example_yaml` written out. Command-line flags of
``padpose run`` override the file. A bad file raises :class:`ConfigError` with the key and the reason.
"""
from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from typing import Any

from . import _core
from .detect import CANDIDATE_SCORE, CANDIDATES
from .filter import FilterOptions
from .flightlog import LogOptions
from .gates import GateOptions
from .mavlink import LinkOptions
from .pipeline import DEFAULT_METHOD, METHOD_HELP, METHODS
from .tracker import MAX_TRACKED


class ConfigError(ValueError):
    """A configuration file or value that cannot be used; the message names the key."""


@dataclass(frozen=True)
class Key:
    default: Any
    kind: str            # "str", "str?", "bool", "int", "float", "choice", "latlon?", "vec3", "mat3", "list[str]"
    help: str
    choices: tuple = ()
    min: float | None = None
    max: float | None = None


_KINDS = {"float": "float", "int": "int", "bool": "bool", "str": "str"}


def option_key(options_type, name: str) -> Key:
    """The schema key of field ``name`` of an options dataclass whose fields are ``padpose.options.option``:
    its default, help, bounds and choices as the dataclass states them."""
    f = next(f for f in dataclasses.fields(options_type) if f.name == name)
    md = f.metadata
    kind = "choice" if md.get("choices") else _KINDS[f.type if isinstance(f.type, str) else f.type.__name__]
    return Key(f.default, kind, md["help"], choices=md.get("choices", ()), min=md.get("min"), max=md.get("max"))


def _keys_from(options_type, prefix: str) -> dict[str, Key]:
    """Schema keys ``prefix.field`` for every field of an options dataclass (``option_key``)."""
    return {f"{prefix}.{f.name}": option_key(options_type, f.name) for f in dataclasses.fields(options_type)}


_POSE = _core.PoseOptions()  # the C++ option struct's defaults: the mount and the attitude's sigma
_MOUNT = [[float(v) for v in row] for row in _POSE.R_body_cam]

SCHEMA: dict[str, Key] = {
    "source": Key("picam", "str", "frames: picam, /dev/videoN or N (V4L2), a GStreamer pipeline ending in appsink, a video file or an image folder"),
    "fast": Key(False, "bool", "a file or folder source plays as fast as it can instead of at its own frame rate"),
    "fps": Key(0.0, "float", "camera frame rate to ask for, or the rate of an image folder without times in its names (0: the source's own)", min=0, max=240),
    "width": Key(0, "int", "capture width to ask a camera for, px (0: its default)", min=0, max=8192),
    "height": Key(0, "int", "capture height to ask a camera for, px (0: its default)", min=0, max=8192),
    "camera": Key("rpi_v2_640x480", "str", "camera calibration: an OpenCV YAML file (padpose calibrate writes one) or a preset name"),
    "pad": Key("paper", "str", "landing pad: a pad YAML file or a preset name; several, comma-separated, are looked for in turn until one is confirmed, and the loop then lands on that one (pads must differ in their colours or kind: two pads alike but for their size cannot be told apart)"),
    "method": Key(DEFAULT_METHOD, "choice", "corner method: " + METHOD_HELP, choices=METHODS),
    "mount": Key(_MOUNT, "mat3", "R_body_cam: camera-frame vectors to body FRD (default: looking down, image top to the nose)"),
    "camera_offset_m": Key([0.0, 0.0, 0.0], "vec3", "camera centre relative to the vehicle's reference point in body FRD, m"),
    "gimbal.enabled": option_key(LinkOptions, "gimbal"),
    "gimbal.component": option_key(LinkOptions, "gimbal_component"),
    "gimbal.latency_s": option_key(LinkOptions, "gimbal_latency_s"),
    "gimbal.max_hold_s": Key(0.1, "float", "a gimbal sample older than this before the capture time is stale, s", min=0.001, max=2),
    "gimbal.max_rate_dps": Key(30.0, "float", "a frame taken while the gimbal turns faster than this sends nothing, deg/s (its rotation at capture is then only as good as the timing: 10 ms at 90 deg/s is 0.9 deg)", min=1, max=1000),
    "gimbal.point": Key("off", "choice", "off: someone else points the gimbal; track: padpose points it (MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW to the autopilot) at the pad it tracks, and before a track at activation.land_at when given", choices=("off", "track")),
    "gimbal.point_hz": Key(10.0, "float", "how often padpose sends the gimbal a new pointing, Hz", min=0.5, max=50),
    "mavlink.url": Key("udpout:127.0.0.1:14550", "str", "pymavlink connection: udpout:HOST:PORT, udpin:0.0.0.0:PORT, tcp:HOST:PORT or /dev/serial0,921600"),
    "mavlink.autopilot": option_key(LinkOptions, "autopilot"),
    "mavlink.source_system": option_key(LinkOptions, "source_system"),
    "mavlink.source_component": option_key(LinkOptions, "source_component"),
    "mavlink.target_system": option_key(LinkOptions, "target_system"),
    "mavlink.signing_key": Key(None, "str?", "file with the MAVLink 2 signing key: 64 hex characters, 32 raw bytes, or a passphrase (SHA-256, as MAVProxy's `signing setup`); null: unsigned"),
    "mavlink.request_streams": option_key(LinkOptions, "request_streams"),
    "mavlink.attitude_hz": option_key(LinkOptions, "attitude_hz"),
    "mavlink.target_relative": Key(False, "bool", "also send TARGET_RELATIVE (MAVLink development dialect, id 511) for PX4's Vision Target Estimator: the pad in the camera frame at capture, pos_std from the pose covariance, the camera's attitude at capture (q_sensor)"),
    "mavlink.link_timeout_s": option_key(LinkOptions, "link_timeout_s"),
    "activation.mode": Key("always", "choice", "when to look for the pad: always, gps (within activation.within_m of activation.land_at; latched), autopilot_mode (while in one of activation.modes) or gps_or_mode", choices=("always", "gps", "autopilot_mode", "gps_or_mode")),
    "activation.land_at": Key(None, "latlon?", "landing point [lat, lon] in degrees for activation.mode gps"),
    "activation.within_m": Key(20.0, "float", "horizontal distance to land_at that starts detection, m", min=0.1, max=100000),
    "activation.modes": Key(["LAND", "RTL"], "list[str]", "flight modes that start detection: LAND, RTL (ArduPilot copter custom_mode 9, 6; PX4 AUTO.LAND, AUTO.RTL) or other names padpose.mavlink.flight_mode_name gives"),
    "detector.model": Key(None, "str?", "ONNX detector model (null: the bundled one); whole-frame: no detector, the pad stage searches the whole frame and the tracker holds the pad (a template or marker pad without a trained detector); truth:FILE takes boxes from a simulator truth file (tests)"),
    "detector.min_score": Key(CANDIDATE_SCORE, "float", "boxes the detector scores at least this (or the model's own threshold, when lower) are candidates; the corner stage verifies each (uniform quadrant colours, straight sides, reprojection) and refuses pad-free ones (1.0: the model's threshold only)", min=0.01, max=1.0),
    "detector.candidates": Key(CANDIDATES, "int", "candidate boxes a frame the corner stage tries at most, best score first, until one is a pad", min=1, max=20),
    "detector.max_tracked": Key(MAX_TRACKED, "int", "run the detector at least every N frames while the pad is held (0: only when lost)", min=0, max=10000),
    "attitude.use_for_pose": Key(True, "bool", "constrain the pose with the autopilot's roll and pitch at capture time"),
    "attitude.require": Key(True, "bool", "send nothing for a frame without a trusted attitude at its capture time"),
    "attitude.sigma_deg": Key(_POSE.attitude_sigma_deg, "float", "1-sigma of the autopilot's roll and pitch, deg: the weight of the pose's attitude prior, and the target's uncertainty when it is rotated into NED with them", min=0.01, max=20),
    "attitude.wait_s": Key(0.03, "float", "wait this long for an attitude sample newer than the capture time, s", min=0, max=1),
    "attitude.max_hold_s": Key(0.1, "float", "an attitude sample older than this before the capture time is stale, s", min=0.001, max=5),
    "log.dir": Key(None, "str?", "folder for flight logs (one sub-folder per run); null: no log"),
    "log.save_frames": option_key(LogOptions, "save_frames"),
    "log.flush_s": option_key(LogOptions, "flush_interval_s"),
    "print_every": Key(1, "int", "print one table row every N frames (0: none)", min=0),
}


def _insert_after(schema: dict, after: str, keys: dict) -> dict:
    out = {}
    for k, v in schema.items():
        out[k] = v
        if k == after:
            out.update(keys)
    return out


# The gates' and the filter's keys: what their options dataclasses say (each default written once).
SCHEMA = _insert_after(SCHEMA, "attitude.max_hold_s", {**_keys_from(GateOptions, "gates"),
                                                       **_keys_from(FilterOptions, "filter")})


def _check(name: str, k: Key, v):
    def bad(what):
        raise ConfigError(f"config key '{name}': {what}, got {v!r} ({k.help})")

    if k.kind == "str?" and v is None:
        return None
    if k.kind == "latlon?" and v is None:
        return None
    if k.kind in ("str", "str?"):
        if not isinstance(v, (str, int)) or isinstance(v, bool):
            bad("expected text")
        return str(v)
    if k.kind == "bool":
        if not isinstance(v, bool):
            bad("expected true or false")
        return v
    if k.kind in ("int", "float"):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            bad("expected a number")
        if k.kind == "int" and (not float(v).is_integer()):
            bad("expected a whole number")
        v = int(v) if k.kind == "int" else float(v)
        if not math.isfinite(v):
            bad("expected a finite number")
        if k.min is not None and v < k.min:
            bad(f"must be >= {k.min:g}")
        if k.max is not None and v > k.max:
            bad(f"must be <= {k.max:g}")
        return v
    if k.kind == "choice":
        if v not in k.choices:
            bad("must be one of " + ", ".join(k.choices))
        return v
    if k.kind == "latlon?":
        if isinstance(v, str):
            try:
                v = [float(p) for p in v.split(",")]
            except ValueError:
                bad("expected LAT,LON")
        if not isinstance(v, (list, tuple)) or len(v) != 2 or not all(isinstance(x, (int, float)) for x in v):
            bad("expected [lat, lon] in degrees")
        lat, lon = float(v[0]), float(v[1])
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            bad("latitude must be within +-90 and longitude within +-180 degrees")
        return [lat, lon]
    if k.kind == "vec3":
        if not isinstance(v, (list, tuple)) or len(v) != 3 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            bad("expected a list of 3 numbers")
        return [float(x) for x in v]
    if k.kind == "mat3":
        import numpy as np

        try:
            m = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            bad("expected a 3x3 list of numbers")
        if m.shape != (3, 3) or not np.all(np.isfinite(m)):
            bad("expected a 3x3 list of numbers")
        if np.abs(m @ m.T - np.eye(3)).max() > 1e-6 or abs(np.linalg.det(m) - 1) > 1e-6:
            bad("must be a rotation matrix (orthonormal, determinant +1)")
        return m.tolist()
    if k.kind == "list[str]":
        if isinstance(v, str):
            v = [v]
        if not isinstance(v, (list, tuple)) or not all(isinstance(x, str) for x in v):
            bad("expected a list of names")
        return [x.upper() for x in v]
    raise AssertionError(k.kind)  # pragma: no cover


_NET_SCHEMES = ("udp", "udpin", "udpout", "udpbcast", "tcp", "tcpin")
MAVLINK_URL_FORMS = "udpout:HOST:PORT, udpin:0.0.0.0:PORT, tcp:HOST:PORT, /dev/DEVICE[,BAUD] or none"


def check_mavlink_url(url: str) -> None:
    """ConfigError unless url is a MAVLink connection padpose run can open: ``none``; ``udp``, ``udpin``,
    ``udpout``, ``udpbcast``, ``tcp`` or ``tcpin`` with HOST:PORT (port 1-65535); or a serial device
    ``/dev/...`` with an optional ``,BAUD`` (the device may appear later: the link retries)."""
    def bad(why):
        raise ConfigError(f"config key 'mavlink.url': {url!r} {why} (expected {MAVLINK_URL_FORMS})")

    if url.lower() == "none":
        return
    if url.startswith("/dev/"):
        dev, _, baud = url.partition(",")
        if len(dev) <= len("/dev/") or any(c.isspace() for c in dev):
            bad("is not a serial device")
        if baud and not (baud.isdigit() and 50 <= int(baud) <= 10_000_000):
            bad("has a bad baud rate")
        return
    scheme, sep, rest = url.partition(":")
    if not sep or scheme.lower() not in _NET_SCHEMES:
        bad("is not a MAVLink connection")
    host, sep, port = rest.rpartition(":")
    if not sep or not host or any(c.isspace() for c in host) or not (port.isdigit() and 1 <= int(port) <= 65535):
        bad("needs HOST:PORT with a port 1-65535")


def defaults() -> dict:
    return {name: k.default for name, k in SCHEMA.items()}


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for key, val in d.items():
        name = f"{prefix}{key}"
        if isinstance(val, dict) and any(s.startswith(name + ".") for s in SCHEMA):
            out.update(_flatten(val, name + "."))
        else:
            out[name] = val
    return out


def validate(values: dict) -> dict:
    """Flat {dotted key: value} checked against SCHEMA, with defaults filled in."""
    cfg = defaults()
    for name, v in values.items():
        if name not in SCHEMA:
            import difflib

            close = difflib.get_close_matches(name, list(SCHEMA), n=1, cutoff=0.75)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(f"config key '{name}': unknown{hint}; known keys: see `padpose run --help-config`")
        cfg[name] = _check(name, SCHEMA[name], v)
    check_mavlink_url(cfg["mavlink.url"])
    if cfg["activation.mode"] in ("gps", "gps_or_mode") and cfg["activation.land_at"] is None:
        raise ConfigError("config key 'activation.land_at': needed when activation.mode is gps "
                          "(give [lat, lon] or --land-at LAT,LON)")
    return cfg


def load(path: str | os.PathLike | None, overrides: dict | None = None) -> dict:
    """Reads and validates a YAML config (None: defaults); overrides (flat dotted keys) win."""
    values: dict = {}
    if path is not None:
        import yaml

        try:
            with open(path, encoding="utf-8") as f:
                data = yaml.safe_load(f)
        except FileNotFoundError as exc:
            raise ConfigError(f"config file {path}: not found") from exc
        except (IsADirectoryError, PermissionError) as exc:
            raise ConfigError(f"config file {path}: cannot be read ({exc.strerror})") from exc
        except UnicodeDecodeError as exc:
            raise ConfigError(f"config file {path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
        except yaml.YAMLError as exc:
            first = str(exc).strip().splitlines()
            raise ConfigError(f"config file {path}: not valid YAML ({' '.join(first[:3])})") from exc
        except RecursionError as exc:
            raise ConfigError(f"config file {path}: nested too deeply") from exc
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(f"config file {path}: the top level must be a mapping of keys, got {type(data).__name__}")
        values = _flatten(data)
    values.update({k: v for k, v in (overrides or {}).items() if v is not None})
    return validate(values)


def example_yaml() -> str:
    """The documented example configuration (every key, its default and its help)."""
    import json

    lines = ["# padpose run --config FILE: every key with its default. Flags of `padpose run` override these.", ""]
    section = None
    for name, k in SCHEMA.items():
        parts = name.split(".")
        if len(parts) == 2 and parts[0] != section:
            section = parts[0]
            lines += ["", f"{section}:"]
        elif len(parts) == 1 and section is not None:
            section = None
            lines.append("")
        indent = "  " if len(parts) == 2 else ""
        val = json.dumps(k.default) if k.default is not None else "null"
        lines.append(f"{indent}# {k.help}")
        lines.append(f"{indent}{parts[-1]}: {val}")
    return "\n".join(lines) + "\n"


def help_text() -> str:
    rows = []
    for name, k in SCHEMA.items():
        rows.append(f"  {name:30s} {str(k.default):>24s}  {k.help}")
    return "Configuration keys (YAML; sections by the part before the dot):\n" + "\n".join(rows)


