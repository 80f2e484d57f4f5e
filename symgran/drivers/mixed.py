"""Mixed stress/strain-rate control as an index-1 DAE on CasADi IDAS.

Holding stress quantities frees rates u along directions E_k (``rates.py``):
L = L_prescribed(t) + sum_k u_k E_k.  The unknown rates are algebraic,
defined by the stress-rate condition

    (dT_h/dx)(x) f(x, L(u)) - target_h'(t) + alpha (T_h(x) - target_h(t)) = 0

which is index 1 (T_h(x) - target = 0 alone would be index 2); the alpha term
is Baumgarte drift correction.  This generalises (76)-(81) of the paper to any
pairing; nothing of (77) is typed here: dT/dx and f are generated.

Branches.  When the freed rates change D.I, f has a kink at D.I = 0 (the
<-D.I> of (28)), and Newton inside IDAS stalls on it.  So each step runs on
one branch -- compaction (c = -D.I >= 0) or dilation (c <= 0) -- with the
algebraic condition written through the affine extension of that branch
(``rates.py``), which is smooth.  When c leaves the branch the crossing is
found by bisection and the run continues on the other branch.  At every
branch choice the freed rates are solved and decided by ``solve_rates``; a
state where none exist stops the run with "no velocity gradient satisfies
...", and an IDAS failure on a state where they exist is reported as such.
"""
from __future__ import annotations

import re

import casadi as ca
import numpy as np

from ..runtime.captured import CapturedStderr
from ..runtime.model import Model
from .rates import STRESS_INDEX, FreeDirections, solve_rates, verdict
from . import fold
from .compiled_ode import Recorder, on_sx_graph, oracle
from .step_ode import exact_key, remember
from .strain_path import PathError, externals_for, partial_trajectory, step_grid
from .sundials import said

__all__ = ["mixed_run", "run_mixed_path", "solve_rates", "STRESS_INDEX"]

_BRANCH_NAMES = {1.0: "compaction", -1.0: "dilation", None: "smooth"}


class _Step:
    """One step's DAE structure on each branch, in normalised time t = t_a + tau * delta, tau in [0, 1].

    The DAE is written with placeholders for the model's functions (``compiled_ode.Recorder``),
    then evaluated on the compiled externals (``externals``; its Jacobian assembled from the
    generated blocks, among them d/dx of the stress rate (dT/dx) f) or on the SX graph (None).
    A constant L and the held quantities' values at the start v0 are parameters
    (p_full = [P, t_a, delta, L (9), v0]); each target is a function of (t, v0), so that steps of
    one structure -- the constant rates of Fig. 5, the same path run again with other parameters --
    share one ``_Step`` from the Model's ``built_steps``, and the targets' dependence on the start
    is differentiable (``sensitivity``); a branch's DAE and its integrators are built when the run
    first needs them.
    """

    def __init__(self, model, externals, fd, step, targets, n_params, chunk, alpha, opts):
        n = model.n_x                       # xs: the model's states, J, gamma
        xs, us = ca.SX.sym("x", n + 2), ca.SX.sym("u", len(fd.names))
        ps, ts = ca.SX.sym("p", n_params), ca.SX.sym("t")
        Lc, tc = ca.SX.sym("L_const", 9), ca.SX.sym("held_start", len(fd.names))
        rec = Recorder(externals, model.n_x)
        if step.clock != "global":
            raise ValueError(f"step {step.label!r}: held quantities take L on the global clock (L(t)), not "
                             f"clock = {step.clock!r}")
        Lp = ca.vertcat(*[ca.SX(v) if isinstance(v, (int, float)) else v for v in step.L(ts)])
        target = ca.vertcat(*[ca.SX(0.0) + tg(ts, tc[k]) for k, tg in enumerate(targets)])
        self.L_values = _constant_values(Lp, 9)
        Lp = Lc if self.L_values is not None else Lp
        E = ca.DM(fd.E.T)
        W = ca.DM(fd.weights)
        Th = ca.mtimes(W, rec.stress_expr(xs[:n], ps))
        dtarget = ca.jacobian(target, ts)
        self.n_held = len(fd.names)
        self.volumetric = not np.allclose(fd.trace_weights(), 0.0)
        I3 = ca.DM(np.eye(3).reshape(9))

        def F(L):     # (dT_h/dx) f(x, L) - target_h'
            return ca.mtimes(W, rec.stress_rate_expr(xs[:n], L, ps)) - dtarget

        L = Lp + ca.mtimes(E, us)
        c = -(L[0] + L[4] + L[8])
        f = rec.rhs_expr(xs[:n], L, ps)
        ode = ca.vertcat(f, xs[n] * (L[0] + L[4] + L[8]), L[1])
        drift = alpha * (Th - target)
        self.L_fun = ca.Function("L", [ts, us, Lc], [L])
        self.Lp_fun = ca.Function("Lp", [ts, Lc], [Lp])
        self.target_fun = ca.Function("target", [ts, tc], [target, dtarget])
        self.c_fun = ca.Function("c", [ts, us, Lc], [c])
        self.chunk = chunk
        self._alg = {}
        self.branches = (1.0, -1.0) if self.volumetric else (None,)
        for sigma in self.branches:
            if sigma is None:
                self._alg[sigma] = F(L) + drift
            else:
                L0 = L + c / 3 * I3                           # same D' and spin, D.I = 0
                Ls = L0 - sigma / 3 * I3                      # same D' and spin, c = sigma (1/s)
                F0 = F(L0)
                self._alg[sigma] = F0 + c * sigma * (F(Ls) - F0) + drift   # the branch's affine extension, exact on it
        self.key = ("mixed", "sx" if externals is None else "compiled", tuple(kind for kind, _, _ in rec.calls),
                    tuple(self._alg), exact_key(ode, *self._alg.values(), *(a for _, args, _ in rec.calls for a in args)),
                    chunk, tuple(sorted(opts.items())))
        self._model, self._rec, self._ode = model, rec, ode
        self._symbols = (ts, xs, us, ps, ca.vertcat(ps, ca.SX.sym("t_a"), ca.SX.sym("delta"), Lc, tc))
        self._opts, self._dae, self._built = opts, {}, {}

    def dae(self, sigma):
        """The DAE on the branch sigma in tau (built once)."""
        if sigma not in self._dae:
            ts, xs, us, ps, p_full = self._symbols
            ta, dl, tau = p_full[ps.numel()], p_full[ps.numel() + 1], ca.SX.sym("tau")
            rec = Recorder(self._rec.externals, self._model.n_x)    # this branch's own copy of the calls
            rec.calls = list(self._rec.calls)
            in_tau = rec.substitute(ts, ta + tau * dl)
            ode, alg = dl * in_tau(self._ode), in_tau(self._alg[sigma])
            if rec.externals is None:
                self._dae[sigma] = {"x": xs, "z": us, "p": p_full, "t": tau,
                                    "ode": on_sx_graph(self._model, rec, ode), "alg": on_sx_graph(self._model, rec, alg)}
            else:
                self._dae[sigma] = oracle(f"mixed_{_BRANCH_NAMES[sigma]}", rec, tau, xs, p_full, ode, us, alg)
        return self._dae[sigma]

    def integrator(self, sigma, n_out=1, calc_ic=True):
        """IDAS on the branch sigma over tau in [0, 1] with n_out equally spaced outputs; built once per n_out.

        A run of aligned output points uses ``chunk`` outputs per call and the
        step's last, shorter run one call of its own length: each IDAS call
        restarts the integrator (about 1.5 ms at rtol 1e-12), each build costs 6 ms.
        ``calc_ic = False``: without IDAS's solve for consistent freed rates at the call's
        start, for a start whose rates are already consistent (IDAS's own last output).
        """
        key = (sigma, n_out, calc_ic)
        if key not in self._built:
            grid = np.arange(1, n_out + 1) / n_out
            name = f"mixed_{_BRANCH_NAMES[sigma]}_{n_out}" + ("" if calc_ic else "_given_ic")
            opts = self._opts if calc_ic else dict(self._opts, calc_ic=False)
            self._built[key] = ca.integrator(name, "idas", self.dae(sigma), 0.0, grid, opts)
        return self._built[key]


def _constant_values(e, n):
    """The values of ``e`` (n entries) when it holds no symbol (a constant L), else None."""
    return None if ca.symvar(ca.SX(e)) else np.array(ca.evalf(e), dtype=float).reshape(n)


class _BoundStep:
    """A shared ``_Step`` with this step's constant L and held start values: the calls the run makes."""

    def __init__(self, form: _Step, L_values, held_values):
        self.form = form
        self.Lc = np.zeros(9) if L_values is None else L_values
        self.tc = np.asarray(held_values, dtype=float)
        self.volumetric, self.chunk = form.volumetric, form.chunk

    def p_full(self, P, t_a, delta):
        return np.concatenate([P, [t_a, delta], self.Lc, self.tc])

    def L_fun(self, t, u):
        return self.form.L_fun(t, u, self.Lc)

    def Lp_fun(self, t):
        return self.form.Lp_fun(t, self.Lc)

    def target_fun(self, t):
        return self.form.target_fun(t, self.tc)

    def c_fun(self, t, u):
        return self.form.c_fun(t, u, self.Lc)

    def integrator(self, sigma, n_out=1, calc_ic=True):
        return self.form.integrator(sigma, n_out, calc_ic)


def _shared_step(model, held_values, *args) -> _BoundStep:
    """The step's ``_Step``, from the Model's ``built_steps`` when one of its structure was built."""
    form = _Step(model, *args)
    return _BoundStep(remember(model, form.key, lambda: form), form.L_values, held_values)


def run_mixed_path(model: Model, x0, steps, held=("T11", "T22", "T33"), **options):
    """Integrate steps whose L is prescribed except for the rates freed by the held quantities.

    ``held`` names stress components (``T11`` ... ``T23``) or ``p``; each frees
    its default direction (D_ij, or I/3 for ``p``) unless ``directions`` gives
    one 3x3 direction per held quantity.  ``targets`` maps a held name to a
    function ``(t, v0)`` of time and of its value v0 at the start (CasADi-compatible) for a
    ramped stress; the others are held at v0.  ``held_values``: the held quantities' v0
    (default: their values at x0; a path that runs a step in pieces passes the step's).
    Raises :class:`PathError`, with the history
    so far in ``.partial``, when no velocity gradient satisfies the held
    quantities or when IDAS fails.  ``t0``, ``J0`` and ``gamma0`` continue a
    path (start time, det F and ∫L12 dt).  ``rtol`` defaults tighter than for
    strain paths: the freed rates are excluded from IDAS's error test
    (``suppress_algebraic``), and the held stresses stay on target to about
    1e-10 relative with rtol = 1e-12.  Each IDAS call covers ``chunk`` output
    points, at each of which the branch is checked; a call restarts IDAS, so
    a larger chunk is faster (Fig. 5: 0.47 s at 40, 0.28 s at 200) and a
    branch switch discards at most one chunk of integration.  ``graph`` is as
    for :func:`run_strain_path`: what IDAS evaluates.  ``first_step``: the number of the
    first step in messages (a path's own numbering when it runs its steps one at a time);
    ``step_names``: what messages call each step instead (a path runner that names the step
    itself passes "this step").
    """
    return mixed_run(model, x0, steps, held, **options).trajectory()


def mixed_run(model: Model, x0, steps, held=("T11", "T22", "T33"), p=None, directions=None, targets=None,
              rtol=1e-12, atol=1e-12, samples=2000, alpha=10.0, max_num_steps=200_000, chunk=200,
              t0=0.0, J0=1.0, gamma0=0.0, graph="auto", first_step=1, step_names=None, held_values=None):
    """:func:`run_mixed_path`'s run itself: its trajectory, and how it got there (``_Run.segments``:
    where each branch began; ``_Run.followed``: whether a step was followed in arc length)."""
    P = model.parameters() if p is None else model.check_parameters(p)
    x0 = model.check_state(x0, P)[0] if np.ndim(x0) == 2 else model.check_state(x0, P)
    fd = FreeDirections.for_held(held, model.stress_names, directions)
    targets = dict(targets or {})
    unknown = set(targets) - set(fd.names)
    if unknown:
        raise ValueError(f"targets given for {sorted(unknown)}, which are not held ({', '.join(fd.names)})")
    v0 = fd.weights @ np.asarray(model.numpy.stress(x0, P)) if held_values is None else \
        np.asarray(held_values, dtype=float).reshape(len(fd.names))
    target_fns = [targets.get(h, _hold) for h in fd.names]
    externals = externals_for(model, graph)
    opts = {"abstol": atol, "reltol": rtol, "max_num_steps": int(max_num_steps), "suppress_algebraic": True,
            "disable_internal_warnings": True,        # SUNDIALS' warnings: in the failure report, not raw
            "show_eval_warnings": False}
    total = sum(s.duration for s in steps)
    run = _Run(model, P, fd, rtol, atol, first_step, step_names)
    run.record(t0, np.concatenate([x0, [J0, gamma0]]), None, -1)
    run.form_arguments = (v0, fd, target_fns, len(P), chunk, alpha, opts)
    state, u = run.X[-1][0], None
    t = float(t0)
    for k, step in enumerate(steps):
        dae = run.bound_step(step, externals)
        grid = step_grid(step, total, samples, t)
        state, u, t = run.step(k, step, dae, grid, state, u, t)
    return run


def _hold(t, v0):
    """The target of a held quantity without one: its value at the start."""
    return v0


_SUNDIALS_TIME = re.compile(r"\b(t|h|t0|tn|tout|tret) = ([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)")


def _in_seconds(text, t_a, delta):
    """SUNDIALS' words with its times in seconds: IDAS runs in tau = (t - t_a) / delta, so its
    "t = 0.946" is t_a + 0.946 delta and its step "h = 1e-14" is 1e-14 delta."""
    def convert(found):
        name, value = found.group(1), float(found.group(2))
        seconds = value * delta if name == "h" else t_a + value * delta
        return f"{name} = {seconds!r} s"
    return _SUNDIALS_TIME.sub(convert, text)


class _Run:
    """Accumulates output and carries one step's branch logic."""

    def __init__(self, model, P, fd, rtol, atol, first_step=1, step_names=None):
        self.model, self.P, self.fd, self.first_step = model, P, fd, first_step
        self.step_names = step_names
        self.rtol, self.atol = rtol, atol
        self.T, self.X, self.L, self.S = [], [], [], []
        self.branch_switches = []
        self.segments = []          # (step k, branch, t, state, freed rates) where each branch run began
        self.followed = False       # a step was followed in arc length (fold.follow), not by IDAS alone
        self.captured = CapturedStderr()

    def bound_step(self, step, externals):
        """``step``'s DAE on ``externals`` (None: the SX graph), with this run's held values."""
        v0, fd, target_fns, n_p, chunk, alpha, opts = self.form_arguments
        return _shared_step(self.model, v0, externals, fd, step, target_fns, n_p, chunk, alpha, opts)

    @property
    def integrator_options(self):
        return self.form_arguments[-1]

    def named(self, k, step):
        """Step k as messages call it: "step N (label)", or the caller's own name for it."""
        if self.step_names is not None:
            return self.step_names[k]
        return f"step {self.first_step + k} ({step.label or 'unnamed'})"

    def record(self, t, x, L, k):
        self.T.append(np.atleast_1d(t))
        self.X.append(np.atleast_2d(x))
        self.L.append(np.zeros((1, 9)) if L is None else np.atleast_2d(L))
        self.S.append(np.full(len(np.atleast_1d(t)), max(k, 0)))

    def trajectory(self):
        return partial_trajectory(self.model, self.P, self.T, self.X, self.L, self.S)

    def fail(self, message):
        return PathError(message, self.trajectory())

    def _c_tol(self, u):
        return 10 * (self.atol + self.rtol * (0.0 if u is None else float(np.max(np.abs(u)))))

    def solve(self, dae, t, x, u_guess):
        Lp = np.array(dae.Lp_fun(t)).ravel()
        _, rate = dae.target_fun(t)
        return solve_rates(self.model, x[:self.model.n_x], Lp, self.fd.names, self.P, u_guess=u_guess,
                           directions=self.fd.E, target_rate=np.array(rate).ravel())

    def _decide(self, k, step, dae, t, x, u_guess, probe):
        """Freed rates and branch at (t, x), looking ``probe`` ahead to choose the branch at a kink."""
        sol = self.solve(dae, t, x, u_guess)
        if not sol.ok:
            raise self._unsolved(k, step, t, x, sol)
        sigma = None
        if dae.volumetric:
            ahead = self.solve(dae, t + probe, x, sol.u)
            u_dir = ahead.u if ahead.ok else sol.u
            c = float(dae.c_fun(t + probe if ahead.ok else t, u_dir))
            sigma = -1.0 if c < -self._c_tol(u_dir) else 1.0
        return sol.u, sigma

    def _unsolved(self, k, step, t, x, sol):
        return self.fail(verdict(sol, f"in {self.named(k, step)} at t = {float(t)!r}, "
                                      f"state {x[:self.model.n_x].tolist()}"))

    def step(self, k, step, dae, grid, x, u, t):
        dt_out = grid[1] - grid[0] if len(grid) > 1 else grid[0] - t
        probe = 1e-3 * dt_out
        first = len(self.T) == 1
        if first:       # the initial row: its prescribed L, kept if no freed rates exist there
            self.L[0] = np.array(dae.Lp_fun(t)).reshape(1, 9)
        u, sigma = self._decide(k, step, dae, t, x, u, probe)
        if first:       # ... and with the freed rates once they are known
            self.L[0] = np.array(dae.L_fun(t, u)).reshape(1, 9)
        self.segments.append((k, sigma, float(t), np.array(x), np.array(u)))
        pending = list(grid)
        z = u
        stalled = 0
        singles = 0          # outputs to integrate one call each: those of a chunk IDAS failed on
        while pending:
            aligned = abs((pending[0] - t) - dt_out) <= 1e-9 * max(dt_out, 1e-300)
            n = min(dae.chunk, len(pending)) if aligned and not singles else 1
            ts, delta = np.array(pending[:n]), pending[n - 1] - t
            try:
                X, Z = self._integrate(dae, sigma, n, t, x, z, delta)
            except RuntimeError as exc:
                if n > 1:            # IDAS gives nothing of a failed call: keep the outputs before the failure
                    singles = n
                    continue
                if not fold.applies(self.fd, sigma):
                    raise self._idas_failure(k, step, dae, sigma, t, x, z, delta, exc) from exc
                # an isotropic freed rate: IDAS fails where the margin of the held condition nears zero, so
                # the step is followed in arc length from the last output, through the near-fold or to a fold
                self.followed = True
                out = self._follow(k, step, dae, sigma, t, x, z, pending, exc)
                del pending[:len(out.t)]
                t, x, z = out.t_stop, out.x_stop, out.u_stop
                if out.reason == "branch":
                    self.branch_switches.append((float(t), _BRANCH_NAMES[sigma], _BRANCH_NAMES[-sigma]))
                    z, _ = self._decide(k, step, dae, t, x, z, probe)
                    sigma = -sigma
                    self.segments.append((k, sigma, float(t), np.array(x), np.array(z)))
                continue
            singles = max(singles - 1, 0)
            cs = np.array(dae.c_fun(ts.reshape(1, -1), Z.T)).ravel() if sigma is not None else None
            bad = np.flatnonzero(sigma * cs < -self._c_tol(Z[-1])) if sigma is not None else []
            if len(bad):
                j = int(bad[0])
                t_prev = t if j == 0 else ts[j - 1]
                x_prev, z_prev = (x, z) if j == 0 else (X[j - 1], Z[j - 1])
                self._accept(dae, k, ts[:j], X[:j], Z[:j])
                del pending[:j]
                t_new, x, z = self._crossing(k, step, dae, sigma, t_prev, x_prev,
                                             z_prev, ts[j] - t_prev)
                stalled = stalled + 1 if t_new <= t_prev else 0
                if stalled > 2:
                    raise self.fail(f"branch switching at D.I = 0 makes no progress in "
                                    f"{self.named(k, step)} at t = {float(t_new)!r}, state "
                                    f"{x[:self.model.n_x].tolist()}: "
                                    f"D.I changes sign within the integration tolerance; tighten rtol")
                self.branch_switches.append((float(t_new), _BRANCH_NAMES[sigma], _BRANCH_NAMES[-sigma]))
                t = t_new
                # c leaves the branch sigma here, so the run continues on the other one; the solve
                # only confirms that freed rates exist at the switch
                z, _ = self._decide(k, step, dae, t, x, z, probe)
                sigma = -sigma
                self.segments.append((k, sigma, float(t), np.array(x), np.array(z)))
                continue
            self._accept(dae, k, ts, X, Z)
            del pending[:len(ts)]
            t, x, z = ts[-1], X[-1], Z[-1]
        return x, z, t

    def _accept(self, dae, k, ts, X, Z):
        if len(ts):
            self.record(ts, X, np.array(dae.L_fun(np.reshape(ts, (1, -1)), Z.T)).T.reshape(-1, 9), k)

    def _integrate(self, dae, sigma, n, t, x, z, delta):
        """(states, freed rates) at the n outputs of one IDAS call; IDAS's failure raises RuntimeError,
        with what SUNDIALS wrote to stderr appended (captured, never printed raw).

        The freed rates given at a call's start are consistent (IDAS's own last output, or a rate
        solve), and IDAS's solve for them (IDACalcIC) can still fail, its line search stalling on
        a residual already at round-off; the call is then made again without that solve."""
        try:
            return self._call(dae.integrator(sigma, n), dae, t, x, z, delta)
        except RuntimeError as exc:
            if "IDACalcIC" not in str(exc):
                raise
            return self._call(dae.integrator(sigma, n, calc_ic=False), dae, t, x, z, delta)

    def _call(self, integ, dae, t, x, z, delta):
        try:
            with self.captured:
                sol = integ(x0=x, z0=z, p=dae.p_full(self.P, t, delta))
        except RuntimeError as exc:
            chatter = " | ".join(dict.fromkeys(line for line in self.captured.text.splitlines() if line.strip()))
            chatter = _in_seconds(chatter, t, delta)
            raise RuntimeError(said(exc) + (f" (SUNDIALS: {chatter})" if chatter else "")) from exc
        return np.array(sol["xf"]).T, np.array(sol["zf"]).T

    def _crossing(self, k, step, dae, sigma, t0, x0, z0, width):
        """Bisect for the time where c = -D.I leaves the branch sigma; return (t, x, u) there."""
        lo, hi = 0.0, width
        x_lo, z_lo = x0, z0
        for _ in range(60):
            if hi - lo <= 1e-12 * max(1.0, abs(t0)):
                break
            mid = 0.5 * (lo + hi)
            try:
                X, Z = self._integrate(dae, sigma, 1, t0, x0, z0, mid)
            except RuntimeError as exc:
                raise self._idas_failure(k, step, dae, sigma, t0, x0, z0, mid, exc) from exc
            if sigma * float(dae.c_fun(t0 + mid, Z[-1])) < -self._c_tol(Z[-1]):
                hi = mid
            else:
                lo, x_lo, z_lo = mid, X[-1], Z[-1]
        return t0 + lo, x_lo, z_lo

    def _reach(self, dae, sigma, t, x, z, delta, k):
        """(t, x, u) of the last state IDAS reaches from (t, x) in ``delta`` (bisected; recorded)."""
        lo, x_lo, z_lo = 0.0, x, z
        width = delta
        for _ in range(30):
            width /= 2
            try:
                X, Z = self._integrate(dae, sigma, 1, t + lo, x_lo, z_lo, width)
            except RuntimeError:
                continue
            lo += width
            x_lo, z_lo = X[-1], Z[-1]
        if lo > 0:
            self.record(t + lo, x_lo, np.array(dae.L_fun(t + lo, z_lo)).reshape(1, 9), k)
        return t + lo, x_lo, z_lo

    def _follow(self, k, step, dae, sigma, t, x, z, pending, exc):
        """The held quantities followed in arc length from (t, x), freed rates z, over the ``pending``
        outputs (``fold.follow``); its rows are recorded, and a fold stops the run with its time."""
        where = f"in {self.named(k, step)}"
        out = fold.follow(self.model, self.P, self.fd, lambda s: np.array(dae.Lp_fun(s)).ravel(),
                          dae.target_fun, sigma, t, x, np.array(pending), rtol=max(self.rtol, 1e-10), u0=z)
        if len(out.t):
            self.record(out.t, out.x, out.L, k)
        held = ", ".join(self.fd.names)
        if out.reason == "failed":
            raise self.fail(f"IDAS failed {where} on the {_BRANCH_NAMES[sigma]} branch after t = {float(t)!r}, "
                            f"and so did following the held {held} in arc length ({out.message}); IDAS: "
                            f"{said(exc)}")
        if out.reason == "fold":
            state = out.x_stop[:self.model.n_x].tolist()
            why = (f"two solutions of the held condition merge there (D.I = {-out.c_stop:.6g} 1/s) and "
                   f"the followed solution ends" if out.merge else
                   f"the held condition's slope in D.I (its solvability margin) crosses zero there, where the "
                   f"freed rate diverges (D.I = {-out.c_stop:.6g} 1/s at the last evaluation)")
            raise self.fail(f"no velocity gradient satisfies the held {held} beyond t = {out.t_stop!r} {where}, "
                            f"state {state}: {why}; followed in arc length from t = {float(t)!r}, where IDAS "
                            f"stopped")
        return out

    def _idas_failure(self, k, step, dae, sigma, t, x, z, delta, exc):
        """Locate the last state IDAS reaches before failing, and decide solvability there."""
        t_f, x_lo, z_lo = self._reach(dae, sigma, t, x, z, delta, k)
        sol = self.solve(dae, t_f, x_lo, z_lo)
        if not sol.ok:
            return self._unsolved(k, step, t_f, x_lo, sol)
        return self.fail(f"IDAS failed in {self.named(k, step)} on the {_BRANCH_NAMES[sigma]} branch "
                         f"after t = {float(t_f)!r}, state {x_lo[:self.model.n_x].tolist()}, where freed rates "
                         f"exist (u = {sol.u.tolist()}; {sol.describe()}); IDAS: {said(exc)}")
