"""What a user gets from an install: a plain `pip install .` pulls what detects and flies; where onnxruntime
or pymavlink is absent (the Debian package) each command says so in one line with exit code 2; the help
text and the package's namespace are what they claim."""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tomllib
import types
from pathlib import Path

import pytest

import padpose
from padpose.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]


def test_a_plain_install_depends_on_what_detects_and_flies():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = {d.split(";")[0].split(">")[0].split("=")[0].split("<")[0].strip().lower() for d in meta["dependencies"]}
    assert {"numpy", "pyyaml", "onnxruntime", "pymavlink"} <= names
    assert set((ROOT / "requirements" / "demo.txt").read_text().split()) >= {"numpy", "pyyaml", "onnxruntime",
                                                                           "pymavlink"}


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    from padpose.sim import pose_from_attitude, render_frame

    cam, pad = padpose.camera_preset("rpi_v2_640x480"), padpose.pad_preset("paper")
    R, C = pose_from_attitude(5.0, 0.2, -0.1, 0.5, 0.0, 0.0)
    img, truth = render_frame(cam, pad, R, C, seed=2)
    d = tmp_path_factory.mktemp("frame")
    padpose.imwrite(str(d / "0000.png"), img, 95)
    return d, truth


def _without(module, argv):
    """`padpose ARGV` in a process where ``import MODULE`` fails, as on a Debian install without it."""
    code = (f"import sys; sys.modules[{module!r}] = None\n"
            "from padpose.cli import main\nsys.exit(main(sys.argv[1:]))")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    return subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, env=env, timeout=120)


def _one_line(proc, *words):
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    for w in words:
        assert w in lines[0], lines[0]


def test_detect_without_onnxruntime_is_one_line(frame):
    _one_line(_without("onnxruntime", ["detect", str(frame[0] / "0000.png")]), "onnxruntime", "pip install")


def test_estimate_without_onnxruntime_needs_a_box_and_works_with_one(frame, tmp_path):
    img = str(frame[0] / "0000.png")
    _one_line(_without("onnxruntime", ["estimate", img]), "onnxruntime", "--bbox")
    x, y, w, h = frame[1]["bbox"]
    proc = _without("onnxruntime", ["estimate", img, "--bbox", f"{x - 5:.1f},{y - 5:.1f},{w + 10:.1f},{h + 10:.1f}"])
    assert proc.returncode == 0 and "position" in proc.stdout, proc.stdout + proc.stderr
    z = float(proc.stdout.split("position")[1].split()[2])
    assert abs(z - 5.0) < 0.05  # 1 % of the 5 m height


def test_run_without_onnxruntime_or_pymavlink_is_one_line(frame):
    common = ["run", "--source", str(frame[0]), "--fast", "--no-attitude"]
    _one_line(_without("onnxruntime", common + ["--mavlink", "none"]), "no detector", "onnxruntime")
    _one_line(_without("pymavlink", common + ["--mavlink", "udpout:127.0.0.1:14999"]), "pymavlink", "pip install")


def test_the_namespace_holds_only_the_api():
    assert "annotations" not in dir(padpose)
    # the core's types and functions, and the submodules imported so far; no stray names (a __future__ feature)
    stray = [n for n in dir(padpose) if not n.startswith("_") and not callable(getattr(padpose, n))
             and not isinstance(getattr(padpose, n), types.ModuleType)]
    assert stray == [], stray


def _subparser(name):
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def test_estimate_help_lists_every_preset_of_the_core():
    text = _subparser("estimate").format_help()
    for name in padpose.pad_preset_names() + padpose.camera_preset_names():
        assert name in text, name
    assert len(padpose.pad_preset_names()) >= 3


def test_train_help_explains_every_option_and_wraps():
    p = _subparser("train")
    for a in p._actions:
        if a.option_strings and a.dest != "help":
            assert a.help, f"train {a.option_strings[0]} has no help text"
    assert all(len(line) <= 80 for line in p.description.splitlines())
