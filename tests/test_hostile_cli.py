"""Hostile input through the command line (issue 15): a seeded set of 2,400 cases of bad images, boxes,
camera and pad files, attitude flags, config files, MAVLink URLs, sources, flight logs and argument soup, run through
``padpose.cli.main`` in worker processes with a per-case limit of 10 s, plus a sample run as real
``python -m padpose`` processes for their exit codes and signals. Each case must end in a result (exit 0,
output on stdout) or a clean error (exit 2, every stderr line ``padpose COMMAND: ...``): no signal, no
hang, no traceback. The counts are printed (``hostile CLI: ...``).
"""
from __future__ import annotations

import contextlib
import io
import json
import multiprocessing as mp
import os
import random
import subprocess
import sys
import time
import traceback
from pathlib import Path

import numpy as np
import pytest

import padpose as pp
from padpose.config import SCHEMA

N_CASES = int(os.environ.get("PADPOSE_HOSTILE_CASES", "2400"))
CASE_LIMIT_S = 10.0
N_SUBPROCESS = 48
SEED = 15
GOOD_BOX = "221.9,162.4,142.8,130.1"  # the detector's box on the scene below (the corner stage finds the pad in it)

NUMBERS = ["0", "-0", "1", "-1", "2", "1e-300", "-1e-300", "1e6", "-1e6", "1e20", "1e300", "-1e308", "1e308", "1e400",
           "-1e400", "nan", "-nan", "inf", "-inf", "3.5", "499", "-499", "5e6", "2147483647", "2147483648",
           "-2147483649", "9223372036854775808", "0x10", "1_000", "", " ", "abc", "1,2", "None", "true", "[]", "{}",
           "0.0000001", "65535", "65536", "180", "-90.0001", "360.5", "1e-5"]


# ----------------------------------------------------------------------------- the files cases are made of
def _png_claiming(w, h):
    """A PNG whose header says w x h and whose data stops right after it."""
    import struct
    import zlib

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", len(ihdr)) + chunk + struct.pack(">I", zlib.crc32(chunk)) + b"\0\0\0\x10IDAT"


def make_corpus(root: Path, rng: random.Random) -> dict:
    from padpose.sim.render import pose_from_attitude, render_frame

    root.mkdir(parents=True, exist_ok=True)
    cam = pp.camera_preset("rpi_v2_640x480")
    pad = pp.pad_preset("paper")
    R, C = pose_from_attitude(6.0, 0.3, -0.2, 0.4)
    img, _ = render_frame(cam, pad, R, C, supersample=2, seed=3)
    good = root / "good.png"
    pp.imwrite(str(good), img)
    jpg = root / "good.jpg"
    pp.imwrite(str(jpg), img, 90)
    png_bytes, jpg_bytes = good.read_bytes(), jpg.read_bytes()
    images = [str(good), str(jpg)]

    def put(name, data):
        p = root / name
        p.write_bytes(data)
        images.append(str(p))

    for k, frac in enumerate((0.01, 0.1, 0.5, 0.9, 0.999)):
        put(f"trunc{k}.png", png_bytes[:max(1, int(len(png_bytes) * frac))])
        put(f"trunc{k}.jpg", jpg_bytes[:max(1, int(len(jpg_bytes) * frac))])
    for k in range(6):
        b = bytearray(jpg_bytes)
        for _ in range(rng.randint(1, 40)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        put(f"flipped{k}.jpg", bytes(b))
    put("random.jpg", bytes(rng.randrange(256) for _ in range(5000)))
    put("empty.png", b"")
    put("text.png", b"this is not an image\n")
    put("huge_claim.png", _png_claiming(100000, 100000))
    put("big_claim.png", _png_claiming(16000, 16000))
    for name, arr in (("small.png", pp.resize(img, 320, 240)), ("tiny.png", np.zeros((1, 1, 3), np.uint8)),
                      ("grey.png", np.full((480, 640), 128, np.uint8)), ("wide.png", np.zeros((2, 4000, 3), np.uint8)),
                      ("big.jpg", np.full((3000, 4000, 3), 90, np.uint8))):
        p = root / name
        pp.imwrite(str(p), arr)
        images.append(str(p))
    (root / "folder.jpg").mkdir()
    images += [str(root / "folder.jpg"), str(root / "missing.png"), "/dev/null", "-", str(root)]

    # Camera files: the preset's own file, then each value made hostile, and broken files.
    base = root / "cam.yaml"
    pp.save_camera(cam, str(base))
    cam_text = base.read_text()
    cameras = ["rpi_v2_640x480", str(base), "nonexistent_preset", str(root / "missing.yaml"), str(root / "folder.jpg")]
    data_line = next(line for line in cam_text.splitlines() if "data:" in line and "499" in line)
    dist_line = [line for line in cam_text.splitlines() if "data:" in line][-1]
    for k in range(40):
        text = cam_text
        what = rng.choice(["K", "dist", "size", "cut", "junk", "shape"])
        if what == "K":
            vals = ["499.", "0.", "323.", "0.", "501.", "234.", "0.", "0.", "1."]
            vals[rng.choice([0, 2, 4, 5, 8, 1])] = rng.choice(NUMBERS[:24])
            text = text.replace(data_line, "   data: [ " + ", ".join(vals) + " ]")
        elif what == "dist":
            vals = ["0.17", "-0.27", "-0.0043", "0.0006", "-0.2"]
            vals[rng.randrange(5)] = rng.choice(NUMBERS[:24])
            text = text.replace(dist_line, "   data: [ " + ", ".join(vals) + " ]")
        elif what == "size":
            text = text.replace("image_width: 640", "image_width: " + rng.choice(NUMBERS))
        elif what == "cut":
            text = text[:rng.randrange(len(text))]
        elif what == "junk":
            text = "".join(rng.choice("%:[]{}!\n -#abc01.,&*|>'\"\t") for _ in range(rng.randint(1, 300)))
        else:
            text = text.replace("rows: 3", "rows: " + rng.choice(["2", "4", "0", "-1", "1000000"]), 1)
        p = root / f"cam{k}.yaml"
        p.write_text(text)
        cameras.append(str(p))
    (root / "cam_bin.yaml").write_bytes(bytes(rng.randrange(256) for _ in range(400)))
    cameras.append(str(root / "cam_bin.yaml"))

    pads = ["paper", "paper_quarter", "sharp_squares", "nonexistent", str(root / "missing_pad.yaml")]
    for k in range(25):
        lines = {"width_m": rng.choice(["1.42", "0.5"] + NUMBERS), "height_m": rng.choice(["1.12", "0.4"] + NUMBERS)}
        body = "".join(f"{key}: {val}\n" for key, val in lines.items())
        r = rng.random()
        if r < 0.3:
            cols = rng.choice([["red", "blue", "white", "black"], ["red"], [], ["pink"] * 4, ["red"] * 100,
                               ["black", "white", "yellow", "black"]])
            body += "quadrants: [" + ", ".join(cols) + "]\n"
        elif r < 0.4:
            body += "quadrants: red blue\n"
        elif r < 0.5:
            body += rng.choice(["colour: red\n", "no colon here\n", "width_m: 1\n" * 1000, "\x00\xff\n"])
        elif r < 0.6:
            body = body[:rng.randrange(len(body) + 1)]
        p = root / f"pad{k}.yaml"
        p.write_text(body, errors="surrogateescape")
        pads.append(str(p))

    configs = [str(root / "missing_config.yaml")]
    keys = list(SCHEMA)
    values = [None, True, False, 0, -1, 1e300, float("nan"), float("inf"), "", "x", [], {}, [1, 2, 3], [[1]], {"a": 1},
              "udpout:127.0.0.1:9", [47.1, 8.2], [1e9, 1e9], "lines", "sharp", 10**30, "1e400", -0.0]
    for k in range(60):
        r = rng.random()
        if r < 0.6:
            doc = {}
            for _ in range(rng.randint(1, 4)):
                key = rng.choice(keys + ["unknown.key", "mavlink", "log"])
                val = rng.choice(values)
                if "." in key and rng.random() < 0.5:
                    sec, sub = key.split(".", 1)
                    if isinstance(doc.setdefault(sec, {}), dict):
                        doc[sec][sub] = val
                else:
                    doc[key] = val
            text = json.dumps(doc, allow_nan=True).replace("NaN", ".nan").replace("Infinity", ".inf")
        elif r < 0.7:
            text = "[" * 5000 + "]" * 5000
        elif r < 0.8:
            text = "".join(rng.choice(":-[]{}!&*\n #'\"ab%@`|>") for _ in range(rng.randint(0, 200)))
        elif r < 0.9:
            text = "a: &a [1,2]\nb: &b [*a,*a,*a,*a]\nc: &c [*b,*b,*b,*b]\nd: [*c,*c,*c,*c]\nsource: !!python/object:os.system x\n"
        else:
            text = None
        p = root / f"config{k}.yaml"
        if text is None:
            p.write_bytes(bytes(rng.randrange(256) for _ in range(300)))
        else:
            p.write_text(text)
        configs.append(str(p))

    # Sources: a folder of good frames, folders of broken ones, files that are no video.
    frames = root / "frames"
    frames.mkdir()
    for i in range(3):
        pp.imwrite(str(frames / f"frame{i:04d}_{1700000000 + i / 10:.6f}.jpg"), img, 90)
    broken = root / "broken_frames"
    broken.mkdir()
    for i in range(3):
        (broken / f"f{i}.jpg").write_bytes(jpg_bytes[: 50 * (i + 1)])
    mixed = root / "mixed_frames"
    mixed.mkdir()
    pp.imwrite(str(mixed / "a.jpg"), img, 90)
    (mixed / "b.jpg").write_bytes(b"junk")
    pp.imwrite(str(mixed / "c.png"), np.zeros((240, 320, 3), np.uint8))
    (root / "no_images").mkdir()
    (root / "no_images" / "readme.txt").write_text("x")
    (root / "video.avi").write_bytes(bytes(rng.randrange(256) for _ in range(3000)))
    (root / "notimage.jpg").write_bytes(b"garbage\n")
    truth = root / "truth.jsonl"
    truth.write_text("\n".join(json.dumps({"index": i, "name": f"frame{i:04d}_{1700000000 + i / 10:.6f}.jpg",
                                           "bbox": [221.9, 162.4, 142.8, 130.1]}) for i in range(3)) + "\n")
    bad_truth = root / "bad_truth.jsonl"
    bad_truth.write_text('{"index": 0, "bbox": [1e308, 1e308, 1e308, 1e308]}\n{"index": "x"}\nnot json\n')
    sources = [str(frames), str(broken), str(mixed), str(root / "no_images"), str(root / "video.avi"),
               str(root / "notimage.jpg"), str(good), str(root / "missing_source"), "/dev/video99", "7", "picam",
               "! ! !", "notanelement ! appsink", str(root / "folder.jpg"), "", "-"]
    urls = ["none", "udpout:127.0.0.1:9", "bogus:xyz", "udpout:", "udpout:127.0.0.1", "udpout:127.0.0.1:0",
            "udpout:127.0.0.1:70000", "udpin:0.0.0.0:-1", "tcp:127.0.0.1:abc", "tcp:127.0.0.1:1", "/dev/",
            "/dev/ttyNOPE,57600", "/dev/ttyNOPE,fast", "udp: 1.2.3.4:5", "http://example.com", "", "x" * 3000,
            "udpout:[::1]:14550", "serial:/dev/ttyS0", "udpout:256.256.256.256:14550"]
    # Flight log folders as replay finds them: broken meta.json, records padpose run did not write.
    logs = []
    meta_ok = {"camera": {"fx": 499.0, "fy": 501.0, "cx": 323.0, "cy": 234.0, "dist": [0.17, -0.27, -0.0043, 0.0006, -0.2],
                          "width": 640, "height": 480}, "pad": {"width_m": 1.42, "height_m": 1.12}, "config": {"pad": "paper"}}
    (frames / ".." / "log_frames").mkdir()
    pp.imwrite(str(frames / ".." / "log_frames" / "f0.jpg"), img, 90)
    good_rec = {"index": 0, "t_capture": 1.0, "frame_file": "../log_frames/f0.jpg", "box": {"box": [221.9, 162.4, 142.8, 130.1]}}
    recs_junk = [good_rec, [1, 2], 7, "x", {"frame_file": "../log_frames/f0.jpg", "box": {"box": "abc"}},
                 {"frame_file": "../log_frames/f0.jpg", "box": {"box": [1e308, 1e308, 1e308, 1e308]}, "index": 1, "t_capture": 2},
                 {"frame_file": "../log_frames/f0.jpg", "box": {"box": [1, 2, 3]}},
                 {"frame_file": "../log_frames/f0.jpg", "box": {"box": [221, 162, 142, 130]}, "attitude": {"roll": "x"}},
                 {"frame_file": "../log_frames/f0.jpg", "box": {"box": [221, 162, 142, 130]}, "attitude": {"roll": 1e30, "pitch": 0, "yaw": 0}},
                 {"frame_file": "/nonexistent.jpg", "box": {"box": [221, 162, 142, 130]}},
                 {"frame_file": "../notimage.jpg", "box": {"box": [221, 162, 142, 130]}, "index": 3, "t_capture": "t"},
                 {"frame_file": "../log_frames/f0.jpg", "box": {"box": [221, 162, 142, 130], "prior": [[1, 2]]}},
                 {"frame_file": "../log_frames/f0.jpg", "box": None, "pose": {"position_m": "abc"}}]
    for name, meta_text, recs in (
            ("log_meta_junk", "not json {", [good_rec]), ("log_meta_list", "[1, 2]", [good_rec]),
            ("log_meta_nocam", json.dumps({"pad": {}}), [good_rec]),
            ("log_meta_badcam", json.dumps({**meta_ok, "camera": {**meta_ok["camera"], "cx": 1e308}}), [good_rec]),
            ("log_meta_strcam", json.dumps({**meta_ok, "camera": {**meta_ok["camera"], "fx": "x"}}), [good_rec]),
            ("log_meta_mount", json.dumps({**meta_ok, "config": {"pad": "paper", "mount": [[1, 2], [3]]}}), [good_rec]),
            ("log_meta_pad", json.dumps({**meta_ok, "config": {"pad": "nonexistent"}}), [good_rec]),
            ("log_records_junk", json.dumps(meta_ok), recs_junk), ("log_empty", json.dumps(meta_ok), [])):
        d = root / name
        d.mkdir()
        (d / "meta.json").write_text(meta_text)
        (d / "frames.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs) + '{"index": 9, "t_cap')
        logs.append(str(d))
    return {"images": images, "good": str(good), "cameras": cameras, "pads": pads, "configs": configs, "logs": logs,
            "sources": sources, "urls": urls, "truth": [str(truth), str(bad_truth), str(root / "missing_truth")],
            "root": str(root), "frames": str(frames)}


# ----------------------------------------------------------------------------- the cases
def _box(rng):
    r = rng.random()
    if r < 0.25:
        return GOOD_BOX
    if r < 0.7:
        return ",".join(rng.choice(NUMBERS[:30] + ["100", "200", "640", "480", "-10"]) for _ in range(4))
    if r < 0.85:
        return ",".join(f"{rng.uniform(-700, 1400):.3g}" for _ in range(4))
    return rng.choice(["1,2,3", "1,2,3,4,5", "", ",,,", "a,b,c,d", "1e6,1e6,1e6,1e6", "0,0,1e6,1e6", "0,0,1e20,1e20",
                       "0,0,1e308,1e308", "0,0,2560,1920", "-1000,0,2500,1"])


def _attitude(rng):
    return ",".join(rng.choice(NUMBERS[:26] + ["2.5", "-1", "45", "89.9", "90", "179"]) for _ in range(rng.choice([1, 2, 2, 3, 4])))


def make_cases(c: dict, rng: random.Random, n: int) -> list[tuple[str, list[str]]]:
    """(kind, argv) pairs: estimate, detect, run, calibrate and argument soup (any command, random flags)."""
    cases = []
    pick = rng.choice

    def estimate():
        # Mostly one hostile value among good ones (so each reaches the stage it is meant for), else several.
        one = pick(["image", "box", "camera", "pad", "attitude", "sigma", "model", "all", "all"])
        hostile = lambda what: one in (what, "all") and rng.random() < (0.6 if one == "all" else 1.0)  # noqa: E731
        imgs = [pick(c["images"]) if hostile("image") else c["good"] for _ in range(rng.choice([1, 1, 1, 2, 3]))]
        a = ["estimate", *imgs]
        if one != "model" or rng.random() < 0.3:
            a.append(f"--bbox={_box(rng) if hostile('box') else GOOD_BOX}")
        if hostile("camera"):
            a += ["--camera", pick(c["cameras"])]
        if hostile("pad"):
            a += ["--pad", pick(c["pads"])]
        if hostile("attitude"):
            a.append(f"--attitude={_attitude(rng)}")
        elif rng.random() < 0.3:
            a.append(f"--attitude={rng.uniform(-20, 20):.2f},{rng.uniform(-20, 20):.2f}")
        if hostile("sigma"):
            a.append(f"--attitude-sigma={pick(NUMBERS)}")
        if hostile("model"):
            a += ["--model", pick(c["images"] + c["cameras"])]
        if rng.random() < 0.4:
            a += ["--method", pick(["lines", "paper", "sharp"])]
        if rng.random() < 0.2:
            a += ["--pose", pick(["ippe", "homography", "linear"])]
        if rng.random() < 0.7:
            a.append("--json")
        return a

    def detect():
        a = ["detect", *[pick(c["images"]) for _ in range(rng.choice([1, 1, 2]))]]
        if rng.random() < 0.2:
            a += ["--imgsz", pick(["320x256", "0x0", "99999x99999", "32x32", "axb", "320", "-32x-32", "4096x16"])]
        if rng.random() < 0.2:
            a.append(f"--score={pick(NUMBERS)}")
        if rng.random() < 0.2:
            a.append(f"--max={pick(NUMBERS)}")
        if rng.random() < 0.1:
            a.append(f"--threads={pick(NUMBERS)}")
        if rng.random() < 0.05:
            a += ["--model", pick(c["images"] + c["cameras"])]
        if rng.random() < 0.6:
            a.append("--json")
        return a

    def run():
        one = pick(["source", "mavlink", "config", "camera", "pad", "model", "flags", "all", "all"])
        hostile = lambda what: one in (what, "all") and rng.random() < (0.5 if one == "all" else 1.0)  # noqa: E731
        a = ["run", "--source", pick(c["sources"]) if hostile("source") else c["frames"], "--fast", "--quiet",
             "--max-frames", pick(["0", "-1", "x", "1e3", "1"]) if hostile("flags") else "3",
             "--mavlink", pick(c["urls"]) if hostile("mavlink") else pick(["none", "none", "udpout:127.0.0.1:9"])]
        if rng.random() < 0.7:
            a.append("--no-attitude")
        if hostile("config"):
            a += ["--config", pick(c["configs"])]
        if hostile("camera"):
            a += ["--camera", pick(c["cameras"])]
        if hostile("pad"):
            a += ["--pad", pick(c["pads"])]
        if hostile("model"):
            a += ["--model", "truth:" + pick(c["truth"]) if rng.random() < 0.7 else pick(c["images"])]
        elif rng.random() < 0.3:
            a += ["--model", "truth:" + c["truth"][0]]
        if rng.random() < 0.2:
            a += ["--method", pick(["lines", "paper", "sharp"])]
        if hostile("flags"):
            r = rng.random()
            if r < 0.2:
                a.append(f"--fps={pick(NUMBERS)}")
            elif r < 0.4:
                a += ["--land-at", pick(["47.1,8.2", "91,0", "nan,nan", "1,2,3", "x"]), "--within", pick(NUMBERS)]
            elif r < 0.55:
                a.append(f"--start-time={pick(['0', '1e300', '-5', 'nan', '1700000000', '1e10'])}")
            elif r < 0.7:
                a += ["--activate", pick(["always", "gps", "autopilot_mode", "gps_or_mode", "never"])]
            elif r < 0.85:
                a += ["--log", pick([str(Path(c["root"]) / "logs"), "/dev/null/x", "/proc/x", c["good"]]),
                      "--save-frames", pick(["none", "jpg", "png", "video", "gif"])]
            else:
                a += ["--signing-key", pick(c["images"] + c["cameras"] + ["/missing/key"])]
        elif rng.random() < 0.15:
            a += ["--log", str(Path(c["root"]) / "logs"), "--save-frames", pick(["jpg", "png", "video"])]
        if rng.random() < 0.3:
            a.append("--json")
        return a

    def calibrate():
        a = ["calibrate", "--images", pick([str(Path(c["root"]) / "*.png"), str(Path(c["root"]) / "trunc*"),
                                            str(Path(c["root"]) / "nothing*"), c["good"], "/dev/null"])]
        if rng.random() < 0.5:
            a += ["--board", pick(["9x6", "1x1", "100000x100000", "axb", "0x0", "101x2", "3x3"])]
        if rng.random() < 0.4:
            a.append(f"--square={pick(NUMBERS)}")
        if rng.random() < 0.4:
            a += ["-o", pick(["/nonexistent/dir/cam.yaml", str(Path(c["root"]) / "out.yaml"), c["root"], "/proc/x.yaml"])]
        if rng.random() < 0.5:
            a.append("--json")
        return a

    def soup():
        cmd = pick(["estimate", "detect", "run", "calibrate", "replay", "bench", "demo", "eval", "train", "nope", ""])
        a = [cmd] if cmd else []
        flags = ["--bbox", "--camera", "--pad", "--attitude", "--json", "--source", "--mavlink", "--config", "--max",
                 "--threads", "--per-bin", "--repeat", "--seconds", "--fps", "--frames", "--n", "--epochs", "--batch",
                 "--supersample", "--imgsz", "--help-config", "--version", "-o", "--board", "--square", "--method",
                 "--suite", "--seed", "--start-height", "--lr", "--renders", "--score", "--max-frames", "--"]
        for _ in range(rng.randint(0, 5)):
            r = rng.random()
            if r < 0.5:
                a.append(pick(flags))
                if rng.random() < 0.8:
                    a.append(pick(NUMBERS + c["images"][:5] + ["x" * 500, "\u00e9\u4e2d", "-", "--json"]))
            else:
                a.append(pick(NUMBERS + c["images"][:5]))
        if cmd in ("bench", "demo", "eval", "train") and "--help-config" not in a:
            # only their argument checks: each one is given a value out of its range, so none starts its long work
            a = [cmd, pick({"bench": ["--per-bin", "--repeat"], "demo": ["--seconds", "--fps", "--supersample",
                                                                          "--start-height"],
                            "eval": ["--n"], "train": ["--epochs", "--batch", "--threads", "--lr"]}[cmd]),
                 pick(["0", "-1", "1e9", "nan", "x", "1e400", "-0"])]
        if cmd == "replay":
            a = ["replay", pick([c["root"], c["frames"], "/nonexistent", c["good"], "/dev/null"])] + a[1:2]
        return a

    def replay():
        return ["replay", pick(c["logs"] + [c["frames"], c["good"], "/nonexistent"])] + (["--json"] if rng.random() < 0.5 else [])

    kinds = [(estimate, 0.41), (detect, 0.1), (run, 0.27), (calibrate, 0.05), (replay, 0.03), (soup, 0.14)]
    for k in range(n):
        r, acc = rng.random(), 0.0
        for fn, w in kinds:
            acc += w
            if r < acc:
                break
        cases.append((fn.__name__, fn()))
    return cases


# ----------------------------------------------------------------------------- running them
def _worker(conn, cwd):
    os.chdir(cwd)
    from padpose.cli import main

    while True:
        argv = conn.recv()
        if argv is None:
            return
        out, err = io.StringIO(), io.StringIO()
        tb = None
        t0 = time.monotonic()
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                code = main(list(argv))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        except BaseException:  # noqa: BLE001 - what the test is looking for
            code, tb = None, traceback.format_exc()
        conn.send((code, out.getvalue()[-4000:], err.getvalue()[-4000:], tb, time.monotonic() - t0))


def judge(argv, code, out, err, tb) -> str | None:
    """None when the case ended as it must; else what is wrong."""
    if tb is not None:
        return "traceback"
    if "Traceback (most recent call last)" in out + err:
        return "traceback"
    if code not in (0, 2):
        return f"exit code {code}"
    lines = [line for line in err.splitlines() if line.strip()]
    if any(not line.startswith("padpose") for line in lines):
        return "stderr line not 'padpose ...: reason'"
    if code == 2 and not lines:
        return "exit 2 without a reason"
    if code == 0 and not out.strip() and not err.strip():
        return "exit 0 without a result"
    if code == 0 and "--json" in argv and argv[:1] in (["estimate"], ["detect"]):
        try:
            [json.loads(line) for line in out.splitlines() if line.strip()]
        except json.JSONDecodeError:
            return "--json output is not JSON lines"
    return None


class Pool:
    """Worker processes that each run cases one at a time; a case over its limit kills its worker (a hang)."""

    def __init__(self, n, cwd):
        self.ctx = mp.get_context("spawn")
        self.cwd = cwd
        self.workers = [self._start() for _ in range(n)]

    def _start(self):
        a, b = self.ctx.Pipe()
        p = self.ctx.Process(target=_worker, args=(b, self.cwd), daemon=True)
        p.start()
        return [p, a, None, 0.0]  # process, conn, case index, start time

    def run(self, cases, limit_s):
        results = [None] * len(cases)
        todo = list(range(len(cases)))[::-1]
        busy = 0
        while todo or busy:
            for w in self.workers:
                if w[2] is None and todo:
                    i = todo.pop()
                    w[1].send(cases[i])
                    w[2], w[3] = i, time.monotonic()
                    busy += 1
            time.sleep(0.002)
            for k, w in enumerate(self.workers):
                if w[2] is None:
                    continue
                i = w[2]
                if w[1].poll():
                    try:
                        results[i] = ("done",) + w[1].recv()
                    except EOFError:
                        results[i] = ("signal", w[0].exitcode)
                elif not w[0].is_alive():
                    results[i] = ("signal", w[0].exitcode)
                elif time.monotonic() - w[3] > limit_s:
                    results[i] = ("hang", limit_s)
                else:
                    continue
                busy -= 1
                if results[i][0] != "done":
                    w[0].kill()
                    w[0].join()
                    self.workers[k] = self._start()
                else:
                    w[2] = None
        return results

    def close(self):
        for w in self.workers:
            try:
                w[1].send(None)
            except (BrokenPipeError, OSError):
                pass
        for w in self.workers:
            w[0].join(timeout=5)
            if w[0].is_alive():
                w[0].kill()


def test_hostile_input_through_the_cli(tmp_path, capsys):
    rng = random.Random(SEED)
    corpus = make_corpus(tmp_path / "corpus", rng)
    named = make_cases(corpus, rng, N_CASES)
    cases = [argv for _, argv in named]
    assert len(cases) >= min(2000, N_CASES)
    work = tmp_path / "cwd"
    work.mkdir()
    jobs = max(1, min(int(os.environ.get("PADPOSE_TEST_JOBS", "2")), os.cpu_count() or 1))
    t0 = time.monotonic()
    pool = Pool(jobs, str(work))
    try:
        results = pool.run(cases, CASE_LIMIT_S)
    finally:
        pool.close()
    wall = time.monotonic() - t0
    signals = [(cases[i], r[1]) for i, r in enumerate(results) if r[0] == "signal"]
    hangs = [cases[i] for i, r in enumerate(results) if r[0] == "hang"]
    bad = []
    by_code: dict = {}
    slowest = 0.0
    for i, r in enumerate(results):
        if r[0] != "done":
            continue
        _, code, out, err, tb, secs = r
        slowest = max(slowest, secs)
        by_code[code] = by_code.get(code, 0) + 1
        why = judge(cases[i], code, out, err, tb)
        if why:
            bad.append((why, cases[i], code, (tb or err)[-600:]))
    tracebacks = [b for b in bad if b[0] == "traceback"]
    kinds: dict = {}
    for kind, _ in named:
        kinds[kind] = kinds.get(kind, 0) + 1

    # A sample as real processes: their exit codes and signals, and a closed stdout pipe.
    sample = random.Random(SEED + 1).sample(cases, N_SUBPROCESS)
    env = dict(os.environ)
    package_dir = str(Path(pp.__file__).resolve().parents[1])  # the run must find this padpose from another folder
    env["PYTHONPATH"] = os.pathsep.join([package_dir] + [x for x in env.get("PYTHONPATH", "").split(os.pathsep) if x])
    sub_bad, sub_codes, sub_signals = [], {}, 0
    t1 = time.monotonic()
    for argv in sample:
        try:
            p = subprocess.run([sys.executable, "-m", "padpose", *argv], capture_output=True, text=True, env=env,
                               cwd=work, timeout=CASE_LIMIT_S + 5, errors="replace")
        except subprocess.TimeoutExpired:
            sub_bad.append(("hang", argv))
            continue
        if p.returncode < 0:
            sub_signals += 1
        sub_codes[p.returncode] = sub_codes.get(p.returncode, 0) + 1
        why = judge(argv, p.returncode, p.stdout, p.stderr, None)
        if why:
            sub_bad.append((why, argv, p.returncode, p.stderr[-600:]))
    pipe_codes = []
    for argv in (["estimate", corpus["good"], corpus["good"], corpus["good"], f"--bbox={GOOD_BOX}", "--json"],
                 ["detect", corpus["good"], corpus["good"], corpus["good"], "--json"],
                 ["run", "--help-config"]):
        p = subprocess.Popen([sys.executable, "-m", "padpose", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             cwd=work, env=env)
        p.stdout.readline()
        p.stdout.close()  # `| head -1`
        err = p.stderr.read().decode(errors="replace")
        p.stderr.close()
        p.wait(timeout=60)
        pipe_codes.append(p.returncode)
        if "Traceback" in err or p.returncode not in (0, 141):
            sub_bad.append(("closed pipe", argv, p.returncode, err[-600:]))
    sub_wall = time.monotonic() - t1

    with capsys.disabled():
        print(f"\nhostile CLI: {len(cases)} cases ({', '.join(f'{k} {v}' for k, v in sorted(kinds.items()))}) in {wall:.0f} s "
              f"on {jobs} workers: exit codes {dict(sorted((str(k), v) for k, v in by_code.items()))}; "
              f"{len(signals)} signals, {len(hangs)} hangs, {len(tracebacks)} tracebacks, {len(bad) - len(tracebacks)} "
              f"other faults; slowest case {slowest:.1f} s")
        print(f"hostile CLI: subprocess sample {len(sample)} cases + 3 closed pipes in {sub_wall:.0f} s: exit codes "
              f"{dict(sorted((str(k), v) for k, v in sub_codes.items()))}, closed pipes {pipe_codes}, {sub_signals} signals, "
              f"{len(sub_bad)} faults")
    if os.environ.get("PADPOSE_HOSTILE_DUMP"):
        Path(os.environ["PADPOSE_HOSTILE_DUMP"]).write_text(json.dumps(
            {"bad": bad, "sub_bad": sub_bad, "signals": signals, "hangs": hangs,
             "slowest": sorted(((r[5], cases[i]) for i, r in enumerate(results) if r[0] == "done"), reverse=True)[:10]},
            indent=1, default=str))
    assert not signals, signals[:5]
    assert not hangs, hangs[:5]
    assert not bad, bad[:8]
    assert not sub_bad, sub_bad[:5]
    assert by_code.get(0, 0) > len(cases) // 10 and by_code.get(2, 0) > len(cases) // 4  # results and refusals both exercised
