"""Each frame of a suite scored as the accuracy tests score it (``padpose.eval.suites.score_frame``, the truth box
and the 5 % jittered one): found or the reason it was refused, the corner and height errors, where the outline came
from (A: the attitude's tilt outlines, rN: corner N rebuilt), and a summary per box with the wrong finds (corner mean
over 2 px or height over 8 %).

    PYTHONPATH=build/python .venv/bin/python tools/corner_misses.py quarter 302 [n] [--cache DIR]
"""
import argparse
import time

import numpy as np

from padpose import _core
from padpose.eval.suites import full_suite, quarter_suite, render_cases, score_frame, summarise


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("suite", choices=("quarter", "full"))
    ap.add_argument("seed", type=int)
    ap.add_argument("n", type=int, nargs="?", default=24)
    ap.add_argument("--cache", default="", help="a folder keeping each render (render_cases)")
    a = ap.parse_args(argv)
    cases = (quarter_suite if a.suite == "quarter" else full_suite)(a.n, seed=a.seed)
    cam = _core.camera_preset("rpi_v2_640x480")
    res = {0.0: [], 0.05: []}
    t0 = time.time()
    wrong = lambda r: r["found"] and (r["corner_err_px"] > 2 or r["height_err"] > 0.08)  # noqa: E731
    for i, (c, img, truth, R, C) in enumerate(render_cases(cases, cache=a.cache)):
        pad = _core.pad_preset(c.pad)
        sm = c.render.get("sensor")
        line = []
        for j in res:
            s, fr = score_frame(c, img, truth, pad, R, C, cam, j)
            res[j].append(s)
            if not s["found"]:
                line.append(f"MISS {s['reason']}")
                continue
            o = fr.observation
            tag = ("A" if o.from_attitude else "") + (f"r{o.rebuilt_corner}" if o.rebuilt_corner >= 0 else "")
            line.append(f"ok ce {s['corner_err_px']:.2f} he {100 * s['height_err']:.2f}% n{len(o.points)} {tag} "
                        f"rms {fr.pose.reprojection_rms_px:.2f}{' WRONG' if wrong(s) else ''}")
        print(f"#{i:2d} px {truth['pad_px']:5.1f} h {c.height:5.2f} {c.ground:10s} blur {sm.blur_sigma_px:.2f} "
              f"motion {sm.motion_blur_px:.2f} shadow {int('shadow' in c.render)} " + " | ".join(line), flush=True)
    for j, rs in res.items():
        s = summarise(rs)
        ok = [r for r in rs if r["found"]]
        ms = [r["ms"].get("corners", 0) + r["ms"].get("pose", 0) for r in rs if r["ms"]]
        print(f"box jitter {j}: found {s['found']}/{s['n']} corner mean {s['corner_mean_px']:.3f} p95 "
              f"{s['corner_p95_px']:.2f} px, height median {100 * s['height_med']:.2f} %, lateral median "
              f"{100 * s['lateral_med']:.2f} %, wrong {sum(map(wrong, rs))} (worst corner mean "
              f"{max([r['corner_err_px'] for r in ok] or [0]):.2f} px, height {100 * max([r['height_err'] for r in ok] or [0]):.1f} %), "
              f"corners+pose wall ms median {np.median(ms):.2f}")
    print(f"{time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
