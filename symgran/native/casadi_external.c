/*
 * The generated kernels as CasADi external functions, for the graphs that CVODES integrates.
 *
 * Not model code: the model enters through the generated kernels that the including
 * translation unit names with SG_RHS, SG_RHS_JAC, SG_RHS_JAC_P, SG_STRESS, SG_STRESS_JAC,
 * SG_STRESS_JAC_P, SG_STRESS_RATE, SG_STRESS_RATE_JAC, SG_ENERGETICS and SG_ENERGETICS_JAC, with
 * SG_NP parameters, SG_NX states (from the generated metadata) and SG_EXT(name) the exported name
 * (symgran.runtime.c_library concatenates generated/<model>_c.c, those defines and this file).
 *
 * Each function follows CasADi's external C API (casadi.external): name(arg, res, iw, w, mem),
 * name_n_in, name_n_out, name_sparsity_in/out, name_name_in/out, name_work.  All inputs and
 * outputs are dense; CasADi stores matrices column-major, the kernels write row-major, so the
 * Jacobian blocks are transposed here.  No function declares derivatives: the graphs that call
 * them (symgran.drivers.compiled_ode) assemble their Jacobians from the *_jac functions, and
 * CasADi refuses, naming the function, any derivative beyond those.
 *
 *   ext_rhs(x[NX], L[9], p)       -> f[NX]                     (6), (9), (28)
 *   ext_rhs_jac(x, L, p)          -> df/dx[NXxNX], df/dL[NXx9]
 *   ext_rhs_jac_p(x, L, p)        -> df/dp[NXxNP]
 *   ext_stress(x, p)              -> T[6]                       (13)/(20)
 *   ext_stress_jac(x, p)          -> dT/dx[6xNX]
 *   ext_stress_jac_p(x, p)        -> dT/dp[6xNP]
 *   ext_energetics(x, L, p)       -> e = [T.D, rho dSigma/dt, D][3]  (11)/(14)
 *   ext_energetics_jac(x, L, p)   -> de/dx[3xNX], de/dL[3x9], de/dp[3xNP]
 *   ext_stress_rate(x, L, p)      -> (dT/dx) f [6]               (mixed control's condition)
 *   ext_stress_rate_jac(x, L, p)  -> its d/dx[6xNX], d/dL[6x9], d/dp[6xNP]
 *   ext_parts(x, L, p)            -> f, T, e                    (a coupled step's three, at once)
 *   ext_parts_jac(x, L, p)        -> f_x, f_L, f_p, T_x, T_p, e_x, e_L, e_p
 */

typedef long long int sg_casadi_int;

static const sg_casadi_int sg_s_x[3] = {SG_NX, 1, 1}, sg_s_L[3] = {9, 1, 1}, sg_s_p[3] = {SG_NP, 1, 1};
static const sg_casadi_int sg_s_f[3] = {SG_NX, 1, 1}, sg_s_fx[3] = {SG_NX, SG_NX, 1},
                            sg_s_fL[3] = {SG_NX, 9, 1};
static const sg_casadi_int sg_s_fp[3] = {SG_NX, SG_NP, 1};
static const sg_casadi_int sg_s_T[3] = {6, 1, 1}, sg_s_Tx[3] = {6, SG_NX, 1}, sg_s_Tp[3] = {6, SG_NP, 1};
static const sg_casadi_int sg_s_TL[3] = {6, 9, 1};
static const sg_casadi_int sg_s_e[3] = {3, 1, 1}, sg_s_ex[3] = {3, SG_NX, 1}, sg_s_eL[3] = {3, 9, 1};
static const sg_casadi_int sg_s_ep[3] = {3, SG_NP, 1};

static void sg_to_column_major(const double *row_major, int rows, int cols, double *out)
{
    for (int r = 0; r < rows; ++r)
        for (int c = 0; c < cols; ++c)
            out[c * rows + r] = row_major[r * cols + c];
}

/* The API boilerplate of one function with inputs IN... and outputs OUT... (sparsity tables). */
#define SG_EXTERNAL_API(NAME, N_IN, N_OUT, SP_IN, SP_OUT, NAMES_IN, NAMES_OUT)                       \
    sg_casadi_int SG_EXT(NAME##_n_in)(void) { return N_IN; }                                          \
    sg_casadi_int SG_EXT(NAME##_n_out)(void) { return N_OUT; }                                        \
    const sg_casadi_int *SG_EXT(NAME##_sparsity_in)(sg_casadi_int i)                                  \
    {                                                                                                 \
        static const sg_casadi_int *const sp[] = SP_IN;                                               \
        return i >= 0 && i < N_IN ? sp[i] : 0;                                                        \
    }                                                                                                 \
    const sg_casadi_int *SG_EXT(NAME##_sparsity_out)(sg_casadi_int i)                                 \
    {                                                                                                 \
        static const sg_casadi_int *const sp[] = SP_OUT;                                              \
        return i >= 0 && i < N_OUT ? sp[i] : 0;                                                       \
    }                                                                                                 \
    const char *SG_EXT(NAME##_name_in)(sg_casadi_int i)                                               \
    {                                                                                                 \
        static const char *const names[] = NAMES_IN;                                                  \
        return i >= 0 && i < N_IN ? names[i] : 0;                                                     \
    }                                                                                                 \
    const char *SG_EXT(NAME##_name_out)(sg_casadi_int i)                                              \
    {                                                                                                 \
        static const char *const names[] = NAMES_OUT;                                                 \
        return i >= 0 && i < N_OUT ? names[i] : 0;                                                    \
    }                                                                                                 \
    int SG_EXT(NAME##_work)(sg_casadi_int *sz_arg, sg_casadi_int *sz_res, sg_casadi_int *sz_iw,       \
                            sg_casadi_int *sz_w)                                                      \
    {                                                                                                 \
        if (sz_arg) *sz_arg = N_IN;                                                                   \
        if (sz_res) *sz_res = N_OUT;                                                                  \
        if (sz_iw) *sz_iw = 0;                                                                        \
        if (sz_w) *sz_w = 0;                                                                          \
        return 0;                                                                                     \
    }

#define SG_LIST(...) {__VA_ARGS__}

int SG_EXT(ext_rhs)(const double **arg, double **res, sg_casadi_int *iw, double *w, int mem)
{
    (void)iw; (void)w; (void)mem;
    if (res[0]) SG_RHS(1, arg[0], arg[1], arg[2], 0, res[0]);
    return 0;
}
SG_EXTERNAL_API(ext_rhs, 3, 1, SG_LIST(sg_s_x, sg_s_L, sg_s_p), SG_LIST(sg_s_f),
                SG_LIST("x", "L", "p"), SG_LIST("f"))

int SG_EXT(ext_rhs_jac)(const double **arg, double **res, sg_casadi_int *iw, double *w, int mem)
{
    double f[SG_NX], fx[SG_NX * SG_NX], fL[SG_NX * 9];
    (void)iw; (void)w; (void)mem;
    SG_RHS_JAC(1, arg[0], arg[1], arg[2], 0, f, fx, fL);
    if (res[0]) sg_to_column_major(fx, SG_NX, SG_NX, res[0]);
    if (res[1]) sg_to_column_major(fL, SG_NX, 9, res[1]);
    return 0;
}
SG_EXTERNAL_API(ext_rhs_jac, 3, 2, SG_LIST(sg_s_x, sg_s_L, sg_s_p), SG_LIST(sg_s_fx, sg_s_fL),
                SG_LIST("x", "L", "p"), SG_LIST("f_x", "f_L"))

int SG_EXT(ext_rhs_jac_p)(const double **arg, double **res, sg_casadi_int *iw, double *w, int mem)
{
    double f[SG_NX], fp[SG_NX * SG_NP];
    (void)iw; (void)w; (void)mem;
    SG_RHS_JAC_P(1, arg[0], arg[1], arg[2], 0, f, fp);
    if (res[0]) sg_to_column_major(fp, SG_NX, SG_NP, res[0]);
    return 0;
}
SG_EXTERNAL_API(ext_rhs_jac_p, 3, 1, SG_LIST(sg_s_x, sg_s_L, sg_s_p), SG_LIST(sg_s_fp),
                SG_LIST("x", "L", "p"), SG_LIST("f_p"))

int SG_EXT(ext_stress)(const double **arg, double **res, sg_casadi_int *iw, double *w, int mem)
{
    (void)iw; (void)w; (void)mem;
    if (res[0]) SG_STRESS(1, arg[0], arg[1], 0, res[0]);
    return 0;
}
SG_EXTERNAL_API(ext_stress, 2, 1, SG_LIST(sg_s_x, sg_s_p), SG_LIST(sg_s_T), SG_LIST("x", "p"), SG_LIST("T"))

int SG_EXT(ext_stress_jac)(const double **arg, double **res, sg_casadi_int *iw, double *w, int mem)
{
    double T[6], Tx[6 * SG_NX];
    (void)iw; (void)w; (void)mem;
    SG_STRESS_JAC(1, arg[0], arg[1], 0, T, Tx);
    if (res[0]) sg_to_column_major(Tx, 6, SG_NX, res[0]);
    return 0;
}
SG_EXTERNAL_API(ext_stress_jac, 2, 1, SG_LIST(sg_s_x, sg_s_p), SG_LIST(sg_s_Tx), SG_LIST("x", "p"),
                SG_LIST("T_x"))

int SG_EXT(ext_stress_jac_p)(const double **arg, double **res, sg_casadi_int *iw, double *w, int mem)
{
    double T[6], Tp[6 * SG_NP];
    (void)iw; (void)w; (void)mem;
    SG_STRESS_JAC_P(1, arg[0], arg[1], 0, T, Tp);
    if (res[0]) sg_to_column_major(Tp, 6, SG_NP, res[0]);
    return 0;
}
SG_EXTERNAL_API(ext_stress_jac_p, 2, 1, SG_LIST(sg_s_x, sg_s_p), SG_LIST(sg_s_Tp), SG_LIST("x", "p"),
                SG_LIST("T_p"))

int SG_EXT(ext_energetics)(const double **arg, double **res, sg_casadi_int *iw, double *w, int mem)
{
    (void)iw; (void)w; (void)mem;
    if (res[0]) SG_ENERGETICS(1, arg[0], arg[1], arg[2], 0, res[0]);
    return 0;
}
SG_EXTERNAL_API(ext_energetics, 3, 1, SG_LIST(sg_s_x, sg_s_L, sg_s_p), SG_LIST(sg_s_e),
                SG_LIST("x", "L", "p"), SG_LIST("energetics"))

int SG_EXT(ext_energetics_jac)(const double **arg, double **res, sg_casadi_int *iw, double *w, int mem)
{
    double e[3], ex[3 * SG_NX], eL[27], ep[3 * SG_NP];
    (void)iw; (void)w; (void)mem;
    SG_ENERGETICS_JAC(1, arg[0], arg[1], arg[2], 0, e, ex, eL, ep);
    if (res[0]) sg_to_column_major(ex, 3, SG_NX, res[0]);
    if (res[1]) sg_to_column_major(eL, 3, 9, res[1]);
    if (res[2]) sg_to_column_major(ep, 3, SG_NP, res[2]);
    return 0;
}
SG_EXTERNAL_API(ext_energetics_jac, 3, 3, SG_LIST(sg_s_x, sg_s_L, sg_s_p), SG_LIST(sg_s_ex, sg_s_eL, sg_s_ep),
                SG_LIST("x", "L", "p"), SG_LIST("e_x", "e_L", "e_p"))

/* All three at one point, for a coupled step that reads them together: one call instead of three. */
int SG_EXT(ext_parts)(const double **arg, double **res, sg_casadi_int *iw, double *w, int mem)
{
    (void)iw; (void)w; (void)mem;
    if (res[0]) SG_RHS(1, arg[0], arg[1], arg[2], 0, res[0]);
    if (res[1]) SG_STRESS(1, arg[0], arg[2], 0, res[1]);
    if (res[2]) SG_ENERGETICS(1, arg[0], arg[1], arg[2], 0, res[2]);
    return 0;
}
SG_EXTERNAL_API(ext_parts, 3, 3, SG_LIST(sg_s_x, sg_s_L, sg_s_p), SG_LIST(sg_s_f, sg_s_T, sg_s_e),
                SG_LIST("x", "L", "p"), SG_LIST("f", "T", "energetics"))

int SG_EXT(ext_parts_jac)(const double **arg, double **res, sg_casadi_int *iw, double *w, int mem)
{
    double f[SG_NX], fx[SG_NX * SG_NX], fL[SG_NX * 9], fp[SG_NX * SG_NP], T[6], Tx[6 * SG_NX], Tp[6 * SG_NP];
    double e[3], ex[3 * SG_NX], eL[27], ep[3 * SG_NP];
    (void)iw; (void)w; (void)mem;
    SG_RHS_JAC(1, arg[0], arg[1], arg[2], 0, f, fx, fL);
    SG_RHS_JAC_P(1, arg[0], arg[1], arg[2], 0, f, fp);
    SG_STRESS_JAC(1, arg[0], arg[2], 0, T, Tx);
    SG_STRESS_JAC_P(1, arg[0], arg[2], 0, T, Tp);
    SG_ENERGETICS_JAC(1, arg[0], arg[1], arg[2], 0, e, ex, eL, ep);
    const double *blocks[8] = {fx, fL, fp, Tx, Tp, ex, eL, ep};
    const int rows[8] = {SG_NX, SG_NX, SG_NX, 6, 6, 3, 3, 3},
              cols[8] = {SG_NX, 9, SG_NP, SG_NX, SG_NP, SG_NX, 9, SG_NP};
    for (int k = 0; k < 8; ++k)
        if (res[k]) sg_to_column_major(blocks[k], rows[k], cols[k], res[k]);
    return 0;
}
SG_EXTERNAL_API(ext_parts_jac, 3, 8, SG_LIST(sg_s_x, sg_s_L, sg_s_p),
                SG_LIST(sg_s_fx, sg_s_fL, sg_s_fp, sg_s_Tx, sg_s_Tp, sg_s_ex, sg_s_eL, sg_s_ep),
                SG_LIST("x", "L", "p"), SG_LIST("f_x", "f_L", "f_p", "T_x", "T_p", "e_x", "e_L", "e_p"))

int SG_EXT(ext_stress_rate)(const double **arg, double **res, sg_casadi_int *iw, double *w, int mem)
{
    (void)iw; (void)w; (void)mem;
    if (res[0]) SG_STRESS_RATE(1, arg[0], arg[1], arg[2], 0, res[0]);
    return 0;
}
SG_EXTERNAL_API(ext_stress_rate, 3, 1, SG_LIST(sg_s_x, sg_s_L, sg_s_p), SG_LIST(sg_s_T),
                SG_LIST("x", "L", "p"), SG_LIST("Tdot"))

int SG_EXT(ext_stress_rate_jac)(const double **arg, double **res, sg_casadi_int *iw, double *w, int mem)
{
    double r[6], rx[6 * SG_NX], rL[54], rp[6 * SG_NP];
    (void)iw; (void)w; (void)mem;
    SG_STRESS_RATE_JAC(1, arg[0], arg[1], arg[2], 0, r, rx, rL, rp);
    if (res[0]) sg_to_column_major(rx, 6, SG_NX, res[0]);
    if (res[1]) sg_to_column_major(rL, 6, 9, res[1]);
    if (res[2]) sg_to_column_major(rp, 6, SG_NP, res[2]);
    return 0;
}
SG_EXTERNAL_API(ext_stress_rate_jac, 3, 3, SG_LIST(sg_s_x, sg_s_L, sg_s_p), SG_LIST(sg_s_Tx, sg_s_TL, sg_s_Tp),
                SG_LIST("x", "L", "p"), SG_LIST("Tdot_x", "Tdot_L", "Tdot_p"))
