"""The paper's Section 5 examples, Figs. 1-6.

Open choices of the paper are parameters here, with these defaults (README):
Fig. 1 a1 in {0.002, 0.02, 0.2}, normalised time T in seconds; Fig. 2
b_c in {0.1, 0.2, 0.3}; Figs. 3-5 phases of 10 s (about 7.6 strain units at
gamma_dot0, long enough for steady state), Fig. 4 ramp gamma_dot0 dt = 0.5,
Fig. 5 the Fig. 4 path with T11, T22, T33 held and ramp gamma_dot0 dt = 0.75;
Fig. 6 the sliding block (82)-(84) for 1 s from Table 5 as printed.
"""
from __future__ import annotations

import csv
from pathlib import Path

import casadi as ca
import numpy as np

from ..calibrate import TABLE5, simple_shear_L, table5_state
from ..drivers import StrainStep, constant, ramp, run_strain_path
from ..drivers.coupling import sliding_block
from ..drivers.mixed import run_mixed_path
from ..runtime.atomic import atomic_path
from ..runtime.model import Model

__all__ = ["GAMMA_DOT0", "fig1", "fig2", "fig3", "fig4", "fig5", "fig6", "FIGURES", "FIGURE_SECONDS", "load_shared",
           "run_figure"]

GAMMA_DOT0 = TABLE5["gamma_dot0"]


def fig1(model: Model, a1_values=(0.002, 0.02, 0.2), samples=2000, **tolerances):
    """Pure dilatation (59)-(61): J = 1 + 0.1 (cos(pi T) - 1), 0 <= T <= 2, L = (J'/J)/3 I."""
    x0 = np.array([1.0, 1, 1, 1, 0, 0, 0, 0.60])

    def L_of(t):
        J = 1 + 0.1 * (ca.cos(ca.pi * t) - 1)
        rate = -0.1 * ca.pi * ca.sin(ca.pi * t) / J / 3
        return [rate, 0, 0, 0, rate, 0, 0, 0, rate]

    steps = [StrainStep(1.0, L_of, "compression"), StrainStep(1.0, L_of, "expansion")]
    return {a1: run_strain_path(model, x0, steps, model.parameters(a1=a1), samples=samples, **tolerances)
            for a1 in a1_values}


def fig2(model: Model, b_c_values=(0.1, 0.2, 0.3), I=None):
    """phi_c(I) of (26) for several b_c, from the generated law."""
    I = np.logspace(-8, 1, 400) if I is None else np.asarray(I)
    out = {}
    for b in b_c_values:
        out[b] = (I, np.asarray(model.law("phi_c_of_I", I, p=model.parameters(b_c=b))))
    return out


def fig3(model: Model, phase=10.0, samples=4000, **tolerances):
    """Constant-volume jump test L = -g0 -> 0 -> g0 -> g0/2 -> g0, from the mirrored Table 5 state."""
    g0 = GAMMA_DOT0
    rates = [("-g0", -g0), ("0", 0.0), ("+g0", g0), ("g0/2", g0 / 2), ("g0 again", g0)]
    steps = [StrainStep(phase, constant(simple_shear_L(r)), label) for label, r in rates]
    return {"jump": run_strain_path(model, table5_state(mirror=True), steps, samples=samples, **tolerances)}


def _reversal_steps(phase, ramp_strain):
    """-g0 for ``phase`` -> 0 for ``phase`` -> linear ramp to g0 over g0 dt = ramp_strain -> g0 for ``phase``."""
    g0 = GAMMA_DOT0
    dt = ramp_strain / g0
    return [StrainStep(phase, constant(simple_shear_L(-g0)), "-g0"),
            StrainStep(phase, constant(np.zeros(9)), "0"),
            StrainStep(dt, ramp(np.zeros(9), simple_shear_L(g0), 2 * phase, dt), "ramp"),
            StrainStep(phase, constant(simple_shear_L(g0)), "+g0")]


def fig4(model: Model, phase=10.0, ramp_strain=0.5, samples=4000, **tolerances):
    """-g0 -> 0 -> linear ramp to g0 over g0 dt = ramp_strain -> g0, at constant volume."""
    return {"ramp": run_strain_path(model, table5_state(mirror=True), _reversal_steps(phase, ramp_strain),
                                    samples=samples, **tolerances)}


def fig5(model: Model, phase=10.0, ramp_strain=0.75, samples=4000, **tolerances):
    """The Fig. 4 path with T11, T22, T33 held at their initial values (76): D11, D22, D33 are solved."""
    return {"ramp": run_mixed_path(model, table5_state(mirror=True), _reversal_steps(phase, ramp_strain),
                                   held=("T11", "T22", "T33"), samples=samples, **tolerances)}


def fig6(model: Model, duration=1.0, rho_b_over_G_s=0.8e-4, H=0.05, kappa_c=0.002, samples=20000, **tolerances):
    """(82)-(84): a block on the sheared layer, rho_b u'' = -T12, L12 = u'/H, u'(0) = g0 H, Table 5 as printed.

    ``samples`` output points resolve every oscillation (about 60 per second
    with the defaults, so about 300 points per period).
    """
    P = model.parameters(kappa_c=kappa_c)
    rho_b = rho_b_over_G_s * P[model.parameter_names.index("G_s")]
    block = sliding_block(H, rho_b, GAMMA_DOT0 * H)
    steps = [StrainStep(duration, constant(np.zeros(9)), "block")]
    return {"block": run_strain_path(model, table5_state(), steps, p=P, samples=samples, coupling=block,
                                     **tolerances)}


def _write_trajectories(path, curves, curve_name):
    """Every curve into one CSV, which appears whole or not at all."""
    with atomic_path(path) as tmp:
        for k, (name, traj) in enumerate(curves.items()):
            traj.write_csv(tmp, curve=name, curve_name=curve_name, mode="a", header=k == 0)


def _plot(fig, curves, png, G_s):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ncols = 3 if fig == "fig6" else 2
    f, axes = plt.subplots(1, ncols, figsize=(5 * ncols, 4))
    if fig == "fig1":
        for a1, tr in curves.items():
            axes[0].plot(tr.J, tr.columns["p"] / G_s, label=f"a1 = {a1}")
            axes[1].plot(tr.J, tr.x[:, 7], label=f"a1 = {a1}")
        axes[0].set(xlabel="J", ylabel="p / G_s")
        axes[1].set(xlabel="J", ylabel="phi_s")
    elif fig == "fig2":
        for b, (I, phic) in curves.items():
            axes[0].semilogx(I, phic, label=f"b_c = {b}")
        axes[0].set(xlabel="I", ylabel="phi_c")
        axes[1].axis("off")
    elif fig == "fig6":
        tr = curves["block"]
        ax3 = axes[2]
        axes[0].plot(tr.t, tr.columns["u"] * 1e3)
        axes[0].set(xlabel="t [s]", ylabel="u [mm]")
        ratio = tr.columns["T12"] / tr.columns["T12"][0]
        elastic = np.where(tr.columns["Gamma"] == 0, ratio, np.nan)
        axes[1].plot(tr.t, ratio, color="0.7", label="inelastic")
        axes[1].plot(tr.t, elastic, color="k", label="elastic (Gamma = 0)")
        axes[1].set(xlabel="t [s]", ylabel="T12 / T12(0)")
        ax3.plot(tr.t, tr.columns["kappa"])
        ax3.set(xlabel="t [s]", ylabel="kappa")
    else:
        tr = next(iter(curves.values()))
        strain = GAMMA_DOT0 * tr.t
        axes[0].plot(strain, tr.columns["T12"] / tr.columns["p"][0], label="T12 / p0")
        axes[0].plot(strain, tr.columns["p"] / tr.columns["p"][0], label="p / p0")
        axes[0].set(xlabel="gamma_dot0 t")
        axes[1].plot(strain, tr.x[:, 7], label="phi_s")
        axes[1].plot(strain, tr.columns["phi_c"], "--", label="phi_c")
        axes[1].set(xlabel="gamma_dot0 t", ylim=(0.58, 0.645))
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
    f.suptitle(fig)
    f.tight_layout()
    with atomic_path(png) as tmp:
        f.savefig(tmp, dpi=110, format="png")
    plt.close(f)


FIGURES = {"fig1": (fig1, "a1"), "fig2": (fig2, "b_c"), "fig3": (fig3, "curve"), "fig4": (fig4, "curve"),
           "fig5": (fig5, "curve"), "fig6": (fig6, "curve")}

# Seconds per figure in one process (without plots, added by the plot, matplotlib's import of about
# 0.2 s not counted), as measured here with the step libraries compiled and cached: the weights by
# which `symgran paper all` shares the figures between processes.
FIGURE_SECONDS = {"fig1": (0.057, 0.2), "fig2": (0.007, 0.2), "fig3": (0.034, 0.2), "fig4": (0.038, 0.21),
                  "fig5": (0.137, 0.15), "fig6": (0.172, 0.36)}


def load_shared(model: Model):
    """Load what every figure uses once (the compiled kernels and their CasADi externals, when there
    is a compiler): before forking workers, so that each inherits them."""
    from ..drivers.strain_path import externals_for
    externals_for(model, "auto")


def run_figure(fig, out_dir, model_name="granular", plots=True, model: Model | None = None):
    """Run one figure, write its CSV (and plot); ``model`` (else a new ``Model(model_name)``) may be
    shared by several figures, so that its compiled code and built integrators are loaded once."""
    if fig not in FIGURES:
        raise ValueError(f"{fig}: not available; available: {', '.join(FIGURES)}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    model = Model(model_name) if model is None else model
    fn, curve_name = FIGURES[fig]
    csv_path = out_dir / f"{fig}.csv"
    curves = fn(model)                      # a PathError carries the partial history to the caller
    if fig == "fig2":
        with atomic_path(csv_path) as tmp, open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["b_c", "I", "phi_c"])
            for b, (I, phic) in curves.items():
                w.writerows([b, repr(float(i)), repr(float(v))] for i, v in zip(I, phic))
    else:
        _write_trajectories(csv_path, curves, curve_name)
    written = [csv_path]
    if plots:
        png = out_dir / f"{fig}.png"
        _plot(fig, curves, png, model.defaults["G_s"])
        written.append(png)
    return curves, written
