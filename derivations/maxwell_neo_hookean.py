"""Compressible neo-Hookean Maxwell fluid in the Eulerian form of (6), (9): elastic volume and distortion.

The state is the elastic volume ratio J_e and the unimodular elastic distortion
B̄e (seven components).  There is no yield: B̄e relaxes towards I at the
constant rate Gamma = 1/tau, with the inelastic direction A_p of (9), so the
model is an upper-convected Maxwell fluid whose spring is neo-Hookean.  There
is no inelastic volume change, so J_e' = J_e tr D and J_e = det F from a
stress-free start.

Energy per unit mass, with rho = rho_z/J_e (4):

    Sigma = (1/rho_z) [ K (J_e - 1 - ln J_e) + (G/2)(tr B̄e - 3) ].

Decision: the volumetric term is K (J_e - 1 - ln J_e), not (K/2)(J_e - 1)^2.
Both are convex in J_e with value and slope 0 at J_e = 1 and bulk modulus K
there, but K (J_e - 1 - ln J_e) (second derivative K/J_e^2 > 0 for every
J_e > 0) grows without bound as J_e -> 0: the pressure p = K (1/J_e - 1) it
gives resists total compression with an unbounded pressure, while
(K/2)(J_e - 1)^2 gives p = K (1 - J_e), which stays below K: a finite pressure
would crush the material to zero volume.

The stress (13) and the distortional dissipation D_d of (14) are derived by the
toolkit: T = K (1 - 1/J_e) I + (G/J_e) B̄e', and
D = D_d = rho Gamma dSigma/dB̄e : A_p = G/(2 tau J_e) tr A_p >= 0 by
tr B̄e tr B̄e^-1 >= 9 (16).
"""
import sympy as sp

from symgran.symbolic import ModelBuilder, guards, tensors as t
from symgran.symbolic.states import log_gap, uniform

B_NAMES = ("b11", "b22", "b33", "b12", "b13", "b23")


def declare_parameters(m: ModelBuilder) -> dict:
    """A soft viscoelastic fluid (a polymer gel), in SI units."""
    P = {}
    P["rho_z"] = m.parameter("rho_z", 1000.0, "kg/m^3", lower=0.0, positive=True, source="symgran example",
                             doc="zero-stress density, rho = rho_z/J_e (4)")
    P["G"] = m.parameter("G", 1.0e4, "Pa", lower=0.0, positive=True, source="symgran example",
                         doc="shear modulus of the neo-Hookean spring")
    P["K"] = m.parameter("K", 5.0e4, "Pa", lower=0.0, positive=True, source="symgran example",
                         doc="bulk modulus at J_e = 1")
    P["tau"] = m.parameter("tau", 1.0, "s", lower=0.0, positive=True, source="symgran example",
                           doc="relaxation time, Gamma = 1/tau")
    return P


def declare_states(m: ModelBuilder):
    """[J_e, B̄e]: J_e > 0; B̄e symmetric positive definite with det B̄e = 1 (9).

    Sampling (symgran verify): J_e within 1e-8 .. 50 % below 1 and 1e-8 .. 100 % above (compression
    and expansion alike); away from kinks (there are none) J_e in (0.8, 1.25).
    """
    J_e = m.scalar_state(
        "J_e", "elastic volume ratio; = det F from a stress-free start (no inelastic volume change)",
        kinematics="volumetric", lower=0.0, reference=1.0, initial=1.0,
        sample=[log_gap(1.0, 1e-8, 0.5, "below", weight=0.5), log_gap(1.0, 1e-8, 1.0, "above", weight=0.5)],
        smooth=[uniform(0.8, 1.25)])
    B = m.tensor_state("Be_bar", B_NAMES, "elastic distortion Be_bar (9)")
    return J_e, B


def build(name="maxwell_neo_hookean", doc=None):
    m = ModelBuilder(name, doc or __doc__.strip().splitlines()[0])
    P = declare_parameters(m)
    J_e, B = declare_states(m)
    L = m.L
    I3 = t.identity()

    # -- kinematics (1), (2) ------------------------------------------------
    trD = t.trace(t.sym(L))
    Lp = t.dev(L)

    # -- energy and density (4) ----------------------------------------------
    m.set_energy((P["K"] * (J_e - 1 - sp.log(J_e)) + P["G"] / 2 * (t.trace(B) - 3)) / P["rho_z"])
    m.set_density(P["rho_z"] / J_e)

    # -- elastic rates: J_e' = J_e D.I, (9) with Gamma = 0 ----------------------
    Bdot_elastic = t.matmul(Lp, B) + t.matmul(B, Lp.T)
    m.set_elastic_rates(J_e=J_e * trD, **dict(zip(B_NAMES, t.symmetric_components(Bdot_elastic))))

    # -- stress (13), derived by the toolkit ------------------------------------
    T = m.stress()
    p = -t.trace(T) / 3

    # -- relaxation of B̄e (9): Gamma = 1/tau, no yield ----------------------------
    Gamma = 1 / P["tau"]
    B_inv = t.inverse_via_adjugate(B)
    A_p = B - 3 / t.trace(B_inv) * I3                                                   # (9)
    Bdot_inelastic = -Gamma * A_p
    inel_B = dict(zip(B_NAMES, t.symmetric_components(Bdot_inelastic)))
    m.set_inelastic_rates(**inel_B)
    m.set_distortional_rate(**inel_B)
    D_d = m.dissipation_of(**inel_B)                                                    # (14)

    # -- dissipation certificate: D = D_d >= 0 by tr B tr B^-1 >= 9 (16) -----------
    e, dl = sp.Symbol("e_v", positive=True), sp.Symbol("delta", positive=True)
    compression = ("compression", {J_e: 1 / (1 + e)})        # 0 < J_e < 1
    expansion = ("expansion", {J_e: 1 + dl})                 # J_e > 1
    m.set_certificate(terms={"distortional D_d": D_d}, branches=[[compression, expansion]], margins={},
                      compression=compression, expansion=expansion)

    # -- outputs ------------------------------------------------------------------------
    gamma_e = sp.sqrt(sp.Rational(3, 2)) * guards.frobenius_norm(t.dev(B)) / 2          # (33), g'_e = B'/2
    m.output("p", p, "Pa", "pressure K (1/J_e - 1) (13)")
    m.output("N1", T[0, 0] - T[1, 1], "Pa", "first normal stress difference T11 - T22")
    m.output("gamma_e", gamma_e, "1", "elastic distortional strain (33)")
    m.output("D_d", D_d, "W/m^3", "distortional dissipation, derived from the energy by (14)")
    m.output("det_Be_minus_1", B.det(method="berkowitz") - 1, "1", "unimodularity defect of Be_bar")

    # -- singular inputs: every generated function and Jacobian must be finite here -------
    identity = {"b11": 1.0, "b22": 1.0, "b33": 1.0, "b12": 0.0, "b13": 0.0, "b23": 0.0}
    g = 0.5                    # an instantaneous simple shear F = I + g e1 e2 from rest: Be_bar = F F^T, det 1
    sheared = {"b11": 1 + g ** 2, "b22": 1.0, "b33": 1.0, "b12": g, "b13": 0.0, "b23": 0.0}
    rest = {"J_e": 1.0, **identity}
    isotropic = {"L11": 0.1, "L22": 0.1, "L33": 0.1}
    m.singular_point("rest", rest, doc="Be_bar = I, J_e = 1, L = 0: T = 0, gamma_e = |B'| = 0")
    m.singular_point("Be = I with shear", rest, {"L12": 1.0}, doc="B' = 0 (the kink of |B'|) with D' != 0")
    m.singular_point("dilatation from rest", rest, isotropic, doc="D' = 0, D.I > 0")
    m.singular_point("compressed, Be = I with compaction", {**rest, "J_e": 0.9}, {k: -v for k, v in isotropic.items()},
                     doc="p > 0, B' = 0, D' = 0")
    m.singular_point("sheared at L = 0", {"J_e": 1.0, **sheared}, doc="relaxation after a shear step")

    # -- initial states a path may name ----------------------------------------------------
    m.named_state("rest", rest, doc="stress free: J_e = 1, Be_bar = I")
    m.named_state("sheared", {"J_e": 1.0, **sheared}, doc=f"after an instantaneous simple shear {g} from rest")

    # -- what symgran verify must sample ---------------------------------------------------
    m.branch("compression", "J_e < 1")
    m.branch("expansion", "J_e > 1")
    m.branch("distorted", "gamma_e > 0.01")
    m.smooth_where("gamma_e > 1e-6")         # |B'| is smooth away from B' = 0

    # -- a path's CSV and figure ---------------------------------------------------------
    m.columns("N1", "gamma_e", "D_d", "dissipation", "det_Be_minus_1")
    m.plot("stress [Pa]", "T11", "T22", "T33", "T12", "p")
    m.plot("first normal stress difference [Pa]", "N1")
    m.plot("elastic distortion", "b11", "b22", "b33", "b12")
    m.plot("volume ratio", "J", "J_e")
    m.plot("velocity gradient [1/s]", "L11", "L22", "L33", "L12")
    return m.build()


def model():
    return build()

