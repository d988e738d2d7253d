#!/usr/bin/env python3
"""The H helipad on the real Raspberry Pi frames of ../shared/data/helipad-picam: a template pad made from one
frame (padpose pad-from-photo, the sheet's corners read by eye, then corrected so that the frames' homographies
are rigid planes'), every frame through the one pipeline (no detector: the whole frame is searched, then the
tracker holds the pad), and the pad plane's roll and pitch against the IMU's (eulang.txt) after fitting one
camera-mount rotation and one clock offset.

    PYTHONPATH=build/python nice -n 10 .venv/bin/python tools/eval_helipad_picam.py [--data ../shared/data]
        [--no-refine] [--lens radial|focal] [--template-reprojection-frac F] [--out DIR] [--json]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")


def main(argv=None) -> int:
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.path.join(here, "..", "..", "shared", "data"), help="the shared data folder")
    ap.add_argument("--no-refine", action="store_true", help="the template from the corners as read, uncorrected")
    ap.add_argument("--template-reprojection-frac", type=float, default=None,
                    help="the pose stage's reprojection bound for the template's points, a fraction of their extent "
                         "(PoseOptions.template_reprojection_frac; default its own)")
    ap.add_argument("--lens", choices=("radial", "focal"), default="radial",
                    help="what the template's refinement fits of the camera, from the frames' rigidity alone: the focal "
                         "length and a radial lens k1 k2 on every frame found (radial, the default), or the focal "
                         "length alone with the data set's lens, on the frames with the whole sheet in view (focal)")
    ap.add_argument("--out", default=None, help="keep the pad file (and its image) here")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.template_reprojection_frac is not None and not (0 < args.template_reprojection_frac < 1):
        print("eval_helipad_picam: --template-reprojection-frac must be within 0 and 1", file=sys.stderr)
        return 2
    if not os.path.isdir(os.path.join(args.data, "helipad-picam")):
        print(f"eval_helipad_picam: {args.data}/helipad-picam is absent", file=sys.stderr)
        return 2
    import numpy as np

    from padpose import _core
    from padpose.eval import picam

    _core.set_num_threads(1)
    out = args.out or tempfile.mkdtemp(prefix="padpose-picam-")
    os.makedirs(out, exist_ok=True)
    pad, info = picam.make_pad(args.data, out, refine=not args.no_refine, lens=args.lens)
    cam = _core.load_camera(os.path.join(args.data, "helipad-picam", "camera.yaml"))
    popt = _core.PoseOptions()
    if args.template_reprojection_frac is not None:
        popt.template_reprojection_frac = args.template_reprojection_frac
    res = picam.evaluate(args.data, pad, pose_options=popt, camera=info["camera"])
    f = res.fit
    if args.json:
        print(json.dumps({"pad": pad, "refine": info.get("correction"), "focal_scale": info["focal_scale"], "dist": info.get("dist"), "frames": res.frames, "found": res.found,
                          "in_view": res.in_view, "found_in_view": res.found_in_view,
                          "clock_offset_s": f.clock_offset_s, "mount_deg": f.mount_deg,
                          "tilt_median_deg": float(np.median(f.angle_deg)),
                          "tilt_in_view_median_deg": float(np.median(res.tilt_in_view_deg)),
                          "roll_median_deg": float(np.median(np.abs(f.d_roll_deg))),
                          "pitch_median_deg": float(np.median(np.abs(f.d_pitch_deg))),
                          "ms_median": res.ms_median}))
    else:
        if "rigidity_before" in info:
            print(f"template: focal length on {info['focal_frames']} frames with the whole sheet in view: rigidity RMS "
                  f"{info['rigidity_before']:.4f} -> {info['rigidity_after']:.4f} (aspect, skew, projective: "
                  f"{np.round(info['focal_correction'], 4).tolist()}), x{info['focal_scale']:.4f} (fx {info['fx']:.1f} px)")
            if "lens_rigidity" in info:
                print(f"template: radial lens on {info['frames']} frames found: median frame's rigidity misfit {info['lens_rigidity'][0]:.4f} -> "
                      f"{info['lens_rigidity'][1]:.4f} (correction {np.round(info['correction'], 4).tolist()}); lens k1 k2 p1 p2 k3 "
                      f"{np.round(info['dist'], 4).tolist()}")
        print(f"pad file {pad}")
        print(res.summary())
        print("found: " + "".join("x" if k else "." for k in res.found_flags))
    return 0


if __name__ == "__main__":
    sys.exit(main())
