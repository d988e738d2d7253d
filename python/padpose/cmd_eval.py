"""``padpose eval --suite paper|full|hard|negatives|tripod [--method lines|paper|sharp]``: render a suite
with exact truth, run the pipeline with the chosen corner/pose method, print the tables beside the
paper's published numbers, write a Markdown report and plots. ``padpose eval --compare lines,sharp``
prints the methods side by side on the same frames, with the slides' own results.

- ``paper``: Table 2/3 (detection IoU table and time, when a detector model exists), the corner error
  (paper: 4 px mean, 2 px std), Table 4 (quarter pad at 6.65 / 10.85 / 16.1 m, yaw differences
  0/30/90/180 deg, with and without attitude), a quarter-pad sample with attitude against the core
  issue's bounds, and the slides' tripod case;
- ``full``: the full pad at 2-30 m, any yaw, roll/pitch within 15 deg, no attitude, against the bounds;
- ``hard``: motion blur, over/under exposure, shadow, JPEG 60, pads of 12-20 px;
- ``negatives``: frames with no pad;
- ``tripod``: the slides' tripod case alone (five poses at ~1.1 m).
Methods: ``lines`` (default), ``paper`` (the seed paper's corners), ``sharp`` (Sharp, Shakernia & Sastry).
"""
from __future__ import annotations

import json
import os
import sys

from .cli import UsageError
from .pipeline import DEFAULT_METHOD, METHOD_HELP, METHODS

SUITES = ("paper", "full", "hard", "negatives", "tripod")
GROUND_NOTE = ", brick, gravel, tarmac with painted lines and real photos from ../shared/data at their true scale"
NO_DATA_NOTE = " (../shared/data absent: brick in place of photos)"


def register(subparsers):
    from .cli import bounded

    p = subparsers.add_parser(
        "eval", help="the paper's tables on rendered suites, beside the paper's numbers",
        description="Renders a suite (exact truth), runs the pipeline with a detector-like box, and prints "
                    "the paper's tables beside its published numbers; writes a Markdown report and PNG plots.",
        epilog="Examples: padpose eval --suite paper --out out/eval; padpose eval --suite full --method sharp; "
               "padpose eval --compare lines,sharp --n 100")
    p.add_argument("--suite", choices=SUITES, default=None, help="which suite (default paper)")
    p.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD,
                   help="corner/pose method: " + METHOD_HELP)
    p.add_argument("--compare", metavar="M1,M2",
                   help="instead of one suite: these methods side by side on the same frames (full pad and quarter "
                        "pad: --n each, default 100; hard: --n/5 per kind; the tripod poses), with the slides' results")
    p.add_argument("--n", type=bounded(int, 1, 100000), default=None,
                   help="frames per sample (paper: 48 per sample and 3 per Table 4 cell; full: 200; hard: 20 per "
                        "kind; negatives: 100)")
    p.add_argument("--seed", type=int, default=None, help="suite seed (default: the suite's own)")
    p.add_argument("--out", default="out/eval", help="folder for the report and plots (default out/eval)")
    p.add_argument("--no-photos", action="store_true",
                   help="procedural grounds only (default: the suites' mix of real photos from ../shared/data at "
                        "their true scale, brick, gravel, tarmac and procedural), so the numbers do not depend on that folder")
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")
    p.set_defaults(func=run)
    return p


def _jsonable(x):
    import numpy as np

    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def evaluate(suite, n=None, seed=None, out_dir=None, progress=True, method="lines", photos=True):
    """Runs one suite with one corner/pose method; returns (markdown text, results dict)."""
    from . import _core
    from .eval import report as R
    from .train.progress import Progress

    camera = _core.camera_preset("rpi_v2_640x480")
    grounds = R.Grounds(photos=photos)
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}")
    md = [f"# padpose eval --suite {suite} --method {method}", "",
          f"Camera: the paper's Raspberry Pi v2.1 at 640x480 (rpi_v2_640x480). Boxes: the truth box with each edge "
          f"moved by up to 5 % (a detector's error). Renders in the camera's order (padpose.sim.sensor: optics and "
          f"motion blur on linear light, the Pi camera's colour filter array, noise, demosaic, sRGB curve, 4:2:0, "
          f"JPEG). Grounds: procedural{GROUND_NOTE if grounds.kinds and suite != 'tripod' else ''}"
          f"{NO_DATA_NOTE if not grounds.photos and photos and suite != 'tripod' else ''}."]
    res: dict = {"suite": suite, "method": method}
    groups = []
    bars = []

    def phase(total, what):
        """A progress bar for the next phase (None without progress); ``done`` closes it."""
        bars.append(Progress(total, f"eval {suite}: {what}") if progress else None)
        return bars[-1]

    def done(n=0):
        bar = bars.pop() if bars else None
        if bar:
            if n:
                bar.update(n)
            bar.close()

    if suite == "paper":
        k = n or 48
        det, det_note = R.load_detector()
        cases4 = R.table4_cases(max(1, k // 16), seed=seed or 40)
        full = R.full_suite(k, seed=seed or 11, camera=camera)
        quarter = R.quarter_suite(k, seed=(seed or 11) + 1, camera=camera)
        # one bar per phase, so that no phase runs silently
        r_full = R.run_cases(full, camera, grounds, phase(len(full), "full pad"), method)
        done()
        r_quarter = R.run_cases(quarter, camera, grounds, phase(len(quarter), "quarter pad"), method)
        done()
        r4 = R.run_cases(cases4, camera, grounds, phase(len(cases4), "Table 4"), method)
        done()
        phase(len(R.SLIDES_TRIPOD), "tripod")
        tri = R.run_tripod(camera, method)
        done(len(R.SLIDES_TRIPOD))
        md += ["", "## Table 2 and 3: detection", ""]
        if det is not None:
            rows, det_ms = R.run_table2(k, camera, det, seed=(seed or 11) + 2, grounds=grounds,
                                        progress=phase(k, "Table 2 detection"))
            done()
            md.append(f"Detector: {det_note}; {k} fresh renders of the full-pad suite, one pad each.\n")
            md.append(R.md_table2(rows, det_ms))
            res["table2"] = [r.as_dict() for r in rows]
            res["detector_ms"] = det_ms
        else:
            md.append(f"Not measured: {det_note}. The paper (YOLOv3, 38 images): F1 1.0 up to IoU 0.85, 0.99 at "
                      f"0.9-0.95, 0.93 at 0.99; 0.0451 s/frame on a GTX 1060, 10.9 s on a Raspberry Pi 3.")
        import numpy as np

        ok = [r for r in r_full if r["found"]]
        ce = np.array([r["corner_err_px"] for r in ok]) if ok else np.array([np.nan])
        ms_c = np.median([r["ms"]["corners"] + r["ms"].get("pose", 0.0) for r in ok]) if ok else float("nan")
        md += ["", "## Corner error", "",
               f"Full pad, 2-30 m, {len(r_full)} frames, found {len(ok)}: mean {ce.mean():.3f} px, std {ce.std():.3f} px, "
               f"median {np.median(ce):.3f} px, p95 {np.percentile(ce, 95):.3f} px "
               f"(the paper: mean {R.PAPER_CORNER_PX[0]:.0f} px, std {R.PAPER_CORNER_PX[1]:.0f} px). "
               f"Corners + pose: {ms_c:.2f} ms median per frame (wall clock, this machine)."]
        res["corner_err"] = {"mean": ce.mean(), "std": ce.std(), "median": float(np.median(ce)), "n": len(ok)}
        md += ["", "## Table 4: quarter pad (0.355 x 0.28 m), the paper's heights and positions", "",
               f"Median over {max(1, k // 16)} render(s) per row (roll/pitch within 8 deg, attitude noise 0.5 deg "
               "when given), error % in the paper's formula |GT - est| / GT (position_m: camera in the pad frame).", "",
               R.md_table4(r4)]
        res["table4"] = r4
        md += ["", "## Quarter pad at 6.65-16.1 m with attitude (0.5 deg noise)", "",
               R.md_summary_table([("quarter pad, attitude given", r_quarter), ("full pad, no attitude", r_full)]), "",
               R.md_checks(R.check_quarter(r_quarter), "quarter pad with attitude"), "",
               R.md_checks(R.check_full(r_full), "full pad, no attitude")]
        res["quarter_checks"] = R.check_quarter(r_quarter)
        res["full_checks"] = R.check_full(r_full)
        res["summary_quarter"] = R.summarise(r_quarter)
        res["summary_full"] = R.summarise(r_full)
        md += ["", "## The slides' tripod case (quarter pad at ~1.1 m, no attitude)", "", R.md_tripod(tri)]
        res["tripod"] = tri
        groups = [("full", r_full), ("quarter", r_quarter)]
    elif suite == "full":
        k = n or 200
        cases = R.full_suite(k, seed=seed or 21, camera=camera)
        r = R.run_cases(cases, camera, grounds, phase(len(cases), "full pad"), method)
        done()
        md += ["", "## Full pad, 2-30 m, any yaw, roll/pitch within 15 deg, no attitude", "",
               R.md_summary_table([("all", r)] + [(f"yaw {b['yaw'][0]}..{b['yaw'][1]} deg",
                                                  [x for x in r if b['yaw'][0] <= x['yaw_deg'] < b['yaw'][1]
                                                   or (b['yaw'][1] == 180 and x['yaw_deg'] == 180)])
                                                 for b in R.yaw_bins(r)]), "",
               R.md_checks(R.check_full(r), "full pad, no attitude")]
        res["summary"] = R.summarise(r)
        res["checks"] = R.check_full(r)
        res["results"] = r
        groups = [("full", r)]
    elif suite == "hard":
        k = n or 20
        kinds = R.hard_cases(k, seed=seed or 70, camera=camera)
        out = []
        for name, cs in kinds.items():
            out.append((name, R.run_cases(cs, camera, grounds, phase(len(cs), name), method)))
            done()
        md += ["", "## Hard conditions (full pad, 2-30 m, no attitude; tiny pads with attitude)", "",
               R.md_summary_table(out)]
        res["summary"] = {name: R.summarise(r) for name, r in out}
        groups = out
    elif suite == "tripod":
        phase(len(R.SLIDES_TRIPOD), "tripod")
        tri = R.run_tripod(camera, method)
        done(len(R.SLIDES_TRIPOD))
        md += ["", "## The slides' tripod case (quarter pad at ~1.1 m, no attitude)", "", R.md_tripod(tri)]
        res["tripod"] = tri
        res["summary"] = R.summarise_tripod(tri)
    else:
        k = n or 100
        det, det_note = R.load_detector()
        neg = R.run_negatives(k, camera, seed=seed or 90, detector=det, method=method, grounds=grounds,
                              progress=phase(k, "negatives"))
        done()
        md += ["", "## Negatives: frames with no pad", "",
               f"{neg['n']} frames of ground only, the corner stage given a random 20-160 px box: "
               f"{neg['false_poses']} false poses ({100 * neg['false_poses'] / max(1, neg['n']):.1f} %)."]
        if neg["detector_false"] is not None:
            md.append(f"Detector ({det_note}): {neg['detector_false']} of {neg['n']} frames with a false box.")
        else:
            md.append(f"Detector: {det_note}.")
        md.append("Reasons given: " + ", ".join(f"{v}x {k2!r}" for k2, v in sorted(neg["reasons"].items(), key=lambda t: -t[1])))
        res["negatives"] = neg
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
        pngs = R.plots(groups, out_dir, suite if method == "lines" else f"{suite}_{method}") if groups else []  # < 1 s
        if pngs:
            md += ["", "## Plots", ""] + [f"![{os.path.basename(p)}]({os.path.basename(p)})" for p in pngs]
        res["plots"] = pngs
        path = os.path.join(out_dir, f"report_{suite}.md" if method == "lines" else f"report_{suite}_{method}.md")
        with open(path, "w") as f:
            f.write("\n".join(md) + "\n")
        res["report"] = path
    return "\n".join(md), _jsonable(res)


def compare(methods, n=None, seed=None, out_dir=None, progress=True, photos=True):
    """The methods side by side on the same frames (``report.compare_methods``); (markdown, results)."""
    from . import _core
    from .eval import report as R
    from .train.progress import Progress

    k = n or 100
    camera = _core.camera_preset("rpi_v2_640x480")
    grounds = R.Grounds(photos=photos)
    bar = Progress(2 * k + 6 * max(1, k // 5) + len(R.SLIDES_TRIPOD), "eval compare") if progress else None
    sets, tri = R.compare_methods(methods, k, camera, grounds, seed, bar)
    if bar:
        bar.close()
    cmd = (f"padpose eval --compare {','.join(methods)} --n {k}" + (f" --seed {seed}" if seed else "")
           + ("" if photos else " --no-photos"))
    md = [f"# {cmd}", "",
          f"Each frame rendered once and given to every method with the same box (the truth box, each edge moved by up "
          f"to 5 %) and attitude. Camera rpi_v2_640x480. Grounds: procedural{GROUND_NOTE if grounds.kinds else ''}"
          f"{NO_DATA_NOTE if not grounds.photos and photos else ''}. "
          "Height and lateral errors in % of the height; rotation = angle of R_est^T R_true.", "",
          R.md_compare(sets, tri, methods)]
    res = {"methods": list(methods), "n": k,
           "summary": {name: {m: R.summarise(by[m]) for m in methods} for name, by in sets.items()},
           "tripod": {m: R.summarise_tripod(tri[m]) for m in methods}}
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
        path = os.path.join(out_dir, f"report_compare_{'_'.join(methods)}.md")
        with open(path, "w") as f:
            f.write("\n".join(md) + "\n")
        res["report"] = path
    return "\n".join(md), _jsonable(res)


def run(args):
    if args.n is not None and args.n < 1:
        raise UsageError("--n must be at least 1")
    if args.compare:
        methods = [m.strip() for m in args.compare.split(",") if m.strip()]
        bad = [m for m in methods if m not in METHODS]
        if bad or len(methods) < 2 or len(set(methods)) != len(methods):
            raise UsageError(f"--compare needs two or more distinct methods of {', '.join(METHODS)}, got '{args.compare}'")
        if args.suite is not None:
            raise UsageError("--compare runs its own sets: leave out --suite")
        text, res = compare(methods, args.n, args.seed, args.out, photos=not args.no_photos)
    else:
        text, res = evaluate(args.suite or "paper", args.n, args.seed, args.out, method=args.method,
                             photos=not args.no_photos)
    if args.json:
        print(json.dumps(res))
    else:
        print(text)
        if res.get("report"):
            print(f"\nwrote {res['report']}" + (f" and {len(res.get('plots', []))} plots" if res.get("plots") else ""))
    sys.stdout.flush()
    return 0
