"""Rubin, Ciambella & Nadler: compressible Eulerian elastic-viscoplastic granular model.

The model in tensor form, one law per block, each citing the paper's equation.
The stress (13) and the dissipation D_d of (14) are *derived* by the toolkit
from the energy (18); nothing here is a component equation of Section 5.

``build(distortional_dissipation=...)`` serves the variant
``granular_as_printed``, which uses D_d exactly as printed in (30).
"""
import sympy as sp

from symgran.symbolic import ModelBuilder, guards, tensors as t
from symgran.symbolic.states import log_gap, uniform

DD_DERIVED = "derived from the energy by (14)"
DD_PRINTED = "as printed in (30)"


def declare_parameters(m: ModelBuilder) -> dict:
    """Table 4, in SI units (G_s = 10 kPa -> 1e4 Pa, d = 0.1 mm -> 1e-4 m)."""
    P = {}
    P["rho_sz"] = m.parameter("rho_sz", 2550.0, "kg/m^3", lower=0.0, positive=True, source="Table 4, (4)",
                              doc="zero-stress density of the solid particles")
    P["G_s"] = m.parameter("G_s", 1.0e4, "Pa", lower=0.0, positive=True, source="Table 4, (18)",
                           doc="zero-stress shear modulus")
    P["nu_s"] = m.parameter("nu_s", 1.0 / 3.0, "1", lower=-1.0, upper=0.5, source="Table 4, (19)",
                            doc="zero-stress Poisson's ratio of the particles")
    P["C"] = m.parameter("C", 0.9, "1", lower=0.0, upper=1.0, positive=True, source="Table 4, (32)",
                         doc="overstress constant of the smooth elastic-inelastic transition")
    P["d"] = m.parameter("d", 1.0e-4, "m", lower=0.0, positive=True, source="Table 4, (23)",
                         doc="particle diameter")
    P["I0"] = m.parameter("I0", 0.01285, "1", lower=0.0, positive=True, source="Table 4, (24)",
                          doc="reference inertial number of mu(I)")
    P["zeta1_deg"] = m.parameter("zeta1_deg", 18.9, "deg", lower=0.0, upper=90.0, positive=True,
                                 source="Table 4, (25)", doc="minimum friction angle, mu1 = tan(zeta1)")
    P["zeta2_deg"] = m.parameter("zeta2_deg", 29.0, "deg", lower=0.0, upper=90.0, positive=True,
                                 source="Table 4, (25)", doc="maximum friction angle, mu2 = tan(zeta2)")
    P["phi_J"] = m.parameter("phi_J", 0.64, "1", lower=0.0, upper=1.0, positive=True, source="Table 4, (28)",
                             doc="jamming solid fraction")
    P["a_c"] = m.parameter("a_c", 0.2161, "1", lower=0.0, lower_open=False, nonnegative=True,
                           source="Table 4, (26)", doc="constant of phi_c")
    P["b_c"] = m.parameter("b_c", 0.20, "1", lower=0.0, positive=True, source="Table 4, (26)",
                           doc="exponent of phi_c; > 0 so that I**b_c has a limit as I -> infinity (p = 0)")
    P["kappa_c"] = m.parameter("kappa_c", 1.0e-5, "1", lower=0.0, positive=True, source="Table 4, (51)",
                               doc="elastic limit of jamming; > 0 keeps Gamma (32) finite")
    P["a1"] = m.parameter("a1", 0.02, "1", lower=0.0, lower_open=False, nonnegative=True,
                          source="Table 4, (28)", doc="resistance to compaction")
    P["a2"] = m.parameter("a2", 60.0, "1", lower=0.0, lower_open=False, nonnegative=True,
                          source="Table 4, (28)", doc="rate of phi_s -> phi_c from above (bulking)")
    P["a3"] = m.parameter("a3", 40.0, "1", lower=0.0, lower_open=False, nonnegative=True,
                          source="Table 4, (28)", doc="rate of phi_s -> phi_c from below")
    P["a4"] = m.parameter("a4", 300.0, "s", lower=0.0, lower_open=False, nonnegative=True,
                          source="Table 4, (28)", doc="influence of compaction rate on phi_s -> phi_c")
    P["eps_v_floor"] = m.parameter(
        "eps_v_floor", 1.0e-8, "1", lower=0.0, positive=True, source="symgran (not in the paper)",
        doc="floor under eps_v in the factor a2/sqrt(eps_v) of (28); any value >= 0 keeps D >= 0")
    return P


def declare_states(m: ModelBuilder):
    """The state [J_se, Be_bar (six components), phi_s] with its admissible domain (4), (9), (3).

    Sampling (symgran verify): eps_v = 1 - J_se log-uniform from 1e-7 to 8 %, a quarter expanded
    (J_se up to 1.1); phi_s up to phi_J (1 - 1e-9), a fifth within a decade of phi_J; away from
    kinks (the Jacobian check): compressed by 0.2 % to 3 %, phi_s in (0.3, 0.62).
    """
    J_se = m.scalar_state(
        "J_se", "elastic dilatation of the solid particles (4)", kinematics="volumetric", lower=0.0,
        reference=1.0, initial=1.0, aliases={"eps_v": "1 - eps_v"},
        sample=[log_gap(1.0, 1e-7, 0.08, "below", weight=0.75), uniform(1.0, 1.1, weight=0.25)],
        smooth=[uniform(1 - 3e-2, 1 - 2e-3)])
    B = m.tensor_state("Be_bar", ("b11", "b22", "b33", "b12", "b13", "b23"), "elastic distortion Be_bar (9)")
    phi_s = m.scalar_state(
        "phi_s", "solid volume fraction (3)", kinematics="internal", lower=0.0, upper="phi_J",
        sample=[log_gap("phi_J", "1e-9*phi_J", "1e-1*phi_J", "below", weight=0.2),
                uniform("0.05*phi_J", "0.999*phi_J", weight=0.8)],
        smooth=[uniform(0.3, 0.62)])
    return J_se, B, phi_s


def build(name="granular", distortional_dissipation=DD_DERIVED, doc=None):
    m = ModelBuilder(name, doc or __doc__.strip().splitlines()[0])
    P = declare_parameters(m)
    J_se, B, phi_s = declare_states(m)
    L = m.L
    I3 = t.identity()

    # -- kinematics (1), (2) ------------------------------------------------
    D = t.sym(L)
    trD = t.trace(D)
    Dp = t.dev(D)
    Lp = t.dev(L)

    # -- elastic measures ---------------------------------------------------
    eps_v = guards.macaulay(1 - J_se)                                 # (7)
    alpha1 = t.trace(B)                                               # (10)
    k_s = 2 * (1 + P["nu_s"]) / (3 * (1 - 2 * P["nu_s"]))             # (19)

    # -- energy (18) and density (4) ----------------------------------------
    m.set_energy(P["G_s"] / P["rho_sz"] * (-k_s * (eps_v + sp.log(1 - eps_v)) + (alpha1 - 3) / 2))
    rho = P["rho_sz"] * phi_s / J_se
    m.set_density(rho)

    # -- elastic rates: (6) and (9) with Gamma = 0 and phi_s fixed ----------
    Bdot_elastic = t.matmul(Lp, B) + t.matmul(B, Lp.T)
    m.set_elastic_rates(J_se=J_se * trD, **dict(zip(("b11", "b22", "b33", "b12", "b13", "b23"),
                                                     t.symmetric_components(Bdot_elastic))))

    # -- stress (13), derived by the toolkit --------------------------------
    T = m.stress()
    p = -t.trace(T) / 3

    # -- inertial number (23) -----------------------------------------------
    # Decision: I = q/s with q = sqrt(2)|D'|d and s = sqrt(p/rho).  At p = 0
    # (expanded, J_se >= 1) and D' != 0, I = +infinity; at D' = 0, I = 0.  The
    # laws of I below are rewritten in (q, s) so both limits are exact values.
    norm_Dp = guards.frobenius_norm(Dp)
    q = sp.sqrt(2) * norm_Dp * P["d"]
    s = guards.guarded_sqrt(p / rho)
    I = sp.Piecewise((0, q <= 0), (sp.oo, s <= 0), (q / s, True))

    # -- mu(I*) (40)-(42), with mu_i = tan(zeta_i) (25) ----------------------
    mu1 = sp.tan(P["zeta1_deg"] * sp.pi / 180)
    mu2 = sp.tan(P["zeta2_deg"] * sp.pi / 180)
    I_star_sym = sp.Symbol("I_star", nonnegative=True)
    mu_law = mu1 + (mu2 - mu1) / (1 + P["I0"] / I_star_sym)                      # (42)
    # I* = phi_J/(phi_J - phi_s) I  (40)  = phi_J q / ((phi_J - phi_s) s)
    mu = guards.ratio_law(mu_law, I_star_sym, P["phi_J"] * q, (P["phi_J"] - phi_s) * s, at_zero_numerator=mu1)

    # -- phi_c (26) -----------------------------------------------------------
    I_sym = sp.Symbol("I", nonnegative=True)
    phi_c_law = P["phi_J"] / (1 + P["a_c"] / P["phi_J"] * I_sym ** P["b_c"])     # (26)
    phi_c = m.define("phi_c", guards.ratio_law(phi_c_law, I_sym, q, s, at_zero_numerator=P["phi_J"]),
                     doc="steady-state solid fraction (26)")

    # -- kappa (48)-(51) -----------------------------------------------------
    # gamma_m solves gamma^3 - m gamma^2 - m = 0 (48); (49) is written with
    # m = r^3, r = mu k_s eps_v, so its m^(1/3) becomes r: smooth and free of
    # cancellation as m -> 0 (gamma_m ~ r).
    m_sym = sp.Symbol("m", positive=True)
    root = (108 * m_sym + 8 * m_sym ** 3 + 12 * m_sym * sp.sqrt(81 + 12 * m_sym ** 2)) ** sp.Rational(1, 3)
    gamma_m_of_m = m_sym / 3 + root / 6 + 2 * m_sym ** 2 / (3 * root)                 # (49)
    r_sym = sp.Symbol("r", positive=True)
    gamma_m_of_r = sp.powdenest(sp.factor_terms(gamma_m_of_m.subs(m_sym, r_sym ** 3)), force=True)
    gamma_m = gamma_m_of_r.subs(r_sym, mu * k_s * eps_v)
    kappa_m = sp.sqrt(3) * gamma_m / 2                                                  # (51)
    kappa = guards.floor(kappa_m, P["kappa_c"])                                         # (51)

    # -- Gamma (31)-(33) -------------------------------------------------------
    eps_dot = sp.sqrt(sp.Rational(2, 3)) * norm_Dp                                      # (31)
    Bp = t.dev(B)
    gamma_e = sp.sqrt(sp.Rational(3, 2)) * guards.frobenius_norm(Bp) / 2                # (33), g'_e = B'/2
    # Decision: at B̄e = I, gamma_e = 0 and g = -infinity, so <g> = 0: Gamma is 0
    # throughout gamma_e <= (1 - C) kappa, and the division by gamma_e happens
    # only where gamma_e > (1 - C) kappa_c > 0.
    # <g> = <gamma_e - (1 - C) kappa> / gamma_e, with 1/gamma_e guarded at 0.
    Gamma = m.define("Gamma", 3 * eps_dot / (2 * P["C"] * kappa)
                     * guards.macaulay(gamma_e - (1 - P["C"]) * kappa) * guards.PosPow(gamma_e, -1),
                     sign="nonnegative", doc="rate of inelastic distortion (32)")                 # (32)
    g = sp.Piecewise((-sp.oo, gamma_e <= 0), (1 - (1 - P["C"]) * kappa / gamma_e, True))

    # -- inelastic distortional rate (9) and its dissipation (14) -------------
    B_inv = t.inverse_via_adjugate(B)
    A_p = B - 3 / t.trace(B_inv) * I3                                                   # (9)
    Bdot_inelastic = -Gamma * A_p
    names_B = ("b11", "b22", "b33", "b12", "b13", "b23")
    inel_B = dict(zip(names_B, t.symmetric_components(Bdot_inelastic)))
    if distortional_dissipation == DD_DERIVED:
        D_d = m.dissipation_of(**inel_B)                                                # (14)
    elif distortional_dissipation == DD_PRINTED:
        D_d = phi_s / (1 - eps_v) * Gamma * P["G_s"] * t.trace(A_p)                     # (30) as printed
    else:
        raise ValueError(f"unknown distortional_dissipation {distortional_dissipation!r}")

    # -- solid fraction (28) -----------------------------------------------------
    compaction = guards.macaulay(-trD)
    # Decision: a2/sqrt(eps_v) is singular as eps_v -> 0; eps_v is floored at
    # eps_v_floor there.  The bulking term keeps D >= 0 for any factor >= 0.
    X = m.define("X_bulking", P["a2"] / sp.sqrt(guards.floor(eps_v, P["eps_v_floor"]))
                 * guards.macaulay(phi_s - phi_c), sign="nonnegative", doc="(a2/sqrt(eps_v))<phi_s - phi_c> of (28)")
    phi_rate_over_phi = (
        sp.exp(-P["a1"] * phi_s / (P["phi_J"] - phi_s)) * compaction
        - X / (P["G_s"] * k_s + X * p) * D_d
        + Gamma * (P["a3"] + P["a4"] * compaction) * eps_v * guards.macaulay(phi_c - phi_s)
    )                                                                                    # (28)
    phi_dot = phi_s * phi_rate_over_phi
    m.set_inelastic_rates(J_se=J_se * phi_rate_over_phi, phi_s=phi_dot, **inel_B)     # (6), (9), (28)
    m.set_distortional_rate(**inel_B)

    # -- dissipation certificate (29): D = sum of these terms, each >= 0 ---------
    e, dl = sp.Symbol("e_v", positive=True), sp.Symbol("delta", positive=True)
    c, c0 = sp.Symbol("c", positive=True), sp.Symbol("c0", nonnegative=True)
    mp, m0 = sp.Symbol("m_phi", positive=True), sp.Symbol("m0_phi", nonnegative=True)
    w, u = sp.Symbol("w_phi", positive=True), sp.Symbol("u_nu", positive=True)
    L11, L22, L33 = L[0, 0], L[1, 1], L[2, 2]
    compression = ("compression", {J_se: 1 / (1 + e)})        # J_se = 1 - eps_v, 0 < eps_v = e/(1+e) < 1
    expansion = ("expansion", {J_se: 1 + dl})                 # J_se > 1: eps_v = 0, p = 0
    m.set_certificate(
        terms={
            "compaction p e^(-a1 phi_s/(phi_J - phi_s)) <-D.I>": p * sp.exp(-P["a1"] * phi_s / (P["phi_J"] - phi_s))
            * compaction,
            "distortional G_s k_s/(G_s k_s + X p) D_d": P["G_s"] * k_s / (P["G_s"] * k_s + X * p) * D_d,
            "to phi_c from below Gamma (a3 + a4 <-D.I>) eps_v <phi_c - phi_s> p":
                Gamma * (P["a3"] + P["a4"] * compaction) * eps_v * guards.macaulay(phi_c - phi_s) * p,
        },
        branches=[
            [compression, expansion],
            [("compaction D.I < 0", {L33: -c - L11 - L22}), ("D.I >= 0", {L33: c0 - L11 - L22})],
            [("phi_s > phi_c", {phi_c: phi_s - mp}), ("phi_s <= phi_c", {phi_c: phi_s + m0})],
        ],
        # 0 < phi_s < phi_J and -1 < nu_s < 1/2, written so SymPy's assumptions decide
        margins={phi_s: P["phi_J"] * w / (1 + w), P["nu_s"]: -1 + sp.Rational(3, 2) * u / (1 + u)},
        compression=compression, expansion=expansion,
    )

    # -- outputs and standalone laws ------------------------------------------------
    m.output("p", p, "Pa", "pressure (13)")
    m.output("eps_v", eps_v, "1", "elastic volume compression (7)")
    m.output("I", I, "1", "inertial number (23); +inf at p = 0 with D' != 0")
    m.output("mu", mu, "1", "mu(I*) (42)")
    m.output("phi_c", phi_c, "1", "steady-state solid fraction (26)")
    m.output("gamma_m", gamma_m, "1", "steady-state root of (48)")
    m.output("kappa", kappa, "1", "hardening variable (51)")
    m.output("gamma_e", gamma_e, "1", "elastic distortional strain (33)")
    m.output("g", g, "1", "yield function (32); -inf at Be = I")
    m.output("Gamma", Gamma, "1/s", "rate of inelastic distortion (32)")
    m.output("D_d", D_d, "W/m^3", f"distortional dissipation, {distortional_dissipation}")
    m.output("det_B_minus_1", B.det(method="berkowitz") - 1, "1", "unimodularity defect of Be_bar")
    m.law("mu_of_I_star", {"I_star": (I_star_sym, "1")}, mu_law, "1", "mu(I*) (42)")
    m.law("phi_c_of_I", {"I": (I_sym, "1")}, phi_c_law, "1", "phi_c(I) (26)")
    mu_arg, eps_arg = sp.Symbol("mu_arg", positive=True), sp.Symbol("eps_v_arg", positive=True)
    m.law("gamma_m_of", {"mu": (mu_arg, "1"), "eps_v": (eps_arg, "1")},
          gamma_m_of_r.subs(r_sym, mu_arg * k_s * eps_arg), "1", "gamma_m (48)-(49)")
    m.law("k_s", {}, k_s, "1", "normalised bulk modulus (19)")

    # -- singular inputs: every generated function and Jacobian must be finite here (symgran verify) ----
    # Table 5: the steady simple shear at L12 = gamma_dot0, eps_v(0) of Table 4, det Be_bar = 1.
    g0, eps0, b11, b22, b12 = 0.758618, 6.1147e-3, 1 + 7.09029e-5, 1 - 1.41803e-5, 6.52235e-3
    identity = {"b11": 1.0, "b22": 1.0, "b33": 1.0, "b12": 0.0, "b13": 0.0, "b23": 0.0}
    table5 = {"J_se": 1 - eps0, "b11": b11, "b22": b22, "b33": 1 / (b11 * b22 - b12 ** 2), "b12": b12,
              "b13": 0.0, "b23": 0.0, "phi_s": 0.6}
    rest = {"J_se": 1.0, **identity, "phi_s": 0.6}
    isotropic = {"L11": 0.1, "L22": 0.1, "L33": 0.1}
    m.singular_point("rest", rest, doc="Be_bar = I, J_se = 1, L = 0 (59): p = 0, I = 0/0, gamma_e = 0")
    m.singular_point("dilatation from rest", rest, isotropic,
                     doc="D' = 0, D.I > 0 at the kink J_se = 1 of eps_v (Fig. 1)")
    m.singular_point("Be = I with compaction", {**table5, **identity},
                     {k: -v for k, v in isotropic.items()}, doc="gamma_e = 0 (g = -inf), D' = 0, D.I < 0, p > 0")
    m.singular_point("Be = I with shear", {**table5, **identity}, {"L12": g0},
                     doc="gamma_e = 0 (g = -inf) with I > 0")
    m.singular_point("zero pressure", {**table5, "J_se": 1.0}, {"L12": g0}, doc="J_se = 1: p = 0, I = +inf")
    m.singular_point("Table 5 with compaction", table5, {k: -v for k, v in isotropic.items()},
                     doc="D' = 0 with D.I < 0: I = 0, the Macaulay bracket of compaction active")
    m.singular_point("Table 5 at L = 0", table5, doc="I = 0, phi_c = phi_J (Fig. 3's second phase)")

    # -- initial states a path may name: Table 5 (steady shear at +gamma_dot0) and its mirror ----------
    m.named_state("table5", table5, doc="Table 5, J_se = 1 - eps_v(0), phi_s = 0.6")
    m.named_state("table5_mirrored", {**table5, "b12": -b12}, doc="Table 5 with b12 < 0 (steady shear at -gamma_dot0)")

    # -- what symgran verify must sample: the branches of (28), (32) and (7) ----------------------------
    m.branch("Gamma > 0", "Gamma > 0")
    m.branch("phi_s > phi_c", "phi_s > phi_c")
    m.branch("phi_s < phi_c", "phi_s < phi_c")
    m.branch("compression", "J_se < 1")
    m.branch("expansion", "J_se > 1")
    m.branch("Gamma > 0 and phi_s < phi_c, compressed", "Gamma > 0 and phi_s < phi_c and J_se < 1")
    # margins from every kink: yielding, phi_s away from phi_c, D.I away from 0, kappa above its floor
    m.smooth_where("g > 0.05 and abs(phi_s - phi_c) > 1e-3 and abs(L11 + L22 + L33) > 1e-3 "
                   "and kappa > 1.05 * kappa_c")

    # -- a path's CSV and figure --------------------------------------------------------------------
    m.columns("phi_c", "eps_v", "I", "kappa", "Gamma", "dissipation", "det_B_minus_1")
    m.plot("stress [Pa]", "T11", "T22", "T33", "T12", "p")
    m.plot("solid fraction", "phi_s", "phi_c")
    m.plot("volume ratio", "J", "J_se")
    m.plot("velocity gradient [1/s]", "L11", "L22", "L33", "L12")
    return m.build()


def model():
    return build()
