"""The compiled k-means of ``linear`` (numba, the ``fast`` extra) against the numpy path.

The kernel performs the numpy path's operations in the same order with the
same random draws, so the cluster labels and every result of ``linear`` are
the same; the distortions agree to round-off (numpy sums pairwise). Skips
without numba.
"""

from __future__ import annotations

import numpy as np
import pytest

from flowportrait import _jit
from flowportrait.field import dominant_orientation, make_windows
from flowportrait.fits import get_method
from flowportrait.fits._linear import kmeans_orientations
from flowportrait.synthetic.fields import random_portrait_field

pytest.importorskip("numba")


@pytest.fixture(scope="module")
def windows():
    rng = np.random.default_rng(21)
    kinds = ("node", "saddle", "center", "spiral", "improper_node", "star_node")
    flow = np.zeros((48, 96, 2))
    for j, k in enumerate(kinds):
        f = random_portrait_field(k, rng, size=16, critical_point="inside").flow
        flow[(j % 3) * 16:(j % 3 + 1) * 16, (j // 3) * 16:(j // 3 + 1) * 16] = f
    flow[16:32, 32:] = random_portrait_field("saddle", rng, size=16, critical_point="inside").flow[:, :1]
    flow += 0.05 * rng.normal(size=flow.shape)  # noisy orientations: clusters that are not clean
    return make_windows(dominant_orientation(flow.astype(np.float32), block=1), 16, 8)


def _both(monkeypatch, fn):
    if not _jit.available():
        pytest.skip("compiled kernels disabled (FLOWPORTRAIT_NO_JIT)")
    out = []
    for on in (True, False):
        monkeypatch.setattr(_jit, "USE", on)
        out.append(fn())
    return out


@pytest.mark.parametrize("n_bins", [64, None])
def test_compiled_kmeans_gives_the_numpy_labels(monkeypatch, windows, n_bins):
    (lab_c, J_c), (lab_n, J_n) = _both(monkeypatch, lambda: kmeans_orientations(
        windows.orientation, windows.weights, 6, rng=3, n_bins=n_bins))
    assert np.array_equal(lab_c, lab_n)
    np.testing.assert_allclose(J_c, J_n, rtol=1e-12, atol=1e-12 * windows.n_cells)
    assert (np.diff(J_n, axis=1) < 0).any()  # the distortion curves fall: there is something to cluster


def test_compiled_linear_gives_the_numpy_result(monkeypatch, windows):
    fast, slow = _both(monkeypatch, lambda: get_method("linear")(windows, rng=0))
    assert np.array_equal(fast.status, slow.status) and np.array_equal(fast.uniform, slow.uniform)
    assert np.array_equal(fast.extras["k"], slow.extras["k"])
    ok = slow.ok
    np.testing.assert_allclose(fast.A[ok], slow.A[ok], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fast.fit[ok], slow.fit[ok], rtol=1e-12)
