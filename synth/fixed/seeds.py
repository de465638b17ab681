"""Stabilising seeds for the fixed-structure search.

A seed must stabilise every design plant at once.  What synth/ proved decides
its form: the controller has an odd number of real unstable poles (parity
interlacing: real closed-RHP zeros of G at s = 0 and s = infinity with one real
unstable pole between them) and no pole at s = 0 (an integrator would cancel the
plant's zero at s = 0).

Construction (deterministic for a given ``seed``):

1. pole placement on the nominal plant: the closed-loop characteristic polynomial
   y(s_hat) den_G(s_hat) + x(s_hat) num_G(s_hat) is matched to a target with
   poles on a circle of radius c p (c drawn from the seeded generator, p the
   unstable pole), a linear (Sylvester) system in the scaled variable
   s_hat = s/w0 of degree n + 3 <= 6 (least squares when the structure has fewer
   parameters than equations);
2. if some design plant is not stabilised (or the parity/integrator rules are
   violated), the largest closed-loop spectral abscissa over all plants is
   minimised by Nelder-Mead from that point until every loop has abscissa
   <= -margin.

References
----------
D. C. Youla, J. J. Bongiorno, C. N. Lu, Automatica 10 (1974) 159-173 (parity interlacing).
"""

from __future__ import annotations

import numpy as np
import scipy.optimize

from derive.errors import InfeasibleError
from derive.lti import closed_loop_matrix, evalfr

from synth.fixed.core import _poly_eval, controller_ss
from synth.analysis import controller_poles_report

__all__ = ["plant_polynomials", "pole_placement_seed", "stabilising_seeds", "worst_abscissa", "closed_loop_abscissas",
           "parity_ok", "reduced_optimum_seeds"]


def plant_polynomials(G, w0):
    """num, den (ascending, den monic) of G(w0 s_hat); degree 3, from eigenvalues (no fitting of high degree)."""
    A = np.asarray(G.A, float) / w0
    den = np.real(np.poly(np.linalg.eigvals(A)))[::-1]
    n = den.size - 1
    zs = 1.3 * np.exp(1j * np.linspace(0.2, 2.9, n + 1))
    vals = evalfr((A, np.asarray(G.B, float) / w0, np.asarray(G.C, float), np.asarray(G.D, float)), zs,
                  method="eig") * _poly_eval(den, zs)
    num = np.real(np.linalg.solve(np.vander(zs, n + 1, increasing=True), vals))
    return num, den


def pole_placement_seed(G, struct, w0, radius, spread=0.9, fast=None):
    """theta = pole_placement_seed(G, struct, w0, radius): nominal pole placement (least squares).

    Target closed-loop poles on an arc of ``radius`` (scaled units), one of them
    replaced by a fast real pole at ``-fast`` when given.
    """
    num, den = plant_polynomials(G, w0)
    n, m = struct.order, struct.num_degree
    N = n + den.size - 1                              # closed-loop degree
    ang = np.linspace(-spread, spread, N) * np.pi / 2
    roots = -radius * np.exp(1j * ang)
    if fast is not None:
        roots[N // 2] = -fast
    target = np.real(np.poly(roots))[::-1]            # ascending, monic, degree N
    # unknowns a_0..a_{n-1}, b_0..b_m ; y = a + s^n
    M = np.zeros((N + 1, n + m + 1))
    rhs = target.copy()
    for j in range(n):
        M[j: j + den.size, j] += den
    rhs[n: n + den.size] -= den                       # the monic s^n den term
    for j in range(m + 1):
        M[j: j + num.size, n + j] += num
    theta, *_ = np.linalg.lstsq(M[:N], rhs[:N], rcond=None)
    return theta


def _plant_stack(plants):
    """Stacked (A, B, C) of all plants (same state dimension), cached on the PlantSet object."""
    mats = getattr(plants, "_stack", None)
    if mats is None:
        A = np.array([np.asarray(p.ss.A, float) for p in plants.plants])
        B = np.array([np.asarray(p.ss.B, float) for p in plants.plants])
        C = np.array([np.asarray(p.ss.C, float) for p in plants.plants])
        mats = (A, B, C)
        object.__setattr__(plants, "_stack", mats)
    return mats


def closed_loop_abscissas(theta, struct, w0, plants):
    """Spectral abscissa (scaled by 1/w0) of every plant's loop, batched (raw observer form)."""
    A, B, C = _plant_stack(plants)
    a, b = struct.split(theta)
    n = struct.order
    bb = np.zeros(n + 1)
    bb[: b.size] = b
    d = bb[n]
    r = bb[:n] - d * a
    Ak = np.zeros((n, n))
    Ak[:, 0] = -a[::-1]
    if n > 1:
        Ak[:-1, 1:] = np.eye(n - 1)
    Bk = r[::-1].reshape(n, 1)
    Ck = np.zeros((1, n))
    Ck[0, 0] = 1.0
    # scaled plants (eigenvalues / w0), all at once: derive.lti.closed_loop_matrix broadcasts
    M = closed_loop_matrix(A / w0, B / w0, C, np.zeros((1, 1)), Ak, Bk, Ck, np.array([[d]]))
    return np.max(np.linalg.eigvals(M).real, axis=1)


def worst_abscissa(theta, struct, w0, plants):
    """Largest closed-loop spectral abscissa over the plants, in units of w0."""
    return float(np.max(closed_loop_abscissas(theta, struct, w0, plants)))


def parity_ok(theta, struct, w0):
    K = controller_ss(theta, struct, w0)
    _, n_rhp, n_int = controller_poles_report(K)
    return (n_rhp % 2 == 1) and n_int == 0


def _stabilise(theta, struct, w0, plants, margin):
    def f(th):
        return worst_abscissa(th, struct, w0, plants)

    best = np.array(theta, float)
    fb = f(best)
    for _ in range(6):
        if fb <= -margin:
            break
        res = scipy.optimize.minimize(f, best, method="Nelder-Mead",
                                      options={"xatol": 1e-6, "fatol": 1e-8, "maxfev": 3000,
                                               "adaptive": True})
        if res.fun < fb - 1e-9:
            best, fb = res.x, res.fun
        else:
            break
    return best, fb


def _order_one_start(rng, w0, p):
    """A start for K = (b1 s + b0)/(s - c): the sum of the closed-loop poles equals the sum of
    the open-loop poles (relative degree of G K is 2), so the controller's unstable pole c
    must stay below the plant's pole sum p' + q - p (~0.128 rad/s here): c is drawn in (0, 0.1),
    b1 < 0 (the plant's gain is negative) in 1e2..1e4 V/rad."""
    c = rng.uniform(0.01, 0.1)
    b1 = -10 ** rng.uniform(2.0, 4.0)
    b0 = -10 ** rng.uniform(0.0, 2.5)
    return np.array([-c / w0, b0 / w0, b1])


def _pd_seeds_from_order_one(struct, w0, plants, seed, count, margin, accept):
    """Seeds of the PD-like form: an order-1 stabiliser (b1 s + b0)/(s - c) times the roll-off
    f/(s + f), with f increased (10..1e4 w0) until every loop is stable (for f -> inf the loop
    tends to the order-1 loop, which is stable)."""
    from synth.fixed.core import make_structure

    s1 = make_structure("tf", 1)
    out = []
    for th1 in stabilising_seeds(s1, w0, plants, seed=seed, count=count, margin=margin, accept=accept):
        a0, b0, b1 = th1                       # y1 = z + a0 (a0 = -c'), x1 = b1 z + b0
        for f in (10.0, 30.0, 100.0, 300.0, 1e3, 1e4):
            th = np.array([a0 * f, a0 + f, f * b0, f * b1])
            if worst_abscissa(th, struct, w0, plants) < -accept and parity_ok(th, struct, w0):
                out.append(th)
                break
    if not out:
        raise InfeasibleError(f"fixed-structure seeds: no pd controller stabilising all "
                              f"{len(plants.plants)} design plants was found (seed={seed})")
    return out


def stabilising_seeds(struct, w0, plants, seed=0, count=6, margin=0.02, accept=1e-4):
    """thetas = stabilising_seeds(struct, w0, plants, seed): seeds that stabilise every plant.

    Every returned seed has a worst closed-loop spectral abscissa below
    ``-accept`` (units of w0); the stabilisation phase aims at ``-margin``.
    Returns a list of parameter vectors (possibly fewer than ``count``); raises
    :class:`InfeasibleError` when none is found.
    """
    if struct.name == "pd":
        return _pd_seeds_from_order_one(struct, w0, plants, seed, count, margin, accept)
    rng = np.random.default_rng(seed)
    nominal = plants.plants[0].ss
    p = max(np.linalg.eigvals(nominal.A).real)
    out = []
    tries = 0
    while len(out) < count and tries < 4 * count:
        tries += 1
        radius = (p / w0) * rng.uniform(1.1, 3.0)
        spread = rng.uniform(0.3, 0.9)
        fast = (p / w0) * 10 ** rng.uniform(1.0, 2.5) if (struct.name == "pd" or tries % 2 == 0) else None
        if struct.order == 1:
            th = _order_one_start(rng, w0, p)
        else:
            th = pole_placement_seed(nominal, struct, w0, radius, spread, fast)
        if worst_abscissa(th, struct, w0, plants) > -margin or not parity_ok(th, struct, w0):
            th, fa = _stabilise(th, struct, w0, plants, margin)
            if fa > -accept:
                continue
        if not parity_ok(th, struct, w0):
            continue
        out.append(th)
    if not out:
        raise InfeasibleError(f"fixed-structure seeds: no {struct.name} controller of order "
                              f"{struct.order} stabilising all {len(plants.plants)} design plants "
                              f"was found (seed={seed})")
    return out


def reduced_optimum_seeds(struct, w0, plants, weights, margin=0.02, accept=1e-4):
    """thetas = reduced_optimum_seeds(struct, w0, plants, weights): seeds from reduced H-inf optima.

    The full-order Riccati optimum (:func:`synth.riccati.hinfsyn_riccati`) of
    the nominal plant, reduced to the structure's order by balanced truncation
    with DC matching (``control.balred``, which keeps the unstable part), then
    stabilised on every design plant as in :func:`stabilising_seeds`.
    Returns [] when the weights are not :class:`synth.weights.MixedSensitivityWeights`
    or the structure is not ``"tf"``.
    """
    import control as ct

    try:
        from synth.riccati import hinfsyn_riccati
        from synth.weights import MixedSensitivityWeights, generalized_plant
    except ImportError:  # pragma: no cover - synth routes absent
        return []
    if struct.name != "tf" or not isinstance(weights, MixedSensitivityWeights):
        return []
    from synth.fixed.core import theta_from_ss

    Kfull = hinfsyn_riccati(generalized_plant(plants.plants[0].ss, weights)).K
    out = []
    for method in ("matchdc", "truncate"):
        try:
            Kr = ct.balred(Kfull, struct.order, method=method)
            th = theta_from_ss(Kr, struct, w0)
        except Exception:  # noqa: BLE001 - a reduction that fails is simply not a seed
            continue
        # only a reduction that already stabilises every plant is a useful seed; forcing
        # stability onto a failed reduction (Nelder-Mead) gives huge, badly scaled controllers
        if worst_abscissa(th, struct, w0, plants) < -accept and parity_ok(th, struct, w0):
            out.append(th)
    return out
