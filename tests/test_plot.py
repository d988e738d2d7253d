"""The project's own charts (padpose.eval.plot): round tick values, and a legend that never covers a curve."""
import numpy as np
import pytest

from padpose.eval import plot


@pytest.mark.parametrize("lo,hi", [(-1.19, 11.9), (0.3, 30.0), (-3.2, 0.4), (0.001, 0.0042), (5.36, 11.9),
                                   (-0.45, -0.05), (0.0, 12.0), (2.0, 2.0)])
def test_ticks_are_round_and_cover_the_range(lo, hi):
    t = plot.nice_ticks(lo, hi)
    step = t[1] - t[0]
    mantissa = step / 10 ** np.floor(np.log10(step))
    assert min(abs(mantissa - m) for m in (1, 2, 2.5, 5)) < 1e-9, t
    assert all(abs(v / step - round(v / step)) < 1e-9 for v in t), t  # every tick a multiple of the step
    assert np.allclose(np.diff(t), step)
    assert t[0] <= lo and t[-1] >= max(hi, lo) and 3 <= len(t) - 1 <= 6, t


def test_the_legend_sits_beside_the_plot_area():
    red = (0, 0, 220)
    # a series with a label and no data: whatever red is drawn is the legend's
    img = plot.chart([{"x": [0, 1], "y": [np.nan, np.nan], "colour": red, "label": "MEASURED"},
                      {"x": [0, 10], "y": [0, 5], "colour": (0, 0, 0), "label": "TRUE"}], width=720, height=260)
    (x, y, w, h), _ = plot.chart_layout(720, 260, ["MEASURED", "TRUE"])
    is_red = np.all(img == red, axis=2)
    assert is_red.sum() > 0
    assert not is_red[y:y + h + 1, x:x + w + 1].any()  # nothing of the legend inside the plot area


def test_values_beyond_the_limits_stay_inside_the_plot_area():
    blue = (200, 0, 0)
    img = plot.chart([{"x": [1, 2, 3], "y": [0.5, 9.0, -4.0], "colour": blue, "style": "dots"},
                      {"x": [0, 4], "y": [-10, 10], "colour": blue}], width=400, height=300, ylim=(0.0, 1.0),
                     legend=False)
    (x, y, w, h), _ = plot.chart_layout(400, 300, [])
    ys, xs = np.nonzero(np.all(img == blue, axis=2))
    assert ys.size and ys.min() >= y - 1 and ys.max() <= y + h + 1 and xs.min() >= x - 1 and xs.max() <= x + w + 1
