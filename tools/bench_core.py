#!/usr/bin/env python3
"""Speed benchmark of the core on one thread: `padpose bench` (corners + pose per 640x480 frame in a
given box, the full pipeline when a detector model exists, and AprilTag 3 36h11 on the same poses).

    PYTHONPATH=build/python .venv/bin/python tools/bench_core.py [--per-bin 8] [--repeat 3] [--out out/bench]
"""
import os
import sys

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

from padpose.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(["bench"] + sys.argv[1:]))
