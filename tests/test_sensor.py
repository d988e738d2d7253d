"""padpose.sim.sensor: the physically ordered camera (its pixel work is the C++ core's; cpp/tests/test_sensor.cpp
checks each stage). Here: the Python API others code against, and what the chain does to a real edge."""
import dataclasses
import math

import numpy as np
import pytest

from padpose import _core
from padpose.sim import sensor as S


def test_sensor_model_fields_and_defaults():
    names = [f.name for f in dataclasses.fields(S.SensorModel)]
    assert names[:13] == ["blur_sigma_px", "motion_blur_px", "motion_angle_deg", "exposure", "white_balance", "vignette",
                          "bayer", "full_well_e", "read_noise_e", "demosaic", "tone", "chroma", "jpeg_quality"]
    m = S.SensorModel()
    assert (m.bayer, m.demosaic, m.tone, m.chroma, m.jpeg_quality) == ("BGGR", "bilinear", "srgb", "420", None)
    assert m.motion_blur_px == 0.0 and m.exposure == 1.0 and m.white_balance == (1.0, 1.0, 1.0) and m.vignette == 0.0
    # The C++ defaults are the same camera.
    c = _core.SensorModel()
    for f in ("blur_sigma_px", "full_well_e", "read_noise_e", "bayer", "demosaic", "tone", "chroma", "raw_bits"):
        assert getattr(c, f) == getattr(m, f), f


def test_srgb_to_linear():
    assert S.srgb_to_linear(255) == pytest.approx(1.0)
    assert S.srgb_to_linear(0) == 0.0
    assert S.srgb_to_linear(np.array([124.0]))[0] == pytest.approx(0.2016, abs=1e-3)  # IEC 61966-2-1
    u8 = np.arange(256, dtype=np.uint8).reshape(16, 16)
    lut = S.srgb_to_linear(u8)
    assert lut.dtype == np.float32 and lut.shape == (16, 16)
    np.testing.assert_allclose(lut, S.srgb_to_linear(u8.astype(float)), atol=1e-7)
    np.testing.assert_allclose(S.linear_to_srgb(S.srgb_to_linear(np.arange(256.0))), np.arange(256.0), atol=1e-9)


def test_expose_returns_contiguous_bgr_and_is_seeded():
    rad = np.full((48, 64, 3), 0.3, np.float32)
    m = S.SensorModel(jpeg_quality=90)
    a = S.expose(rad, m, seed=5)
    assert a.dtype == np.uint8 and a.shape == (48, 64, 3) and a.flags["C_CONTIGUOUS"]
    np.testing.assert_array_equal(a, S.expose(rad, m, seed=5))
    assert np.any(a != S.expose(rad, m, seed=6))
    # float64 and non-contiguous radiance are converted.
    b = S.expose(np.asarray(rad, np.float64)[:, ::-1], m, seed=5)
    np.testing.assert_array_equal(a, b)
    # A flat 0.3 grey comes out at its sRGB level (noise averages out).
    clean = S.SensorModel(full_well_e=math.inf, read_noise_e=0.0, blur_sigma_px=0.0)
    assert float(S.expose(rad, clean, 0).mean()) == pytest.approx(S.linear_to_srgb(0.3), abs=0.6)


@pytest.mark.parametrize("bad", [dict(bayer="XYZW"), dict(blur_sigma_px=-1.0), dict(tone="log"), dict(chroma="422"),
                                 dict(jpeg_quality=0), dict(jpeg_quality=120), dict(white_balance=(1.0, 1.0)),
                                 dict(full_well_e=0.0), dict(demosaic="ahd")])
def test_expose_rejects_a_bad_model(bad):
    with pytest.raises(ValueError):
        S.expose(np.zeros((8, 8, 3), np.float32), S.SensorModel(**bad), 0)


def test_expose_rejects_bad_radiance():
    m = S.SensorModel()
    for bad in (np.zeros((8, 8), np.float32), np.zeros((8, 8, 4), np.float32), np.full((8, 8, 3), np.nan, np.float32)):
        with pytest.raises(ValueError):
            S.expose(bad, m, 0)


def test_sample_model_draws_within_the_ranges():
    rng = np.random.default_rng(3)
    ms = [S.sample_model(rng) for _ in range(200)]
    blur = [m.blur_sigma_px for m in ms]
    assert 0.3 <= min(blur) and max(blur) <= 1.2 and max(blur) - min(blur) > 0.7
    assert all(0.0 <= m.motion_blur_px <= 4.0 for m in ms)
    assert all(70 <= m.jpeg_quality <= 95 and isinstance(m.jpeg_quality, int) for m in ms)
    assert {m.demosaic for m in ms} == {"bilinear", "edge_aware"}
    assert all(2000 <= m.full_well_e <= 16000 for m in ms)
    assert all(len(m.white_balance) == 3 and all(0.92 <= g <= 1.08 for g in m.white_balance) for m in ms)
    # The same seed, the same model; keywords override.
    assert S.sample_model(np.random.default_rng(9)) == S.sample_model(np.random.default_rng(9))
    m = S.sample_model(1, jpeg_quality=None, motion_blur_px=0.0, blur_sigma_px=(0.5, 0.6), demosaic=("vng",))
    assert m.jpeg_quality is None and m.motion_blur_px == 0.0 and 0.5 <= m.blur_sigma_px <= 0.6 and m.demosaic == "vng"
    with pytest.raises(ValueError):
        S.sample_model(1, blur=(0, 1))
    # Every drawn model is one the core takes.
    for m in ms[:20]:
        m.to_core()


def test_an_edge_formed_in_linear_light_is_asymmetric_in_srgb():
    # A white-on-black step blurred by the optics: in the camera's sRGB output the half-way level between the
    # two plateaus lies on the dark side of the true edge (a bright region grows), by about a third of a pixel
    # at sigma 1 px; the same blur applied after the curve (the old renders) leaves it on the edge.
    rad = np.full((16, 64, 3), 0.03, np.float32)
    rad[:, 32:] = 0.8
    m = S.SensorModel(blur_sigma_px=1.0, full_well_e=math.inf, read_noise_e=0.0, bayer="none", chroma="444")
    row = S.expose(rad, m, 0)[8].mean(axis=1)
    lo, hi = row[:20].mean(), row[-20:].mean()
    x = np.interp(0.5 * (lo + hi), row, np.arange(64))
    assert x < 31.5 - 0.25
