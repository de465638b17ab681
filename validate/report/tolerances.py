"""How far each number of ``results.json`` may move between machines, and the comparison itself.

Two runs of ``flywheel-bike run`` on the same parameter file give byte-identical
``results.json`` on one machine.  On another machine (another BLAS kernel, another
instruction set) the last bits of every floating-point operation may differ, and they grow
through the computation by its conditioning.  What is promised across machines:

* every boolean, verdict, name, key, integer and list length is identical (except the integers
  whose row allows more than :data:`DESIGN_COUNT_RTOL`: counts of work or of cycles on a designed
  controller), and so is every
  text once its numbers are masked (a number at rounding level is printed as such, so no
  text carries a sign that rounding chose);
* every number is within the tolerance of its kind, :data:`TOLERANCES` (the first pattern
  that matches its key path wins; ``*`` matches one key or list index, ``**`` any number):
  relative ``rtol`` of the larger magnitude, or absolute ``atol``, whichever is larger;
  a reduction's singular values that carry a finite ``rounding_level`` (the Zilouchian
  reading: eigenvalues of P Q) agree in sigma^2 within twice its square;
* the matrices of a state-space record (a dict with keys ``A``, ``B``, ``C``, ``D``) are compared
  entry by entry against their row's rtol of the larger of the two matrices' largest entries (or
  the row's own rule, whichever allows more): a realisation is computed by similarity
  transformations whose rounding is bounded in norm, not entry by entry (the own vehicle's bstmr5
  reduction: an entry 0.2274 of a C whose largest is 30464 moved by 2.4e-5 between two BLAS
  kernels, 8e-10 of the norm, while the two controllers' responses agree to 1.8e-8);
* a list of poles (key ``poles``, rows ``[re, im]``) is compared pole by pole, except where poles
  lie within :data:`CLUSTER_RTOL` of each other: such a cluster (a nearly double pair, real or
  complex) is compared by its mean and its spread (the mean squared distance of its members from
  the mean), each within its row's rtol of the cluster's modulus (squared for the spread).  A
  perturbation of size d of the matrix moves the members of a nearly defective cluster by about
  sqrt(d) but its mean by about d (Stewart & Sun, Matrix Perturbation Theory, 1990, ch. V): the
  Youla design's closed loop on the paper's nominal plant has the pair -6.8555 +- 0.1415j, whose
  imaginary part moves by 3.5e-3 relative between two BLAS kernels for a controller that moves
  by 1e-8.

:func:`compare_results` enforces exactly this table; ``bench/bench_kernels.py`` runs it on
``run``'s output under every OpenBLAS kernel of the machine, and the documentation's results.json
reference prints it.

The tolerances are those of the computation behind each kind: the poles and norms of a
given (printed) controller depend on the data through well-conditioned steps (1e-9); a
designed controller (an optimiser's output: fixed-structure search, the front, LMI) is
defined only to its solver's tolerance amplified by the flatness of the optimum
(:data:`derive.lti.rounding.DESIGN_RTOL`, 1e-3), while the worst case that a design
minimises and certifies is held to 1e-4; a recoverable tilt is a bisection result (one
bisection step, 0.01 deg).
"""

from __future__ import annotations

import fnmatch
import math
import re

__all__ = ["TOLERANCES", "CLUSTER_RTOL", "tolerance_for", "compare_results", "mask_numbers"]

#: Integers are identical across machines, except where their row allows more than this relative
#: difference: counts of work or cycles on a designed controller (the proof's cells, the chip's cycles).
DESIGN_COUNT_RTOL = 1e-3

#: (key-path pattern, rtol, atol, kind): first match wins.  A path is the keys and list
#: indices joined by "/", e.g. ``controllers/fixed:2/cases/0/poles/3/0``.
TOLERANCES = (
    ("**/seconds", math.inf, math.inf, "run time: not compared"),
    # where a maximum over the load box is attained: a flat maximum has no well-defined location
    # (the value attained is compared, under its own key)
    ("**/worst_*load_mass_kg", math.inf, math.inf, "location of a maximum: not compared"),
    ("**/worst_*h_b_m", math.inf, math.inf, "location of a maximum: not compared"),
    # the LMI's optimum is a face, not a point: its controller's matrices are not unique (gamma is)
    ("controllers/synth:lmi/controller/**", math.inf, math.inf, "LMI controller realisation: not unique"),
    ("**/timings/**", math.inf, math.inf, "run time: not compared"),
    # recoverable tilts: bisection results, one step of 0.01 deg (validate.recoverable)
    ("**/recover*/**", 1e-3, 0.02, "recoverable tilt: one bisection step"),
    # the smallest recoverable tilt as a fraction of its case's physical limit: one bisection step of
    # 0.01 deg is 0.01/limit of it, 5e-3 for limits down to 2 deg (the paper's smallest is 2.31 deg)
    ("**/min_recoverable_fraction", 1e-3, 5e-3, "recoverable fraction: one bisection step over a limit >= 2 deg"),
    ("**/physical_limit*/**", 1e-4, 0.02, "physical limit: optimal control, IPOPT tol"),
    # where a peak is attained: the location of a flat maximum moves by the square root of
    # the relative change of the function (sqrt(1e-3) ~ 3e-2)
    ("**/S_frequency", 3e-2, 1e-6, "frequency of a peak: sqrt of the design tolerance"),
    # designs: an optimiser's output, its solver tolerance amplified by a flat optimum; the
    # certificate's worst-case figures are what the design minimises and holds (1e-4)
    ("recommended/worst_case/**", 1e-4, 1e-9, "the recommendation's certified worst case"),
    ("pareto_front/points/*/worst_case/**", 1e-4, 1e-9, "the front's certified worst cases"),
    ("recommended/**", 1e-3, 1e-6, "designed controller and its other figures"),
    ("pareto_front/**", 1e-3, 1e-6, "designed controllers of the front"),
    ("sampling_time/options/*/worst_case/**", 1e-4, 1e-9, "each sampling time's certified front point"),
    ("sampling_time/**", 1e-3, 1e-6, "the fronts of the candidate sampling times"),
    ("fixed_structure/**", 1e-3, 1e-6, "fixed-structure designs"),
    ("controllers/fixed:*/**", 1e-3, 1e-6, "fixed-structure designs"),
    ("synthesis/**", 1e-4, 1e-9, "RH-inf designs"),
    ("controllers/synth:*/**", 1e-3, 1e-6, "RH-inf designs and what is measured on them"),
    ("reductions/**", 1e-4, 1e-6, "reductions: singular values, bounds"),
    # the paper's Tables 2-4 against our reductions of R15: distances, poles and zeros measured on those
    # reductions (their zeros are the roots of a reduced controller, defined as the reduction is)
    ("paper/tables/**", 1e-4, 1e-9, "our reductions of R15 against the printed tables"),
    ("controllers/reduced:*/**", 1e-4, 1e-6, "reduced controllers"),
    ("high_order_controller/**", 1e-3, 1e-6, "the RH-inf design the reductions start from"),
    # the proof over the continuous box of the recommended point: its bounds are refined to the proof's
    # own rtol (synth.fixed.box_proof.DEFAULT_RTOL) on a controller defined to 1e-3; its work counts
    # (cells, pieces, evaluations) follow the branch and bound's path, a measure of work like a time
    ("box_proof/cells", math.inf, math.inf, "work of the branch and bound: not compared"),
    ("box_proof/pieces", math.inf, math.inf, "work of the branch and bound: not compared"),
    ("box_proof/evaluations", math.inf, math.inf, "work of the branch and bound: not compared"),
    ("box_proof/**", 1e-2, 1e-9, "bounds of the proof over the box"),
    # the AVR's software floating point takes operand-dependent cycles: the designed controller's
    # coefficients (1e-3) move its worst step by a few cycles of some 3000
    ("computation_delay/recommended_on_chip/**", 1e-2, 1e-6, "cycles of a designed controller's step"),
    ("**", 1e-9, 1e-12, "norms and poles of a given controller, plants, limits"),
)

#: Poles within this relative distance of each other (of the larger modulus) form a cluster.
CLUSTER_RTOL = 0.05

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def mask_numbers(text):
    """``mask_numbers("gamma 2.17 at 3e-4")`` -> ``"gamma # at #"``: the text without its numbers."""
    return _NUMBER.sub("#", text)


def _match(path, pattern):
    parts, pats = path.split("/"), pattern.split("/")

    def rec(i, j):
        if j == len(pats):
            return i == len(parts)
        if pats[j] == "**":
            return any(rec(k, j + 1) for k in range(i, len(parts) + 1))
        return i < len(parts) and fnmatch.fnmatchcase(parts[i], pats[j]) and rec(i + 1, j + 1)

    return rec(0, 0)


def tolerance_for(path):
    """``rtol, atol, kind = tolerance_for("controllers/fixed:2/...")``: the row of :data:`TOLERANCES`."""
    for pattern, rtol, atol, kind in TOLERANCES:
        if _match(path, pattern):
            return rtol, atol, kind
    raise AssertionError("the last pattern matches every path")  # pragma: no cover


def compare_results(a, b, path=""):
    """``problems = compare_results(a, b)``: every difference beyond :data:`TOLERANCES`.

    Each problem is ``(path, what)``; an empty list means the two documents agree.
    """
    out = []
    _compare(a, b, path, out)
    return out


def _singular_values(a, b, path, out):
    """A reduction's singular values: sigma^2 within twice the record's rounding level squared
    (each is computed within it: :func:`derive.lti.rounding.product_eig_bound`), or the table's."""
    rl = max(float(a["rounding_level"]), float(b["rounding_level"]))
    sa, sb = a["singular_values"], b["singular_values"]
    if len(sa) != len(sb):
        out.append((f"{path}/singular_values", f"lengths differ: {len(sa)} != {len(sb)}"))
        return
    rtol, atol, kind = tolerance_for(f"{path}/singular_values/0")
    for i, (x, y) in enumerate(zip(sa, sb)):
        if abs(x * x - y * y) <= 2.0 * rl * rl or abs(x - y) <= max(atol, rtol * max(abs(x), abs(y))):
            continue
        out.append((f"{path}/singular_values/{i}", f"{x!r} != {y!r} (allowed: sigma^2 within 2 x "
                                                   f"{rl:.3g}^2, or rtol {rtol:g}; {kind})"))


def _is_matrix(x):
    return (isinstance(x, list) and all(isinstance(r, list) for r in x) and len({len(r) for r in x}) <= 1
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for r in x for v in r))


def _state_space(a, b):
    return all(k in a and k in b and _is_matrix(a[k]) and _is_matrix(b[k]) for k in "ABCD")


def _matrix(a, b, path, out):
    """A realisation's matrix: each entry within the row's rtol of the larger matrix's largest entry
    (normwise rounding of similarity transformations), or within the row's own rule."""
    if [len(r) for r in a] != [len(r) for r in b]:
        out.append((path, f"shapes differ: {len(a)} rows != {len(b)} rows or their lengths"))
        return
    rtol, atol, kind = tolerance_for(f"{path}/0/0")
    top = max([abs(float(v)) for r in a + b for v in r] or [0.0])
    for i, (ra, rb) in enumerate(zip(a, b)):
        for j, (x, y) in enumerate(zip(ra, rb)):
            x, y = float(x), float(y)
            allowed = max(atol, rtol * max(abs(x), abs(y)), rtol * top)
            if not abs(x - y) <= allowed:
                out.append((f"{path}/{i}/{j}", f"{x!r} != {y!r} (|diff| {abs(x - y):.3g}; allowed {allowed:.3g}: "
                                               f"rtol {rtol:g} of the matrix's largest entry {top:.3g}; {kind})"))


def _is_pole_list(x):
    return isinstance(x, list) and all(isinstance(r, list) and len(r) == 2 and
                                       all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in r)
                                       for r in x)


def _clusters(z):
    """Index groups of the poles ``z`` linked by distance <= CLUSTER_RTOL of the larger modulus, in
    the order of their first member."""
    parent = list(range(len(z)))

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i

    for i in range(len(z)):
        for j in range(i + 1, len(z)):
            if abs(z[i] - z[j]) <= CLUSTER_RTOL * max(abs(z[i]), abs(z[j])):
                parent[root(j)] = root(i)
    groups = {}
    for i in range(len(z)):
        groups.setdefault(root(i), []).append(i)
    return sorted(groups.values(), key=lambda g: g[0])


def _poles(a, b, path, out):
    """A pole list: pole by pole, a cluster by its mean and spread (module docstring)."""
    if len(a) != len(b):
        out.append((path, f"lengths differ: {len(a)} != {len(b)}"))
        return
    za, zb = [complex(*r) for r in a], [complex(*r) for r in b]
    ca, cb = _clusters(za), _clusters(zb)
    if ca != cb:
        out.append((path, f"pole clusters differ: {ca} != {cb}"))
        return
    rtol, atol, kind = tolerance_for(f"{path}/0/0")
    for g in ca:
        if len(g) == 1:
            _compare(a[g[0]], b[g[0]], f"{path}/{g[0]}", out)
            continue
        ma, mb = (sum(z[i] for i in g) / len(g) for z in (za, zb))
        va, vb = (sum(abs(z[i] - m) ** 2 for i in g) / len(g) for z, m in ((za, ma), (zb, mb)))
        scale = max(abs(ma), abs(mb))
        for what, x, y, allowed in (("mean", ma, mb, max(atol, rtol * scale)),
                                    ("spread", va, vb, max(atol, rtol * scale * scale))):
            if not abs(x - y) <= allowed:
                out.append((f"{path}/{g[0]}", f"cluster {g} {what}: {x!r} != {y!r} (|diff| {abs(x - y):.3g}; "
                                               f"allowed {allowed:.3g}: rtol {rtol:g} of the cluster's "
                                               f"modulus; {kind})"))


def _compare(a, b, path, out):
    here = path or "(top)"
    if isinstance(a, dict) and isinstance(b, dict):
        if list(a) != list(b):
            out.append((here, f"keys differ: {sorted(set(a) ^ set(b)) or 'order'}"))
            return
        rounding = ("singular_values" in a and isinstance(a.get("rounding_level"), float)
                    and math.isfinite(a["rounding_level"]) and math.isfinite(b["rounding_level"]))
        realisation = _state_space(a, b)
        for k in a:
            if realisation and k in ("A", "B", "C", "D"):
                _matrix(a[k], b[k], f"{path}/{k}" if path else k, out)
                continue
            if k == "singular_values" and rounding:
                _singular_values(a, b, path, out)
                continue
            if k == "poles" and _is_pole_list(a[k]) and _is_pole_list(b[k]):
                _poles(a[k], b[k], f"{path}/{k}" if path else k, out)
                continue
            _compare(a[k], b[k], f"{path}/{k}" if path else str(k), out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append((here, f"lengths differ: {len(a)} != {len(b)}"))
            return
        for i, (x, y) in enumerate(zip(a, b)):
            _compare(x, y, f"{path}/{i}" if path else str(i), out)
    elif isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
        if a != b:
            out.append((here, f"{a!r} != {b!r}"))
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)):
        rtol, atol, kind = tolerance_for(path)
        if isinstance(a, int) and isinstance(b, int) and not (rtol > DESIGN_COUNT_RTOL):
            if a != b:
                out.append((here, f"integers differ: {a} != {b}"))
            return
        a, b = float(a), float(b)
        if math.isnan(a) and math.isnan(b) or a == b:
            return
        diff = abs(a - b)
        if not diff <= max(atol, rtol * max(abs(a), abs(b))):
            out.append((here, f"{a!r} != {b!r} (|diff| {diff:.3g}; allowed: rtol {rtol:g}, atol {atol:g}, "
                              f"{kind})"))
    elif isinstance(a, str) and isinstance(b, str):
        if mask_numbers(a) != mask_numbers(b):
            out.append((here, f"texts differ beyond their numbers: {a[:200]!r} != {b[:200]!r}"))
    elif type(a) is not type(b):
        out.append((here, f"types differ: {type(a).__name__} != {type(b).__name__}"))
