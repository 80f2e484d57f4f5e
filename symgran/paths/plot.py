"""One PNG per path run: the panels the model's derivation declares (``PLOTS``) against time."""
from __future__ import annotations

__all__ = ["plot_trajectory", "default_plots"]


def default_plots(model) -> tuple:
    """Panels for a model that declares none: the stress and p, one per scalar state, and L."""
    scalars = tuple((g["name"], (g["name"],)) for g in model.layout.scalars)
    return (("stress [Pa]", ("T11", "T22", "T33", "T12", "p")), *scalars,
            ("velocity gradient [1/s]", ("L11", "L22", "L33", "L12")))


def plot_trajectory(traj, png, title="", plots=None):
    """``plots``: (ylabel, column names) per panel; default the model's ``PLOTS``
    (``default_plots`` when it declares none)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    if plots is None:
        plots = tuple(traj.model.numpy.PLOTS) or default_plots(traj.model)
    ncols = 2 if len(plots) > 1 else 1
    nrows = -(-len(plots) // ncols)
    f, ax = plt.subplots(nrows, ncols, figsize=(5 * ncols, 3.5 * nrows), sharex=True, squeeze=False)
    axes = ax.ravel()
    for a, (ylabel, names) in zip(axes, plots):
        for name in names:
            a.plot(traj.t, traj.columns[name], label=name)
        a.set(ylabel=ylabel)
        a.legend(fontsize=8)
    for a in axes[len(plots):]:
        a.set_visible(False)
    for k, a in enumerate(axes[:len(plots)]):
        if k + ncols >= len(plots):              # the lowest panel of its column
            a.set(xlabel="t [s]")
            a.xaxis.set_tick_params(labelbottom=True)
    f.suptitle(title)
    f.tight_layout()
    from ..runtime.atomic import atomic_path
    with atomic_path(png) as tmp:
        f.savefig(tmp, dpi=110, format="png")
    plt.close(f)
