"""The training loop: letterboxed items in memory, augmented batches, AdamW + cosine, ONNX out."""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from .augment import AugmentOptions, augment_batch
from .dataset import Sample
from .mining import DISTRACTOR_KINDS
from .progress import Progress
from .model import PadNet, count_parameters, detection_loss, export_onnx, to_tensor_batch


@dataclass
class Item:
    """One training image at the network size: uint8 H x W x 3 BGR canvas, boxes xyxy (input pixel
    edges), corners K x 4 x 2 (input pixel edges) or None."""

    image: np.ndarray
    boxes: np.ndarray
    corners: np.ndarray | None = None
    name: str = ""


@dataclass
class TrainConfig:
    input_size: tuple[int, int] = (320, 256)  # network input (width, height), multiples of 32
    epochs: int = 30
    steps: int | None = None         # optimiser steps in all (the schedule's length); None: epochs x steps per epoch
    batch: int = 32
    lr: float = 4e-3                 # AdamW peak learning rate
    weight_decay: float = 5e-4
    warmup_steps: int = 50
    min_steps_per_epoch: int = 10    # small data sets still get this many steps per epoch
    crop: tuple[int, int] | None = (192, 160)  # train on crops this size (w, h; multiples of 32), None: whole canvas
    threads: int = 1                 # torch CPU threads (1 is fastest on a shared 2-core machine)
    seed: int = 0
    time_limit_s: float | None = None  # optional wall-clock budget: the schedule runs on max(step, time)
    #                                    progress and training stops when either is used up (results then
    #                                    depend on the machine's load; None: the steps alone end it)
    prefetch: bool = True            # build the next batch (paste, augmentation) in a second thread while
    #                                  this one trains: the same batches as without, on a second core
    widths: tuple[int, int, int, int, int] = (16, 24, 32, 64, 64)
    stem: str = "s2"                 # "s2": half-resolution input, stride 8; "s4": full resolution, stride 16
    context: int = 0                 # extra 3x3 convs at stride 32 (PadNet(context=)): a wider view for large pads
    ignore_cut: bool = True          # pads the crop cuts are left out of the background term, not taught as it
    iou_ignore: float = 0.6          # non-positive cells predicting a target at this IoU are not background
    neg_fraction: float = 0.0        # share of each batch drawn from the pad-free pool (``negatives``), by hardness
    mine_every: int = 150            # steps between rescoring the pad-free pool with the network (hard-negative mining)
    paste_p: float = 0.0             # probability that an image gets a training pad pasted onto it (copy-paste)
    paste_side: tuple[float, float] = (0.08, 0.6)  # the pasted pad's longer side, fraction of the input height
    distract_p: float = 0.0          # probability that an image gets a distractor pasted onto it (a pad-like thing
    #                                  that is not the pad: mining.DistractorBank), as background
    distractors: int = 600           # distractors drawn for the bank; as many pool canvases as half the pad-free
    #                                  windows get one too (mined like the others)
    distract_kinds: tuple[str, ...] = DISTRACTOR_KINDS  # the kinds the bank draws from (mining.DISTRACTOR_KINDS)
    augment: AugmentOptions = field(default_factory=AugmentOptions)


def parse_imgsz(text: str | int) -> tuple[int, int]:
    """``"320x256"`` or ``320`` (width; height = 3/4 of it) -> (w, h) rounded up to multiples of 32."""
    s = str(text).lower()
    if "x" in s:
        w, h = (int(v) for v in s.split("x", 1))
    else:
        w = int(s)
        h = int(round(w * 0.75))
    r = lambda v: max(32, int(math.ceil(v / 32.0)) * 32)  # noqa: E731
    return r(w), r(h)


def item_from_image(img: np.ndarray, boxes_xywh: np.ndarray, size: tuple[int, int],
                    corners: np.ndarray | None = None, name: str = "") -> Item:
    """Letterboxes an image (core) and maps its pixel boxes (project convention) into the canvas."""
    import padpose

    canvas, scale, px, py = padpose.letterbox(np.ascontiguousarray(img), size[0], size[1])
    b = np.asarray(boxes_xywh, dtype=np.float64).reshape(-1, 4)
    xyxy = np.stack([b[:, 0] + 0.5, b[:, 1] + 0.5, b[:, 0] + 0.5 + b[:, 2], b[:, 1] + 0.5 + b[:, 3]], axis=1)
    xyxy = xyxy * scale + [px, py, px, py]
    c = None
    if corners is not None and len(corners) == len(b):
        c = (np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2) + 0.5) * scale + [px, py]
    return Item(np.asarray(canvas), xyxy.astype(np.float32), None if c is None else c.astype(np.float32), name)


def items_from_samples(samples: list[Sample], size: tuple[int, int]) -> list[Item]:
    import padpose

    out = []
    for s in samples:
        img = padpose.imread(str(s.image_path))
        corners = s.corners if s.corners is not None and len(s.corners) == len(s.boxes) else None
        out.append(item_from_image(img, s.boxes, size, corners, s.image_path.name))
    return out


def _batch_tensors(items: list[Item]):
    imgs = to_tensor_batch([it.image for it in items])
    boxes = [torch.from_numpy(it.boxes.reshape(-1, 4).astype(np.float32)) for it in items]
    corners = [None if it.corners is None else torch.from_numpy(it.corners.astype(np.float32)) for it in items]
    return imgs, boxes, corners


def evaluate_loss(net: PadNet, items: list[Item], batch: int = 64, iou_ignore: float = 1.0) -> float:
    """Mean loss on whole canvases (no augmentation), with the training's IoU ignore rule."""
    if not items:
        return float("nan")
    net.eval()
    tot, n = 0.0, 0
    with torch.no_grad():
        for i in range(0, len(items), batch):
            chunk = items[i:i + batch]
            imgs, boxes, _ = _batch_tensors(chunk)
            loss, _ = detection_loss(net(imgs), boxes, net.stride, iou_ignore=iou_ignore)
            tot += float(loss) * len(chunk)
            n += len(chunk)
    return tot / n


def batch_seed(seed: int, step: int) -> int:
    """The seed of step ``step``'s paste and augmentation draws: each batch is the same whichever
    thread builds it and whenever it is built."""
    return (int(seed) * 1_000_003 + int(step) * 7919 + 12345) % (1 << 62)


def train(train_items: list[Item], val_items: list[Item], cfg: TrainConfig, *, progress: bool = True,
          log=None, negatives: list[np.ndarray] | None = None) -> tuple[PadNet, dict]:
    """Trains a PadNet; returns it and the history (per-epoch train and val loss, timings).

    The schedule is ``cfg.steps`` optimiser steps (else ``cfg.epochs`` passes), warm-up then cosine
    to zero; ``cfg.time_limit_s``, when set, can end it earlier. ``negatives``: pad-free canvases at
    the input size (``padpose.train.mining``); with ``cfg.neg_fraction`` > 0 that share of every batch
    comes from them, drawn by how high the network scores them (rescored every ``cfg.mine_every``
    steps). With ``cfg.paste_p`` > 0 the training pads are pasted onto other images and negatives
    (``mining.PatchBank``). With ``cfg.prefetch`` the next batch is built in a second thread."""
    if not train_items:
        raise ValueError("train: no training images")
    from concurrent.futures import ThreadPoolExecutor

    from .mining import DistractorBank, NegativePool, PatchBank

    # the thread count first: torch's float reductions (a mean, an interpolation) split their sums by
    # thread, so the pool's distractor canvases below and every batch depend on it; set here, the model
    # does not depend on the caller's count (OMP_NUM_THREADS, a bench run in the same process, the cores)
    torch.set_num_threads(max(1, cfg.threads))
    distract = DistractorBank(cfg.distractors, seed=cfg.seed + 101, kinds=tuple(cfg.distract_kinds)) if cfg.distract_p > 0 and cfg.distractors > 0 else None
    pool = None
    if negatives is not None and len(negatives) and cfg.neg_fraction > 0:
        canvases = list(negatives)
        if distract:  # half as many more pool canvases again, each a pad-free window with a distractor on it
            g0 = torch.Generator().manual_seed(cfg.seed + 202)
            for k in torch.randint(0, len(negatives), (len(negatives) // 2,), generator=g0).tolist():
                img = torch.from_numpy(np.ascontiguousarray(negatives[k])).permute(2, 0, 1).float() / 255.0
                for _ in range(1 + int(torch.rand(1, generator=g0) < 0.3)):
                    distract.paste(img, torch.zeros((0, 4)), g0, cfg.paste_side)
                canvases.append((img * 255.0 + 0.5).clamp(0, 255).byte().permute(1, 2, 0).contiguous().numpy())
        pool = NegativePool(canvases)
    n_neg = min(cfg.batch - 1, int(round(cfg.batch * cfg.neg_fraction))) if pool else 0
    n_pos = cfg.batch - n_neg
    bank = PatchBank(train_items) if cfg.paste_p > 0 else None
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    net = PadNet(cfg.widths, cfg.stem, cfg.context).to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = max(cfg.min_steps_per_epoch, int(math.ceil(len(train_items) / n_pos)))
    total = int(cfg.steps) if cfg.steps else steps_per_epoch * cfg.epochs
    n_epochs = int(math.ceil(total / steps_per_epoch))
    t0 = time.monotonic()
    cpu0 = time.thread_time()

    def progress_fraction(step: int) -> float:
        f = step / total
        if cfg.time_limit_s:
            f = max(f, (time.monotonic() - t0) / cfg.time_limit_s)
        return min(1.0, f)

    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1.0, (s + 1) / max(1, cfg.warmup_steps)) * 0.5 * (1 + math.cos(math.pi * progress_fraction(s))))
    hist: dict = {"epoch": [], "train_loss": [], "val_loss": [], "step_loss": [], "config": _config_dict(cfg),
                  "parameters": count_parameters(net), "train_images": len(train_items), "val_images": len(val_items),
                  "negatives": len(pool) if pool else 0, "pasteable_pads": len(bank) if bank else 0, "mining_rounds": 0,
                  "distractors": len(distract) if distract else 0,
                  "planned_steps": total}
    bar = Progress(total, "train") if progress else None
    order = rng.permutation(len(train_items))
    pos = 0

    def draw(step: int):
        """Which images make step ``step``'s batch (this thread: the pool's hardness as it is now)."""
        nonlocal order, pos
        if pos + n_pos > len(order):
            order = rng.permutation(len(train_items))
            pos = 0
        idx = order[pos:pos + n_pos] if len(order) >= n_pos else rng.integers(0, len(order), n_pos)
        pos += n_pos
        neg = pool.draw(n_neg, rng) if n_neg else []
        return step, [int(i) for i in idx], [int(j) for j in neg]

    def build(spec):
        """The batch of a draw: pasted, augmented tensors (any thread; its own generator)."""
        step, idx, neg = spec
        g = torch.Generator().manual_seed(batch_seed(cfg.seed, step))
        batch_items = [train_items[i] for i in idx] + [Item(pool.canvases[j], np.zeros((0, 4), np.float32)) for j in neg]
        imgs, boxes, corners = _batch_tensors(batch_items)
        if bank:
            r = torch.rand(len(batch_items), generator=g)
            for i in torch.nonzero(r < cfg.paste_p).flatten().tolist():
                nb = bank.paste(imgs[i], boxes[i], g, cfg.paste_side)
                if len(nb) != len(boxes[i]):
                    boxes[i], corners[i] = nb, None
        if distract:
            r = torch.rand(len(batch_items), generator=g)
            for i in torch.nonzero(r < cfg.distract_p).flatten().tolist():
                distract.paste(imgs[i], boxes[i], g, cfg.paste_side)
        cut: list = []
        imgs, boxes = augment_batch(imgs, boxes, corners, cfg.augment, g, cfg.crop, ignore=cut)
        return imgs.contiguous(memory_format=torch.channels_last), boxes, cut

    worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="padpose-batch",
                                initializer=torch.set_num_threads, initargs=(max(1, cfg.threads),)) if cfg.prefetch else None
    pending = None
    step = 0
    try:
        for ep in range(n_epochs):
            net.train()
            ep_loss = 0.0
            done = 0
            for _ in range(steps_per_epoch):
                if step >= total or progress_fraction(step) >= 1.0:
                    break
                if pool and step and step % max(1, cfg.mine_every) == 0:
                    pool.rescore(net)
                    hist["mining_rounds"] += 1
                    if log:
                        log(f"step {step}: mined {len(pool)} negatives, best score {pool.hardness.max():.3f}, "
                            f"{int((pool.hardness > 0.5).sum())} above 0.5")
                if pending is None:
                    pending = worker.submit(build, draw(step)) if worker else draw(step)
                imgs, boxes, cut = pending.result() if worker else build(pending)
                # the next batch's draw now, in this thread (deterministic), built while this one trains
                pending = None
                if step + 1 < total:
                    pending = worker.submit(build, draw(step + 1)) if worker else draw(step + 1)
                loss, parts = detection_loss(net(imgs), boxes, net.stride,
                                             ignore=cut if cfg.ignore_cut else None, iou_ignore=cfg.iou_ignore)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
                opt.step()
                sched.step()
                step += 1
                done += 1
                ep_loss += float(loss.detach())
                hist["step_loss"].append(float(loss.detach()))
                if bar:  # the bar follows whichever of the steps and the clock is further along
                    bar.update(max(1, int(progress_fraction(step) * total) - bar.n),
                               f"ep {ep + 1}/{n_epochs} loss {float(loss.detach()):.3f} iou {parts['iou']:.2f}")
            if done == 0:
                break
            val = evaluate_loss(net, val_items, iou_ignore=cfg.iou_ignore)
            hist["epoch"].append(ep + 1)
            hist["train_loss"].append(ep_loss / done)
            hist["val_loss"].append(val)
            if log:
                log(f"epoch {ep + 1}: train loss {ep_loss / done:.4f}, val loss {val:.4f}, {step} steps, "
                    f"{time.monotonic() - t0:.0f} s")
    finally:
        if worker:
            if pending is not None:
                pending.cancel()
            worker.shutdown(wait=True)
    if bar:
        bar.close()
    hist["train_seconds"] = round(time.monotonic() - t0, 1)
    hist["train_cpu_seconds"] = round(time.thread_time() - cpu0, 1)  # this thread's CPU time (not the batch thread's)
    hist["steps"] = step
    if pool:
        hist["final_negative_hardness"] = {"max": round(float(pool.hardness.max()), 4),
                                           "above_0.5": int((pool.hardness > 0.5).sum())}
    net.eval()
    return net, hist


def _config_dict(cfg: TrainConfig) -> dict:
    d = asdict(cfg)
    d["input_size"] = list(cfg.input_size)
    d["crop"] = list(cfg.crop) if cfg.crop else None
    d["paste_side"] = list(cfg.paste_side)
    d["distract_kinds"] = list(cfg.distract_kinds)
    return d


def save_outputs(net: PadNet, hist: dict, out: str | Path, cfg: TrainConfig, metadata: dict | None = None) -> dict:
    """Writes MODEL.onnx, MODEL.history.json and the loss curve MODEL.loss.png beside it."""
    from .plot import loss_curve_png

    out = Path(out)
    meta = {"train_seconds": hist.get("train_seconds", ""), "steps": hist.get("steps", "")}
    meta.update(metadata or {})
    export_onnx(net, out, cfg.input_size, meta)
    hist_path = out.with_suffix(".history.json")
    hist_path.write_text(json.dumps({k: v for k, v in hist.items() if k != "step_loss"}, indent=1) + "\n")
    png = out.with_suffix(".loss.png")
    loss_curve_png(png, hist["step_loss"], hist["epoch"], hist["train_loss"], hist["val_loss"])
    return {"model": str(out), "history": str(hist_path), "loss_png": str(png)}
