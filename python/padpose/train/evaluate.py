"""The paper's Table 2: average IoU, TP, FP, FN and F1 at several IoU thresholds.

Per image, detections are taken best first; each one matches the unmatched truth box it overlaps
most, and is a true positive when that IoU reaches the threshold, else a false positive. Truth
boxes left unmatched are false negatives. Average IoU is the mean IoU of the true positives, as
darknet's ``detector map`` prints it (the paper's Table 2 came from there).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

THRESHOLDS = (0.25, 0.5, 0.75, 0.85, 0.9, 0.95, 0.99)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every pair of (x, y, w, h) boxes: len(a) x len(b)."""
    a = np.asarray(a, float).reshape(-1, 4)
    b = np.asarray(b, float).reshape(-1, 4)
    ax2, ay2 = a[:, 0] + a[:, 2], a[:, 1] + a[:, 3]
    bx2, by2 = b[:, 0] + b[:, 2], b[:, 1] + b[:, 3]
    iw = np.clip(np.minimum(ax2[:, None], bx2[None]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
    ih = np.clip(np.minimum(ay2[:, None], by2[None]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
    inter = iw * ih
    union = (a[:, 2] * a[:, 3])[:, None] + (b[:, 2] * b[:, 3])[None] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


@dataclass
class Row:
    threshold: float
    average_iou: float
    tp: int
    fp: int
    fn: int

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else 0.0

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else 0.0

    @property
    def f1(self) -> float:
        d = 2 * self.tp + self.fp + self.fn
        return 2 * self.tp / d if d else 1.0

    def as_dict(self) -> dict:
        return {"threshold": self.threshold, "average_iou": round(self.average_iou, 4), "tp": self.tp,
                "fp": self.fp, "fn": self.fn, "precision": round(self.precision, 4),
                "recall": round(self.recall, 4), "f1": round(self.f1, 4)}


def match_image(pred: np.ndarray, truth: np.ndarray, threshold: float) -> tuple[list[float], int, int, np.ndarray]:
    """Greedy matching of one image's predictions (best first, x y w h) to its truth boxes.

    Returns (IoUs of the true positives, FP count, FN count, per-truth matched flag).
    """
    pred = np.asarray(pred, float).reshape(-1, 4)
    truth = np.asarray(truth, float).reshape(-1, 4)
    used = np.zeros(len(truth), bool)
    ious: list[float] = []
    fp = 0
    m = iou_matrix(pred, truth) if len(pred) and len(truth) else np.zeros((len(pred), len(truth)))
    for i in range(len(pred)):
        if len(truth) == 0:
            fp += 1
            continue
        cand = np.where(used, -1.0, m[i])
        j = int(np.argmax(cand))
        if cand[j] >= threshold:
            used[j] = True
            ious.append(float(cand[j]))
        else:
            fp += 1
    return ious, fp, int((~used).sum()), used


def table2(predictions: list[np.ndarray], truths: list[np.ndarray], thresholds=THRESHOLDS) -> list[Row]:
    """Table 2 over a set of images: one Row per IoU threshold."""
    rows = []
    for t in thresholds:
        all_ious: list[float] = []
        fp = fn = 0
        for p, g in zip(predictions, truths):
            ious, f, n, _ = match_image(p, g, t)
            all_ious += ious
            fp += f
            fn += n
        rows.append(Row(float(t), float(np.mean(all_ious)) if all_ious else 0.0, len(all_ious), fp, fn))
    return rows


def format_table2(rows: list[Row], title: str = "") -> str:
    lines = [title] if title else []
    lines.append(f"{'IoU thr':>8} {'avg IoU %':>10} {'TP':>5} {'FP':>5} {'FN':>5} {'precision':>9} {'recall':>7} {'F1':>7}")
    for r in rows:
        lines.append(f"{r.threshold:8.2f} {100 * r.average_iou:10.2f} {r.tp:5d} {r.fp:5d} {r.fn:5d} "
                     f"{r.precision:9.3f} {r.recall:7.3f} {r.f1:7.3f}")
    return "\n".join(lines)


def per_group(predictions, truths, keys, threshold: float = 0.5) -> dict:
    """Table 2 at one IoU threshold for each group of images (video or folder: ``dataset.group_key``),
    in first-seen order: {key: {"images", "pads", "tp", "fp", "fn", "precision", "recall", "f1"}}."""
    order: dict = {}
    for i, k in enumerate(keys):
        order.setdefault(k, []).append(i)
    out = {}
    for k, idx in order.items():
        r = table2([predictions[i] for i in idx], [truths[i] for i in idx], (threshold,))[0]
        pads = int(sum(len(np.asarray(truths[i]).reshape(-1, 4)) for i in idx))
        out[k] = {"images": len(idx), "pads": pads, **{key: v for key, v in r.as_dict().items()
                                                         if key not in ("threshold", "average_iou")}}
    return out


def format_groups(groups: dict, threshold: float = 0.5) -> str:
    w = max([len("video / folder")] + [len(k) for k in groups])
    lines = [f"per video / folder at IoU {threshold:g}:",
             f"{'video / folder':<{w}} {'images':>6} {'pads':>5} {'TP':>5} {'FP':>5} {'FN':>5} {'precision':>9} {'recall':>7} {'F1':>7}"]
    for k, g in groups.items():
        lines.append(f"{k:<{w}} {g['images']:6d} {g['pads']:5d} {g['tp']:5d} {g['fp']:5d} {g['fn']:5d} "
                     f"{g['precision']:9.3f} {g['recall']:7.3f} {g['f1']:7.3f}")
    return "\n".join(lines)


def pad_free_frames(samples, per_image: int, seed: int = 0, frac=(0.3, 0.7)) -> list[np.ndarray]:
    """Pad-free frames from a set of labelled samples: the images without labels, whole, and
    ``per_image`` windows of every image that keep clear of its pads (``mining.background_windows``;
    for the images without labels too)."""
    import padpose

    from .mining import background_crops

    rng = np.random.default_rng(seed)
    out = []
    for s in samples:
        img = padpose.imread(str(s.image_path))
        if not len(s.boxes):
            out.append(img)
        out += background_crops(img, s.boxes, rng, per_image, frac=frac)
    return out


def false_positives(detector, frames) -> tuple[int, int]:
    """(boxes the detector gives on these pad-free frames, frames)."""
    n = sum(len(detector.detect(f)) for f in frames)
    return int(n), len(frames)


def predict_boxes(detector, images) -> list[np.ndarray]:
    """Runs a ``padpose.detect.Detector`` over images (arrays or paths): x y w h arrays, best first."""
    import padpose

    out = []
    for im in images:
        img = padpose.imread(str(im)) if not isinstance(im, np.ndarray) else im
        dets = detector.detect(img)
        out.append(np.array([[d.x, d.y, d.w, d.h] for d in dets], float).reshape(-1, 4))
    return out


def by_size(predictions, truths, ranges=((16, 1e9), (12, 16), (0, 12)), threshold: float = 0.5) -> dict:
    """TP/FP/FN, recall and F1 at one IoU threshold over the images whose pad (the longer box side,
    pixels; one pad per image) falls in each size range, and false positives per 1000 pad-free frames."""
    out: dict = {}
    for lo, hi in ranges:
        tp = fp = fn = 0
        for p, g in zip(predictions, truths):
            g = np.asarray(g, float).reshape(-1, 4)
            if not len(g) or not (lo <= np.max(g[:, 2:]) < hi):
                continue
            ious, f, n, _ = match_image(p, g, threshold)
            tp, fp, fn = tp + len(ious), fp + f, fn + n
        d = 2 * tp + fp + fn
        key = f"{lo:g}-{hi:g}px" if hi < 1e9 else f">={lo:g}px"
        out[key] = {"tp": tp, "fp": fp, "fn": fn, "recall": tp / (tp + fn) if tp + fn else float("nan"),
                    "f1": 2 * tp / d if d else float("nan")}
    free = [p for p, g in zip(predictions, truths) if not len(np.asarray(g).reshape(-1, 4))]
    nfp = int(sum(len(np.asarray(p).reshape(-1, 4)) for p in free))
    out["pad_free"] = {"frames": len(free), "fp": nfp, "fp_per_1000": 1000.0 * nfp / len(free) if free else float("nan")}
    return out


def _scored(detector, images) -> list[np.ndarray]:
    """Every box the detector gives at score 0.05 or more, per image: K x 5 [x, y, w, h, score] (its own
    threshold is left as it was)."""
    import padpose

    old = detector.options.score_threshold
    detector.options.score_threshold = 0.05
    scored = []
    try:
        for im in images:
            img = padpose.imread(str(im)) if not isinstance(im, np.ndarray) else im
            scored.append(np.array([[d.x, d.y, d.w, d.h, d.score] for d in detector.detect(img)], float).reshape(-1, 5))
    finally:
        detector.options.score_threshold = old
    return scored


def pick_threshold(detector, images, truths, iou: float = 0.5, grid=None) -> tuple[float, float]:
    """The score threshold with the best F1 at ``iou`` on these (training) images: (threshold, F1).

    Pick it on the training images, never on the images you report Table 2 for. (The bundled model's
    rule, set against a false-positive rate, is ``threshold_above_pad_free``.)
    """
    scored = _scored(detector, images)
    best = (0.3, -1.0)
    for t in grid if grid is not None else np.round(np.arange(0.3, 0.951, 0.05), 2):
        f1 = table2([p[p[:, 4] >= t, :4] for p in scored], truths, (iou,))[0].f1
        if f1 > best[1] + 1e-9:
            best = (float(t), float(f1))
    return best


def threshold_above_pad_free(detector, images, margin: float = 0.02, floor: float = 0.3,
                             cap: float = 0.95) -> tuple[float, float]:
    """The score threshold just above the best score the detector gives on any of these pad-free images
    (+ ``margin``, kept within [floor, cap]): (threshold, that best score; 0 when it found nothing).

    The bundled model's rule (``tools/train_default_model.py``), for a false-positive target: set on
    1000 pad-free images, about 1 in 1000 new ones is expected to pass it.
    """
    worst = max((float(p[:, 4].max()) for p in _scored(detector, images) if len(p)), default=0.0)
    return float(max(floor, min(cap, worst + margin))), worst
