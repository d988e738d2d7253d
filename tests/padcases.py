"""Helpers the pad tests share: random camera poses above a pad, the pipeline on their renders, and pad files
that must be refused."""
from __future__ import annotations

import numpy as np
import pytest

from padpose import _core
from padpose.sim.render import pose_from_attitude
from padpose.sim.sensor import SensorModel


def views(seed, n, h_lo, h_hi, x_frac):
    """n camera poses above the pad from numpy's generator at ``seed``: height uniform in [h_lo, h_hi] m, x within
    +-x_frac and y within +-0.2 of the height, heading all round, pitch and roll within +-0.2 rad.
    Yields (R_pad_cam, position_m)."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        h = rng.uniform(h_lo, h_hi)
        yield pose_from_attitude(h, rng.uniform(-x_frac, x_frac) * h, rng.uniform(-0.2, 0.2) * h,
                                 rng.uniform(-3.1, 3.1), rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2))


def processed_renders(plane_camera, pipe, poses):
    """Each pose of ``poses`` (as views yields them) captured by ``plane_camera`` through the Pi camera's sensor chain
    (the k-th pose's noise from seed k), and ``pipe`` run on the frame given the truth box. Yields
    (img, truth, position_m, result) for each frame in which the pad is in sight."""
    for k, (R, C) in enumerate(poses):
        img, truth = plane_camera.capture(R, C, seed=k, sensor=SensorModel())
        if not truth["visible"]:
            continue
        yield img, truth, C, pipe.process(img, box=truth["bbox"])


def assert_pad_files_refused(path, bad):
    """Writes each text of ``bad`` (text -> reason) to ``path``: load_pad must raise ValueError matching the reason."""
    for text, why in bad.items():
        path.write_text(text)
        with pytest.raises(ValueError, match=why):
            _core.load_pad(str(path))
