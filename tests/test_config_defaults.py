"""Each config key that sets an option of a stage has that stage's own default: the schema's default against
the default-constructed option struct (Python dataclass or bound C++ struct) and the constructors' keyword
defaults, key by key, so the two cannot drift apart."""
from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest

import padpose
from padpose import config as config_mod
from padpose.detect import CANDIDATE_SCORE, CANDIDATES
from padpose.filter import FilterOptions
from padpose.flightlog import FlightLog, LogOptions
from padpose.gates import GateOptions
from padpose.mavlink import LinkOptions, MavLink
from padpose.pipeline import Pipeline
from padpose.tracker import Tracker

_POSE = padpose.PoseOptions()
# schema key -> field of LinkOptions (MavLink's keyword of the same name) and of LogOptions (FlightLog's)
LINK = {"mavlink.autopilot": "autopilot", "mavlink.source_system": "source_system",
        "mavlink.source_component": "source_component", "mavlink.target_system": "target_system",
        "mavlink.request_streams": "request_streams", "mavlink.attitude_hz": "attitude_hz",
        "mavlink.link_timeout_s": "link_timeout_s", "gimbal.enabled": "gimbal", "gimbal.component": "gimbal_component",
        "gimbal.latency_s": "gimbal_latency_s"}
LOG = {"log.save_frames": "save_frames", "log.flush_s": "flush_interval_s"}

# schema key -> the default the stage itself holds
BACKED = {
    **{f"gates.{f.name}": getattr(GateOptions(), f.name) for f in dataclasses.fields(GateOptions)},
    **{f"filter.{f.name}": getattr(FilterOptions(), f.name) for f in dataclasses.fields(FilterOptions)},
    **{key: getattr(LinkOptions(), name) for key, name in LINK.items()},
    **{key: getattr(LogOptions(), name) for key, name in LOG.items()},
    "mount": np.asarray(_POSE.R_body_cam, float).tolist(),
    "attitude.sigma_deg": _POSE.attitude_sigma_deg,
    "detector.min_score": CANDIDATE_SCORE,
    "detector.candidates": CANDIDATES,
}

# schema key -> (callable, keyword) whose default must be the schema's too
KEYWORDS = {
    **{key: (MavLink, name) for key, name in LINK.items()},
    **{key: (FlightLog, name) for key, name in LOG.items()},
    "method": (Pipeline, "method"),
    "detector.max_tracked": (Pipeline, "max_tracked"),
    "gates.max_reprojection_px": (Pipeline, "max_reprojection_px"),
}


@pytest.mark.parametrize("key", sorted(BACKED))
def test_schema_default_is_the_option_structs(key):
    assert key in config_mod.SCHEMA
    got, want = config_mod.SCHEMA[key].default, BACKED[key]
    assert type(got) is type(want) and got == want, (key, got, want)


@pytest.mark.parametrize("key", sorted(KEYWORDS))
def test_schema_default_is_the_constructors(key):
    func, name = KEYWORDS[key]
    assert inspect.signature(func).parameters[name].default == config_mod.SCHEMA[key].default


def test_the_tracker_and_the_pipeline_agree():
    sig_t, sig_p = inspect.signature(Tracker).parameters, inspect.signature(Pipeline).parameters
    for name in ("max_tracked", "max_reprojection_px"):
        assert sig_t[name].default == sig_p[name].default


def test_every_option_field_is_a_schema_key_with_its_help_and_bounds():
    """Gates and filter: every field is a key, with the help and the bounds the field states."""
    for prefix, options in (("gates", GateOptions), ("filter", FilterOptions)):
        for f in dataclasses.fields(options):
            k = config_mod.SCHEMA[f"{prefix}.{f.name}"]
            assert (k.help, k.min, k.max) == (f.metadata["help"], f.metadata["min"], f.metadata["max"])


def test_the_defaults_validate_and_a_bound_still_refuses():
    cfg = config_mod.validate({})
    assert cfg == config_mod.defaults()
    with pytest.raises(config_mod.ConfigError, match=r"'mavlink.source_component': must be <= 255"):
        config_mod.validate({"mavlink.source_component": 256})
    with pytest.raises(config_mod.ConfigError, match=r"'log.save_frames': must be one of none, jpg, png, video"):
        config_mod.validate({"log.save_frames": "gif"})
    with pytest.raises(config_mod.ConfigError, match=r"'gimbal.enabled': expected true or false"):
        config_mod.validate({"gimbal.enabled": "yes"})
