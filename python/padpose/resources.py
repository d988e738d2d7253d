"""Named presets and files: a camera or pad argument is a preset name or a file path."""
from __future__ import annotations

import os

from . import _core


def _preset_or_file(what: str, value: str, names, preset, load):
    if value in names():
        return preset(value)
    if not os.path.exists(value):
        raise ValueError(f"{what} '{value}': no such file or preset (presets: {', '.join(names())})")
    return load(value)


def load_camera_arg(value: str):
    return _preset_or_file("camera", value, _core.camera_preset_names, _core.camera_preset, _core.load_camera)


def load_pad_arg(value: str):
    return _preset_or_file("pad", value, _core.pad_preset_names, _core.pad_preset, _core.load_pad)
