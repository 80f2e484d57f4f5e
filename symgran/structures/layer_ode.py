"""The layer's ODE: every cell's model rates, the nodes' momentum balance and the energy account.

States, in this order: the model's states of each cell (cell 0 at the bottom), the velocities of
the nodes that move freely (1 ... N, or 1 ... N-1 when the top's velocity is prescribed), the top's
displacement u, the energy dissipated per area and the work done on the layer per area (by
gravity and at the top).  With v_0 = 0 and the cells' fixed heights h_i (``vertical = "fixed"``):

    x_i' = f(x_i, L_i),   L_i = e1 (x) e2 (v_{i+1} - v_i)/h_i,
    M_j v_j' = T12_j - T12_{j-1} + M_j g sin(theta)       (T12_N: 0 free, and the block is in M_N),
    u' = v_N,   dissipated' = sum_i h_i D_i,   work' = g sin(theta) sum_j M_j v_j + t_top v_N,

with t_top the traction that keeps a prescribed top moving at v_N (T12 of the top cell less its
half cell's weight along the slope).  Summed by parts, sum_j v_j M_j v_j' = work' - sum_i h_i T:L_i,
and T:L = (rho Sigma)' + D per volume in each cell (the model's energetics): the discrete system
keeps kinetic + stored + dissipated - work constant, to the integrator's error.

The model's functions enter through ``compiled_ode.Recorder`` (the generated C with its Jacobian
blocks, or the SX graph), so the ODE's Jacobian is sparse: each cell's block, and the velocities
of the two nodes beside it.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..drivers.compiled_ode import Recorder, on_sx_graph, oracle
from ..drivers.coupling import L_INDEX

__all__ = ["DRIFT_RATE", "LayerGeometry", "LayerODE", "layer_ode", "node_balance"]

DRIFT_RATE = 10.0           # 1/s: Baumgarte's alpha for the force balance of nodes without inertia


@dataclass(frozen=True)
class LayerGeometry:
    """Masses and heights per area: cells' ``dm`` and ``h`` (N), nodes' ``M`` (N + 1, the bottom's
    unused), and the top's added mass (the block's)."""

    dm: np.ndarray
    h: np.ndarray
    M: np.ndarray               # the mass each node carries (its weight)
    g_along: float              # g sin(theta)
    M_inertia: np.ndarray       # the mass each node accelerates: M, or without the layer's inertia the block's

    @classmethod
    def of(cls, layer, rho0):
        """Equal masses per area from the cells' initial densities rho0 (N) and height H."""
        n = layer.cells
        h = np.full(n, layer.height / n)
        dm = np.asarray(rho0, dtype=float) * h
        M = np.zeros(n + 1)
        M[1:] += 0.5 * dm
        M[:-1] += 0.5 * dm
        M[0] = 0.0
        if layer.top == "block":
            M[-1] += layer.rho_b
        M_inertia = M.copy() if layer.inertia else np.zeros(n + 1)
        if not layer.inertia and layer.top == "block":
            M_inertia[-1] = layer.rho_b
        return cls(dm, h, M, layer.gravity * np.sin(np.radians(layer.slope_deg)), M_inertia)

    def node_heights(self):
        """Heights of the N + 1 nodes above the bottom."""
        return np.concatenate([[0.0], np.cumsum(self.h)])


@dataclass(frozen=True)
class LayerODE:
    """Where each quantity sits in a row, and the integrator over tau in [0, 1].

    A row is the integrator's states (the cells', the velocities of the nodes with inertia, u,
    dissipated, work), then its algebraic states (the velocities of the nodes without inertia,
    with ``inertia = false``).  ``slots[j - 1]``: where node j's velocity sits in a row."""

    n_cells: int
    n_x: int                   # the model's states per cell
    n_diff: int                # the integrator's states
    slots: tuple               # for the free nodes 1 ... n_v
    v_top: float | None        # the prescribed top velocity (None: a state)
    integrator: object         # casadi.Function (x0 - offset, z0, p = [P, delta]) -> xf - offset (, zf)
    offset: np.ndarray
    n_out: int

    @property
    def size(self):
        return self.n_diff + self.n_alg

    @property
    def n_alg(self):
        return sum(1 for k in self.slots if k >= self.n_diff)

    def cells(self, Z):
        """The cells' states (rows, N, n_x) of rows Z (rows, size)."""
        return Z[..., :self.n_cells * self.n_x].reshape(Z.shape[:-1] + (self.n_cells, self.n_x))

    def velocities(self, Z):
        """All N + 1 node velocities (rows, N + 1), the bottom's 0 and a prescribed top's included."""
        v = Z[..., list(self.slots)]
        zero = np.zeros(v.shape[:-1] + (1,))
        parts = [zero, v] + ([np.full(v.shape[:-1] + (1,), self.v_top)] if self.v_top is not None else [])
        return np.concatenate(parts, axis=-1)

    def tail(self, Z):
        """(u, dissipated, work) of rows Z."""
        k = self.n_diff
        return Z[..., k - 3], Z[..., k - 2], Z[..., k - 1]

    def state(self, X, v_nodes, u=0.0, dissipated=0.0, work=0.0):
        """The row from the cells' states X (N, n_x) and the N + 1 node velocities."""
        row = np.zeros(self.size)
        row[:self.n_cells * self.n_x] = np.asarray(X, dtype=float).reshape(-1)
        row[list(self.slots)] = np.asarray(v_nodes, dtype=float)[1:1 + len(self.slots)]
        row[self.n_diff - 3:self.n_diff] = u, dissipated, work
        return row

    def run(self, row, p_full):
        """The rows at the n_out outputs from ``row`` at tau = 0: (n_out, size)."""
        args = {"x0": row[:self.n_diff] - self.offset, "p": p_full}
        if self.n_alg:
            args["z0"] = row[self.n_diff:]
        out = self.integrator(**args)
        xf = np.array(out["xf"]).T + self.offset
        return np.column_stack([xf, np.array(out["zf"]).T]) if self.n_alg else xf


def node_balance(T12, M, M_inertia, g_along, nodes):
    """The momentum balance of each node j in ``nodes``: (T12_j - T12_{j-1} + M_j g sin(theta)) / I_j,
    with nothing above the top cell (a free surface; a block is in M_N) and I_j the node's inertia
    ``M_inertia[j]`` (its v_j'), or 1 without inertia (the force that must vanish)."""
    n = len(T12)
    return [((T12[j] if j < n else 0.0) - T12[j - 1] + M[j] * g_along) / (M_inertia[j] or 1.0) for j in nodes]


def layer_ode(model, layer, geometry: LayerGeometry, externals, n_out, options, alpha=DRIFT_RATE) -> LayerODE:
    """The layer's integrator over tau in [0, 1] (t = tau delta from the chunk's start) with
    ``n_out`` equal outputs; ``externals`` None for the SX graph.

    Without inertia a node's force balance is a constraint on the cells' stresses, not on the
    velocities; held through its rate (index 1, as ``drivers.mixed`` holds a stress),

        d/dt (T12_j - T12_{j-1}) + alpha (T12_j - T12_{j-1} + M_j g sin(theta)) = 0,

    it fixes the node's velocity, an algebraic state of IDAS (alpha: Baumgarte's drift correction).
    """
    n, nx = layer.cells, model.n_x
    prescribed = layer.top == "velocity"
    n_v = n - 1 if prescribed else n
    nodes = range(1, n_v + 1)
    inertial = [j for j in nodes if geometry.M_inertia[j] > 0]
    massless = [j for j in nodes if geometry.M_inertia[j] == 0]
    n_diff = n * nx + len(inertial) + 3
    n_p = len(model.parameter_names)
    tau, ys, ps, delta = ca.SX.sym("tau"), ca.SX.sym("y", n_diff), ca.SX.sym("p", n_p), ca.SX.sym("delta")
    ws = ca.SX.sym("w", len(massless))
    offset = np.zeros(n_diff)
    offset[:n * nx] = np.tile(model.layout.reference(), n)
    xs = ys + ca.DM(offset)
    slot = {j: n * nx + k for k, j in enumerate(inertial)}
    slot.update({j: n_diff + k for k, j in enumerate(massless)})
    row = ca.vertcat(xs, ws)
    v = [ca.SX(0.0)] + [row[slot[j]] for j in nodes] + ([ca.SX(float(layer.v))] if prescribed else [])
    rec = Recorder(externals, nx)
    energetics = list(model.numpy.ENERGETICS_NAMES)
    k12 = list(model.stress_names).index("T12")
    rates, T12, T12_rate, dissipation = [], [], [], 0
    for i in range(n):
        x = xs[i * nx:(i + 1) * nx]
        L = [ca.SX(0.0)] * 9
        L[L_INDEX["L12"]] = (v[i + 1] - v[i]) / geometry.h[i]
        L = ca.vertcat(*L)
        rates.append(rec.rhs_expr(x, L, ps))
        T12.append(rec.stress_expr(x, ps)[k12])
        if massless:
            T12_rate.append(rec.stress_rate_expr(x, L, ps)[k12])
        dissipation += geometry.h[i] * rec.energetics_expr(x, L, ps)[energetics.index("dissipation")]
    M, g = geometry.M, geometry.g_along
    accel = node_balance(T12, M, geometry.M_inertia, g, inertial)
    alg = [a + alpha * b for a, b in zip(node_balance(T12_rate, np.zeros_like(M), geometry.M_inertia, 0.0, massless),
                                         node_balance(T12, M, geometry.M_inertia, g, massless))]
    work = g * sum(M[j] * v[j] for j in range(1, n + 1))
    if prescribed:
        work += (T12[n - 1] - M[n] * g) * v[n]   # the traction that keeps the top at v_N
    ode = ca.vertcat(*rates, *accel, v[n], dissipation, work)
    ode_tau, alg = delta * ode, ca.vertcat(*alg)
    p_full = ca.vertcat(ps, delta)
    if externals is None:
        dae = {"x": ys, "p": p_full, "t": tau, "ode": on_sx_graph(model, rec, ode_tau)}
        if massless:
            dae.update(z=ws, alg=on_sx_graph(model, rec, alg))
    else:
        dae = oracle("layer_ode", rec, tau, ys, p_full, ode_tau, *((ws, alg) if massless else ()))
    grid = np.arange(1, n_out + 1) / n_out
    integ = ca.integrator("layer", "idas" if massless else "cvodes", dae, 0.0, grid, options)
    return LayerODE(n, nx, n_diff, tuple(slot[j] for j in nodes), float(layer.v) if prescribed else None, integ,
                    offset, n_out)
