"""Rao & Jain's non-linear phase-portrait fit (thesis 4.2): Levenberg-Marquardt and CMA-ES.

Both minimise the triangle-area objective of eq. 4.5-4.6 between the observed
orientations and the *unit* predicted vectors of ``v = A p + b`` over
``p = (a, b, c, d, e, f)`` (see :mod:`flowportrait.fits._objective`). The
orientation field fixes ``p`` only up to a non-zero factor of either sign, so both
fits fix the scale (``||p|| = 1``) and report ``signed=False``: stability and
rotation are unknown for them and the classifier reports them as null.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from .._validate import check_float_range
from .._validate import check_int as _check_int
from .._validate import check_positive_float as _check_pos
from .._validate import check_rng as _rng
from ..errors import FlowPortraitError
from ._data import STATUS_NOT_CONVERGED, STATUS_OK, FitResult, WindowData
from ._objective import area_sum, orientation_result, polish_best, prepare, translation_start
from .interface import register

__all__ = ["fit_cmaes", "fit_lm", "cmaes_batch", "cma_defaults"]

N_PARAMS = 6
#: Stop reasons of :func:`cmaes_batch` (``extras["stop"]`` codes).
STOP_REASONS = {0: "running", 1: "ftarget", 2: "tolfun", 3: "tolx", 4: "conditioncov", 5: "maxiter"}


def cma_defaults(n: int = N_PARAMS, popsize: int | None = None) -> dict:
    """Hansen's default strategy parameters of the (mu/mu_w, lambda)-CMA-ES.

    From N. Hansen, "The CMA Evolution Strategy: A Tutorial" (2016), Table 1,
    positive recombination weights only.
    """
    lam = popsize if popsize is not None else 4 + int(math.floor(3 * math.log(n)))
    mu = lam // 2
    wts = math.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
    wts = wts / wts.sum()
    mueff = 1.0 / float((wts**2).sum())
    cc = (4 + mueff / n) / (n + 4 + 2 * mueff / n)
    cs = (mueff + 2) / (n + mueff + 5)
    c1 = 2 / ((n + 1.3) ** 2 + mueff)
    cmu = min(1 - c1, 2 * (mueff - 2 + 1 / mueff) / ((n + 2) ** 2 + mueff))
    damps = 1 + 2 * max(0.0, math.sqrt((mueff - 1) / (n + 1)) - 1) + cs
    chin = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
    return dict(lam=lam, mu=mu, weights=wts, mueff=mueff, cc=cc, cs=cs, c1=c1, cmu=cmu, damps=damps, chin=chin)


def _design(pn, th, w):
    """Precomputed per-window arrays of the area objective: design (W, 3, M), cos, sin, w."""
    one = np.ones(pn.shape[:2])
    design = np.stack([pn[..., 0], pn[..., 1], one], axis=1)
    return design, np.cos(th)[:, None, :], np.sin(th)[:, None, :], (0.5 * w)[:, :, None]


def _objective(x, design, cos, sin, hw, sw, penalty):
    """Area sum (eq. 4.5-4.6, unit vectors) plus ``penalty * sum_w * (||x|| - 1)^2``; (W, L).

    Same value as :func:`flowportrait.fits._objective.area_sum` (tested), with the
    window-constant parts precomputed.
    """
    vx = np.matmul(x[..., _IX], design)
    vy = np.matmul(x[..., _IY], design)
    r = np.abs(vx * sin - vy * cos)
    r /= np.maximum(np.sqrt(vx * vx + vy * vy), 1e-300)
    f = np.matmul(r, hw)[..., 0]
    if penalty:
        f += penalty * sw[:, None] * (np.sqrt((x * x).sum(-1)) - 1.0) ** 2
    return f


_IX = [0, 1, 4]
_IY = [2, 3, 5]


def cmaes_batch(
    pn,
    theta,
    w,
    x0,
    rng,
    *,
    sigma0: float = 0.3,
    maxiter: int = 1500,
    tolfun: float = 1e-11,
    tolx: float = 1e-11,
    popsize: int | None = None,
    penalty: float = 0.5,
    tolfun_rel: float = 0.0,
):
    """One batched CMA-ES run minimising the area objective of every window at once.

    Parameters
    ----------
    pn : (W, M, 2) float
        Normalised cell positions of ``W`` independent problems.
    theta, w : (W, M) float
        Orientations and weights.
    x0 : (W, 6) float
        Initial means.
    rng : numpy.random.Generator
        The only source of randomness: a fixed seed gives a fixed result.
    sigma0 : float
        Initial step size (the same for all coordinates).
    maxiter : int
        Generations at most.
    tolfun : float
        Stop a window when the range of its best objective values over the last
        ``10 + ceil(30 n / lambda)`` generations and of its current population
        is below ``tolfun * sum(w)``, or its best value is below that.
    tolx : float
        Stop when ``sigma * max(sqrt(diag C)) < tolx`` (``x`` has norm ~1).
    tolfun_rel : float
        Also stop when that range is below ``tolfun_rel`` times the best value.
    popsize : int, optional
        ``lambda``; default ``4 + floor(3 ln 6) = 9``.
    penalty : float
        Weight of the scale term ``penalty * sum(w) * (||x|| - 1)^2`` added to
        the (scale-invariant) area sum, which makes the minimiser unique up to
        sign with ``||x|| = 1``. 0 disables it.

    Returns
    -------
    dict
        ``x`` (W, 6) best point, ``f`` (W,) its area sum, ``fcma`` its
        penalised objective, ``iterations`` (W,), ``evaluations`` (W,),
        ``stop`` (W,) codes of :data:`STOP_REASONS`. The initial mean is
        evaluated first; a window whose start already meets ``tolfun`` stops
        there (0 iterations).

    Notes
    -----
    Every generation samples ``x_k = m + sigma B D z_k`` for all windows at
    once (arrays ``(W, lambda, 6)``), evaluates the objective of all windows'
    populations in one numpy expression, and applies the standard updates of
    the mean, the evolution paths ``p_sigma``, ``p_c``, the covariance (rank-one
    plus rank-mu) and the cumulative step-size adaptation, with the
    eigendecomposition ``C = B D^2 B^T`` batched by :func:`numpy.linalg.eigh`
    on ``(W, 6, 6)``. Windows that meet a stopping rule are frozen and dropped
    from the active batch, so they stop changing and cost nothing more.
    """
    pn = np.asarray(pn, dtype=np.float64)
    th = np.asarray(theta, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    x0 = np.asarray(x0, dtype=np.float64)
    W = x0.shape[0]
    n = x0.shape[1]
    P = cma_defaults(n, popsize)
    lam, mu, wts, mueff = P["lam"], P["mu"], P["weights"], P["mueff"]
    cc, cs, c1, cmu, damps, chin = P["cc"], P["cs"], P["c1"], P["cmu"], P["damps"], P["chin"]
    hist_len = 10 + int(math.ceil(30 * n / lam))
    sw_all = w.sum(1)

    # outputs
    best_x = x0.copy()
    best_f = np.full(W, np.inf)
    iters = np.zeros(W, dtype=np.int64)
    stop = np.zeros(W, dtype=np.int8)

    # active state
    idx = np.arange(W)
    m = x0.copy()
    sigma = np.full(W, float(sigma0))
    C = np.broadcast_to(np.eye(n), (W, n, n)).copy()
    B = C.copy()
    D = np.ones((W, n))
    pc = np.zeros((W, n))
    ps = np.zeros((W, n))
    hist = np.zeros((W, hist_len))
    dz_a, cos_a, sin_a, hw_a = _design(pn, th, w)
    sw_a = sw_all
    bf_a = best_f.copy()
    bx_a = best_x.copy()
    it = 0
    sq_csm = math.sqrt(cs * (2 - cs) * mueff)
    sq_ccm = math.sqrt(cc * (2 - cc) * mueff)
    hthresh = (1.4 + 2 / (n + 1)) * chin
    wcol = wts[None, :, None]
    # Hansen's lazy update of B, D: every lambda / ((c1 + cmu) n 10) generations
    eig_every = max(1, int(lam / ((c1 + cmu) * n * 10)))
    ev = np.ones((W, n))
    check_every = 2
    # The initial mean is evaluated too (pycma's ``CMA_elitist='initial'`` in
    # spirit): a start that already fits to ``tolfun`` (an exact algebraic
    # solution) is returned at once instead of being rediscovered by sampling.
    f0 = _objective(m[:, None, :], dz_a, cos_a, sin_a, hw_a, sw_a, penalty)[:, 0]
    bf_a = np.minimum(bf_a, f0)
    exact = f0 <= tolfun * sw_a
    if exact.any():
        gi = idx[exact]
        best_x[gi] = m[exact]
        best_f[gi] = f0[exact]
        stop[gi] = 1
        keep = ~exact
        idx = idx[keep]
        m, sigma, C, B, D, ev, pc, ps, hist = (a[keep] for a in (m, sigma, C, B, D, ev, pc, ps, hist))
        dz_a, cos_a, sin_a, hw_a, sw_a, bf_a, bx_a = (a[keep] for a in (dz_a, cos_a, sin_a, hw_a, sw_a, bf_a, bx_a))
    while idx.size and it < maxiter:
        it += 1
        Wa = idx.size
        rows = np.arange(Wa)[:, None]
        z = rng.standard_normal((Wa, lam, n))
        y = np.matmul(z, np.swapaxes(B * D[:, None, :], 1, 2))  # rows: B D z_k
        x = m[:, None, :] + sigma[:, None, None] * y
        f = _objective(x, dz_a, cos_a, sin_a, hw_a, sw_a, penalty)
        order = np.argsort(f, axis=1)
        sel = order[:, :mu]
        top = order[:, 0]
        ar = rows[:, 0]
        fs = f[ar, top]
        better = fs < bf_a
        bf_a = np.where(better, fs, bf_a)
        bx_a = np.where(better[:, None], x[ar, top], bx_a)
        ysel = y[rows, sel]
        zsel = z[rows, sel]
        wy = ysel * wcol
        yw = wy.sum(1)
        zw = (zsel * wcol).sum(1)
        m = m + sigma[:, None] * yw
        ps = (1 - cs) * ps + sq_csm * np.matmul(B, zw[:, :, None])[:, :, 0]
        psn = np.sqrt((ps * ps).sum(1))
        hsig = psn / math.sqrt(1 - (1 - cs) ** (2 * it)) < hthresh
        pc = (1 - cc) * pc + (hsig * sq_ccm)[:, None] * yw
        rank_mu = np.matmul(np.swapaxes(wy, 1, 2), ysel)
        dh = (c1 * (1 - hsig) * cc * (2 - cc))[:, None, None]
        C = (1 - c1 - cmu + dh) * C + c1 * (pc[:, :, None] * pc[:, None, :]) + cmu * rank_mu
        sigma = sigma * np.exp((cs / damps) * (psn / chin - 1))
        if it % eig_every == 0:
            ev, B = np.linalg.eigh(C)
            ev = np.maximum(ev, 1e-300)
            D = np.sqrt(ev)
        # stopping rules (checked every `check_every` generations)
        hist[:, it % hist_len] = fs
        if it % check_every and it < maxiter:
            continue
        tol_abs = tolfun * sw_a
        code = np.zeros(Wa, dtype=np.int8)
        code[bf_a <= tol_abs] = 1
        if it >= hist_len:
            frange = np.maximum(hist.max(1), f[ar, order[:, -1]]) - np.minimum(hist.min(1), fs)
            # stalled: the range is below tolfun * sum(w), or below tolfun_rel of the
            # best value itself (a noisy window's minimum is far from 0, and its
            # last digits do not change the portrait)
            code[(code == 0) & (frange < np.maximum(tol_abs, tolfun_rel * bf_a))] = 2
        sdev = sigma * np.sqrt(np.diagonal(C, axis1=1, axis2=2).max(1))
        code[(code == 0) & (sdev < tolx)] = 3
        code[(code == 0) & (ev[:, -1] > 1e14 * ev[:, 0])] = 4
        if it >= maxiter:
            code[code == 0] = 5
        done = code > 0
        if done.any():
            gi = idx[done]
            best_x[gi] = bx_a[done]
            best_f[gi] = bf_a[done]
            iters[gi] = it
            stop[gi] = code[done]
            keep = ~done
            idx = idx[keep]
            m, sigma, C, B, D, ev, pc, ps, hist = (a[keep] for a in (m, sigma, C, B, D, ev, pc, ps, hist))
            dz_a, cos_a, sin_a, hw_a, sw_a, bf_a, bx_a = (
                a[keep] for a in (dz_a, cos_a, sin_a, hw_a, sw_a, bf_a, bx_a)
            )
    if idx.size:  # maxiter == 0 edge case
        best_x[idx] = bx_a
        best_f[idx] = bf_a
        iters[idx] = it
        stop[idx] = 5
    S = area_sum(best_x[:, None, :], pn, th, w)[:, 0]
    return dict(x=best_x, f=S, fcma=best_f, iterations=iters, evaluations=iters * lam + 1, stop=stop)


def _random_unit(rng, shape):
    x = rng.standard_normal(shape)
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


@register("cmaes")
def fit_cmaes(
    data: WindowData,
    *,
    rng=None,
    restarts: int = 2,
    sigma0: float = 0.3,
    maxiter: int = 1500,
    tolfun: float = 5e-7,
    tolfun_rel: float = 1e-6,
    tolx: float = 1e-9,
    popsize: int | None = None,
    x0: str = "algebraic",
    alpha: float = 0.01,
    ml_polish: bool = True,
) -> FitResult:
    """Rao-Jain orientation fit by a batched CMA-ES over all windows at once.

    Parameters
    ----------
    data : WindowData
        ``n`` windows; only orientations, positions and weights are used (the
        restored directions only fix the reported sign, see below).
    rng : None, int or numpy.random.Generator
        Seed of the run; the result is deterministic for a given seed.
    restarts : int
        Runs per window; the best is kept. The first starts at ``x0``; the
        others start from random unit vectors, in one batch, and only for the
        windows whose first run did not reach an exact fit. Default 2.
    sigma0 : float
        Initial step size in the normalised parameter space (``||p|| = 1``).
    maxiter, tolfun, tolfun_rel, tolx, popsize
        Stopping rules and population size of :func:`cmaes_batch`
        (``tolfun_rel``: a window also stops when its objective has stalled to
        this fraction of its own value). ``tolfun = 5e-7``: an area sum below
        ``tolfun * sum(w)`` is a mean ``|sin|`` below
        :data:`~flowportrait.fits._objective.ORIENTATION_NOISE_FLOOR`, the
        package's exact fit (float32 flow of an exact linear field fits to
        about 1e-8).
    x0 : "algebraic" or "random"
        Initial mean of the first run: the algebraic solution of the
        orientation condition ``n_perp . (A p + b) = 0`` (the smallest
        eigenvector of its 6x6 normal matrix, closed form, as in ``linear``'s
        fallback) and the translation along the mean orientation, each
        polished by batched Gauss-Newton steps on ``sum w sin^2``
        (:func:`~flowportrait.fits._objective.polish_best`), the better kept;
        or a random unit vector. A start that already fits exactly is the
        answer (0 generations). The other runs always start at random unit
        vectors from ``rng``.
    alpha : float
        Significance level of the uniform-vs-affine model selection
        (:func:`flowportrait.fits._objective.uniform_test`).
    ml_polish : bool
        **(beyond the thesis)** Finish with batched Gauss-Newton steps on the
        orientation likelihood under isotropic vector noise (``sum w rho
        sin^2``, :func:`~flowportrait.fits._objective.polish_best`) from the
        CMA-ES optimum of the area sum and from the polished start (``x0 =
        "algebraic"``: the algebraic solution or the translation along the
        mean orientation; ``"random"``: the translation), the lowest
        likelihood objective kept (the likelihood's optimum need not lie in
        the area sum's basin): the area sum weighs every orientation
        alike, though the cells near the critical point are the noisiest.
        False: the area-sum optimum as it is.

    Returns
    -------
    FitResult
        ``signed=False``; ``A, b`` scaled so that ``||(A_n, b_n)|| = 1`` in
        the window's normalised coordinates and signed to agree with the data's
        restored directions; ``extras``: ``objective`` (area sum S per window),
        ``iterations``, ``evaluations``, ``stop`` (reason names), ``seed_entropy``.
        Windows that hit ``maxiter`` get ``STATUS_NOT_CONVERGED`` (their best
        point is still returned).

    Notes
    -----
    Objective: ``S(p) = 1/2 sum_i w_i |sin(theta_i - angle(A p_i + b))|``
    (eq. 4.5-4.6 with unit vectors) in normalised window coordinates
    ``p_n = (p - c) / s`` (``c`` the window centre, ``s`` half its extent),
    plus ``0.5 sum(w) (||p|| - 1)^2`` which fixes the scale without changing
    the minimum of ``S``. Initial mean: the algebraic solution (``x0``) for the
    first run, random unit vectors in ``R^6`` from ``rng`` for the others;
    ``sigma0 = 0.3``. Strategy parameters are
    Hansen's defaults (``lambda = 9``, ``mu = 4``). A window stops when its best
    objective is below ``tolfun * sum(w)`` (an exact fit), when its objective
    values stall (range over the last ``10 + 30 n / lambda`` generations below
    ``tolfun * sum(w)``), when the step is below ``tolx``, when the covariance
    condition number exceeds 1e14, or at ``maxiter``.

    References
    ----------
    A. R. Rao and R. C. Jain, "Computerized flow field analysis: oriented
    texture fields", IEEE PAMI 14(7), 1992. N. Hansen, "The CMA Evolution
    Strategy: A Tutorial", arXiv:1604.00772.
    """
    restarts = _check_int("restarts", restarts, 1)
    sigma0 = _check_pos("sigma0", sigma0)
    maxiter = _check_int("maxiter", maxiter, 1)
    tolfun = _check_pos("tolfun", tolfun)
    tolx = _check_pos("tolx", tolx)
    tolfun_rel = check_float_range("tolfun_rel", tolfun_rel, 0.0, 1.0)
    if popsize is not None:
        popsize = _check_int("popsize", popsize, 4)
    if x0 not in ("algebraic", "random"):
        raise FlowPortraitError(f"`x0` must be 'algebraic' or 'random', got {x0!r}")
    gen = _rng(rng)
    prep = prepare(data)
    n = data.n_windows
    good = np.flatnonzero(prep.good)
    params = np.zeros((n, N_PARAMS))
    obj = np.full(n, np.nan)
    iters = np.zeros(n, dtype=np.int64)
    evals = np.zeros(n, dtype=np.int64)
    stop = np.zeros(n, dtype=np.int8)
    t0 = time.perf_counter()
    if good.size:
        if x0 == "algebraic":
            from ._linear import algebraic_solution

            alg = np.zeros((n, N_PARAMS))
            alg[good] = algebraic_solution(prep.pn[good], prep.theta[good], prep.w[good])
            # Gauss-Newton polish of the algebraic solution and of the translation
            # along the mean orientation (far critical points), the better kept
            first_all = polish_best(prep, [alg, translation_start(prep)], prep.good)
            first = first_all[good]
        else:
            first = _random_unit(gen, (good.size, N_PARAMS))
        kw = dict(sigma0=sigma0, maxiter=maxiter, tolfun=tolfun, tolx=tolx, popsize=popsize, tolfun_rel=tolfun_rel)
        runs = [cmaes_batch(prep.pn[good], prep.theta[good], prep.w[good], first, gen, **kw)]
        # Restarts from random unit vectors, only for windows whose first run did
        # not reach an exact fit (stop reason ftarget).
        todo = np.flatnonzero(runs[0]["stop"] != 1)
        for _ in range(restarts - 1):
            out = {k: np.array(v, copy=True) for k, v in runs[0].items()}
            out["fcma"] = np.full(good.size, np.inf)
            out["iterations"] = np.zeros(good.size, dtype=np.int64)
            out["evaluations"] = np.zeros(good.size, dtype=np.int64)
            if todo.size:
                g = good[todo]
                r = cmaes_batch(prep.pn[g], prep.theta[g], prep.w[g], _random_unit(gen, (todo.size, N_PARAMS)),
                                gen, **kw)
                for k in r:
                    out[k][todo] = r[k]
            runs.append(out)
        f = np.stack([r["fcma"] for r in runs])
        pick = f.argmin(0)
        cols = np.arange(good.size)
        params[good] = np.stack([r["x"] for r in runs])[pick, cols]
        obj[good] = np.stack([r["f"] for r in runs])[pick, cols]
        iters[good] = sum(r["iterations"] for r in runs)
        evals[good] = sum(r["evaluations"] for r in runs)
        stop[good] = np.stack([r["stop"] for r in runs])[pick, cols]
        if ml_polish:
            # the likelihood's optimum need not lie in the area sum's basin: the
            # polished algebraic start competes by the same objective
            starts = [params, first_all] if x0 == "algebraic" else [params, translation_start(prep)]
            params = polish_best(prep, starts, prep.good)
    status = prep.status.copy()
    status[(status == STATUS_OK) & (stop == 5)] = STATUS_NOT_CONVERGED
    extras = dict(
        objective=obj,
        iterations=iters,
        evaluations=evals,
        stop=np.array([STOP_REASONS[int(s)] for s in stop], dtype=object),
        time_s=time.perf_counter() - t0,
    )
    res = orientation_result("cmaes", prep, params, status=prep.status.copy(), alpha=alpha, extras=extras)
    return _with_status(res, status)


def _with_status(res: FitResult, status: np.ndarray) -> FitResult:
    """``res`` with ``status`` (not-converged windows keep their best system)."""
    if (status == res.status).all():
        return res
    return replace(res, status=status.astype(np.int8), uniform=res.uniform & (status == STATUS_OK))


# --------------------------------------------------------------------------- LM


def _lm_residual(p, x, y, c, s, sq):
    vx = p[0] * x + p[1] * y + p[4]
    vy = p[2] * x + p[3] * y + p[5]
    nrm = np.sqrt(vx * vx + vy * vy)
    nrm = np.where(nrm > 1e-300, nrm, 1e-300)
    r = sq * (vx * s - vy * c) / nrm  # = sqrt(w) sin(theta_obs - theta_pred)
    return np.concatenate([r, [(p @ p) - 1.0]])


def _lm_jac(p, x, y, c, s, sq):
    vx = p[0] * x + p[1] * y + p[4]
    vy = p[2] * x + p[3] * y + p[5]
    n2 = vx * vx + vy * vy
    n2 = np.where(n2 > 1e-300, n2, 1e-300)
    nrm = np.sqrt(n2)
    cross = vx * s - vy * c
    # d(cross/|v|)/dv = (s, -c)/|v| - cross v / |v|^3
    gx = sq * (s / nrm - cross * vx / (n2 * nrm))
    gy = sq * (-c / nrm - cross * vy / (n2 * nrm))
    one = np.ones_like(x)
    J = np.stack([gx * x, gx * y, gy * x, gy * y, gx * one, gy * one], axis=1)
    return np.vstack([J, 2.0 * p[None, :]])


@register("lm")
def fit_lm(
    data: WindowData,
    *,
    rng=None,
    starts: int = 3,
    max_nfev: int = 2000,
    xtol: float = 1e-12,
    ftol: float = 1e-12,
    x0: str = "algebraic",
    alpha: float = 0.01,
    ml_polish: bool = True,
) -> FitResult:
    """Rao-Jain orientation fit by Levenberg-Marquardt, one scipy run per window and start.

    Parameters
    ----------
    data : WindowData
        ``n`` windows; orientations, positions and weights are used.
    rng : None, int or numpy.random.Generator
        Seed of the random starts.
    starts : int
        Starts per window; the run with the smallest area sum is kept.
        Default 3.
    x0 : "algebraic" or "random"
        First start: the algebraic solution of the orientation condition
        (as in ``cmaes``), or a random unit vector; the other starts are
        random unit vectors in ``R^6`` from ``rng``. ``x0="random"`` is the
        plain baseline whose start sensitivity the thesis reports.
    max_nfev, xtol, ftol : passed to :func:`scipy.optimize.least_squares`.
    alpha : float
        Significance level of the uniform-vs-affine model selection.
    ml_polish : bool
        **(beyond the thesis)** As in ``cmaes``: finish with Gauss-Newton steps
        on the orientation likelihood (``sum w rho sin^2``) from the kept run,
        from the algebraic start (``x0="algebraic"``) and from the translation
        along the mean orientation, the lowest likelihood objective kept.

    Returns
    -------
    FitResult
        ``signed=False``; ``extras``: ``objective`` (area sum of the kept run),
        ``iterations`` (function evaluations, all starts), ``starts`` (the start
        vectors, (n, starts, 6)). A window whose every start ends without
        convergence (``status <= 0`` from MINPACK) is ``STATUS_NOT_CONVERGED``.

    Notes
    -----
    Residuals ``r_i = sqrt(w_i) sin(theta_obs_i - theta_pred_i)`` with
    ``theta_pred`` the angle of ``A p_n + b`` in the window's normalised
    coordinates, plus ``||p||^2 - 1`` which fixes the (otherwise free) scale;
    ``scipy.optimize.least_squares(method="lm")`` (MINPACK) with the analytic
    Jacobian. This is the thesis's baseline (Table 4.1); it is a local method and
    its answer depends on the start.
    """
    from scipy.optimize import least_squares  # imported here: heavy, and only lm needs it

    starts = _check_int("starts", starts, 1)
    max_nfev = _check_int("max_nfev", max_nfev, 1)
    xtol = _check_pos("xtol", xtol)
    ftol = _check_pos("ftol", ftol)
    if x0 not in ("algebraic", "random"):
        raise FlowPortraitError(f"`x0` must be 'algebraic' or 'random', got {x0!r}")
    gen = _rng(rng)
    prep = prepare(data)
    n = data.n_windows
    params = np.zeros((n, N_PARAMS))
    obj = np.full(n, np.nan)
    nfev = np.zeros(n, dtype=np.int64)
    x0s = _random_unit(gen, (n, starts, N_PARAMS))
    if x0 == "algebraic" and prep.good.any():
        from ._linear import algebraic_solution

        g = prep.good
        x0s[g, 0] = algebraic_solution(prep.pn[g], prep.theta[g], prep.w[g])
    status = prep.status.copy()
    for i in np.flatnonzero(prep.good):
        used = prep.w[i] > 0
        x, y = prep.pn[i, used, 0], prep.pn[i, used, 1]
        th = prep.theta[i, used]
        c, s, sq = np.cos(th), np.sin(th), np.sqrt(prep.w[i, used])
        if x.size < N_PARAMS - 1:  # MINPACK lm needs residuals >= unknowns
            pad = N_PARAMS - 1 - x.size
            x, y, c, s, sq = (np.concatenate([a, np.zeros(pad)]) for a in (x, y, c, s, sq))
        best, best_f, conv = None, np.inf, False
        for k in range(starts):
            r = least_squares(
                _lm_residual, x0s[i, k], jac=_lm_jac, method="lm", args=(x, y, c, s, sq),
                max_nfev=max_nfev, xtol=xtol, ftol=ftol, gtol=1e-12,
            )
            nfev[i] += r.nfev
            p = r.x / max(np.linalg.norm(r.x), 1e-300)
            f = area_sum(p[None, None, :], prep.pn[i : i + 1], prep.theta[i : i + 1], prep.w[i : i + 1])[0, 0]
            if f < best_f:
                best, best_f = p, f
            conv |= r.status > 0
        params[i] = best
        obj[i] = best_f
        if not conv:
            status[i] = STATUS_NOT_CONVERGED
    if ml_polish and prep.good.any():
        starts = [params, translation_start(prep)]
        if x0 == "algebraic":  # the algebraic start too (as in ``cmaes``): the best by the likelihood
            starts.insert(1, x0s[:, 0])
        params = polish_best(prep, starts, prep.good)
    extras = dict(objective=obj, iterations=nfev, starts=x0s)
    res = orientation_result("lm", prep, params, status=prep.status.copy(), alpha=alpha, extras=extras)
    return _with_status(res, status)
