"""The streaming detector's lean paths give the numbers of the full ones.

Truth: the full classifier (:func:`classify`: every field of a
:class:`Portraits`) on fits of analytic fields whose phase portraits are known
(the types are checked against the matrices' own type too), and hand-made
arrays for the identity cache.
"""

from __future__ import annotations

import numpy as np
import pytest

from flowportrait._numeric import by_identity, fixed
from flowportrait.classify import PORTRAIT_TYPES, classify, classify_types
from flowportrait.errors import InputError
from flowportrait.field import OrientationField, make_windows
from flowportrait.fits import get_method
from flowportrait.fits._lsq import fit_lsq_stacked

#: Linear parts with known portraits (y down; see METHOD.md).
KNOWN = {
    "saddle": [[1.0, 0.0], [0.0, -1.0]],
    "node": [[-1.0, 0.0], [0.0, -0.4]],
    "star_node": [[0.5, 0.0], [0.0, 0.5]],
    "spiral": [[-0.2, -1.0], [1.0, -0.2]],
    "center": [[0.0, -1.0], [1.0, 0.0]],
}


def _field(A, rng, noise):
    """An analytic affine field ``v = A (p - c)`` on 40 x 30 cells of 8 px with a hole of cells without motion."""
    h, w, B = 30, 40, 8
    ys, xs = np.mgrid[0:h, 0:w] * B + (B - 1) / 2
    p = np.stack([xs, ys], -1) - np.array([160.0, 120.0])
    v = 0.01 * p @ np.asarray(A).T + noise * rng.normal(size=p.shape)
    v[:6, :9] = 0.0  # no motion there: weight 0
    return OrientationField.from_vectors(v, block=B, input_shape=(h * B, w * B), noise_threshold=0.05)


@pytest.mark.parametrize("name", sorted(KNOWN))
@pytest.mark.parametrize("noise", [0.0, 0.02])
def test_classify_types_is_classify(name, noise):
    rng = np.random.default_rng(3)
    fld = _field(KNOWN[name], rng, noise)
    groups = [make_windows(fld, 10, 10, cover=True), make_windows(fld, None), make_windows(fld, 5, 3)]
    res = fit_lsq_stacked(groups)
    full = classify(res)
    lean = classify_types(res)
    np.testing.assert_array_equal(lean.type, full.type)
    np.testing.assert_array_equal(lean.critical_point, full.critical_point)  # NaN where there is none
    assert PORTRAIT_TYPES[int(lean.type[res.A.shape[0] - groups[2].n_windows - 1])] == name  # the whole frame
    assert lean.type.dtype == full.type.dtype


def test_classify_types_needs_a_signed_fit():
    fld = _field(KNOWN["saddle"], np.random.default_rng(0), 0.01)
    res = get_method("linear")(make_windows(fld, 10), rng=0)
    with pytest.raises(InputError, match="signed"):
        classify_types(res)


def test_by_identity_caches_fixed_arrays_only():
    calls = []

    @by_identity
    def total(a):
        calls.append(1)
        return float(a.sum())

    a = np.arange(6.0)
    a.flags.writeable = False
    assert fixed(a) and total(a) == 15.0 and total(a) == 15.0 and len(calls) == 1
    b = np.arange(6.0)  # writeable: recomputed every call, and a change is seen
    assert not fixed(b) and total(b) == 15.0
    b[0] = 10.0
    assert total(b) == 25.0 and len(calls) == 3
    v = a[:3]  # a view does not own its data
    assert not fixed(v) and total(v) == 3.0 and len(calls) == 4
