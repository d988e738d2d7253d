"""The corner stage as the detector's verifier (`padpose.pipeline.first_found`): the detector's boxes are
candidates, best first, and the first one the corner stage accepts is the pad. Frames are renders with
known truth; the decoy boxes lie on pad-free ground."""
import importlib.util
import math

import numpy as np
import pytest

from padpose import _core
from padpose.pipeline import estimate_frame, first_found
from padpose.sim.render import Ground, pose_from_attitude, render_frame


@pytest.fixture(scope="module")
def scene():
    cam = _core.camera_preset("rpi_v2_640x480")
    pad = _core.pad_preset("paper")
    # 14 m up, the pad left of the image centre: the right half of the frame is pad-free ground
    R, C = pose_from_attitude(14.0, 3.0, 0.5, math.radians(35), math.radians(4), math.radians(-3))
    img, truth = render_frame(cam, pad, R, C, ground=Ground("procedural", seed=41), seed=41, blur_sigma=0.6,
                              noise_sigma=2.0, jpeg_quality=90)
    assert truth["visible"]
    x, y, w, h = truth["bbox"]
    assert x + w < 0.5 * cam.width  # the decoys below do not overlap the pad
    return cam, pad, img, truth


def _corner_err(res, truth):
    return float(np.mean(np.linalg.norm(np.asarray(res.observation.corners) - np.asarray(truth["corners_px"]), axis=1)))


def test_second_candidate_is_the_pad(scene):
    cam, pad, img, truth = scene
    decoys = [[400.0, 60.0, 90.0, 70.0], [450.0, 300.0, 120.0, 100.0]]
    res, k = first_found(decoys + [truth["bbox"]], lambda b: estimate_frame(img, b, cam, pad))
    assert k == 2 and res.found
    assert _corner_err(res, truth) < 0.3
    assert res.bbox == pytest.approx(truth["bbox"])
    assert np.asarray(res.pose.position_m)[2] == pytest.approx(14.0, rel=0.02)


def test_no_candidate_is_a_pad(scene):
    cam, pad, img, truth = scene
    calls = []

    def est(b):
        calls.append(b)
        return estimate_frame(img, b, cam, pad)

    res, k = first_found([[400.0, 60.0, 90.0, 70.0], [450.0, 300.0, 120.0, 100.0]], est)
    assert len(calls) == 2  # every candidate was tried
    assert k == 0 and not res.found and res.reason  # the first box's reason is reported
    assert res.bbox == pytest.approx([400.0, 60.0, 90.0, 70.0])
    assert first_found([], est) == (None, -1)


def test_a_bad_box_does_not_stop_the_search(scene):
    cam, pad, img, truth = scene
    outside = [2000.0, 2000.0, 50.0, 50.0]  # wholly outside the 640x480 frame
    with pytest.raises(ValueError):
        estimate_frame(img, outside, cam, pad)
    res, k = first_found([outside, truth["bbox"]], lambda b: estimate_frame(img, b, cam, pad))
    assert k == 1 and res.found
    res, k = first_found([outside], lambda b: estimate_frame(img, b, cam, pad))
    assert k == 0 and not res.found and res.reason.startswith("estimate failed")
    assert res.bbox == outside


def test_a_refused_box_gets_a_second_look_grown(monkeypatch):
    """A bench frame at 30 m, a 25 x 28 px pad. The detector's box (score 1.0, within a pixel of the truth; its
    numbers here, so the test needs no model) is found at once; the same box cut short (0.85x its size, 10 %
    of its width to the left, as a worse detector would give) is refused, and the second look, the box grown
    1.15x, finds the pad with the corners on the truth."""
    from padpose import pipeline
    from padpose.sim.composite import pad_target, render_composite
    from padpose.sim.render import pad_truth

    cam = _core.camera_preset("rpi_v2_640x480")
    pad = _core.pad_preset("paper")
    R = np.array([[-0.2850784706046974, -0.9556624474435019, -0.0737533195455125],
                  [-0.949801842748745, 0.2919978245717758, -0.11231086303843606],
                  [0.12886708310804043, 0.038033629745873807, -0.9909322468764347]])
    C = np.array([0.9873756149791619, -0.3230764787758522, 29.970643098414335])
    s = 83138097
    img = render_composite(cam, R, C, pad_target(pad, seed=s), ground=Ground("procedural", seed=s % 1000),
                           supersample=3, seed=s, noise_sigma=1.5, blur_sigma=0.6, jpeg_quality=90)
    truth = pad_truth(cam, pad, R, C)
    det = [244.3366105238335, 217.29098472574978, 25.33085383546947, 28.206809536987947]
    assert estimate_frame(img, det, cam, pad, second_look=None).found
    box = [det[0] + 0.075 * det[2] - 0.1 * det[2], det[1] + 0.075 * det[3], 0.85 * det[2], 0.85 * det[3]]
    first = estimate_frame(img, box, cam, pad, second_look=None)
    assert not first.found and first.reason == "pad edges not found around the outline"
    res = estimate_frame(img, box, cam, pad)
    assert res.found and res.second_look
    assert _corner_err(res, truth) < 0.5  # a 25 px pad at 30 m, JPEG 90
    g = _core.roi_from_box(_core.Box(*box), pipeline.SECOND_LOOK, 640, 480)
    assert res.bbox == pytest.approx([g.x, g.y, g.w, g.h])
    assert g.w == pytest.approx(1.15 * box[2]) and g.x + g.w / 2 == pytest.approx(box[0] + box[2] / 2)
    # the same box in, the same result out (replay)
    again = estimate_frame(img, box, cam, pad)
    assert np.allclose(again.pose.position_m, res.pose.position_m, atol=0)
    # clipped to the image
    e = _core.roi_from_box(_core.Box(600.0, 450.0, 40.0, 30.0), 1.5, 640, 480)
    assert e.x + e.w == pytest.approx(640.0) and e.y + e.h == pytest.approx(480.0)
    # no second look for a box under 16 px, nor for a tracked box (held outline): one corner run each
    calls = []
    real = pipeline.run_stages
    monkeypatch.setattr(pipeline, "run_stages", lambda *a, **k: calls.append(1) or real(*a, **k))
    assert not estimate_frame(img, [100.0, 100.0, 13.0, 12.0], cam, pad).found and len(calls) == 1
    held = np.asarray(truth["corners_px"]) + [40.0, 0.0]
    assert not estimate_frame(img, [284.0, 217.0, 25.0, 28.0], cam, pad, prior_corners=held.tolist()).found
    assert len(calls) == 2
    assert not estimate_frame(img, [100.0, 100.0, 30.0, 30.0], cam, pad).found and len(calls) == 4


@pytest.mark.skipif(importlib.util.find_spec("onnxruntime") is None,
                    reason="onnxruntime is not installed (pip install onnxruntime)")
def test_candidate_detector_threshold():
    from padpose.detect import CANDIDATE_SCORE, DEFAULT_MODEL, Detector, candidate_detector

    if not DEFAULT_MODEL.is_file():
        pytest.skip(f"no bundled model at {DEFAULT_MODEL}")
    own = Detector().options.score_threshold
    assert own == pytest.approx(float(Detector().metadata["score_threshold"]))
    assert candidate_detector().options.score_threshold == pytest.approx(min(own, CANDIDATE_SCORE))
    assert candidate_detector(min_score=1.0).options.score_threshold == pytest.approx(own)  # never raised
    for bad in (0.0, -0.2, 1.5):
        with pytest.raises(ValueError, match="min_score"):
            candidate_detector(min_score=bad)


def _fly_frames(tmp_path, poses, ground_seed, detector):
    """Renders one 640x480 frame per (x, y) at 12 m (yaw 0.3) into a folder named by capture time, runs the
    flight loop over it with ``detector`` as the box source (no link, attitude not required) and returns
    (truths, images, loop, log records)."""
    import padpose
    from padpose import config as config_mod
    from padpose.flightlog import FlightLog, read_records
    from padpose.loop import FlightLoop
    from padpose.sources import FolderSource

    cam = _core.camera_preset("rpi_v2_640x480")
    pad = _core.pad_preset("paper")
    folder = tmp_path / "frames"
    folder.mkdir()
    truths, imgs = [], []
    for i, (x, y) in enumerate(poses):
        R, C = pose_from_attitude(12.0, x, y, 0.3, 0.0, 0.0)
        img, truth = render_frame(cam, pad, R, C, ground=Ground("procedural", seed=ground_seed), seed=i, blur_sigma=0.5,
                                  noise_sigma=1.5)
        padpose.imwrite(str(folder / f"frame{i:04d}_{1700000000.0 + 0.1 * i:.6f}.png"), img)
        truths.append(truth)
        imgs.append(img)
    detector.truths = truths
    cfg = config_mod.validate({"attitude.require": False, "print_every": 0})
    log = FlightLog(tmp_path / "log", meta={"test": True})
    loop = FlightLoop(cfg, FolderSource(folder, fps=10.0, fast=True), cam, pad, link=None, log=log, box_source=detector)
    loop.run()
    log.close()
    return truths, imgs, loop, read_records(tmp_path / "log")


def test_loop_falls_back_to_the_detector_on_the_same_frame(tmp_path):
    """Frame 1's pad is 3 m away from where frame 0 held it: the held box misses it, and the loop runs the
    detector on that same frame instead of losing it; the log names the fallback and the box used."""
    from padpose.detect import Detection

    class TwoBoxes:  # the detector: frame 0's pad on its first call, frame 1's after
        calls = 0

        def detect(self, image):
            b = self.truths[min(self.calls, 1)]["bbox"]
            self.calls += 1
            return [Detection(*b, 0.9)]

    det = TwoBoxes()
    truths, _, loop, recs = _fly_frames(tmp_path, [(-3.0, 0.0), (3.0, 0.0)], 5, det)
    b0, b1 = truths[0]["bbox"], truths[1]["bbox"]
    assert b1[0] > b0[0] + b0[2] or b0[0] > b1[0] + b1[2]  # the boxes do not overlap
    assert len(recs) == 2 and det.calls == 2
    assert recs[0]["box"]["source"] == "detector" and "fallback_from" not in recs[0]["box"]
    assert recs[1]["box"]["source"] == "detector" and recs[1]["box"]["fallback_from"] == "tracked"
    assert recs[1]["box"]["box"] == pytest.approx(b1)
    assert loop.tracker.stats == {"tracked": 1, "detector": 2, "none": 0}
    for r, truth in zip(recs, truths):
        c = np.asarray(r["corners"])
        assert float(np.mean(np.linalg.norm(c - np.asarray(truth["corners_px"]), axis=1))) < 0.3
        assert r["pose"]["position_m"][2] == pytest.approx(12.0, rel=0.02)


def test_loop_refines_the_held_outline_first(tmp_path):
    """Frames 1 and 2 move the pad 5 cm (about 2 px at 12 m): the loop hands the corner stage the held outline,
    the log keeps it (``box.prior``, what replay uses), and the corners come from it with the outline search
    skipped (``detect_corners(..., prior_corners=...)``: ``from_prior``)."""
    from padpose.detect import Detection

    class FirstOnly:
        calls = 0

        def detect(self, image):
            self.calls += 1
            return [Detection(*self.truths[0]["bbox"], 0.9)]

    det = FirstOnly()
    truths, imgs, loop, recs = _fly_frames(tmp_path, [(-0.5 + 0.05 * i, 0.2) for i in range(3)], 6, det)
    cam = _core.camera_preset("rpi_v2_640x480")
    pad = _core.pad_preset("paper")
    assert len(recs) == 3 and det.calls == 1
    assert recs[0]["box"]["source"] == "detector" and "prior" not in recs[0]["box"]
    for k in (1, 2):
        assert recs[k]["box"]["source"] == "tracked"
        assert np.asarray(recs[k]["box"]["prior"]) == pytest.approx(np.asarray(recs[k - 1]["corners"]), abs=1e-3)
    for r, truth in zip(recs, truths):
        c = np.asarray(r["corners"])
        assert float(np.mean(np.linalg.norm(c - np.asarray(truth["corners_px"]), axis=1))) < 0.3
    # The same call the loop made on frame 2: the outline came from the prior.
    b = recs[2]["box"]["box"]
    obs = _core.detect_corners(imgs[2], _core.Box(*b), cam, pad, _core.CornerOptions(), recs[2]["box"]["prior"])
    assert obs.found and obs.from_prior
    assert not _core.detect_corners(imgs[2], _core.Box(*b), cam, pad).from_prior
    with pytest.raises(ValueError, match="prior_corners"):
        _core.detect_corners(imgs[2], _core.Box(*b), cam, pad, _core.CornerOptions(), [[1, 2], [3, 4], [5, 6]])
