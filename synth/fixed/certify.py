"""Certification of a controller on a set of plants, independent of any optimiser.

Everything here works on state space and exact norms, from :mod:`derive.lti`:
the interconnection (plant states + controller states,
:func:`derive.lti.closed_loop_system`) and the stability of all its
eigenvalues (:func:`derive.lti.classify_poles`), the weighted
mixed-sensitivity closed loop [W_S S; W_KS KS; W_T T] as a state space, its
H-infinity norm (:func:`derive.lti.hinf_norm`), and the classical margins of
the loop G K (:func:`derive.lti.loop_margins`).

References
----------
N. A. Bruinsma, M. Steinbuch, "A fast algorithm to compute the H-infinity norm
of a transfer function matrix", Systems & Control Letters 14 (1990) 287-293.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from derive.lti import classify_poles, closed_loop_system, hinf_norm, loop_margins
from synth.weights import weighted_objective

__all__ = ["PlantCertificate", "certify_plant"]


@dataclass(frozen=True)
class PlantCertificate:
    """Certification of one loop: stability, exact gamma, KS norm, margins."""

    name: str
    role: str
    stable: bool
    spectral_abscissa: float
    gamma: float              # exact ||[W_S S; W_KS KS; W_T T]||inf (inf if unstable)
    gamma_frequency: float
    ks_norm: float            # exact ||K S||inf [V/rad]
    gain_margin: tuple        # (lower, upper) factors of the loop gain keeping stability (derive.lti.loop_margins)
    phase_margin_deg: float
    s_norm: float
    t_norm: float


def certify_plant(name, G, K, weights, role="objective", with_margins=True):
    """cert = certify_plant(name, G, K, weights): exact certificate of one loop."""
    cl = closed_loop_system(G, K)
    st = classify_poles(cl.A)
    sa, stable = st.abscissa, st.stable
    if not stable:
        return PlantCertificate(name, role, False, sa, np.inf, np.nan, np.inf, (np.nan, np.nan),
                                np.nan, np.inf, np.inf)
    g, f = hinf_norm(weighted_objective(G, K, weights))
    t_n, s_n, ks = (hinf_norm(cl[i, 0])[0] for i in range(3))
    if with_margins:
        m = loop_margins(G, K)
        gm, pm = (m.gain_margin_low, m.gain_margin_high), m.phase_margin_deg
    else:
        gm, pm = (np.nan, np.nan), np.nan
    return PlantCertificate(name, role, True, sa, g, f, ks, gm, pm, s_n, t_n)
