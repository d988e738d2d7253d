"""Named presets and files: a camera or pad argument is a preset name or a file path."""
from __future__ import annotations

import os

from . import _core


def load_camera_arg(value: str):
    if value in _core.camera_preset_names():
        return _core.camera_preset(value)
    if not os.path.exists(value):
        raise ValueError(f"camera '{value}': no such file or preset (presets: {', '.join(_core.camera_preset_names())})")
    return _core.load_camera(value)


def load_pad_arg(value: str):
    if value in _core.pad_preset_names():
        return _core.pad_preset(value)
    if not os.path.exists(value):
        raise ValueError(f"pad '{value}': no such file or preset (presets: {', '.join(_core.pad_preset_names())})")
    return _core.load_pad(value)
