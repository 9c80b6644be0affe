"""The orientation fits against the Cramer-Rao bound, and the undetermined verdict of the equality types.

Truth from construction: analytic fields with a known ``A`` and i.i.d. Gaussian
vector noise of known sigma, many realisations of one window; hand-built
systems and covariances for the classifier.
"""

from __future__ import annotations

import numpy as np
import pytest

from flowportrait.classify import classify, classify_matrices
from flowportrait.fits import WindowData, get_method
from flowportrait.fits._objective import noise_weights, orientation_crb
from flowportrait.synthetic.fields import affine_field, random_system


def _grid(n):
    y, x = np.mgrid[0:n, 0:n].astype(np.float64)
    return np.stack([x.ravel(), y.ravel()], -1)


def test_noise_weights_are_squared_speeds_of_unit_geometric_mean():
    rng = np.random.default_rng(0)
    pn = rng.uniform(-1, 1, (3, 20, 2))
    w = np.ones((3, 20))
    params = rng.normal(size=(3, 6))
    rho = noise_weights(params, pn, w)
    v = np.einsum("nij,nmj->nmi", params[:, :4].reshape(3, 2, 2), pn) + params[:, None, 4:]
    v2 = (v * v).sum(-1)
    np.testing.assert_allclose(rho / rho[:, :1], v2 / v2[:, :1], rtol=1e-10)
    np.testing.assert_allclose(np.exp(np.log(rho).mean(1)), 1.0, rtol=1e-10)
    # invariant to the arbitrary scale and sign of (A, b)
    np.testing.assert_allclose(noise_weights(-3.0 * params, pn, w), rho, rtol=1e-10)


@pytest.mark.parametrize("kind", ["node", "spiral"])
def test_linear_reaches_the_cramer_rao_bound_far_from_the_critical_point(kind):
    rng = np.random.default_rng(3)
    N, reps = 16, 160
    A = random_system(kind, rng)
    p0 = (N - 1) / 2 + 3 * N * np.array([np.cos(1.0), np.sin(1.0)])
    b = -A @ p0
    clean = affine_field(A, b, (N, N)).reshape(-1, 2)
    sigma = 0.05 * np.linalg.norm(clean, axis=1).mean()
    v = clean[None] + rng.normal(0, sigma, (reps, N * N, 2))
    data = WindowData.from_points(_grid(N), v)
    res = get_method("linear")(data, rng=0)
    crb = orientation_crb(data, np.broadcast_to(A, (reps, 2, 2)), np.broadcast_to(b, (reps, 2)), sigma)[0]
    # the fitted (A, b) matched in scale to the truth (least squares on the 6-vector
    # of the window's normalised coordinates p_n = (p - c) / h, the bound's gauge)
    c, h = np.full(2, (N - 1) / 2), (N - 1) / 2
    bt = np.concatenate([(A * h).ravel(), b + A @ c])
    bh = np.concatenate([(res.A * h).reshape(reps, 4), res.b + res.A @ c], 1)
    s = (bh @ bt) / (bh * bh).sum(1)
    err = res.A.reshape(reps, 4) * s[:, None] - A.ravel()
    # the fit's own covariance is the bound ...
    own = np.trace(res.cov * (s * s)[:, None, None], axis1=1, axis2=2) / np.trace(crb)
    assert 0.75 < np.median(own) < 1.35, np.median(own)
    # ... and its errors lie within it (mean chi^2(4) = 4 for an efficient unbiased
    # estimator; the maximum-likelihood fit is slightly biased and less spread)
    chi2 = np.einsum("ni,ij,nj->n", err, np.linalg.inv(crb), err)
    assert 1.5 < chi2.mean() < 5.5, chi2.mean()
    assert np.trace(np.cov(err.T)) < 1.3 * np.trace(crb)


def _improper(eps=0.0):
    return np.array([[[1.0, 1.0], [-eps, 1.0]]])  # D = (a - d)^2 + 4 b c = -4 eps


def test_an_improper_node_accepted_by_its_test_is_determined():
    # D = -4 eps = 1.5 standard errors of D from zero: accepted at z = 2, and
    # one standard error more stays inside the band widened by one
    c = 0.01
    cov = (c * c * np.eye(4))[None]
    se_D = np.sqrt(16 * c * c + 4 * c * c * 0 + 4 * c * c)  # grad D = (0, 4 c_, 4 b_, 0) at a = d: (0, -4 eps, 4, 0)
    eps = -1.5 * 4 * c / 4  # D = -4 eps = 1.5 * (4 c) with |grad D| ~ 4
    pt = classify_matrices(_improper(eps), cov=cov, signed=False, undetermined=True)
    assert pt.names == ["improper_node"] and pt.labels == ["improper_node"], se_D
    # a covariance so large that the test cannot reject any node: void, undetermined
    pt = classify_matrices(_improper(eps), cov=(0.5 * np.eye(4))[None], signed=False, undetermined=True)
    assert pt.labels == ["undetermined"]


def test_a_center_whose_test_has_no_power_is_undetermined():
    A = np.array([[[0.0, -1.0], [1.0, 0.0]]])
    assert classify_matrices(A, cov=(1e-4 * np.eye(4))[None], signed=False, undetermined=True).labels == ["center"]
    assert classify_matrices(A, cov=(0.6 * np.eye(4))[None], signed=False, undetermined=True).labels == ["undetermined"]


def test_far_noisy_windows_are_rarely_wrong():
    from flowportrait.synthetic.fields import random_portrait_field

    rng = np.random.default_rng(9)
    kinds = ("node", "saddle", "star_node", "improper_node", "center", "spiral")
    fields = [random_portrait_field(k, rng, size=16, critical_point="outside", noise=0.05) for k in kinds for _ in range(10)]
    data = WindowData.from_points(_grid(16), np.stack([f.flow.reshape(-1, 2) for f in fields]))
    got = np.array(classify(get_method("linear")(data, rng=0)).labels)
    truth = np.array([f.kind for f in fields])
    wrong = np.mean((got != truth) & (got != "undetermined"))
    assert wrong <= 0.1 and wrong < 0.25 * np.mean(got == "undetermined"), (wrong, list(zip(truth, got)))
