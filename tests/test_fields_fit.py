"""The fit between two orientation fields (eq. 4.27 between fields, thesis 4.4.3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flowportrait.errors import FlowPortraitError
from flowportrait.field import dominant_orientation, fields_fit


def _uniform(shape, angle, mag=1.0):
    f = np.zeros(shape + (2,))
    f[..., 0] = mag * math.cos(angle)
    f[..., 1] = mag * math.sin(angle)
    return f


@pytest.mark.parametrize("phi", [0.0, 0.3, math.pi / 4, math.pi / 2, 2.0])
def test_a_turned_quarter_of_the_cells_lowers_c_by_the_triangle_areas(phi):
    a = _uniform((8, 8), 0.2)
    b = a.copy()
    b[:4, :4] = _uniform((4, 4), 0.2 + phi)  # 16 of 64 cells turned by phi
    C = fields_fit(dominant_orientation(a, 1), dominant_orientation(b, 1))
    # hand-computed: S = 16 * |sin phi| / 2 over N^2 / 2 = 32
    assert C.shape == (1,)
    assert C[0] == pytest.approx(1.0 - 16 * abs(math.sin(phi)) / 64, abs=1e-12)


def test_per_window_and_orientation_not_direction():
    a = _uniform((8, 8), 0.0)
    b = a.copy()
    b[:, 4:] *= -1.0  # reversed flow: same orientation
    b[4:, :4] = _uniform((4, 4), math.pi / 2)  # one quadrant at right angles
    C = fields_fit(dominant_orientation(a, 1), dominant_orientation(b, 1), size=4)
    np.testing.assert_allclose(C, [1.0, 1.0, 0.0, 1.0], atol=1e-12)


def test_no_common_motion_is_nan_and_shapes_must_agree():
    a = dominant_orientation(_uniform((8, 8), 0.0), 1)
    still = dominant_orientation(np.zeros((8, 8, 2)), 1)
    assert np.isnan(fields_fit(a, still)[0])
    with pytest.raises(FlowPortraitError, match="one shape"):
        fields_fit(a, dominant_orientation(_uniform((8, 16), 0.0), 1))
