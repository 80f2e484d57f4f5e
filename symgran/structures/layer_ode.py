"""The layer's ODE: every cell's model rates, the nodes' momentum balance and the energy account.

States, in this order (``LayerODE``): the model's states of each cell (cell 0 at the bottom), with
held heights each cell's height ratio J_i, the velocities of the nodes with inertia (in a DAE
their momenta), the top's displacement u, the energy dissipated per area and the work done on
the layer per area (by gravity and at the top); then the algebraic states of a DAE, cell by cell:
with held heights the cell's w (its L22 in a row), and the velocity of the node above it.  With
v_0 = 0 and heights h_i:

    x_i' = f(x_i, L_i),   L_i = e1 (x) e2 (v_{i+1} - v_i)/h_i,
    M_j v_j' = T12_j - T12_{j-1} + M_j g sin(theta)       (T12_N: 0 free, and the block is in M_N),
    u' = v_N,   dissipated' = sum_i h_i D_i,   work' = g sin(theta) sum_j M_j v_j + t_top v_N,

with t_top the traction that moves a prescribed top as prescribed (T12 of the top cell less its
half cell's weight along the slope, plus its inertia M_N v_N').  A prescribed top's velocity is a
state too, driven by the prescription's rate from its value at each piece's start.
Summed by parts, sum_j v_j M_j v_j' = work' - sum_i h_i T:L_i,
and T:L = (rho Sigma)' + D per volume in each cell (the model's energetics): the discrete system
keeps kinetic + stored + dissipated - work constant, to the integrator's error.

The model's functions enter through ``compiled_ode.Recorder`` (the generated C with its Jacobian
blocks, or the SX graph), so the ODE's Jacobian is sparse: each cell's block, and the velocities
of the two nodes beside it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..drivers.compiled_ode import Recorder, on_sx_graph, oracle
from ..drivers.coupling import L_INDEX
from ..drivers.sundials import said
from ..runtime.captured import CapturedStderr
from .layer import top_velocity

__all__ = ["DRIFT_RATE", "L22_of_w", "LayerGeometry", "LayerODE", "layer_ode", "node_balance", "w_of_L22"]

DRIFT_RATE = 10.0           # 1/s: Baumgarte's alpha for the force balance of nodes without inertia
FIRST_TIME = 1e-6           # of a call: where IDAS's solve for consistent algebraic states aims


@dataclass(frozen=True)
class LayerGeometry:
    """Masses and heights per area: cells' ``dm`` and initial heights ``h`` (N), nodes' masses (N + 1,
    the bottom's unused), and gravity along and across the slope."""

    dm: np.ndarray
    h: np.ndarray
    M: np.ndarray               # the mass each node carries, the block's included (its weight along the slope)
    g_along: float              # g sin(theta)
    M_inertia: np.ndarray       # the mass each node accelerates: M, or without the layer's inertia the block's
    M_load: np.ndarray          # the mass whose weight each node lays on the cells below (the block's if weight)
    g_normal: float = 0.0       # g cos(theta)

    @classmethod
    def of(cls, layer, rho0, dm=None):
        """Masses per area from the cells' initial densities rho0 (N), each cell of height H / N;
        or given masses ``dm`` (N), each cell of height dm / rho0."""
        n = layer.cells
        rho0 = np.asarray(rho0, dtype=float)
        if dm is None:
            h = np.full(n, layer.height / n)
            dm = rho0 * h
        else:
            dm = np.asarray(dm, dtype=float)
            h = dm / rho0
        M = np.zeros(n + 1)
        M[1:] += 0.5 * dm
        M[:-1] += 0.5 * dm
        M[0] = 0.0
        M_load = M.copy()
        if layer.top == "block":
            M[-1] += layer.rho_b
            if layer.weight:
                M_load[-1] += layer.rho_b
        M_inertia = M.copy() if layer.inertia else np.zeros(n + 1)
        if not layer.inertia and layer.top == "block":
            M_inertia[-1] = layer.rho_b
        theta = np.radians(layer.slope_deg)
        return cls(dm, h, M, layer.gravity * np.sin(theta), M_inertia, M_load, layer.gravity * np.cos(theta))

    def overburden(self):
        """T22 that each cell holds with ``vertical = "held"``: minus the weight across the slope of
        what lies above its centre (half its own mass, the cells above, a block's if it weighs)."""
        above = np.cumsum(self.M_load[::-1])[::-1]          # above[j] = sum of M_load[j:]
        return -self.g_normal * above[1:]

    def node_heights(self):
        """Heights of the N + 1 nodes above the bottom."""
        return np.concatenate([[0.0], np.cumsum(self.h)])


@dataclass(frozen=True)
class LayerODE:
    """Where each quantity sits in a row, and the integrator over tau in [0, 1].

    A row is the integrator's states -- the cells' model states, with ``vertical = "held"`` the
    cells' height ratios J_i = h_i / h_i(0), the velocities of the nodes with inertia (in a DAE
    their momenta, ``momenta``), a prescribed top's velocity, u, dissipated, work -- then a DAE's
    algebraic states, cell by cell: with ``vertical = "held"`` the cell's freed L22
    (``w_slots``), and the velocity of the node above it.
    ``slots[j - 1]``: where node j's velocity sits in a row.  p = [P, delta, t0, the clock
    (t_start, duration, v_start, v_end), stretch]: the model's parameters, the call's duration
    and start time, the clock of the top's prescription and each held cell's stretch
    (``parameters``).  A row holds each held cell's L22; the integrator's algebraic state is its
    w (``layer_ode``), converted at each call (``run``)."""

    n_cells: int
    n_x: int                   # the model's states per cell
    n_diff: int                # the integrator's states
    slots: tuple               # for the nodes 1 ... N
    integrator: object         # casadi.Function (x0 - offset, z0, p) -> xf - offset (, zf)
    offset: np.ndarray
    n_out: int
    held: bool = False         # vertical = "held": J_i after the cells' states, L22_i last
    n_alg: int = 0
    h0: np.ndarray | None = None
    targets: np.ndarray | None = None     # each cell's T22 with vertical = "held"
    alpha: float = DRIFT_RATE
    model: object = None
    w_slots: tuple = ()        # where each held cell's w (a row: its L22) sits
    momenta: tuple = ()        # a DAE's (slot, node, mass) of each node with inertia: its momentum
    captured: CapturedStderr = field(default_factory=CapturedStderr, repr=False, compare=False)

    @property
    def size(self):
        return self.n_diff + self.n_alg

    def cells(self, Z):
        """The cells' states (rows, N, n_x) of rows Z (rows, size)."""
        return Z[..., :self.n_cells * self.n_x].reshape(Z.shape[:-1] + (self.n_cells, self.n_x))

    def heights(self, Z):
        """The cells' heights (rows, N)."""
        if not self.held:
            return np.broadcast_to(self.h0, Z.shape[:-1] + (self.n_cells,))
        k = self.n_cells * self.n_x
        return self.h0 * Z[..., k:k + self.n_cells]

    def J(self, Z):
        """det F of each cell (rows, N): its height ratio (1 with fixed heights)."""
        return self.heights(Z) / self.h0

    def L22(self, Z):
        """Each cell's L22 (rows, N): the freed rates with ``vertical = "held"``, else 0."""
        if not self.held:
            return np.zeros(Z.shape[:-1] + (self.n_cells,))
        return Z[..., list(self.w_slots)]

    def velocities(self, Z):
        """All N + 1 node velocities (rows, N + 1), the bottom's 0 included."""
        v = Z[..., list(self.slots)]
        return np.concatenate([np.zeros(v.shape[:-1] + (1,)), v], axis=-1)

    @staticmethod
    def parameters(P, duration, t0=0.0, clock=(0.0, 1.0, 0.0, 0.0), stretch=()):
        """p of a call of ``duration`` s from time t0, the top's prescription on ``clock`` (its start
        and duration, and for a table's piece its values there), the held cells' ``stretch``
        (``layer_run.stretch``)."""
        return np.concatenate([P, [duration, t0, *clock], stretch])

    def tail(self, Z):
        """(u, dissipated, work) of rows Z."""
        k = self.n_diff
        return Z[..., k - 3], Z[..., k - 2], Z[..., k - 1]

    def state(self, X, v_nodes, u=0.0, dissipated=0.0, work=0.0):
        """The row from the cells' states X (N, n_x) and the N + 1 node velocities (J = 1, L22 = 0)."""
        row = np.zeros(self.size)
        n = self.n_cells * self.n_x
        row[:n] = np.asarray(X, dtype=float).reshape(-1)
        if self.held:
            row[n:n + self.n_cells] = 1.0
        row[list(self.slots)] = np.asarray(v_nodes, dtype=float)[1:]
        for k, j, mass in self.momenta:
            row[k] = mass * row[self.slots[j - 1]]
        row[self.n_diff - 3:self.n_diff] = u, dissipated, work
        return row

    def run(self, row, p_full):
        """The rows at the n_out outputs from ``row`` at tau = 0: (n_out, size)."""
        args = {"x0": row[:self.n_diff] - self.offset, "p": p_full}
        integrator = self.integrator
        if self.n_alg:
            z0 = np.array(row[self.n_diff:], dtype=float)
            if self.held:        # each held cell's L22 as the integrator's w (a first guess: IDAS solves it)
                at = np.array(self.w_slots) - self.n_diff
                z0[at] = w_of_L22(z0[at], np.asarray(p_full[-self.n_cells:], dtype=float))
            args["z0"] = z0
        captured = self.captured             # IDAS writes its own warnings to stderr: they join its failure
        try:
            with captured:
                out = integrator(**args)
        except RuntimeError as exc:
            chatter = " | ".join(dict.fromkeys(line for line in captured.text.splitlines() if line.strip()))
            raise RuntimeError(said(exc) + (f" (SUNDIALS, in the interval's own time: {chatter})" if chatter
                                            else "")) from exc
        xf = np.array(out["xf"]).T + self.offset
        if not self.n_alg:
            return xf
        zf = np.array(out["zf"]).T
        if self.held:            # w back to L22 = -c
            at = np.array(self.w_slots) - self.n_diff
            zf[:, at] = L22_of_w(zf[:, at], np.asarray(p_full[-self.n_cells:], dtype=float))
        return np.column_stack([xf, zf])


def L22_of_w(w, k, where=np.where):
    """A held cell's L22 from its algebraic state w and stretch k: c = -L22 is w on the dilation
    side and k w on the compaction side (``layer_ode``); ``where``: np.where, or ca.if_else in SX."""
    return -where(w > 0, k * w, w)


def w_of_L22(L22, k):
    """The inverse of ``L22_of_w``: the w of a held cell's L22 at stretch k."""
    c = -np.asarray(L22, dtype=float)
    return np.where(c > 0, c / k, c)


def node_balance(T12, M, M_inertia, g_along, nodes):
    """The momentum balance of each node j in ``nodes``: (T12_j - T12_{j-1} + M_j g sin(theta)) / I_j,
    with nothing above the top cell (a free surface; a block is in M_N) and I_j the node's inertia
    ``M_inertia[j]`` (its v_j'), or 1 without inertia (the force that must vanish)."""
    n = len(T12)
    return [((T12[j] if j < n else 0.0) - T12[j - 1] + M[j] * g_along) / (M_inertia[j] or 1.0) for j in nodes]


def layer_ode(model, layer, geometry: LayerGeometry, externals, n_out, options, alpha=DRIFT_RATE) -> LayerODE:
    """The layer's integrator over tau in [0, 1] (t = t0 + tau delta) with ``n_out`` equal outputs,
    p = [P, delta, t0, the top's clock, and with ``vertical = "held"`` each cell's stretch k_i]
    (``LayerODE.parameters``); ``externals`` None for the SX graph.

    Without inertia a node's force balance is a constraint on the cells' stresses, not on the
    velocities; held through its rate (index 1, as ``drivers.mixed`` holds a stress),

        d/dt (T12_j - T12_{j-1}) + alpha (T12_j - T12_{j-1} + M_j g sin(theta)) = 0,

    it fixes the node's velocity, an algebraic state of IDAS (alpha: Baumgarte's drift correction).
    With ``vertical = "held"`` each cell holds T22 at its overburden the same way, through
    d/dt T22_i + alpha (T22_i - target_i) = 0.  The model's rates have a kink where
    c_i = -L22_i = -D.I changes sign (the <-D.I> of (28)), and the hold's slopes in c_i on the two
    sides differ (by about 2 for the paper's granular model), so that IDAS's Newton iteration,
    with a Jacobian from one side, does not converge on the other.  Its algebraic
    state is w_i instead, with c_i = w_i on the dilation side and c_i = k_i w_i on the
    compaction side, k_i the ratio of the hold's two slopes at the call's start
    (``layer_run.stretch``): in w_i the hold has one slope on both sides.  This is a change of
    variable, not of the model: the model's functions are called at the cell's own L, whatever
    k_i is.
    """
    n, nx = layer.cells, model.n_x
    held = layer.vertical == "held"
    prescribed = layer.top == "velocity"
    free = range(1, n if prescribed else n + 1)          # the nodes whose velocity the balance sets
    inertial = [j for j in free if geometry.M_inertia[j] > 0]
    massless = [j for j in free if geometry.M_inertia[j] == 0]
    n_J = n if held else 0
    n_diff = n * nx + n_J + len(inertial) + prescribed + 3
    n_alg = len(massless) + (n if held else 0)
    # a DAE (IDAS): its algebraic states are each cell's w (held) and the velocity of the node above
    # it, side by side, and a node with inertia carries its momentum as a differential state.  The
    # LU of IDAS's Newton matrix (CSparse, in the states' own order) then eliminates each cell with
    # its neighbours and its cost grows as N; with the velocities among the differential states,
    # before every algebraic one, it fills in as N^2.
    is_dae = n_alg > 0
    if is_dae:
        n_alg += len(inertial)
    n_p = len(model.parameter_names)
    tau, ys, ps, delta = ca.SX.sym("tau"), ca.SX.sym("y", n_diff), ca.SX.sym("p", n_p), ca.SX.sym("delta")
    t0, clock = ca.SX.sym("t0"), ca.SX.sym("clock", 4)
    stretch = ca.SX.sym("stretch", n if held else 0)
    ws = ca.SX.sym("w", n_alg)
    offset = np.zeros(n_diff)
    offset[:n * nx] = np.tile(model.layout.reference(), n)
    offset[n * nx:n * nx + n_J] = 1.0
    xs = ys + ca.DM(offset)
    momentum = {j: n * nx + n_J + k for k, j in enumerate(inertial)}      # a DAE's momenta, else velocities
    slot = {} if is_dae else dict(momentum)
    if prescribed:
        slot[n] = n * nx + n_J + len(inertial)
    w_slot, k = [], n_diff
    if is_dae:
        for i in range(n):                   # cell i's w, then the velocity of node i + 1 (if not prescribed)
            if held:
                w_slot.append(k)
                k += 1
            if i + 1 in free:
                slot[i + 1] = k
                k += 1
    row = ca.vertcat(xs, ws)
    v = [ca.SX(0.0)] + [row[slot[j]] for j in range(1, n + 1)]
    J = [xs[n * nx + i] for i in range(n)] if held else [1.0] * n
    w = [row[k] for k in w_slot]
    L22 = [L22_of_w(w[i], stretch[i], ca.if_else) for i in range(n)] if held else [0.0] * n
    h = [geometry.h[i] * J[i] for i in range(n)]
    rec = Recorder(externals, nx)
    energetics = list(model.numpy.ENERGETICS_NAMES)
    k12, k22 = list(model.stress_names).index("T12"), list(model.stress_names).index("T22")
    targets = geometry.overburden()
    rates, T12, T12_rate, holds, dissipation = [], [], [], [], 0
    for i in range(n):
        x = xs[i * nx:(i + 1) * nx]

        L = [ca.SX(0.0)] * 9
        L[L_INDEX["L12"]] = (v[i + 1] - v[i]) / h[i]
        L[L_INDEX["L22"]] = L22[i]
        L = ca.vertcat(*L)
        rates.append(rec.rhs_expr(x, L, ps))
        T = rec.stress_expr(x, ps)
        T12.append(T[k12])
        if massless or held:
            rate = rec.stress_rate_expr(x, L, ps)
            T12_rate.append(rate[k12])
            if held:
                holds.append(rate[k22] + alpha * (T[k22] - targets[i]))
        dissipation += h[i] * rec.energetics_expr(x, L, ps)[energetics.index("dissipation")]
    M, g = geometry.M, geometry.g_along
    accel = node_balance(T12, M, geometry.M_inertia, g, inertial)
    balance = dict(zip(massless, [a + alpha * b for a, b in zip(
        node_balance(T12_rate, np.zeros_like(M), geometry.M_inertia, 0.0, massless),
        node_balance(T12, M, geometry.M_inertia, g, massless))]))
    if is_dae:        # the momenta's rates; each inertial node's velocity is its momentum over its mass
        accel = [geometry.M_inertia[j] * a for j, a in zip(inertial, accel)]
        balance.update({j: v[j] - xs[momentum[j]] / geometry.M_inertia[j] for j in inertial})
    alg = []
    for i in range(n):                       # in the algebraic states' order
        alg += ([holds[i]] if held else []) + ([balance[i + 1]] if is_dae and i + 1 in free else [])
    work = g * sum(M[j] * v[j] for j in range(1, n + 1))
    top_rate = []
    if prescribed:      # its rate in t, d/dtau / delta, of the prescription on its clock
        t = t0 + tau * delta
        if hasattr(layer.v, "piece"):        # a table: on each piece a ramp from clock[2] to clock[3]
            v_top = clock[2] + (clock[3] - clock[2]) * (t - clock[0]) / clock[1]
        else:
            v_top = top_velocity(layer.v, t, clock[0], clock[1])
        top_rate = [ca.densify(ca.jacobian(ca.SX(v_top), tau)) / delta]
        # the traction that moves the top as prescribed, its inertia included
        work += (T12[n - 1] - M[n] * g + geometry.M_inertia[n] * top_rate[0]) * v[n]
    if held:                                     # the weights' work as the nodes rise: y_j' = sum_{i<j} h_i L22_i
        rise = 0
        for j in range(1, n + 1):
            rise += h[j - 1] * L22[j - 1]
            work -= geometry.g_normal * geometry.M_load[j] * rise
    ode = ca.vertcat(*rates, *[J[i] * L22[i] for i in range(n_J)], *accel, *top_rate, v[n], dissipation, work)
    ode_tau, alg = delta * ode, ca.vertcat(*alg)
    p_full = ca.vertcat(ps, delta, t0, clock, stretch)
    if externals is None:
        dae = {"x": ys, "p": p_full, "t": tau, "ode": on_sx_graph(model, rec, ode_tau)}
        if n_alg:
            dae.update(z=ws, alg=on_sx_graph(model, rec, alg))
    else:
        dae = oracle("layer_ode", rec, tau, ys, p_full, ode_tau, *((ws, alg) if n_alg else ()))
    grid = np.arange(1, n_out + 1) / n_out
    if n_alg:
        # the algebraic states off IDAS's error test, as drivers.mixed has them; IDAS's solve for them
        # at each call's start (its derivatives start at 0) aimed at a first time of 1e-6 of the call,
        # not at its end, where on a long call it stalls (IDA_LINESEARCH_FAIL)
        options = dict(options, suppress_algebraic=True, first_time=FIRST_TIME)
    integ = ca.integrator("layer", "idas" if n_alg else "cvodes", dae, 0.0, grid, options)
    return LayerODE(n, nx, n_diff, tuple(slot[j] for j in range(1, n + 1)), integ, offset, n_out, held, n_alg,
                    geometry.h.copy(), targets, alpha, model, tuple(w_slot),
                    tuple((momentum[j], j, geometry.M_inertia[j]) for j in inertial) if is_dae else ())
