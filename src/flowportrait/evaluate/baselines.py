"""Training-free reference scores that every evaluation reports beside the detector's.

Both are computed per frame from what the field cache stores (no extra flow),
scored by the same metrics as the detector, and written to ``metrics.json``
under ``baselines``:

- ``mean_magnitude``: the mean flow magnitude over the unmasked pixels of the
  frame (the plain baseline; also ``metrics.json`` ``baseline``);
- ``fastest_window``: the mean magnitude of the fastest 24 x 24 px window of
  the frame, i.e. the largest mean of the dominant-orientation magnitude
  ``rho`` over any ``k x k`` square of blocks, ``k = round(24 / B)`` (3 at the
  default block ``B = 8``), stepping one block; squares with fewer than half
  of their blocks valid (masked, or no flow) are not counted. It sees a small
  fast object (a bike among walkers) that barely moves the frame's mean.

Frame 0 (no flow yet) scores 0 in both, as the detector's frame 0 does.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BASELINES", "FASTEST_WINDOW_PX", "baseline_scores", "fastest_window"]

#: Side of the fastest-window baseline's square, in input pixels.
FASTEST_WINDOW_PX = 24

#: Name -> description of each baseline score.
BASELINES: dict[str, str] = {
    "mean_magnitude": "mean flow magnitude over the unmasked pixels",
    "fastest_window": f"mean magnitude of the fastest {FASTEST_WINDOW_PX}x{FASTEST_WINDOW_PX} px window",
}


def fastest_window(magnitude: np.ndarray, valid: np.ndarray, k: int) -> np.ndarray:
    """Largest ``k x k`` window mean of ``magnitude`` per frame.

    Parameters
    ----------
    magnitude : (T, h, w) array
        Block magnitudes per frame.
    valid : (T, h, w) bool
        Blocks that count; invalid ones are left out of a window's mean.
    k : int
        Window side in blocks (clipped to the field's size).

    Returns
    -------
    (T,) float64
        0 for a frame with no window at least half valid.
    """
    mag = np.asarray(magnitude, np.float64)
    ok = np.asarray(valid, bool) & np.isfinite(mag)
    T, h, w = mag.shape
    if T == 0:
        return np.zeros(0)
    k = max(1, min(int(k), h, w))

    def window_sums(a):
        c = np.zeros((T, h + 1, w + 1))
        c[:, 1:, 1:] = a.cumsum(1).cumsum(2)
        return c[:, k:, k:] - c[:, :-k, k:] - c[:, k:, :-k] + c[:, :-k, :-k]

    s = window_sums(np.where(ok, mag, 0.0))
    n = window_sums(ok.astype(np.float64))
    mean = np.where(n >= 0.5 * k * k, s / np.maximum(n, 1.0), -np.inf)
    best = mean.reshape(T, -1).max(axis=1)
    return np.where(np.isfinite(best), best, 0.0)


def baseline_scores(fields) -> dict[str, np.ndarray]:
    """Both baselines for one sequence's :class:`~flowportrait.evaluate.cache.CachedFields`.

    Returns
    -------
    dict of str to (n_frames,) float64
        Keyed as :data:`BASELINES`.
    """
    k = int(round(FASTEST_WINDOW_PX / fields.block))
    fw = fastest_window(fields.magnitude, fields.valid, k)
    return {
        "mean_magnitude": np.asarray(fields.flow_mean, np.float64),
        "fastest_window": np.r_[0.0, fw],
    }
