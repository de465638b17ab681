"""The base layer for SISO LTI work: each numeric concept of the linear analysis written once.

Modules (one concept each):

* :mod:`derive.lti.siso` -- :func:`as_siso`, the one input check;
* :mod:`derive.lti.interconnect` -- the loop U = K (r - alpha): :func:`closed_loop_matrix`
  (plain or batched), :func:`closed_loop_system`, :func:`closed_loop_poles`;
* :mod:`derive.lti.freqresp` -- :func:`evalfr`, :func:`freqresp`, :func:`sigma_max`;
* :mod:`derive.lti.norms` -- :func:`hinf_norm` (gamma, omega);
* :mod:`derive.lti.margins` -- classical gain/phase margins and disk margins;
* :mod:`derive.lti.zpk` -- :func:`ss_zpk`, state space to zeros, poles, gain;
* :mod:`derive.lti.tustin` -- :func:`tustin_constant`, :func:`tustin_roots`, :func:`tustin_matrices`,
  :func:`tustin_preimage`, the bilinear map;
* :mod:`derive.lti.stability` -- :func:`classify_poles`, the stability predicate;
* :mod:`derive.lti.sampling` -- :func:`zoh_delayed`, the ZOH plant with a computation delay of any length;
* :mod:`derive.lti.rounding` -- decisions on computed numbers against their error bounds, tie rules.

References
----------
S. Skogestad, I. Postlethwaite, Multivariable Feedback Control, 2nd ed., Wiley 2005.
"""

from derive.lti.siso import as_siso
from derive.lti.interconnect import closed_loop_matrix, closed_loop_poles, closed_loop_system, sort_poles
from derive.lti.freqresp import evalfr, freqresp, frequency_points, response_gain, sigma_max
from derive.lti.norms import bilinear_to_continuous, hinf_norm
from derive.lti.margins import (LoopMargins, disk_gain_margin, disk_margin, disk_margin_closed_loop,
                                disk_phase_margin_deg, loop_margins)
from derive.lti.zpk import ss_zpk
from derive.lti.tustin import tustin_constant, tustin_matrices, tustin_preimage, tustin_roots
from derive.lti.stability import Stability, abscissa_off_axis, classify_poles, is_stable, stability_tolerance
from derive.lti.sampling import split_delay, zoh_delayed

__all__ = ["as_siso", "closed_loop_matrix", "closed_loop_poles", "closed_loop_system", "sort_poles",
           "evalfr", "freqresp", "frequency_points", "response_gain", "sigma_max",
           "bilinear_to_continuous", "hinf_norm", "LoopMargins", "disk_gain_margin", "disk_margin",
           "disk_margin_closed_loop", "disk_phase_margin_deg", "loop_margins", "ss_zpk", "tustin_constant",
           "tustin_roots", "tustin_matrices", "tustin_preimage", "Stability", "classify_poles", "is_stable", "stability_tolerance",
           "abscissa_off_axis", "split_delay", "zoh_delayed"]
