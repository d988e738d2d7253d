"""The ONNX detector (every output layout it reads, on models whose outputs are known exactly),
NMS, error messages, the CLI, the tracker, and the bundled model on fresh renders."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

padpose = pytest.importorskip("padpose")
pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (pip install onnxruntime)")
onnx = pytest.importorskip("onnx", reason="onnx is needed to build the test models (pip install onnx)")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

from padpose.detect import DEFAULT_MODEL, Detector, ModelError, nms  # noqa: E402
from padpose.tracker import DETECTOR, NONE, TRACKED, Tracker  # noqa: E402


def _const_model(path, outputs: dict, *, input_shape=(1, 3, 640, 640), uint8=False, metadata=None):
    """An ONNX model whose outputs are the given constants (+ 0 * mean(input))."""
    inp = helper.make_tensor_value_info("images", TensorProto.UINT8 if uint8 else TensorProto.FLOAT, list(input_shape))
    nodes = [helper.make_node("Cast", ["images"], ["imf"], to=TensorProto.FLOAT),
             helper.make_node("ReduceMean", ["imf"], ["m"], keepdims=0),
             helper.make_node("Mul", ["m", "zero"], ["z"])]
    inits = [numpy_helper.from_array(np.zeros((), np.float32), "zero")]
    outs = []
    for name, arr in outputs.items():
        arr = np.asarray(arr, np.float32)
        inits.append(numpy_helper.from_array(arr, name + "_c"))
        nodes.append(helper.make_node("Add", [name + "_c", "z"], [name]))
        outs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, list(arr.shape)))
    graph = helper.make_graph(nodes, "const", [inp], outs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    for k, v in (metadata or {}).items():
        e = model.metadata_props.add()
        e.key, e.value = k, v
    onnx.save(model, str(path))
    return path


def _logit(p):
    return math.log(p / (1 - p))


IMG = np.zeros((960, 1280, 3), np.uint8)  # letterboxed into 640x640: scale 0.5, pad_y 80


def test_yolov8_layout_decodes_to_original_pixels_and_suppresses_duplicates(tmp_path):
    # [1, 4+1, N]: cx cy w h score in input pixels
    cols = [[320, 240, 100, 50, 0.9], [322, 241, 100, 50, 0.8], [100, 400, 40, 40, 0.7], [500, 500, 30, 30, 0.1]]
    cols += [[0, 0, 0, 0, 0]] * 6  # real exports have thousands of candidates; N > 4 + classes
    m = _const_model(tmp_path / "v8.onnx", {"output0": np.array(cols, np.float32).T[None]})
    det = Detector(m, score_threshold=0.3)
    assert det.layout == "yolov8"
    boxes = det.detect(IMG)
    assert len(boxes) == 2  # duplicate suppressed, low score dropped
    b = boxes[0]
    assert (b.x, b.y, b.w, b.h) == pytest.approx((539.5, 269.5, 200.0, 100.0), abs=1e-4)
    assert b.score == pytest.approx(0.9, abs=1e-6)
    assert (boxes[1].x, boxes[1].y, boxes[1].w) == pytest.approx((159.5, 599.5, 80.0), abs=1e-4)


def test_yolov5_layout_multiplies_objectness_and_class(tmp_path):
    rows = [[320, 240, 100, 50, 0.9, 0.5, 1.0], [100, 100, 20, 20, 0.9, 0.2, 0.1]]  # 2 classes
    rows += [[0, 0, 0, 0, 0, 0, 0]] * 8
    m = _const_model(tmp_path / "v5.onnx", {"output": np.array(rows, np.float32)[None]})
    det = Detector(m, score_threshold=0.1)
    assert det.layout == "yolov5"
    boxes = det.detect(IMG)
    assert [round(b.score, 4) for b in boxes] == [0.9, 0.18]
    assert boxes[0].class_id == 1 and boxes[1].class_id == 0
    assert Detector(m, score_threshold=0.1, class_id=0).detect(IMG)[0].score == pytest.approx(0.45)


def _tiny_heads(cell=(6, 6), anchor=0, nc=1):
    h13 = np.full((1, 3 * (5 + nc), 13, 13), -10.0, np.float32)
    h26 = np.full((1, 3 * (5 + nc), 26, 26), -10.0, np.float32)
    base = anchor * (5 + nc)
    gy, gx = cell
    h13[0, base + 0:base + 4, gy, gx] = 0.0  # tx ty tw th
    h13[0, base + 4, gy, gx] = 5.0           # objectness logit
    h13[0, base + 5, gy, gx] = 5.0           # class logit
    return h13, h26


def test_darknet_tiny_heads_with_default_anchors(tmp_path):
    h13, h26 = _tiny_heads()
    m = _const_model(tmp_path / "tiny.onnx", {"o13": h13, "o26": h26}, input_shape=(1, 3, 416, 416))
    det = Detector(m, score_threshold=0.5)
    assert det.layout == "darknet"
    boxes = det.detect(np.zeros((416, 416, 3), np.uint8))
    assert len(boxes) == 1
    b = boxes[0]
    # cell 6 of 13 -> centre 6.5/13*416 = 208; anchor 3 of yolov3-tiny = (81, 82)
    assert (b.x, b.y, b.w, b.h) == pytest.approx((208 - 40.5 - 0.5, 208 - 41 - 0.5, 81, 82), abs=1e-3)
    assert b.score == pytest.approx(1 / (1 + math.exp(-5)) ** 2, abs=1e-5)


def test_darknet_heads_read_anchors_from_the_cfg_beside_the_model(tmp_path):
    h13, h26 = _tiny_heads(anchor=1)
    m = _const_model(tmp_path / "mine.onnx", {"o13": h13, "o26": h26}, input_shape=(1, 3, 416, 416))
    (tmp_path / "mine.cfg").write_text(
        "[net]\nwidth=416\n[yolo]\nmask = 3,4,5\nanchors = 1,2, 3,4, 5,6, 7,8, 100,60, 11,12\nclasses=1\n"
        "[yolo]\nmask = 0,1,2\nanchors = 1,2, 3,4, 5,6, 7,8, 100,60, 11,12\n")
    b = Detector(m, score_threshold=0.5).detect(np.zeros((416, 416, 3), np.uint8))[0]
    assert (b.w, b.h) == pytest.approx((100, 60), abs=1e-3)  # mask 4 of the cfg


def test_boxes_confs_layout(tmp_path):
    boxes = np.array([[[[0.25, 0.25, 0.5, 0.75]]]], np.float32)  # [1, N=1, 1, 4] x1 y1 x2 y2 fractions
    confs = np.array([[[0.8]]], np.float32)
    m = _const_model(tmp_path / "bc.onnx", {"boxes": boxes, "confs": confs}, input_shape=(1, 3, 416, 416))
    det = Detector(m)
    assert det.layout == "boxes-confs"
    b = det.detect(np.zeros((832, 832, 3), np.uint8))[0]
    assert (b.x, b.y, b.w, b.h, b.score) == pytest.approx((207.5, 207.5, 208, 416, 0.8), abs=1e-3)


def test_padpose_grid_layout_uint8_input(tmp_path):
    g = np.full((1, 5, 8, 8), -9.0, np.float32)
    g[0, :, 3, 2] = [_logit(0.95), 0.0, 0.0, math.log(2.0), 0.0]  # centre (2.5, 3.5) cells, 16 x 8 px
    m = _const_model(tmp_path / "grid.onnx", {"grid": g}, input_shape=(1, 64, 64, 3), uint8=True,
                     metadata={"padpose_layout": "grid-v1", "stride": "8"})
    det = Detector(m)
    assert det.layout == "padpose-grid" and det.input_size == (64, 64)
    b = det.detect(np.zeros((128, 128, 3), np.uint8))[0]
    assert (b.x, b.y, b.w, b.h) == pytest.approx((23.5, 47.5, 32.0, 16.0), abs=1e-4)
    assert b.score == pytest.approx(0.95, abs=1e-5)


def test_nms_keeps_the_best_of_each_cluster():
    xyxy = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [20, 20, 30, 30], [0, 0, 10, 9]], float)
    scores = np.array([0.6, 0.9, 0.5, 0.7])
    assert nms(xyxy, scores, 0.5, 10) == [1, 2]
    assert nms(xyxy, scores, 0.95, 10) == [1, 3, 0, 2]
    assert nms(xyxy, scores, 0.5, 1) == [1]


def test_missing_and_malformed_models_name_the_file(tmp_path):
    missing = tmp_path / "nope.onnx"
    with pytest.raises(ModelError, match="nope.onnx.*not found"):
        Detector(missing)
    bad = tmp_path / "garbage.onnx"
    bad.write_bytes(b"this is not a protobuf \x00\x01\x02")
    with pytest.raises(ModelError, match="garbage.onnx.*not a loadable ONNX model"):
        Detector(bad)
    odd = _const_model(tmp_path / "odd.onnx", {"out": np.zeros((1, 7), np.float32)})
    with pytest.raises(ModelError, match="odd.onnx.*unrecognised output layout"):
        Detector(odd)


def test_cli_detect_json_lines(tmp_path):
    cols = [[320, 240, 100, 50, 0.9]] + [[0, 0, 0, 0, 0]] * 7
    m = _const_model(tmp_path / "v8.onnx", {"output0": np.array(cols, np.float32).T[None]})
    img = tmp_path / "frame.png"
    padpose.imwrite(str(img), IMG)
    env_cmd = [sys.executable, "-m", "padpose", "detect", str(img), str(img), "--model", str(m), "--json"]
    r = subprocess.run(env_cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = [json.loads(s) for s in r.stdout.splitlines()]
    assert len(lines) == 2 and lines[0]["image"] == str(img)
    assert lines[0]["boxes"] == [[539.5, 269.5, 200.0, 100.0, 0.9]]
    r = subprocess.run([sys.executable, "-m", "padpose", "detect", str(img), "--model", str(tmp_path / "x.onnx")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "x.onnx" in r.stderr and "not found" in r.stderr


class _FakeDetector:
    def __init__(self, boxes):
        self.boxes, self.calls = boxes, 0

    def detect(self, image):
        from padpose.detect import Detection

        self.calls += 1
        return [Detection(*b) for b in self.boxes]


def test_tracker_skips_the_detector_while_held_and_falls_back_when_lost():
    fake = _FakeDetector([(100, 80, 40, 30, 0.9)])
    tr = Tracker(fake, max_reprojection_px=2.0)
    frame = np.zeros((480, 640, 3), np.uint8)
    s1 = tr.box_for(frame)
    assert s1.source == DETECTOR and fake.calls == 1 and s1.box.x == 100
    corners = [[110, 90], [150, 92], [148, 120], [108, 118]]
    assert tr.update_from(True, corners, 0.7)
    s2 = tr.box_for(frame)
    assert s2.source == TRACKED and fake.calls == 1
    assert (s2.box.x, s2.box.y, s2.box.w, s2.box.h) == pytest.approx((108, 90, 42, 30))
    assert s1.prior is None and s2.prior == corners  # a held box comes with its outline, for the corner stage
    assert s2.to_json()["prior"] == corners and "prior" not in s1.to_json()
    assert not tr.update_from(True, corners, 5.0)  # reprojection too large: lost
    assert tr.box_for(frame).source == DETECTOR and fake.calls == 2
    tr.update_from(False)
    fake.boxes = []
    assert tr.box_for(frame).source == NONE and fake.calls == 3
    assert tr.stats == {TRACKED: 1, DETECTOR: 2, NONE: 1}
    # max_tracked forces a fresh detection every N frames
    tr2 = Tracker(_FakeDetector([(1, 1, 10, 10, 0.5)]), max_tracked=2)
    seq = []
    for _ in range(6):
        seq.append(tr2.box_for(frame).source)
        tr2.update_from(True, corners, 0.5)
    assert seq == [DETECTOR, TRACKED, TRACKED, DETECTOR, TRACKED, TRACKED]


def _have_grounds():
    from padpose.train.renders import ground_photo_paths

    return bool(ground_photo_paths("test"))


@pytest.mark.skipif(not DEFAULT_MODEL.is_file(), reason="the bundled model has not been trained yet")
@pytest.mark.skipif(not _have_grounds(), reason="../shared/data (the held-out ground photos) not found")
def test_bundled_model_on_fresh_renders():
    """Renders it never saw (new seed, held-out ground photos or procedural grounds), 640x480."""
    from padpose.train.evaluate import by_size, iou_matrix, predict_boxes
    from padpose.train.renders import RenderSpec, render_frames

    frames = render_frames(16, seed=987654, split="test", spec=RenderSpec(pad_px=(16, 200), empty=0.0), full_size=True)
    frames += render_frames(4, seed=55, split="test", spec=RenderSpec(empty=1.0), full_size=True)
    det = Detector()
    preds = predict_boxes(det, [f[0] for f in frames])
    truths = [np.zeros((0, 4)) if f[1] is None else f[1][None] for f in frames]
    m = by_size(preds, truths, ranges=((16, 1e9),))
    assert m[">=16px"]["tp"] + m[">=16px"]["fn"] == 16
    # The shipped model reaches 12 TP, 0 FP, 4 FN here (F1 0.857; its card has the 1300-frame
    # figures); the bounds below catch a broken export or decode, not the last percent.
    assert m[">=16px"]["fp"] == 0, m
    assert m[">=16px"]["recall"] >= 0.7, m
    assert m[">=16px"]["f1"] >= 0.8, m
    assert m["pad_free"]["fp"] == 0, m
    # boxes that match are tight: mean IoU of the true positives
    ious = [max(iou_matrix(p, t)[:, 0]) for p, t in zip(preds, truths) if len(t) and len(p)]
    assert np.mean(ious) >= 0.8


def test_options_that_size_time_are_bounded():
    """(issue 15) onnxruntime would start a million threads; NMS would keep a million boxes."""
    from padpose.detect import Detector

    for kw, msg in (({"threads": 10**6}, "threads"), ({"threads": 0}, "threads"), ({"max_detections": 10**6}, "max_detections"),
                    ({"iou_threshold": float("nan")}, "iou_threshold")):
        with pytest.raises(ValueError, match=msg):
            Detector(**kw)
