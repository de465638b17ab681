"""Figures of the report (matplotlib, Agg backend), each reproducing one of the paper's.

Every function writes one PNG atomically and returns its path.  The
time-domain figures show each response twice: as the paper simulates it
(no voltage limit) and on the real vehicle's 15 V supply (|U| <= U_max),
both with the nonlinear CasADi model of :mod:`validate.simulator`.

References
----------
D. T. Vu and T. H. Nguyen, Math. Probl. Eng. 2021, 6693807, Figs. 5, 8, 9,
11, 13, 15–17.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from validate.simulator import simulate  # noqa: E402

__all__ = ["plants_bode_figure", "tilt_response_figure", "singular_values_figure", "identification_figures",
           "UNLIMITED_VOLTAGE"]

#: Stand-in for "no voltage limit" (the paper's Simulink runs): far above any demand.
UNLIMITED_VOLTAGE = 1e12


def _save(fig, path):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=110, metadata={"Software": None})
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except OSError as exc:
        if exc.filename is None:  # a failed write() names no file (a full disk): this one
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def plants_bode_figure(path, derived, printed, omega=None, title=None, reference_label="printed"):
    """Fig. 5: Bode diagrams of the derived plants and of the printed eqs. (36)–(40).

    ``plants_bode_figure(path, {"nominal": ss, ...}, {"nominal": ss, ...})``
    """
    omega = np.logspace(-2, 3, 600) if omega is None else omega
    fig, (ax_m, ax_p) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, name in enumerate(derived):
        for style, table, tag in (("-", derived, "derived"), ("--", printed, reference_label)):
            if name not in table:
                continue
            resp = table[name].frequency_response(omega)
            h = np.asarray(resp.complex).ravel()
            ax_m.semilogx(omega, 20 * np.log10(np.abs(h)), style, color=colors[i % len(colors)],
                          label=f"{name} ({tag})")
            ax_p.semilogx(omega, np.degrees(np.unwrap(np.angle(h))), style, color=colors[i % len(colors)])
    ax_m.set_ylabel("|W(jω)| (dB, rad/V)")
    ax_p.set_ylabel("phase (deg)")
    ax_p.set_xlabel("ω (rad/s)")
    ax_m.legend(fontsize=7, ncol=2)
    ax_m.set_title(title or "Fig. 5: plants of every load case, derived (solid) and printed eqs. (36)-(40) (dashed)",
                   fontsize=9)
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    return _save(fig, path)


def tilt_response_figure(path, title, curves, t_final=20.0, initial_tilt_deg=2.0, U_max=15.0):
    """Tilt, voltage and flywheel speed from an initial tilt, without and with the voltage limit.

    ``tilt_response_figure(path, title, [(label, controller_ss, params), ...])``

    Left column: no voltage limit (as the paper's Simulink runs); right:
    |U| <= ``U_max``.  The flywheel speed row shows slow drifts that the tilt
    hides.  Diverging trajectories are cut where they leave |α| > 30°.
    """
    fig, axes = plt.subplots(3, 2, figsize=(11, 8.5), sharex=True)
    x0 = [np.radians(initial_tilt_deg), 0.0, 0.0]
    for col, limit in enumerate((UNLIMITED_VOLTAGE, U_max)):
        for label, K, params in curves:
            # cut at 30 deg below: a trajectory that has fallen need not be integrated on
            res = simulate(K, x0, t_final, params=params, U_max=limit, stop_fallen=True)
            alpha = np.degrees(res.alpha[0])
            u = res.U[0].copy()
            speed = res.delta_dot[0].copy()
            bad = ~np.isfinite(alpha) | (np.abs(alpha) > 30)
            if bad.any():
                cut = int(np.argmax(bad))
                alpha[cut:] = np.nan
                u[cut:] = np.nan
                speed[cut:] = np.nan
            axes[0, col].plot(res.time, alpha, label=label, lw=1.1)
            axes[1, col].plot(res.time, u, lw=1.1)
            axes[2, col].plot(res.time, speed, lw=1.1)
        axes[0, col].set_title("no voltage limit" if col == 0 else f"|U| <= {U_max:g} V")
        axes[2, col].set_xlabel("t (s)")
    axes[0, 0].set_ylabel("α (deg)")
    axes[1, 0].set_ylabel("U (V)")
    axes[2, 0].set_ylabel("flywheel speed δ̇ (rad/s)")
    axes[1, 0].set_yscale("symlog", linthresh=1.0)
    axes[0, 0].legend(fontsize=7)
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def singular_values_figure(path, series, title=None):
    """Hankel (or method-specific) singular values of the reductions.

    ``singular_values_figure(path, {"balancmr": sv, ...})``
    """
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, sv in series.items():
        sv = np.asarray(sv, float)
        if sv.size:
            ax.semilogy(np.arange(1, sv.size + 1), sv, "o-", label=name, ms=3)
    ax.set_xlabel("index")
    ax.set_ylabel("singular value")
    ax.set_title(title or "Singular values of the reductions of R(s) (eqs. (41)-(42))")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def identification_figures(directory, result):
    """Measured against simulated, one PNG per log of an identification (``identify --figures``).

    ``paths = identification_figures("figs", res)`` for a :class:`derive.identify.IdentificationResult`:
    each logged channel over time, the measurement and the fitted model's output (the simulation
    from the fitted initial state, with the fitted bias), with the fit % in the legend.
    """
    paths = []
    for i, e in enumerate(result.experiments):
        fig, axes = plt.subplots(len(e.channels), 1, figsize=(8, 2.6 * len(e.channels) + 0.6), sharex=True,
                                 squeeze=False)
        for ax, c in zip(axes[:, 0], e.channels):
            y, yh = e.measured[c.channel], e.simulated[c.channel]
            t = e.t[-y.size:]
            ax.plot(t, y, ".", ms=2, color="0.5", label="measured")
            ax.plot(t, yh, "-", lw=1.0, color="C0", label=f"model (fit {c.fit_percent:.1f} %)")
            ax.set_ylabel({"alpha": "alpha [rad]", "delta_dot": "delta_dot [rad/s]"}[c.channel])
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
        axes[-1, 0].set_xlabel("t [s]")
        fig.suptitle(f"{e.role} log: {e.kind} ({Path(e.source).name})", fontsize=10)
        fig.tight_layout()
        paths.append(_save(fig, Path(directory) / f"identify_{i + 1}_{e.kind}.png"))
    return tuple(paths)
