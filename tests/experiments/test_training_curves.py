"""The training curves' return row: a scale fitted to the curves, not to 0 or the std bands."""

import matplotlib.pyplot as plt
import numpy as np

from sparsepolicy.experiments import figures


def _heights(ax, values) -> np.ndarray:
    """Where ``values`` lie on the height of ``ax``: 0 its floor, 1 its top."""
    points = np.column_stack([np.zeros(len(values)), values])
    return (ax.transScale + ax.transLimits).transform(points)[:, 1]


def test_the_return_row_fits_its_curves_with_ticks_to_read_them():
    fig, (one, two) = plt.subplots(1, 2)
    good, diverged = np.linspace(-300.0, -30.0, 10), np.linspace(-1e5, -2e3, 10)
    one.plot(good)
    figures._return_scale([one], [good])
    # a decade of curves fills the axis (it sat on the floor under a scale from 0 to the bands)
    low, high = _heights(one, [good.min(), good.max()])
    assert 0 < low < 0.1 and 0.9 < high < 1
    ticks = [t for t in one.get_yticks() if good.min() <= t <= good.max()]
    assert len(ticks) >= 3 and one.yaxis.get_major_formatter()(-50.0, 0) == "-50"
    # a diverged agent beside good ones: both on the axis, the good ones still apart
    figures._return_scale([two], [good, diverged])
    heights = _heights(two, [diverged.min(), good.min(), good.max()])
    assert 0 < heights[0] and heights[2] < 1 and heights[2] - heights[1] > 0.1
    plt.close(fig)
