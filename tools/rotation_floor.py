#!/usr/bin/env python3
"""What rotation accuracy the pad's points allow without attitude: the nine pad points projected exactly
through the Pi camera preset, Gaussian noise of SIGMA px added, `padpose.estimate_pose` (no attitude),
median rotation error per height (any yaw, roll/pitch within 15 deg, the pad within 20 % of the height
off-axis).

    PYTHONPATH=build/python .venv/bin/python tools/rotation_floor.py [--sigma 0.05,0.1,0.2] [--n 200] [--pad paper]
"""
import argparse
import math
import sys

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="Example: tools/rotation_floor.py --sigma 0.05 --n 100")
    ap.add_argument("--sigma", default="0.05,0.1,0.2", help="point noise, px (comma separated)")
    ap.add_argument("--heights", default="5,10,15,20,25,30", help="heights, m (comma separated)")
    ap.add_argument("--n", type=int, default=200, help="poses per height (default 200)")
    ap.add_argument("--pad", default="paper", help="pad preset (default paper)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    try:
        sigmas = [float(v) for v in a.sigma.split(",")]
        heights = [float(v) for v in a.heights.split(",")]
    except ValueError:
        ap.error("--sigma and --heights take numbers separated by commas")
    if a.n < 1 or not all(s >= 0 for s in sigmas) or not all(h > 0 for h in heights):
        ap.error("--n must be >= 1, sigmas >= 0, heights > 0")
    from padpose import _core
    from padpose.sim.render import pose_from_attitude, project_points

    cam = _core.camera_preset("rpi_v2_640x480")
    pad = _core.pad_preset(a.pad)
    P = np.asarray(pad.points())
    rng = np.random.default_rng(a.seed)
    print("| height m | " + " | ".join(f"sigma {s:g} px" for s in sigmas) + " |")
    print("|---:|" + "---:|" * len(sigmas))
    for h in heights:
        row = []
        for s in sigmas:
            errs = []
            for _ in range(a.n):
                R, C = pose_from_attitude(h, rng.uniform(-0.2, 0.2) * h, rng.uniform(-0.2, 0.2) * h,
                                          rng.uniform(-math.pi, math.pi), *np.deg2rad(rng.uniform(-15, 15, 2)))
                px = project_points(cam, R, C, P) + rng.normal(0, s, (len(P), 2))
                est = _core.estimate_pose(px, P, cam, None, _core.PoseOptions())
                if est.ok:
                    errs.append(_core.rotation_angle_deg(np.asarray(est.R_pad_cam), R))
            row.append(f"{np.median(errs):.2f} deg" if errs else "-")
        print(f"| {h:g} | " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
