"""Elastic-viscoplastic solid with a smooth overstress and a saturating hardening variable kappa.

The state is the elastic volume ratio J_e, the unimodular elastic distortion
B̄e (9) and the hardening variable kappa, the elastic limit of gamma_e (33):

    Gamma  = Gamma0 <gamma_e - kappa> / kappa              overstress rate, no yield surface to track
    B̄e'   = L'B̄e + B̄e L'^T - Gamma A_p                    (9), A_p = B̄e - 3/tr(B̄e^-1) I
    kappa' = h Gamma (kappa_inf - kappa)                   saturating hardening (softening above kappa_inf)
    J_e'   = J_e D.I                                        no inelastic volume change

Energy per unit mass, with rho = rho_z/J_e (4), the compressible neo-Hookean
energy of ``maxwell_neo_hookean`` (see its docstring for the volumetric term):

    Sigma = (1/rho_z) [ K (J_e - 1 - ln J_e) + (G/2)(tr B̄e - 3) ].

kappa is absent from the energy, so D = D_d = rho Gamma dSigma/dB̄e : A_p =
G Gamma/(2 J_e) tr A_p >= 0 for Gamma >= 0, whatever kappa does.

Decision (kappa's domain): kappa > 0, the whole domain where Gamma is finite.
kappa' has the sign of kappa_inf - kappa, so kappa moves monotonically from its
initial value towards kappa_inf > 0 and never leaves the interval between them:
kappa > 0 holds for hardening (kappa < kappa_inf) and softening alike, for any
admissible parameters, with no relation between parameters to impose.
"""
import math

import sympy as sp

from symgran.symbolic import ModelBuilder, guards, tensors as t
from symgran.symbolic.states import log_gap, uniform

B_NAMES = ("b11", "b22", "b33", "b12", "b13", "b23")
KAPPA_INITIAL = 0.01          # the annealed elastic limit of gamma_e; an initial condition, not a parameter


def declare_parameters(m: ModelBuilder) -> dict:
    """A soft elastic-viscoplastic solid, in SI units."""
    P = {}
    P["rho_z"] = m.parameter("rho_z", 1000.0, "kg/m^3", lower=0.0, positive=True, source="symgran example",
                             doc="zero-stress density, rho = rho_z/J_e (4)")
    P["G"] = m.parameter("G", 1.0e5, "Pa", lower=0.0, positive=True, source="symgran example",
                         doc="shear modulus")
    P["K"] = m.parameter("K", 3.0e5, "Pa", lower=0.0, positive=True, source="symgran example",
                         doc="bulk modulus at J_e = 1")
    P["Gamma0"] = m.parameter("Gamma0", 100.0, "1/s", lower=0.0, positive=True, source="symgran example",
                              doc="rate of inelastic distortion at an overstress gamma_e = 2 kappa")
    P["kappa_inf"] = m.parameter("kappa_inf", 0.05, "1", lower=0.0, positive=True, source="symgran example",
                                 doc="saturation value of kappa")
    P["h"] = m.parameter("h", 0.2, "1", lower=0.0, lower_open=False, nonnegative=True, source="symgran example",
                         doc="hardening per unit of the integral of Gamma (0: no hardening); the inelastic "
                             "distortion per unit of that integral is about gamma_e, so kappa saturates over "
                             "a shear of a few kappa/h")
    return P


def declare_states(m: ModelBuilder):
    """[J_e, B̄e, kappa]: J_e > 0; B̄e SPD with det 1 (9); kappa > 0.

    Sampling (symgran verify): J_e within 1e-8 .. 50 % below 1 and above 1 (compression and
    expansion); kappa from 1e-6 kappa_inf up to 2 kappa_inf (hardening and softening), a fifth of
    it within two decades of 0; away from the kink gamma_e = kappa: B̄e within about 5 % of I,
    kappa in (0.2, 1.5) kappa_inf, so both sides of the kink are sampled.
    """
    J_e = m.scalar_state(
        "J_e", "elastic volume ratio; = det F from a stress-free start (no inelastic volume change)",
        kinematics="volumetric", lower=0.0, reference=1.0, initial=1.0,
        sample=[log_gap(1.0, 1e-8, 0.5, "below", weight=0.5), log_gap(1.0, 1e-8, 0.5, "above", weight=0.5)],
        smooth=[uniform(0.9, 1.1)])
    B = m.tensor_state("Be_bar", B_NAMES, "elastic distortion Be_bar (9)", smooth_spread=0.03)
    kappa = m.scalar_state(
        "kappa", "hardening variable: the elastic limit of gamma_e", kinematics="internal", lower=0.0,
        initial=KAPPA_INITIAL,
        sample=[log_gap(0.0, "1e-6*kappa_inf", "1e-2*kappa_inf", "above", weight=0.2),
                uniform("1e-2*kappa_inf", "2*kappa_inf", weight=0.8)],
        smooth=[uniform("0.2*kappa_inf", "1.5*kappa_inf")])
    return J_e, B, kappa


def build(name="overstress_hardening", doc=None):
    m = ModelBuilder(name, doc or __doc__.strip().splitlines()[0])
    P = declare_parameters(m)
    J_e, B, kappa = declare_states(m)
    L = m.L
    I3 = t.identity()

    # -- kinematics (1), (2) ------------------------------------------------
    trD = t.trace(t.sym(L))
    Lp = t.dev(L)

    # -- energy and density (4): kappa does not enter the energy --------------
    m.set_energy((P["K"] * (J_e - 1 - sp.log(J_e)) + P["G"] / 2 * (t.trace(B) - 3)) / P["rho_z"])
    m.set_density(P["rho_z"] / J_e)

    # -- elastic rates: J_e' = J_e D.I, (9) with Gamma = 0, kappa fixed ------------
    Bdot_elastic = t.matmul(Lp, B) + t.matmul(B, Lp.T)
    m.set_elastic_rates(J_e=J_e * trD, **dict(zip(B_NAMES, t.symmetric_components(Bdot_elastic))))

    # -- stress (13), derived by the toolkit --------------------------------------
    T = m.stress()
    p = -t.trace(T) / 3

    # -- overstress rate: Gamma = Gamma0 <gamma_e - kappa>/kappa ----------------------
    gamma_e = sp.sqrt(sp.Rational(3, 2)) * guards.frobenius_norm(t.dev(B)) / 2          # (33), g'_e = B'/2
    Gamma = m.define("Gamma", P["Gamma0"] * guards.macaulay(gamma_e - kappa) / kappa, sign="nonnegative",
                     doc="rate of inelastic distortion: the overstress <gamma_e - kappa>/kappa")

    # -- inelastic rates: (9) and the hardening law ------------------------------------
    B_inv = t.inverse_via_adjugate(B)
    A_p = B - 3 / t.trace(B_inv) * I3                                                   # (9)
    Bdot_inelastic = -Gamma * A_p
    inel_B = dict(zip(B_NAMES, t.symmetric_components(Bdot_inelastic)))
    kappa_dot = P["h"] * Gamma * (P["kappa_inf"] - kappa)
    m.set_inelastic_rates(kappa=kappa_dot, **inel_B)
    m.set_distortional_rate(**inel_B)
    D_d = m.dissipation_of(**inel_B)                                                    # (14)

    # -- dissipation certificate: D = D_d >= 0 (Gamma >= 0, tr B tr B^-1 >= 9) ------------
    e, dl = sp.Symbol("e_v", positive=True), sp.Symbol("delta", positive=True)
    compression = ("compression", {J_e: 1 / (1 + e)})        # 0 < J_e < 1
    expansion = ("expansion", {J_e: 1 + dl})                 # J_e > 1
    m.set_certificate(terms={"distortional D_d": D_d}, branches=[[compression, expansion]], margins={},
                      compression=compression, expansion=expansion)

    # -- outputs ----------------------------------------------------------------------------
    m.output("p", p, "Pa", "pressure K (1/J_e - 1) (13)")
    m.output("gamma_e", gamma_e, "1", "elastic distortional strain (33)")
    m.output("g", gamma_e / kappa - 1, "1", "overstress (gamma_e - kappa)/kappa; Gamma = Gamma0 <g>")
    m.output("Gamma", Gamma, "1/s", "rate of inelastic distortion")
    m.output("D_d", D_d, "W/m^3", "distortional dissipation, derived from the energy by (14)")
    m.output("det_Be_minus_1", B.det(method="berkowitz") - 1, "1", "unimodularity defect of Be_bar")

    # -- singular inputs: every generated function and Jacobian must be finite here -----------
    identity = {"b11": 1.0, "b22": 1.0, "b33": 1.0, "b12": 0.0, "b13": 0.0, "b23": 0.0}
    rest = {"J_e": 1.0, **identity, "kappa": KAPPA_INITIAL}
    # a simple shear F = I + s e1 e2 from rest has gamma_e = (s/2) sqrt(s^2 + 3); kappa set to it
    s = 0.05
    on_kink = {"J_e": 1.0, "b11": 1 + s ** 2, "b22": 1.0, "b33": 1.0, "b12": s, "b13": 0.0, "b23": 0.0,
               "kappa": s / 2 * math.sqrt(s ** 2 + 3)}
    isotropic = {"L11": 0.1, "L22": 0.1, "L33": 0.1}
    m.singular_point("rest", rest, doc="Be_bar = I, J_e = 1, L = 0: T = 0, gamma_e = |B'| = 0, Gamma = 0")
    m.singular_point("Be = I with shear", rest, {"L12": 1.0}, doc="B' = 0 (the kink of |B'|) with D' != 0")
    m.singular_point("dilatation from rest", rest, isotropic, doc="D' = 0, D.I > 0")
    m.singular_point("at the overstress kink with shear", on_kink, {"L12": 1.0},
                     doc="gamma_e = kappa (to round-off): the kink of <gamma_e - kappa>")
    m.singular_point("saturated, yielding", {**on_kink, "b12": 2 * s, "b11": 1 + 4 * s ** 2, "kappa": 0.05},
                     {"L12": 1.0}, doc="kappa = kappa_inf: kappa' = 0 while Gamma > 0")

    # -- initial states a path may name -------------------------------------------------------
    m.named_state("rest", rest, doc=f"stress free and annealed: J_e = 1, Be_bar = I, kappa = {KAPPA_INITIAL}")

    # -- what symgran verify must sample ------------------------------------------------------
    m.branch("yielding", "Gamma > 0")
    m.branch("elastic", "gamma_e < kappa")
    m.branch("compression", "J_e < 1")
    m.branch("expansion", "J_e > 1")
    m.branch("hardening while yielding", "Gamma > 0 and kappa < kappa_inf")
    m.branch("softening while yielding", "Gamma > 0 and kappa > kappa_inf")
    m.smooth_where("abs(gamma_e - kappa) > 0.05 * kappa and gamma_e > 1e-6")

    # -- a path's CSV and figure -----------------------------------------------------------------
    m.columns("gamma_e", "g", "Gamma", "D_d", "dissipation", "det_Be_minus_1")
    m.plot("stress [Pa]", "T11", "T22", "T33", "T12", "p")
    m.plot("elastic distortional strain", "gamma_e", "kappa")
    m.plot("rate of inelastic distortion [1/s]", "Gamma")
    m.plot("volume ratio", "J", "J_e")
    m.plot("velocity gradient [1/s]", "L11", "L22", "L33", "L12")
    return m.build()


def model():
    return build()
