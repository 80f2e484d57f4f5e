"""One PNG per path run: stresses, solid fraction, volume and the freed or prescribed rates against time."""
from __future__ import annotations

__all__ = ["plot_trajectory"]


def plot_trajectory(traj, png, title=""):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    c = traj.columns
    f, ax = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    for name in ("T11", "T22", "T33", "T12", "p"):
        ax[0, 0].plot(traj.t, c[name], label=name)
    ax[0, 0].set(ylabel="stress [Pa]")
    ax[0, 1].plot(traj.t, c["phi_s"], label="phi_s")
    ax[0, 1].plot(traj.t, c["phi_c"], "--", label="phi_c")
    ax[0, 1].set(ylabel="solid fraction")
    ax[1, 0].plot(traj.t, traj.J, label="J = det F")
    ax[1, 0].plot(traj.t, c["J_se"], label="J_se")
    ax[1, 0].set(xlabel="t [s]", ylabel="volume ratio")
    for name in ("L11", "L22", "L33", "L12"):
        ax[1, 1].plot(traj.t, c[name], label=name)
    ax[1, 1].set(xlabel="t [s]", ylabel="velocity gradient [1/s]")
    for a in ax.ravel():
        a.legend(fontsize=8)
    f.suptitle(title)
    f.tight_layout()
    from ..runtime.atomic import atomic_path
    with atomic_path(png) as tmp:
        f.savefig(tmp, dpi=110, format="png")
    plt.close(f)
