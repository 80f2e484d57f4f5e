"""One PNG per layer run: the velocity profiles at the profile times (beside the steady flow, where
one is given), a space-time map of one profile column (``layer.map``, by default the shear rate
L12), and the energy account."""
from __future__ import annotations

import numpy as np

__all__ = ["plot_layer"]


def plot_layer(result, png, title="", steady=None):
    """``steady``: the steady flow's {"y", "v"} at the cells' centres (``steady_profile.steady_centres``)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    f, (a, b, c) = plt.subplots(1, 3, figsize=(15, 4))
    times, y, v = result.profile_times, result.profiles["y"], result.profiles["v"]
    colours = plt.cm.viridis(np.linspace(0, 1, len(times)))
    for k in range(len(times)):
        a.plot(v[k], y[k], color=colours[k], lw=1)
    if steady is not None:
        a.plot(steady["v"], steady["y"], "k--", lw=1.5, label="steady flow (semi-analytic)")
        a.legend(fontsize=8)
    a.set(xlabel="v1 [m/s]", ylabel="height x2 [m]", title=f"profiles, t = 0 ... {float(times[-1]):.4g} s")
    extent = (float(times[0]), float(times[-1]), 0.0, float(result.series["h"][0]))
    column = result.layer.map
    im = b.imshow(result.profiles[column].T, origin="lower", aspect="auto", extent=extent, interpolation="nearest")
    f.colorbar(im, ax=b, label=column)
    b.set(xlabel="t [s]", ylabel="height x2 [m]", title=f"{column} over time and height")
    s = result.series
    for name in ("kinetic_energy", "stored_energy", "dissipated", "work"):
        c.plot(s["t"], s[name], label=name)
    c.set(xlabel="t [s]", ylabel="per area [J/m^2]", title="energy")
    c.legend(fontsize=8)
    f.suptitle(title)
    f.tight_layout()
    from ..runtime.atomic import atomic_path
    with atomic_path(png) as tmp:
        f.savefig(tmp, dpi=110, format="png")
    plt.close(f)
