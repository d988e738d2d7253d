"""A campaign of closed-loop landings: scenarios x seeds x baselines, and what it writes.

Per landing (``index`` counts from 0 across the campaign): ``landing_<i>.tlog`` (every message SITL sent
to the ground station: recompute the touchdown from SIM_STATE with any MAVLink tool), ``landing_<i>.json``
(the report of :func:`padpose.sitl.landing.fly`), and for the padpose baseline ``landing_<i>_log/`` (the
flight loop's own log, as ``padpose run`` writes it: ``padpose replay`` reads it). For the campaign:
``summary.json`` (every landing and the statistics per scenario and baseline), ``summary.md`` (a table
per scenario), ``landings_<scenario>.png`` (ground tracks around the pad's outline, height and target
error against time) and ``landing_<i>_annotated.avi`` (one padpose landing as the camera saw it).
"""
from __future__ import annotations

import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from .landing import FlyOptions, fly
from .scenarios import Scenario, plan

TARGETS = {  # touchdown error bounds per scenario (the issue's): median, p95, max, m
    "calm": (0.10, 0.25, 0.5), "gps-offset": (0.10, 0.25, 0.5), "wind": (0.10, 0.25, 0.5), "high": (0.10, 0.25, 0.5),
    "short": (0.10, 0.25, 0.5), "quarter-pad": (0.15, None, None), "moving-deck": (0.30, None, None),
    "gimbal": (0.15, None, None),
}


def _stats(values):
    v = [x for x in values if x is not None and math.isfinite(x)]
    if not v:
        return None
    return {"n": len(v), "median": round(statistics.median(v), 4), "p95": round(float(np.percentile(v, 95)), 4),
            "max": round(max(v), 4), "mean": round(statistics.fmean(v), 4)}


def summarise(reports: list[dict]) -> dict:
    """Statistics per scenario and baseline, and padpose against the perfect sensor in the same run."""
    groups: dict[tuple, list] = {}
    for r in reports:
        groups.setdefault((r["scenario"], r["baseline"]), []).append(r)
    out: dict = {}
    for (sc, base), rs in sorted(groups.items()):
        ok = [r for r in rs if not r.get("failed")]
        vis = [r.get("vision") or {} for r in ok]
        out.setdefault(sc, {})[base] = {
            "landings": len(rs), "failed": len(rs) - len(ok),
            "touchdown_error_m": _stats([r["touchdown"]["error_m"] for r in ok]),
            "landing_time_s": _stats([r.get("landing_time_s") for r in ok]),
            "last_target_height_m": _stats([v.get("last_target_height_m") for v in vis]) if base == "padpose" else None,
            "latency_ms_median": _stats([(v.get("latency_ms") or {}).get("median") for v in vis]) if base == "padpose" else None,
            "fps": _stats([v.get("fps") for v in vis]) if base == "padpose" else None,
            "failures": [r["failed"] for r in rs if r.get("failed")],
        }
        if any("on_deck" in r for r in ok):
            out[sc][base]["off_deck"] = sum(1 for r in ok if r.get("on_deck") is False)
    for sc, bases in out.items():
        p, q = bases.get("padpose"), bases.get("perfect")
        if p and q and p["touchdown_error_m"] and q["touchdown_error_m"]:
            bases["padpose_vs_perfect"] = {
                "median_m_worse": round(p["touchdown_error_m"]["median"] - q["touchdown_error_m"]["median"], 4),
                "landing_time_ratio": round(p["landing_time_s"]["median"] / q["landing_time_s"]["median"], 3)
                if p["landing_time_s"] and q["landing_time_s"] else None}
        bound = TARGETS.get(sc)
        if p and p["touchdown_error_m"] and bound:
            t = p["touchdown_error_m"]
            med, p95, mx = bound
            bases["padpose_meets_targets"] = bool(
                p["failed"] == 0 and t["median"] <= med and (p95 is None or t["p95"] <= p95)
                and (mx is None or t["max"] <= mx) and not p.get("off_deck"))
    return out


def markdown(summary: dict, scenarios: dict[str, Scenario]) -> str:
    lines = []
    for sc, bases in summary.items():
        s = scenarios.get(sc)
        lines += [f"### {sc}" + (f": {s.description}" if s else ""), "",
                  "| baseline | landings | failed | touchdown median m | p95 m | max m | landing time median s "
                  "| last target height median m | latency median ms | fps |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for base in ("padpose", "perfect", "none"):
            b = bases.get(base)
            if not b:
                continue
            t = b["touchdown_error_m"] or {}
            lt = b["landing_time_s"] or {}

            def f(d, k="median", nd=3):
                return "-" if not d else f"{d[k]:.{nd}f}"
            lines.append(f"| {base} | {b['landings']} | {b['failed']} | {f(t)} | {f(t, 'p95')} | {f(t, 'max')} | "
                         f"{f(lt, nd=1)} | {f(b.get('last_target_height_m'), nd=2)} | "
                         f"{f(b.get('latency_ms_median'), nd=0)} | {f(b.get('fps'), nd=1)} |")
        vs = bases.get("padpose_vs_perfect")
        if vs:
            lines.append("")
            lines.append(f"padpose against the perfect sensor: median {vs['median_m_worse']:+.3f} m, landing time "
                         f"x{vs['landing_time_ratio']}" if vs["landing_time_ratio"] else
                         f"padpose against the perfect sensor: median {vs['median_m_worse']:+.3f} m")
        decks = {b: bases[b]["off_deck"] for b in ("padpose", "perfect", "none") if b in bases and "off_deck" in bases[b]}
        if decks:
            lines.append("")
            lines.append("landings off the deck: " + ", ".join(f"{b} {n}" for b, n in decks.items()))
        if "padpose_meets_targets" in bases:
            lines.append(f"targets met: {'yes' if bases['padpose_meets_targets'] else 'no'}")
        lines.append("")
    return "\n".join(lines)


def plot_scenario(reports: list[dict], path: Path, pad_size: tuple[float, float]) -> None:
    """Ground tracks around the pad's outline (north up), height against time, target error against time."""
    from ..eval import plot
    from .. import imwrite

    colours = {"padpose": (200, 90, 0), "perfect": (0, 160, 0), "none": (0, 0, 220)}
    track, height, err = [], [], []
    for r in reports:
        tr = r.get("track")
        if not tr:
            continue
        a = np.asarray(tr, float)
        c = colours.get(r["baseline"], (0, 0, 0))
        first = not any(s.get("label") == r["baseline"] for s in track)
        track.append({"x": a[:, 2], "y": a[:, 1], "colour": c, "label": r["baseline"] if first else "", "thickness": 1})
        height.append({"x": a[:, 0], "y": a[:, 3], "colour": c, "label": r["baseline"] if first else "", "thickness": 1})
        te = (r.get("vision") or {}).get("target_error")
        if te:
            b = np.asarray(te, float)
            err.append({"x": b[:, 0], "y": b[:, 1], "colour": c, "style": "dots", "label": ""})
    if not track:
        return
    yaw = math.radians(reports[0]["pad"]["yaw_deg"])
    w, h = pad_size[0] / 2, pad_size[1] / 2
    pts = np.array([(-w, h), (w, h), (w, -h), (-w, -h), (-w, h)])  # pad frame x right, y top
    # pad +y points along yaw from north; +x along yaw + 90 deg: east = x cos - (-y) ..., north, east of each corner
    north = pts[:, 1] * math.cos(yaw) - pts[:, 0] * math.sin(yaw)
    east = pts[:, 1] * math.sin(yaw) + pts[:, 0] * math.cos(yaw)
    track.append({"x": east, "y": north, "colour": (0, 0, 0), "label": "pad", "thickness": 2})
    lim = 3.5
    img1 = plot.chart(track, title=f"{reports[0]['scenario']}: ground track from LAND (north up)", xlabel="east m",
                      ylabel="north m", xlim=(-lim, lim), ylim=(-lim, lim), width=480, height=480)
    img2 = plot.chart(height, title="height above the pad", xlabel="s from LAND", ylabel="m", width=480, height=480)
    imgs = [img1, img2]
    if err:
        imgs.append(plot.chart(err, title="padpose target error", xlabel="s from LAND", ylabel="m", width=480,
                               height=480, legend=False))
    imwrite(str(path), plot.stack(imgs, cols=len(imgs)), 95)


def run(scenarios: list[Scenario], baselines: list[str], runs: int, seed: int, out: Path, binary: Path,
        opts: FlyOptions, video: bool = True, stream=None) -> dict:
    """Flies the campaign; writes everything into ``out``; returns the summary (see the module docstring)."""
    stream = stream or sys.stderr
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    total = len(scenarios) * runs * len(baselines)
    reports: list[dict] = []
    index = 0
    t0 = time.time()
    video_done = not video
    for sc in scenarios:
        for k in range(runs):
            for base in baselines:
                p = plan(sc, base, seed + k)
                o = opts
                if base == "padpose" and not video_done:
                    o = FlyOptions(**{**opts.__dict__, "video": True})
                    video_done = True
                print(f"padpose sitl: landing {index + 1}/{total}: {sc.name}, {base}, seed {seed + k} ...",
                      file=stream, flush=True)
                r = fly(p, binary, out, index, o)
                (out / f"landing_{index}.json").write_text(json.dumps(r, indent=1, default=_json_default))
                if r.get("failed"):
                    line = f"FAILED: {r['failed']}"
                else:
                    v = r.get("vision") or {}
                    extra = ""
                    if base == "padpose":
                        lh = v.get("last_target_height_m")
                        lat = (v.get("latency_ms") or {}).get("median")
                        extra = (f", {v.get('sent', 0)} targets, last at {lh:.2f} m" if lh is not None else ", no target") + \
                                (f", latency {lat:.0f} ms, {v.get('fps')} fps" if lat is not None else "")
                    line = f"touchdown {r['touchdown']['error_m']:.3f} m from the pad in {r['landing_time_s']:.1f} s{extra}"
                print(f"padpose sitl: landing {index + 1}/{total}: {line} ({r['wall_s']:.0f} s; "
                      f"{time.time() - t0:.0f} s in all)", file=stream, flush=True)
                reports.append(r)
                index += 1
    summary = {"scenarios": [s.name for s in scenarios], "baselines": baselines, "runs": runs, "seed": seed,
               "sitl": str(binary), "results": summarise(reports),
               "landings": [{k: r.get(k) for k in ("index", "scenario", "baseline", "seed", "failed", "touchdown",
                                                   "landing_time_s")} for r in reports],
               "wall_s": round(time.time() - t0, 1)}
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=_json_default))
    from .scenarios import SCENARIOS

    (out / "summary.md").write_text(markdown(summary["results"], SCENARIOS))
    from padpose.resources import load_pad_arg

    for sc in scenarios:
        rs = [r for r in reports if r["scenario"] == sc.name and not r.get("failed")]
        if rs:
            pad = load_pad_arg(sc.pad)
            plot_scenario(rs, out / f"landings_{sc.name}.png", (pad.width_m, pad.height_m))
    return summary


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    return str(o)


__all__ = ["run", "summarise", "markdown", "plot_scenario", "TARGETS"]
