"""Template pads (any flat picture of known printed size): pad files, and the H helipad's points and height on
renders with known truth (the sim's plane renderer through the Pi camera's sensor chain) through the one
pipeline, from the detector's box and from a tracked outline; a pad-free box is refused."""
from __future__ import annotations

import numpy as np
import pytest

from padcases import assert_pad_files_refused, processed_renders, views
from padpose import _core
from padpose.pipeline import Pipeline
from padpose.sim.helipad import h_pad, h_pad_image
from padpose.sim.plane import PlaneCamera, PlaneScene
from padpose.sim.render import pose_from_attitude
from padpose.sim.sensor import SensorModel


def test_template_pad_files(tmp_path):
    _core.imwrite(str(tmp_path / "h.png"), h_pad_image(128), 95)
    f = tmp_path / "pad.yaml"
    f.write_text("kind: template\nimage: h.png\nwidth_m: 0.4\nheight_m: 0.4\n")
    p = _core.load_pad(str(f))  # the image is found beside the pad file
    assert p.kind == _core.PadKind.template and np.asarray(p.image).shape == (128, 128, 3)
    assert not p.has_quadrants()
    bad = {
        "kind: template\nwidth_m: 0.4\nheight_m: 0.4\n": "needs image",
        "kind: template\nimage: nothere.png\nwidth_m: 0.4\nheight_m: 0.4\n": "cannot be read",
        "kind: template\nimage: h.png\nwidth_m: 0.4\nheight_m: 0.3\n": "must agree within 3 %",
        "kind: template\nimage: h.png\nsize_m: 0.4\n": "size_m is only for marker pads",
        "kind: template\nimage: h.png\nwidth_m: 0.4\n": "required",
        "image: h.png\nwidth_m: 0.4\nheight_m: 0.4\n": "image is only for kind template",
    }
    assert_pad_files_refused(f, bad)
    (tmp_path / "junk.png").write_bytes(b"not an image")
    f.write_text("kind: template\nimage: junk.png\nwidth_m: 0.4\nheight_m: 0.4\n")
    with pytest.raises(ValueError, match="cannot be read"):
        _core.load_pad(str(f))


@pytest.fixture(scope="module")
def scene():
    pad = h_pad()
    return pad, PlaneScene(pad, seed=7)


def test_rendered_h_pad_points_and_height(scene, camera):
    """20 views of the 0.40 m H pad at 0.8-5 m (60-300 px across), heading all round, tilt to 11 deg, the Pi
    camera's sensor chain: found on every view in full sight, its nine points within 0.3 px (mean; reached: about
    0.05 px, asserted <= 0.12) and the height within 1 % (median; reached: about 0.2 %, asserted <= 0.5 %), from
    the detector's box and again from the last outline moved 1.5 px (a tracked frame). Seed 301 (the options were
    set on seed 5)."""
    pad, sc = scene
    pc = PlaneCamera(camera, sc)
    pipe = Pipeline(camera, pad)
    errs, dh, tracked_errs, n, found = [], [], [], 0, 0
    for img, truth, C, res in processed_renders(pc, pipe, views(301, 20, 0.8, 5.0, 0.3)):
        n += 1
        if not res.found:
            continue
        found += 1
        pts = np.asarray(truth["points_px"])[list(res.observation.point_ids)]
        errs += list(np.linalg.norm(np.asarray(res.observation.points) - pts, axis=1))
        dh.append(abs(res.pose.position_m[2] - C[2]) / C[2])
        prior = np.asarray(res.observation.corners) + [1.5, -1.0]
        again = pipe.process(img, box=truth["bbox"], prior=prior.tolist())
        assert again.found and again.observation.from_prior
        tracked_errs += list(np.linalg.norm(np.asarray(again.observation.points) - pts, axis=1))
    print(f"H pad: found {found}/{n}, point error mean {np.mean(errs):.3f} px (tracked {np.mean(tracked_errs):.3f}), "
          f"height error median {100 * np.median(dh):.2f} %")
    assert n >= 12 and found == n
    assert np.mean(errs) <= 0.12 and np.mean(tracked_errs) <= 0.12
    assert np.median(dh) <= 0.005


def test_pad_free_box_is_refused(camera):
    """The H pad's template in boxes of bare ground (the same renderer without the pad): never found."""
    pad = h_pad()
    pc = PlaneCamera(camera, PlaneScene(pad, seed=8, draw_pad=False))
    pipe = Pipeline(camera, pad)
    rng = np.random.default_rng(9)
    for k in range(6):
        R, C = pose_from_attitude(rng.uniform(1, 4), 0.0, 0.0, rng.uniform(-3, 3))
        img, _ = pc.capture(R, C, seed=k, sensor=SensorModel())
        x, y = rng.uniform(50, 450), rng.uniform(50, 300)
        res = pipe.process(img, box=[x, y, 100, 100])
        assert not res.found, res.reason


def test_template_bad_input(camera):
    pad = h_pad(128)
    img = np.zeros((camera.height, camera.width, 3), np.uint8)
    with pytest.raises(ValueError, match="not a template pad"):
        _core.detect_template(img, _core.Box(10, 10, 50, 50), camera, _core.pad_preset("paper"))
    with pytest.raises(ValueError, match="camera is calibrated"):
        _core.detect_template(np.zeros((100, 100, 3), np.uint8), _core.Box(10, 10, 50, 50), camera, pad)
    with pytest.raises(ValueError, match="prior_corners"):
        _core.detect_template(img, _core.Box(10, 10, 50, 50), camera, pad, _core.TemplateOptions(), [[1, 2], [3, 4]])
    opt = _core.TemplateOptions()
    opt.max_samples = 10
    with pytest.raises(ValueError, match="max_samples"):
        _core.detect_template(img, _core.Box(10, 10, 50, 50), camera, pad, opt)
    opt = _core.TemplateOptions()
    opt.motion_blur_px = [2.0, 30.0]
    with pytest.raises(ValueError, match="motion_blur_px"):
        _core.detect_template(img, _core.Box(10, 10, 50, 50), camera, pad, opt)
    assert not _core.detect_template(img, _core.Box(10, 10, 50, 50), camera, pad).found
    with pytest.raises(ValueError, match="aspect"):
        _core.make_template_pad(h_pad_image(64), 0.4, 0.2)


def test_motion_blurred_frames_are_found(scene, camera):
    """A camera swinging smears the pad (the real Pi frames): renders of the H pad with a 14-20 px motion streak
    at 1-3 m, from the last outline moved 1.5 px. The sharp template alone correlates 0.7-0.9 with them and its
    points are off by about 1.6 px (mean); with the blurred templates tried in turn (TemplateOptions.motion_blur_px)
    every one is found, the points within 1 px (reached: about 0.8 px)."""
    pad, sc = scene
    pc = PlaneCamera(camera, sc)
    rng = np.random.default_rng(404)
    sharp_only = _core.TemplateOptions()
    sharp_only.motion_blur_px = []
    errs = {"blurred": [], "sharp": []}
    found, n = 0, 0
    for k, (R, C) in enumerate(views(405, 10, 1.0, 3.0, 0.3)):
        sensor = SensorModel(motion_blur_px=float(rng.uniform(14, 20)), motion_angle_deg=float(rng.uniform(0, 180)))
        img, truth = pc.capture(R, C, seed=k, sensor=sensor)
        if not truth["visible"]:
            continue
        n += 1
        prior = (np.asarray(truth["corners_px"]) + [1.5, -1.0]).tolist()
        box = _core.Box(*truth["bbox"])
        for name, opt in (("blurred", _core.TemplateOptions()), ("sharp", sharp_only)):
            m = _core.match_template(img, box, camera, pad, opt, prior)
            if m.obs.found:
                found += name == "blurred"
                pts = np.asarray(truth["points_px"])[list(m.obs.point_ids)]
                errs[name] += list(np.linalg.norm(np.asarray(m.obs.points) - pts, axis=1))
    print(f"motion-blurred H pad: found {found}/{n}, point error mean {np.mean(errs['blurred']):.3f} px "
          f"(the sharp template alone {np.mean(errs['sharp']):.3f} px)")
    assert n >= 8 and found == n
    assert np.mean(errs["blurred"]) <= 1.0 and np.mean(errs["blurred"]) < 0.7 * np.mean(errs["sharp"])


def test_whole_frame_find_is_aligned_again_in_its_own_box(scene, camera):
    """No detector (the whole frame as the box, ``WholeFrame``): the frame is aligned on a grid max_work_px (160)
    across, where a 160-310 px pad spans 40-80 px; the pad found is aligned once more in its own box. Renders of the
    H pad at 0.8-1.6 m: the nine points as close as from the truth box (reached: 0.015 px mean from the whole frame,
    0.016 px from the truth box; 0.196 px with the whole frame's grid alone). Seed 501."""
    pad, sc = scene
    pc = PlaneCamera(camera, sc)
    whole = _core.Box(0, 0, camera.width, camera.height)
    e_whole, e_box, n = [], [], 0
    for k, (R, C) in enumerate(views(501, 12, 0.8, 1.6, 0.2)):
        img, truth = pc.capture(R, C, seed=k, sensor=SensorModel())
        if not truth["visible"]:
            continue
        n += 1
        pts = np.asarray(truth["points_px"])
        for errs, box in ((e_whole, whole), (e_box, _core.Box(*truth["bbox"]))):
            m = _core.match_template(img, box, camera, pad)
            if m.obs.found:
                errs.append(np.mean(np.linalg.norm(np.asarray(m.obs.points) - pts[list(m.obs.point_ids)], axis=1)))
    print(f"whole frame: found {len(e_whole)}/{n}, points {np.mean(e_whole):.3f} px; truth box {np.mean(e_box):.3f} px")
    assert n >= 10 and len(e_whole) >= n - 1
    assert np.mean(e_whole) <= 0.05 and np.mean(e_whole) <= 2 * np.mean(e_box)


def test_lost_template_pad_restarts_from_its_last_outline(scene, camera, monkeypatch):
    """The real Pi frames' case on renders: the pad found (whole frame, no detector), then lost on a frame without
    it, then back smeared by an 18-24 px streak, the camera 3 cm on. The whole-frame search finds nothing on the
    smeared frame; the alignment from the last found outline (``OUTLINE_FRAMES``) finds it, its points within 1.5 px
    (reached: 0.86 px mean; the blur's own error, as from a tracked outline), and gives no pose on the bare frames
    it is also tried on. Without it (OUTLINE_FRAMES 0) none of the smeared frames is found. Seed 601."""
    import padpose.pipeline as pipeline_module
    from padpose.pipeline import WholeFrame

    pad, sc = scene
    pc = PlaneCamera(camera, sc)
    bare = PlaneCamera(camera, PlaneScene(pad, seed=7, draw_pad=False))
    for frames in (pipeline_module.OUTLINE_FRAMES, 0):
        monkeypatch.setattr(pipeline_module, "OUTLINE_FRAMES", frames)
        rng = np.random.default_rng(77)
        errs, n = [], 0
        for k, (R, C) in enumerate(views(601, 8, 0.8, 1.6, 0.2)):
            a, truth = pc.capture(R, C, seed=k, sensor=SensorModel())
            if not truth["visible"]:
                continue
            pipe = Pipeline(camera, pad, detector=WholeFrame())
            if not pipe.process(a).found:
                continue
            assert not pipe.process(bare.capture(R, C, seed=k, sensor=SensorModel())[0]).found
            sensor = SensorModel(motion_blur_px=float(rng.uniform(18, 24)), motion_angle_deg=float(rng.uniform(0, 180)))
            C2 = np.asarray(C, float) + [0.03, 0.0, 0.0]
            img, truth = pc.capture(R, C2, seed=100 + k, sensor=sensor)
            res = pipe.process(img)
            n += 1
            if res.found:
                pts = np.asarray(truth["points_px"])[list(res.observation.point_ids)]
                errs.append(np.mean(np.linalg.norm(np.asarray(res.observation.points) - pts, axis=1)))
        print(f"OUTLINE_FRAMES {frames}: smeared frames found {len(errs)}/{n}"
              + (f", points {np.mean(errs):.3f} px" if errs else ""))
        assert n >= 5
        if frames:
            assert len(errs) == n and np.mean(errs) <= 1.5
        else:
            assert not errs
