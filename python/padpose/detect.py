"""Pad detection with onnxruntime: letterbox (C++ core), run, decode, NMS.

``Detector(model).detect(image)`` returns ``Detection`` boxes in the original image's pixels
(project convention: origin at the centre of the top-left pixel; ``x, y`` the box's top-left corner),
best first. It reads the output layouts people actually have:

``padpose-grid``
    The project's own model (``padpose train``): input ``uint8 [1, H, W, 3]`` BGR, one output
    ``[1, 5, H/s, W/s]`` per stride-``s`` cell: objectness logit, x and y offsets (logits), log width
    and log height in units of the stride. The ONNX metadata carries ``padpose_layout = grid-v1``
    and ``stride``.
``yolov8``
    ``[1, 4 + classes, N]``: ``cx, cy, w, h`` in input pixels, then per-class scores (already
    sigmoid), as ultralytics exports YOLOv8/v11.
``yolov5``
    ``[1, N, 5 + classes]``: ``cx, cy, w, h, objectness, class scores``, as YOLOv5's ``export.py``.
``darknet``
    YOLOv3 / YOLOv3-tiny heads exported from darknet before the ``[yolo]`` layer: one output per
    scale, ``[1, A*(5+classes), gh, gw]`` (or ``[1, A, gh, gw, 5+classes]``) of raw logits. The
    anchors come from the ``.cfg`` beside the model (same name) when there is one, else the
    darknet defaults for 3 scales (YOLOv3) or 2 scales (YOLOv3-tiny).
``boxes-confs``
    Two outputs ``[1, N, 1, 4]`` (x1, y1, x2, y2 as fractions of the input) and ``[1, N, classes]``,
    as the common darknet-to-ONNX converters write YOLOv3/v4.

onnxruntime is imported lazily: ``pip install onnxruntime``.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np

#: The bundled model for the default quadrant pad.
DEFAULT_MODEL = Path(__file__).resolve().parent / "models" / "padpose_quadrant.onnx"

# darknet's published anchors (input pixels at 416) and the masks of their .cfg files.
_YOLOV3_ANCHORS = [(10, 13), (16, 30), (33, 23), (30, 61), (62, 45), (59, 119), (116, 90), (156, 198), (373, 326)]
_YOLOV3_MASKS = [[6, 7, 8], [3, 4, 5], [0, 1, 2]]  # first [yolo] layer = coarsest grid
_YOLOV3_TINY_ANCHORS = [(10, 14), (23, 27), (37, 58), (81, 82), (135, 169), (344, 319)]
_YOLOV3_TINY_MASKS = [[3, 4, 5], [1, 2, 3]]  # as in darknet's yolov3-tiny.cfg


class ModelError(ValueError):
    """The model file is missing, unreadable, or has an output layout this module does not know."""


@dataclass(frozen=True)
class Detection:
    """One detected pad: box in original-image pixels (top-left corner, size) and its score 0..1."""

    x: float
    y: float
    w: float
    h: float
    score: float
    class_id: int = 0

    @property
    def box(self):
        """The box as a core ``padpose.Box`` (what ``roi_from_box`` and ``estimate_frame`` take)."""
        import padpose

        return padpose.Box(self.x, self.y, self.w, self.h)

    def as_list(self, ndigits: int = 2) -> list[float]:
        """``[x, y, w, h, score]``, rounded for JSON."""
        return [round(self.x, ndigits), round(self.y, ndigits), round(self.w, ndigits), round(self.h, ndigits),
                round(self.score, 4)]


@dataclass
class DetectorOptions:
    threads: int = 1                    # onnxruntime intra-op threads, 1-256 (1: leave cores to the pipeline)
    input_size: tuple[int, int] | None = None  # (width, height) of the network input; None: the model's own
    score_threshold: float | None = None  # minimum score kept (0..1); None: the model's own
    #                                       recommendation (metadata "score_threshold"), else 0.3
    iou_threshold: float = 0.45         # NMS: a box overlapping a better one by more than this is dropped
    max_detections: int = 20            # boxes returned at most, best first (1-1000)
    class_id: int | None = None         # keep only this class (None: all classes)


def _session_options(ort, threads: int):
    so = ort.SessionOptions()
    so.intra_op_num_threads = max(1, int(threads))
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3
    return so


def import_onnxruntime():
    try:
        import onnxruntime as ort
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError("padpose.detect needs onnxruntime: pip install onnxruntime") from exc
    return ort


def parse_darknet_cfg(path: str | os.PathLike) -> list[tuple[list[int], list[tuple[float, float]]]]:
    """The ``[yolo]`` sections of a darknet .cfg, in file order: (mask, anchors) each."""
    sections: list[dict[str, str]] = []
    current: dict[str, str] | None = None
    for raw in Path(path).read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith("["):
            current = {"_name": line.strip("[]").strip()}
            sections.append(current)
        elif current is not None and "=" in line:
            k, v = line.split("=", 1)
            current[k.strip()] = v.strip()
    out = []
    for s in sections:
        if s["_name"] != "yolo":
            continue
        nums = [float(v) for v in s.get("anchors", "").split(",") if v.strip()]
        anchors = list(zip(nums[0::2], nums[1::2]))
        mask = [int(v) for v in s.get("mask", ",".join(str(i) for i in range(len(anchors)))).split(",") if v.strip()]
        out.append((mask, anchors))
    if not out:
        raise ModelError(f"{path}: no [yolo] section with anchors")
    return out


def nms(boxes_xyxy: np.ndarray, scores: np.ndarray, iou_threshold: float, max_keep: int) -> list[int]:
    """Greedy non-maximum suppression; indices of the kept boxes, best first."""
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    x1, y1, x2, y2 = boxes_xyxy.T
    area = np.maximum(0.0, x2 - x1) * np.maximum(0.0, y2 - y1)
    while order.size and len(keep) < max_keep:
        i = int(order[0])
        keep.append(i)
        rest = order[1:]
        iw = np.clip(np.minimum(x2[i], x2[rest]) - np.maximum(x1[i], x1[rest]), 0, None)
        ih = np.clip(np.minimum(y2[i], y2[rest]) - np.maximum(y1[i], y1[rest]), 0, None)
        inter = iw * ih
        union = area[i] + area[rest] - inter
        ov = np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)
        order = rest[ov <= iou_threshold]
    return keep


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def _logit(p: float) -> float:
    p = min(max(p, 1e-7), 1 - 1e-7)
    return math.log(p / (1 - p))


#: The pipeline's candidate threshold: boxes scored at least this (or the model's own threshold, when
#: lower) go to the corner stage, which verifies each -- four uniform quadrant colours, straight sides,
#: a pose that reprojects -- and refuses pad-free ones. ``padpose detect`` alone keeps the model's threshold.
CANDIDATE_SCORE = 0.4
#: Candidate boxes per frame the pipeline tries at most, best score first.
CANDIDATES = 3


def candidate_detector(model: str | os.PathLike | None = None, min_score: float = CANDIDATE_SCORE,
                       **options) -> Detector:
    """The detector as the pipeline uses it: its score threshold lowered to ``min_score`` (never raised
    above the model's own), because every box it returns is verified by the corner stage."""
    det = Detector(model, **options)
    if not 0.0 < float(min_score) <= 1.0:
        raise ValueError(f"min_score must be in (0, 1], not {min_score!r}")
    det.options.score_threshold = min(float(det.options.score_threshold), float(min_score))
    return det


class Detector:
    """An ONNX pad detector.

    >>> det = Detector()                      # the bundled model
    >>> boxes = det.detect(padpose.imread("frame.jpg"))
    >>> boxes[0].as_list()                    # [x, y, w, h, score] in the frame's pixels
    """

    def __init__(self, model: str | os.PathLike | None = None, options: DetectorOptions | None = None, *,
                 anchors: Sequence[tuple[list[int], list[tuple[float, float]]]] | None = None, **kwargs):
        opt = replace(options) if options is not None else DetectorOptions()
        for k, v in kwargs.items():
            if not hasattr(opt, k):
                raise TypeError(f"Detector: unknown option {k!r}")
            setattr(opt, k, v)
        if not (isinstance(opt.threads, int) and 1 <= opt.threads <= 256):
            raise ValueError(f"Detector: threads must be a whole number 1 to 256, not {opt.threads!r}")
        if not (isinstance(opt.max_detections, int) and 1 <= opt.max_detections <= 1000):
            raise ValueError(f"Detector: max_detections must be a whole number 1 to 1000, not {opt.max_detections!r}")
        if not (0.0 <= float(opt.iou_threshold) <= 1.0):
            raise ValueError(f"Detector: iou_threshold must be within 0 and 1, not {opt.iou_threshold!r}")
        self.options = opt
        self.path = Path(model) if model is not None else DEFAULT_MODEL
        if not self.path.is_file():
            raise ModelError(f"{self.path}: model file not found")
        ort = import_onnxruntime()
        try:
            self.session = ort.InferenceSession(str(self.path), _session_options(ort, opt.threads),
                                                providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ModelError(f"{self.path}: not a loadable ONNX model ({first})") from exc
        self._inputs = self.session.get_inputs()
        self._outputs = self.session.get_outputs()
        meta = self.session.get_modelmeta().custom_metadata_map or {}
        self.metadata = dict(meta)
        if len(self._inputs) != 1:
            raise ModelError(f"{self.path}: expected one image input, found {len(self._inputs)}")
        inp = self._inputs[0]
        self._uint8_nhwc = inp.type == "tensor(uint8)"
        shape = list(inp.shape)
        if len(shape) != 4:
            raise ModelError(f"{self.path}: input {inp.name!r} has shape {shape}, expected 4 dimensions")
        hw = (shape[1], shape[2]) if self._uint8_nhwc else (shape[2], shape[3])
        fixed = all(isinstance(d, int) and d > 0 for d in hw)
        if opt.input_size is not None:
            w, h = int(opt.input_size[0]), int(opt.input_size[1])
            if fixed and (h, w) != tuple(hw):
                raise ModelError(f"{self.path}: the model's input is fixed at {hw[1]}x{hw[0]}, not {w}x{h}")
        elif fixed:
            w, h = int(hw[1]), int(hw[0])
        elif "input_size" in meta:
            try:
                w, h = (int(v) for v in meta["input_size"].lower().split("x"))
            except ValueError:
                raise ModelError(f"{self.path}: bad input_size metadata {meta['input_size']!r}") from None
        else:
            w, h = 640, 640
        if not (16 <= w <= 4096 and 16 <= h <= 4096):
            raise ModelError(f"{self.path}: input size {w}x{h}: each side must be 16 to 4096 px")
        self.input_size = (w, h)
        self._anchors = list(anchors) if anchors is not None else None
        self.layout = self._guess_layout()
        if opt.score_threshold is None:
            try:
                opt.score_threshold = float(meta.get("score_threshold", 0.3))
            except ValueError:
                raise ModelError(f"{self.path}: bad score_threshold metadata {meta['score_threshold']!r}") from None
        self.last_ms: dict[str, float] = {}

    # ------------------------------------------------------------------ layout
    def _guess_layout(self) -> str:
        outs = self._outputs
        shapes = [list(o.shape) for o in outs]
        if self.metadata.get("padpose_layout") == "grid-v1":
            if len(outs) != 1 or len(shapes[0]) != 4:
                raise ModelError(f"{self.path}: padpose grid model with outputs {shapes}")
            self._stride = int(self.metadata.get("stride", "8"))
            return "padpose-grid"
        if len(outs) == 2 and len(shapes[0]) in (3, 4) and shapes[0][-1] == 4 and len(shapes[1]) == 3:
            return "boxes-confs"
        if len(outs) == 1 and len(shapes[0]) == 3:
            a, b = shapes[0][1], shapes[0][2]
            if isinstance(a, int) and isinstance(b, int):
                if a < b and a >= 5:
                    return "yolov8"
                if b < a and b >= 6:
                    return "yolov5"
            elif isinstance(a, int) and a >= 5:
                return "yolov8"
            elif isinstance(b, int) and b >= 6:
                return "yolov5"
        if all(len(s) in (4, 5) for s in shapes) and len(outs) in (1, 2, 3, 4):
            if self._anchors is None:
                cfg = self.path.with_suffix(".cfg")
                if cfg.is_file():
                    self._anchors = parse_darknet_cfg(cfg)
                elif len(outs) == 3:
                    self._anchors = [(m, _YOLOV3_ANCHORS) for m in _YOLOV3_MASKS]
                elif len(outs) == 2:
                    self._anchors = [(m, _YOLOV3_TINY_ANCHORS) for m in _YOLOV3_TINY_MASKS]
                else:
                    raise ModelError(f"{self.path}: {len(outs)} darknet heads need anchors: put the .cfg beside "
                                     f"the model as {cfg.name}")
            if len(self._anchors) != len(outs):
                raise ModelError(f"{self.path}: {len(outs)} output heads but {len(self._anchors)} [yolo] sections")
            return "darknet"
        raise ModelError(f"{self.path}: unrecognised output layout {shapes} (known: padpose grid, "
                         "YOLOv8 [1,4+nc,N], YOLOv5 [1,N,5+nc], darknet YOLOv3 heads, boxes+confs)")

    # ------------------------------------------------------------------ run
    def _prepare(self, image: np.ndarray):
        import padpose

        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim not in (2, 3):
            raise ValueError("Detector.detect: image must be a uint8 numpy array, HxW or HxWx3")
        w, h = self.input_size
        canvas, scale, pad_x, pad_y = padpose.letterbox(np.ascontiguousarray(image), w, h)
        canvas = np.asarray(canvas)
        if self._uint8_nhwc:
            blob = canvas[None]
        else:
            blob = np.ascontiguousarray(canvas[:, :, ::-1].transpose(2, 0, 1)[None], dtype=np.float32)
            blob *= 1.0 / 255.0
        return blob, float(scale), float(pad_x), float(pad_y)

    def raw(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Candidate boxes before NMS: (xyxy in input pixels, scores, class ids)."""
        blob, *_ = self._prepare(image)
        outs = self._run(blob)
        return self._decode(outs)

    def _run(self, blob):
        try:
            return self.session.run(None, {self._inputs[0].name: blob})
        except Exception as exc:  # onnxruntime's own exception types: the model cannot run on this input
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ModelError(f"{self.path}: the model failed on a {self.input_size[0]}x{self.input_size[1]} input ({first})") from exc

    def detect(self, image: np.ndarray) -> list[Detection]:
        """Boxes in the image's pixels after NMS, best first."""
        opt = self.options
        t0 = time.perf_counter()
        blob, scale, pad_x, pad_y = self._prepare(image)
        t1 = time.perf_counter()
        outs = self._run(blob)
        t2 = time.perf_counter()
        xyxy, scores, cls = self._decode(outs)
        dets: list[Detection] = []
        if scores.size:
            keep = nms(xyxy, scores, opt.iou_threshold, opt.max_detections)
            H, W = image.shape[:2]
            for i in keep:
                # letterbox input (pixel-edge coordinates) -> original pixel edges -> pixel-centre convention
                x1 = min(max((xyxy[i, 0] - pad_x) / scale, 0.0), W)
                y1 = min(max((xyxy[i, 1] - pad_y) / scale, 0.0), H)
                x2 = min(max((xyxy[i, 2] - pad_x) / scale, 0.0), W)
                y2 = min(max((xyxy[i, 3] - pad_y) / scale, 0.0), H)
                if x2 - x1 <= 0 or y2 - y1 <= 0:
                    continue
                dets.append(Detection(float(x1 - 0.5), float(y1 - 0.5), float(x2 - x1), float(y2 - y1),
                                      float(scores[i]), int(cls[i])))
        t3 = time.perf_counter()
        self.last_ms = {"letterbox": 1e3 * (t1 - t0), "infer": 1e3 * (t2 - t1), "decode": 1e3 * (t3 - t2)}
        return dets

    __call__ = detect

    # ------------------------------------------------------------------ decoders (-> input pixels)
    def _finish(self, xyxy: np.ndarray, scores: np.ndarray, cls: np.ndarray):
        opt = self.options
        keep = scores >= opt.score_threshold
        if opt.class_id is not None:
            keep &= cls == opt.class_id
        xyxy, scores, cls = xyxy[keep], scores[keep], cls[keep]
        if scores.size > 300:  # NMS on the best few hundred only
            top = np.argpartition(-scores, 300)[:300]
            xyxy, scores, cls = xyxy[top], scores[top], cls[top]
        return xyxy.astype(np.float64), scores.astype(np.float64), cls.astype(np.int64)

    def _pick(self, cls_scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per candidate (last axis = classes): the best class and its score, or the chosen class's."""
        if self.options.class_id is not None:
            c = int(self.options.class_id)
            if not 0 <= c < cls_scores.shape[-1]:
                return np.zeros(cls_scores.shape[:-1]), np.full(cls_scores.shape[:-1], c)
            return cls_scores[..., c], np.full(cls_scores.shape[:-1], c)
        cls = np.argmax(cls_scores, axis=-1)
        return np.take_along_axis(cls_scores, cls[..., None], axis=-1)[..., 0], cls

    @staticmethod
    def _cxcywh_to_xyxy(b: np.ndarray) -> np.ndarray:
        half = b[:, 2:4] * 0.5
        return np.concatenate([b[:, 0:2] - half, b[:, 0:2] + half], axis=1)

    def _decode(self, outs: list[np.ndarray]):
        try:
            return getattr(self, "_decode_" + self.layout.replace("-", "_"))(outs)
        except (IndexError, ValueError) as exc:
            raise ModelError(f"{self.path}: output does not match layout {self.layout} "
                             f"({[o.shape for o in outs]}: {exc})") from exc

    def _decode_padpose_grid(self, outs):
        g = outs[0][0]  # [5, gh, gw]
        s = self._stride
        thr = _logit(self.options.score_threshold)
        iy, ix = np.nonzero(g[0] >= thr)
        if iy.size == 0:
            return self._finish(np.zeros((0, 4)), np.zeros(0), np.zeros(0, np.int64))
        v = g[:, iy, ix].astype(np.float64)
        cx = (ix + 2.0 * _sigmoid(v[1]) - 0.5) * s
        cy = (iy + 2.0 * _sigmoid(v[2]) - 0.5) * s
        bw = np.exp(np.clip(v[3], -8, 8)) * s
        bh = np.exp(np.clip(v[4], -8, 8)) * s
        xyxy = np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], axis=1)
        return self._finish(xyxy, _sigmoid(v[0]), np.zeros(iy.size, np.int64))

    def _decode_yolov8(self, outs):
        p = outs[0][0].T  # [N, 4+nc]
        scores, cls = self._pick(p[:, 4:])
        return self._finish(self._cxcywh_to_xyxy(p[:, :4]), scores, cls)

    def _decode_yolov5(self, outs):
        p = outs[0][0]  # [N, 5+nc]
        scores, cls = self._pick(p[:, 5:] * p[:, 4:5])
        return self._finish(self._cxcywh_to_xyxy(p[:, :4]), scores, cls)

    def _decode_boxes_confs(self, outs):
        b = outs[0].reshape(-1, 4).astype(np.float64)
        c = outs[1].reshape(b.shape[0], -1)
        w, h = self.input_size
        xyxy = b * np.array([w, h, w, h], dtype=np.float64)
        scores, cls = self._pick(c)
        return self._finish(xyxy, scores, cls)

    def _decode_darknet(self, outs):
        w, h = self.input_size
        # Pair heads with [yolo] sections: coarsest grid first, as darknet's cfg orders them.
        order = sorted(range(len(outs)), key=lambda i: outs[i].shape[-2] * outs[i].shape[-1]
                       if outs[i].ndim == 4 else outs[i].shape[2] * outs[i].shape[3])
        all_xyxy, all_s, all_c = [], [], []
        for head_i, (mask, anchors) in zip(order, self._anchors):
            o = outs[head_i]
            na = len(mask)
            if o.ndim == 4:
                _, c, gh, gw = o.shape
                if c % na:
                    raise ValueError(f"{c} channels are not {na} anchors x (5 + classes)")
                o = o.reshape(na, c // na, gh, gw).transpose(0, 2, 3, 1)  # [A, gh, gw, 5+nc]
            else:
                o = o[0]
                na, gh, gw = o.shape[:3]
            gy, gx = np.mgrid[0:gh, 0:gw]
            aw = np.array([anchors[m][0] for m in mask], dtype=np.float64)[:, None, None]
            ah = np.array([anchors[m][1] for m in mask], dtype=np.float64)[:, None, None]
            # Anchors are in pixels of the network input the cfg was written for (its width/height);
            # the exported model fixes that size, so they are used as they are.
            cx = (gx + _sigmoid(o[..., 0])) / gw * w
            cy = (gy + _sigmoid(o[..., 1])) / gh * h
            bw = np.exp(np.clip(o[..., 2], -8, 8)) * aw
            bh = np.exp(np.clip(o[..., 3], -8, 8)) * ah
            sc, cls = self._pick(_sigmoid(o[..., 5:]) * _sigmoid(o[..., 4:5]))
            xyxy = np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], axis=-1)
            all_xyxy.append(xyxy.reshape(-1, 4))
            all_s.append(sc.reshape(-1))
            all_c.append(cls.reshape(-1))
        return self._finish(np.concatenate(all_xyxy), np.concatenate(all_s), np.concatenate(all_c))


__all__ = ["DEFAULT_MODEL", "Detection", "Detector", "DetectorOptions", "ModelError", "nms", "parse_darknet_cfg"]
