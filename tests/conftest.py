"""Shared test fixtures.

Real data lives in ``../shared/data`` beside the repository (or wherever
``FLOWPORTRAIT_DATA`` points). Tests that need it take the ``shared_data``
fixture and are skipped cleanly when it is absent, as in a user's fresh clone.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def _shared_data_dir() -> Path | None:
    env = os.environ.get("FLOWPORTRAIT_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(REPO.parent / "shared" / "data")
    for c in candidates:
        if c.is_dir():
            return c
    return None


@pytest.fixture(scope="session")
def shared_data() -> Path:
    d = _shared_data_dir()
    if d is None:
        pytest.skip("../shared/data not present (real-data tests run in CI only)")
    return d


@pytest.fixture(scope="session")
def umn_root(shared_data) -> Path:
    d = shared_data / "umn-unusual-crowd"
    if not d.is_dir():
        pytest.skip("UMN data not present")
    return d


@pytest.fixture(scope="session")
def avenue_frames(shared_data):
    """``read(name, start, n)``: frames ``start .. start + n - 1`` of ``avenue-normal/<name>`` at 320x180
    (grey uint8, stacked) and the video's frame rate; skips when the video is absent."""
    from flowportrait.io.video import open_source

    def read(name: str, start: int, n: int):
        path = shared_data / "avenue-normal" / name
        if not path.is_file():
            pytest.skip(f"{path} not present")
        frames = []
        with open_source(path, kind="frames", resize=(320, 180)) as src:
            for i, f in enumerate(src):
                if i >= start + n:
                    break
                if i >= start:
                    frames.append(f)
            fps = src.fps
        return np.stack(frames), fps

    return read


@pytest.fixture(scope="session")
def avenue_composite(shared_data, tmp_path_factory):
    """``make(name, **kw)``: the composite ``name`` over ``avenue-normal`` written to a fresh folder, as
    ``(dataset, folder)`` (:func:`~flowportrait.synthetic.composites.make_composite` arguments in ``kw``);
    skips when the footage is absent."""
    from flowportrait.synthetic.composites import make_composite, write_composite

    def make(name: str, **kw):
        avenue = shared_data / "avenue-normal"
        if not list(avenue.glob("*.avi")):
            pytest.skip(f"{avenue} holds no footage")
        ds = make_composite(name, avenue, **kw)
        out = tmp_path_factory.mktemp(name)
        write_composite(ds, out)
        return ds, out

    return make


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def texture() -> np.ndarray:
    """A real grayscale texture (scikit-image's camera photo), uint8 (512, 512)."""
    from skimage import data

    return data.camera()


def _bitwise_same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.fixture(scope="session")
def assert_stacked_is_separate():
    """A check: ``fit_lsq_stacked(groups)`` gives each group's own ``lsq`` fit, row for row, bit for bit."""
    from flowportrait.fits import get_method
    from flowportrait.fits._lsq import fit_lsq_stacked

    def check(groups):
        stacked = fit_lsq_stacked(groups)
        start = 0
        for g in groups:
            one = get_method("lsq")(g)
            rows = slice(start, start + g.n_windows)
            start = rows.stop
            for k in ("A", "b", "fit", "status", "uniform", "n_cells", "residual", "cov", "n_effective"):
                assert _bitwise_same(getattr(stacked, k)[rows], getattr(one, k)), k
            for k, v in one.extras.items():
                assert _bitwise_same(stacked.extras[k][rows], v), k
        return stacked

    return check

