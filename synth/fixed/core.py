"""Building blocks of the fixed-structure search: parametrisation, plant sets, frequency data.

The fixed-structure controllers of :mod:`synth.fixed` are proper SISO transfer
functions of low order n (1, 2 or 3), K(s) = x(s)/y(s), written in the scaled
variable s_hat = s/omega_0 so that every coefficient is of order one:

    y(s_hat) = s_hat^n + a_{n-1} s_hat^{n-1} + ... + a_0     (monic: K proper, order n)
    x(s_hat) = b_m s_hat^m + ... + b_0                     (m = n for "tf", m = 1 for "pd")

The parameter vector is theta = [a_0 .. a_{n-1}, b_0 .. b_m].  With n <= 3 the
polynomials are of degree <= 3 in a variable scaled to the plant's bandwidth,
which is well conditioned; the controller leaves this module only as a
``control.StateSpace`` (observer canonical form, de-scaled, diagonally
balanced), and every certification works on state space.

Structures
----------
``"tf"``
    the full proper transfer function of order n (2n + 1 parameters).
``"pd"``
    the filtered PD-like form of order 2, K = (k_p + k_d s)/((1 - s/w_u)(1 + s/w_f)):
    a PD law whose derivative is rolled off by one stable pole and which carries the
    one real unstable pole that parity interlacing demands (a stable filtered PD,
    k_p + k_d s/(tau s + 1), cannot stabilise this plant).  In the coefficients above it
    is order 2 with m = 1 and a_0 < 0 (4 parameters).

Sign convention: U = K (r - alpha), negative feedback, loop L = G K (ARCHITECTURE.md).

References
----------
P. Apkarian, D. Noll, "Nonsmooth H-infinity synthesis", IEEE TAC 51 (2006) 71-86
(fixed-structure H-infinity as a nonsmooth program over controller parameters).
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg

from derive.errors import InputError
from derive.lti import as_siso, evalfr

__all__ = ["STRUCTURES", "Structure", "make_structure", "controller_ss", "theta_from_ss",
           "DesignPlant", "PlantSet", "design_plant_set", "load_box_plants",
           "eval_weight", "FrequencyData", "frequency_data", "grid_objective", "responses"]

STRUCTURES = ("tf", "pd")


@dataclass(frozen=True)
class Structure:
    """A controller structure: ``name`` ('tf' or 'pd'), ``order`` n, numerator degree m."""

    name: str
    order: int
    num_degree: int

    @property
    def n_params(self):
        return self.order + self.num_degree + 1

    def split(self, theta):
        theta = np.asarray(theta, float)
        return theta[: self.order], theta[self.order:]


def make_structure(structure, order):
    """s = make_structure("tf", 2): check and build a :class:`Structure`."""
    if structure not in STRUCTURES:
        raise InputError(f"structure: expected one of {STRUCTURES} but found {structure!r}")
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)):
        raise InputError(f"order: expected an integer 1, 2 or 3 but found {order!r}")
    order = int(order)
    if structure == "tf":
        if order not in (1, 2, 3):
            raise InputError(f"order: expected 1, 2 or 3 for structure 'tf' but found {order}")
        return Structure("tf", order, order)
    if order != 2:
        raise InputError(f"order: the 'pd' structure (k_p + k_d s)/((1 - s/w_u)(1 + s/w_f)) "
                         f"has order 2 but order {order} was requested")
    return Structure("pd", 2, 1)


def _poly_eval(coeffs_ascending, z):
    """sum_j c_j z^j for an array z (Horner; degree <= 3 here)."""
    out = np.zeros_like(z, dtype=complex)
    for c in coeffs_ascending[::-1]:
        out = out * z + c
    return out


def controller_ss(theta, struct, w0):
    """K = controller_ss(theta, struct, w0): the controller as a balanced ``control.StateSpace``.

    Observer canonical form of x(s_hat)/y(s_hat) with s_hat = s/w0, de-scaled
    (A -> w0 A, B -> w0 B) and diagonally balanced (``scipy.linalg.matrix_balance``).
    """
    a, b = struct.split(theta)
    n = struct.order
    bb = np.zeros(n + 1)
    bb[: b.size] = b                          # ascending, padded to degree n
    d = bb[n]
    # x/y = d + (x - d y)/y, remainder r_j = b_j - d a_j (j < n)
    r = bb[:n] - d * a
    A = np.zeros((n, n))
    A[:, 0] = -a[::-1]                        # observer canonical: first column -a_{n-1}..-a_0
    if n > 1:
        A[:-1, 1:] = np.eye(n - 1)
    B = r[::-1].reshape(n, 1)
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    A, B = w0 * A, w0 * B
    Ab, T = scipy.linalg.matrix_balance(A, permute=False)
    Ti = np.linalg.inv(T)
    return ct.ss(Ab, Ti @ B, C @ T, [[d]])


def theta_from_ss(K, struct, w0):
    """theta = theta_from_ss(K, struct, w0): coefficients of a SISO controller of the structure's order.

    Used only to start a search from a given controller (e.g. a lower-order
    result); raises :class:`InputError` when K's order does not match.
    """
    as_siso(K, "K")
    if K.nstates != struct.order:
        raise InputError(f"seed controller: expected {struct.order} states but found {K.nstates}")
    # scaled system: A/w0, B/w0
    Ks = ct.ss(K.A / w0, K.B / w0, K.C, K.D)
    poles = np.linalg.eigvals(Ks.A)
    y = np.real(np.poly(poles))[::-1]              # ascending, monic (degree <= 3)
    # x(z) = y(z) K(z): fit at n + 1 points (exact for a proper order-n system)
    zs = np.exp(1j * np.linspace(0.3, 2.8, struct.order + 1)) * 1.7
    vals = np.array([complex(np.squeeze(Ks(z))) * _poly_eval(y, np.array([z]))[0] for z in zs])
    V = np.vander(zs, struct.order + 1, increasing=True)
    x = np.real(np.linalg.solve(V, vals))
    if struct.num_degree < struct.order:
        if np.any(np.abs(x[struct.num_degree + 1:]) > 1e-8 * max(1.0, np.max(np.abs(x)))):
            raise InputError(f"seed controller: structure {struct.name!r} needs a numerator of "
                             f"degree {struct.num_degree} but the seed's is higher")
        x = x[: struct.num_degree + 1]
    return np.concatenate([y[:-1], x])


@dataclass(frozen=True)
class DesignPlant:
    """One plant of a design: ``name``, ``ss`` (U -> alpha), ``role`` ('objective' or 'stability')."""

    name: str
    ss: ct.StateSpace
    role: str = "objective"


@dataclass(frozen=True)
class PlantSet:
    """The plants a fixed-structure design must serve, in order (objective plants first)."""

    plants: tuple

    @property
    def names(self):
        return tuple(p.name for p in self.plants)

    @property
    def objective(self):
        return tuple(p for p in self.plants if p.role == "objective")


def load_box_plants(parameter_set, n_mass=3, n_height=3, base=None):
    """plants = load_box_plants(ps, n_mass, n_height): a grid over the parameter file's load box.

    The box is :func:`derive.loadbox.load_box_of` (the file's ``[load_box]``,
    or the smallest box holding every load case): load mass added to the
    nominal m_b, CoG height h_b, I_b by the box's rule.  Returns a tuple of
    ``(name, ss)``.
    """
    from derive import linear_plant
    from derive.loadbox import load_box_of

    nom = base if base is not None else parameter_set.nominal
    box = load_box_of(parameter_set)
    out = []
    for m, h in box.grid(n_mass, n_height):
        p = box.parameters(nom, m, h)
        name = f"box_m{m:g}kg_h{h * 1000:.0f}mm".replace(".", "p")
        out.append((name, linear_plant(p, name).ss))
    return tuple(out)


def design_plant_set(parameter_set, load_box="stability", n_box=3):
    """plants = design_plant_set(ps, load_box="stability"): the five cases plus load-box samples.

    ``load_box`` is 'none', 'stability' (box samples are hard stability
    constraints only) or 'objective' (they also enter the worst case).
    """
    from derive import linear_plant

    if load_box not in ("none", "stability", "objective"):
        raise InputError(f"load_box: expected 'none', 'stability' or 'objective' but found {load_box!r}")
    plants = [DesignPlant(c.name, linear_plant(c.parameters, c.name).ss, "objective")
              for c in parameter_set.cases]
    if load_box != "none":
        role = "objective" if load_box == "objective" else "stability"
        plants += [DesignPlant(n, G, role) for n, G in load_box_plants(parameter_set, n_box, n_box)]
    plants.sort(key=lambda p: p.role != "objective")
    return PlantSet(tuple(plants))


def eval_weight(W, s):
    """v = eval_weight(W, s): response of a weight (SISO system, number, or None -> 0) at points s.

    Systems are evaluated by :func:`derive.lti.evalfr` with the eigen-decomposition
    method (the weights and plants here have at most 3 distinct, well separated poles).
    """
    s = np.asarray(s, complex)
    if W is None:
        return np.zeros_like(s)
    if isinstance(W, (int, float, np.floating, np.integer)):
        return np.full_like(s, float(W))
    as_siso(W, "weight")
    if W.nstates == 0:
        return np.full_like(s, float(np.asarray(W.D)[0, 0]))
    return evalfr(W, s, method="eig")


@dataclass(frozen=True)
class FrequencyData:
    """Everything the grid-based optimisers need: frequencies and responses."""

    w: np.ndarray            # (k,) rad/s
    zhat: np.ndarray         # (k,) j w / w0
    G: np.ndarray            # (p, k) plant responses
    WS: np.ndarray           # (k,)
    WKS: np.ndarray
    WT: np.ndarray
    objective_mask: np.ndarray   # (p,) bool


def frequency_data(plants, weights, w, w0):
    """fd = frequency_data(plants, weights, w, w0): responses on the grid w."""
    w = np.unique(np.asarray(w, float))
    s = 1j * w
    G = np.array([evalfr(p.ss, s, method="eig") for p in plants.plants])
    return FrequencyData(w=w, zhat=s / w0, G=G,
                         WS=eval_weight(weights.W_S, s), WKS=eval_weight(weights.W_KS, s),
                         WT=eval_weight(weights.W_T, s),
                         objective_mask=np.array([p.role == "objective" for p in plants.plants]))


def responses(theta, struct, fd):
    """x, y = responses(theta, struct, fd): the controller polynomials at the scaled grid points."""
    a, b = struct.split(theta)
    y = _poly_eval(np.concatenate([a, [1.0]]), fd.zhat)
    x = _poly_eval(b, fd.zhat)
    return x, y


def grid_objective(theta, struct, fd):
    """f = grid_objective(theta, struct, fd): (p, k) array of |[W_S S, W_KS KS, W_T T](j w)|_2."""
    x, y = responses(theta, struct, fd)
    num = (np.abs(fd.WS * y) ** 2)[None, :] + np.abs(fd.WKS * x)[None, :] ** 2 \
        + np.abs(fd.WT[None, :] * fd.G * x[None, :]) ** 2
    den = np.abs(y[None, :] + fd.G * x[None, :]) ** 2
    with np.errstate(divide="ignore"):
        return np.sqrt(num / den)
