"""``padpose sitl``: closed-loop landings against a real ArduPilot (SITL): see :mod:`padpose.sitl`."""
from __future__ import annotations

import json
import sys


def register(subparsers):
    from padpose.sitl.scenarios import BASELINES, SCENARIOS

    names = ", ".join(f"{n} ({s.description})" for n, s in SCENARIOS.items())
    p = subparsers.add_parser(
        "sitl", help="land a real ArduPilot (SITL) on the pad with padpose in the loop; touchdown error per landing",
        description="Flies closed-loop landings: ArduPilot's Copter SITL (the real AC_PrecLand, EKF3 and LAND mode) "
                    "takes off, flies to where GPS says the pad is and lands with precision landing on, while a "
                    "camera rendered from its true state feeds padpose's own flight loop, which sends "
                    "LANDING_TARGET back. Each landing's touchdown error is the distance from the vehicle's true "
                    "position at disarm to the pad's centre; baselines on the same seeds: SITL's perfect "
                    f"precision-landing sensor and GPS alone. Scenarios: {names}.",
        epilog="Examples: padpose sitl --scenario calm --runs 5 --out out/sitl    "
               "padpose sitl --scenario gps-offset,wind,high --runs 10 --json")
    p.add_argument("--scenario", default="calm", help="comma-separated scenarios (default calm)")
    p.add_argument("--baselines", default=",".join(BASELINES),
                   help=f"comma-separated baselines (default {','.join(BASELINES)}): padpose (the camera and the flight "
                        "loop), perfect (SITL's own sensor, PLND_TYPE 4), none (GPS only)")
    p.add_argument("--pad", default=None,
                   help="fly this pad instead of the scenarios' own: a preset or a pad file of any kind (quadrant, "
                        "aruco, apriltag, template); for a marker or template pad the whole frame is searched")
    p.add_argument("--runs", type=int, default=1, help="landings per scenario and baseline (seeds SEED...SEED+RUNS-1)")
    p.add_argument("--seed", type=int, default=1, help="first seed (default 1)")
    p.add_argument("--out", default="out/sitl", help="output folder (default out/sitl)")
    p.add_argument("--sitl", help="an ArduPilot Copter SITL binary (default: $PADPOSE_SITL or ../shared/sitl/arducopter)")
    p.add_argument("--fps", type=float, default=20.0, help="the simulated camera's frame rate (default 20)")
    p.add_argument("--speedup", type=float, default=10.0,
                   help="SITL speed-up while booting and climbing, and for the camera-free baselines' landing (default 10; "
                        "a landing with the camera runs at 1x)")
    p.add_argument("--connect-timeout", type=float, default=30.0, help="seconds to wait for SITL's first HEARTBEAT")
    p.add_argument("--no-video", action="store_true", help="write no annotated video")
    p.add_argument("--pin", action="store_true",
                   help="SITL on the first CPU, the camera and padpose's flight loop together on the second (the "
                        "real-time measure: camera and pipeline on one core beside SITL); needs 2 CPUs")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from padpose.cli import UsageError
    from padpose.sitl import campaign
    from padpose.sitl.autopilot import GroundStation, Sitl, SitlError, SitlOptions, find_sitl, free_instance, have_pymavlink
    from padpose.sitl.landing import FlyOptions
    from padpose.sitl.scenarios import parse_baselines, parse_scenarios

    try:
        scenarios = parse_scenarios(args.scenario)
        if args.pad:
            import dataclasses

            from padpose.resources import load_pad_arg

            load_pad_arg(args.pad)  # a bad pad file is bad input now, not a failed landing later
            scenarios = [dataclasses.replace(s, pad=args.pad) for s in scenarios]
        baselines = parse_baselines(args.baselines)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    if args.runs < 1 or args.runs > 1000:
        raise UsageError(f"--runs must be 1-1000, got {args.runs}")
    if not (0 < args.fps <= 60):
        raise UsageError(f"--fps must be in (0, 60], got {args.fps:g}")
    if not (0.5 <= args.speedup <= 20):
        raise UsageError(f"--speedup must be 0.5-20, got {args.speedup:g}")
    if not (1 <= args.connect_timeout <= 600):
        raise UsageError(f"--connect-timeout must be 1-600 s, got {args.connect_timeout:g}")
    if not have_pymavlink():
        raise UsageError("padpose sitl needs pymavlink: pip install pymavlink")
    try:
        binary = find_sitl(args.sitl)
    except SitlError as exc:
        raise UsageError(str(exc)) from exc
    # One short contact first: a binary that is not SITL, or that never answers, is bad input (exit 2);
    # a SITL that dies in the middle of a landing only fails that landing.
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory(prefix="padpose-sitl-check-") as tmp:
        try:
            with Sitl(SitlOptions(binary=binary, workdir=Path(tmp), instance=free_instance(60))) as sitl:
                gcs = GroundStation(sitl.gcs_port, sitl=sitl)
                try:
                    gcs.connect(args.connect_timeout)
                finally:
                    gcs.close()
        except SitlError as exc:
            raise UsageError(f"{binary}: {exc}") from exc
    sitl_cpus = None
    if args.pin:
        import os

        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) < 2:
            raise UsageError(f"--pin needs 2 CPUs, this process may use {len(cpus)}")
        sitl_cpus = (cpus[0],)
        os.sched_setaffinity(0, {cpus[1]})  # this process: the camera, the flight loop, the ground station
    opts = FlyOptions(boot_speedup=args.speedup, baseline_speedup=args.speedup, fps=args.fps,
                      connect_timeout_s=args.connect_timeout, sitl_cpus=sitl_cpus)
    summary = campaign.run(scenarios, baselines, args.runs, args.seed, Path(args.out), binary, opts,
                           video=not args.no_video)
    print(f"padpose sitl: {len(summary['landings'])} landings in {summary['wall_s']:.0f} s; "
          f"{args.out}/summary.md, summary.json", file=sys.stderr)
    if args.json:
        print(json.dumps(summary["results"]))
    else:
        print((Path(args.out) / "summary.md").read_text())
    return 0
