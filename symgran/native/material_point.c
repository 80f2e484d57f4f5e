/*
 * The implicit material-point update of symgran.integrate.material_point, in C, fused per point.
 *
 * Not model code: the model enters only through three generated kernels, which the
 * including translation unit names with SG_INELASTIC_JAC, SG_RATE_PARTS and SG_STRESS_JAC,
 * and through its shape, read from the generated metadata (STATE_GROUPS): SG_NX states,
 * SG_NVOL volumetric scalars at the indices SG_VOL_INDEX, and SG_TENSOR, the index of the
 * unimodular tensor's first component (-1 without one); the other scalars are internal
 * (symgran.native.sources concatenates generated/<model>_c.c, those defines,
 * dense_lu.c (sg_lu, sg_lu_solve) and this file).  The algorithm is the numpy one, step for
 * step, so that the two can be compared to rounding:
 *   1. exact elastic predictor of (6), (9): each volumetric scalar times exp(h tr L), the
 *      internal scalars unchanged, Fbar B Fbar^T with Fbar = exp(h L') for the tensor,
 *      and its derivative in L through the Frechet derivative of exp (Taylor recurrence
 *      differentiated through Horner and the squarings);
 *   2. backward-Euler inelastic corrector y = x_pred + h f_inel(y) by Newton on
 *      I - h df_inel/dx, each step halved (up to 30 times) until the scaled residual falls;
 *   3. projection B / det(B)^(1/3), and the consistent tangents dx/dL, dT/dL.
 * The only difference from numpy: the scaling 2^-s of exp is chosen per point, not over
 * the whole batch.
 */

#include <string.h>

#define SG_MAX_HALVINGS 30
#define SG_NXX (SG_NX * SG_NX)
#define SG_NX9 (SG_NX * 9)
#define SG_HAS_TENSOR (SG_TENSOR >= 0)

/* the volumetric scalars' indices ({-1} when there are none: a C array is never empty) */
static const int sg_vol_index[SG_NVOL > 0 ? SG_NVOL : 1] = SG_VOL_INDEX;

static void sg_mm3(const double *a, const double *b, double *c)   /* c = a b, 3x3 row-major */
{
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            c[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
}

static void sg_mmt3(const double *a, const double *b, double *c)  /* c = a b^T */
{
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            c[3 * i + j] = a[3 * i] * b[3 * j] + a[3 * i + 1] * b[3 * j + 1] + a[3 * i + 2] * b[3 * j + 2];
}

static const int sg_sym_i[6] = {0, 1, 2, 0, 0, 1};
static const int sg_sym_j[6] = {0, 1, 2, 1, 2, 2};

/* Smallest degree d with norm^(d+1)/(d+1)! <= 1e-17 (norm <= 1/2 after scaling), at most 18. */
static int sg_taylor_degree(double norm)
{
    double term = norm;
    int d = 0;
    while (d < 18) {
        d += 1;
        term *= norm / (d + 1);
        if (term <= 1e-17)
            break;
    }
    return d;
}

/* exp(A) -> X and its Frechet derivatives along the first nd directions D[k] -> dX[k] (all 3x3). */
static int sg_expm_frechet(const double *A, const double (*D)[9], int nd, double *X, double (*dX)[9])
{
    double norm = 0.0;
    for (int j = 0; j < 3; ++j) {
        double col = fabs(A[j]) + fabs(A[3 + j]) + fabs(A[6 + j]);
        norm = col > norm ? col : norm;
    }
    if (!isfinite(norm))
        return 0;
    int s = norm > 0.5 ? (int)ceil(log2(norm / 0.5)) : 0;
    if (s < 0)
        s = 0;
    double scale = ldexp(1.0, -s);
    norm *= scale;
    int d = sg_taylor_degree(norm);
    double As[9], Ds[9][9], T[9], U[9];
    for (int e = 0; e < 9; ++e)
        As[e] = A[e] * scale;
    for (int k = 0; k < nd; ++k)
        for (int e = 0; e < 9; ++e)
            Ds[k][e] = D[k][e] * scale;
    for (int e = 0; e < 9; ++e)
        X[e] = (e % 4 == 0 ? 1.0 : 0.0) + As[e] / d;
    for (int k = 0; k < nd; ++k)
        for (int e = 0; e < 9; ++e)
            dX[k][e] = Ds[k][e] / d;
    for (int j = d - 1; j >= 1; --j) {
        for (int k = 0; k < nd; ++k) {
            sg_mm3(Ds[k], X, T);
            sg_mm3(As, dX[k], U);
            for (int e = 0; e < 9; ++e)
                dX[k][e] = (T[e] + U[e]) / j;
        }
        sg_mm3(As, X, T);
        for (int e = 0; e < 9; ++e)
            X[e] = (e % 4 == 0 ? 1.0 : 0.0) + T[e] / j;
    }
    for (int q = 0; q < s; ++q) {
        for (int k = 0; k < nd; ++k) {
            sg_mm3(X, dX[k], T);
            sg_mm3(dX[k], X, U);
            for (int e = 0; e < 9; ++e)
                dX[k][e] = T[e] + U[e];
        }
        sg_mm3(X, X, T);
        for (int e = 0; e < 9; ++e)
            X[e] = T[e];
    }
    return 1;
}

static double sg_scaled_norm(const double *R, const double *scale)
{
    double r = 0.0;
    for (int k = 0; k < SG_NX; ++k) {
        double v = fabs(R[k]) / scale[k];
        if (!(v <= r))          /* NaN makes the norm infinite */
            r = isfinite(v) ? v : INFINITY;
    }
    return r;
}

/* R = y - xp - h f_inel(y) (values only). */
static void sg_residual(const double *y, const double *xp, const double *L, const double *p, double h, double *R)
{
    double el[SG_NX], inel[SG_NX];
    SG_RATE_PARTS(1, y, L, p, 0, el, inel);
    for (int k = 0; k < SG_NX; ++k)
        R[k] = y[k] - xp[k] - h * inel[k];
}

/*
 * One step for n points.  Outputs per point i: x_new (SG_NX), T (6), dx_dL (SG_NX x 9), dT_dL (6x9),
 * status[4 i ..]: converged (0/1), Newton iterations, Jacobian evaluations, residual evaluations;
 * residual[i]: final scaled residual.  With tangent = 0 the tangents are NaN.
 */
void SG_STEP_NAME(long n, const double *restrict x_n, const double *restrict L_all, double h,
                  const double *restrict p, long p_stride, double tol, long max_iterations, long tangent,
                  double *restrict x_out, double *restrict T_out, double *restrict dx_dL, double *restrict dT_dL,
                  long *restrict status, double *restrict residual)
{
    double eye[SG_NXX];
    for (int e = 0; e < SG_NXX; ++e)
        eye[e] = e % (SG_NX + 1) == 0 ? 1.0 : 0.0;
    double D[9][9];
    for (int k = 0; k < 9; ++k) {            /* h times the deviatoric part of e_(k/3) (x) e_(k%3) */
        for (int e = 0; e < 9; ++e)
            D[k][e] = 0.0;
        D[k][k] = h;
        if (k % 4 == 0)
            for (int e = 0; e < 9; e += 4)
                D[k][e] -= h / 3.0;
    }
    for (long i = 0; i < n; ++i) {
        const double *x = x_n + SG_NX * i, *L = L_all + 9 * i, *pi = p + p_stride * i;
        double *xo = x_out + SG_NX * i, *To = T_out + 6 * i, *dxo = dx_dL + SG_NX9 * i, *dTo = dT_dL + 54 * i;
        long *st = status + 4 * i;
        st[0] = 0; st[1] = 0; st[2] = 0; st[3] = 0;

        /* 1. predictor and its L-derivative */
        double trL = L[0] + L[4] + L[8], xp[SG_NX], dxp[SG_NX9];
        int ok = 1;
        for (int e = 0; e < SG_NX9; ++e)
            dxp[e] = 0.0;
        for (int k = 0; k < SG_NX; ++k)         /* the internal scalars: unchanged */
            xp[k] = x[k];
        for (int v = 0; v < SG_NVOL; ++v) {     /* the volumetric scalars (6): x exp(h tr L) */
            int k = sg_vol_index[v];
            xp[k] = x[k] * exp(h * trL);
            dxp[9 * k] = dxp[9 * k + 4] = dxp[9 * k + 8] = xp[k] * h;
        }
        if (SG_HAS_TENSOR) {                    /* the tensor (9): Fbar B Fbar^T */
            const int t0 = SG_HAS_TENSOR ? SG_TENSOR : 0;
            double A[9], F[9], dF[9][9], B[9], FB[9], Bp[9], BFt[9], T1[9], T2[9];
            for (int e = 0; e < 9; ++e)
                A[e] = h * (L[e] - (e % 4 == 0 ? trL / 3.0 : 0.0));
            /* the derivative only for a tangent, and along 8 directions: the deviatoric parts of
               e1(x)e1, e2(x)e2, e3(x)e3 sum to 0, so the last is minus the sum of the other two */
            ok = sg_expm_frechet(A, (const double (*)[9])D, tangent ? 8 : 0, F, dF);
            if (tangent)
                for (int e = 0; e < 9; ++e)
                    dF[8][e] = -(dF[0][e] + dF[4][e]);
            for (int k = 0; k < 6; ++k) {
                B[3 * sg_sym_i[k] + sg_sym_j[k]] = x[t0 + k];
                B[3 * sg_sym_j[k] + sg_sym_i[k]] = x[t0 + k];
            }
            sg_mm3(F, B, FB);
            sg_mmt3(FB, F, Bp);
            sg_mmt3(B, F, BFt);
            for (int k = 0; k < 6; ++k)
                xp[t0 + k] = Bp[3 * sg_sym_i[k] + sg_sym_j[k]];
            for (int q = 0; q < (tangent ? 9 : 0); ++q) {
                sg_mm3(dF[q], BFt, T1);
                sg_mmt3(FB, dF[q], T2);
                for (int k = 0; k < 6; ++k) {
                    int e = 3 * sg_sym_i[k] + sg_sym_j[k];
                    dxp[9 * (t0 + k) + q] = T1[e] + T2[e];
                }
            }
        }
        if (!ok)
            for (int k = 0; k < SG_NX; ++k)
                xp[k] = NAN;

        /* 2. corrector: Newton with halving */
        double y[SG_NX], scale[SG_NX], f[SG_NX], J[SG_NXX], JL[SG_NX9], M[SG_NXX], R[SG_NX], dy[SG_NX],
            trial[SG_NX], Rt[SG_NX];
        int piv[SG_NX];
        for (int k = 0; k < SG_NX; ++k) {
            y[k] = xp[k];
            scale[k] = fabs(xp[k]) + 1e-8;
        }
        double r = INFINITY;
        int converged = 0;
        if (max_iterations < 0)
            max_iterations = 0;
        /* The full Newton step is tried with the Jacobian kernel itself: if it is accepted (the
           usual case), its f, J and JL are the next iteration's, so that evaluation is not
           repeated; only halved trials use the cheaper rate kernel. */
        int fresh = 0;
        double ft[SG_NX], Jt[SG_NXX], JLt[SG_NX9];
        for (long it = 0; it <= max_iterations; ++it) {
            if (!fresh) {
                SG_INELASTIC_JAC(1, y, L, pi, 0, f, J, JL);
                st[2] += 1;
            }
            fresh = 0;
            for (int k = 0; k < SG_NX; ++k)
                R[k] = y[k] - xp[k] - h * f[k];
            r = sg_scaled_norm(R, scale);
            if (r <= tol) {
                converged = 1;
                break;
            }
            if (it == max_iterations || !isfinite(r))
                break;
            for (int e = 0; e < SG_NXX; ++e)
                M[e] = eye[e] - h * J[e];
            if (!sg_lu(M, SG_NX, piv))
                break;
            for (int k = 0; k < SG_NX; ++k)
                dy[k] = -R[k];
            sg_lu_solve(M, SG_NX, piv, dy, 1);
            double lam = 1.0;
            int accepted = 0;
            for (int q = 0; q <= SG_MAX_HALVINGS; ++q) {
                for (int k = 0; k < SG_NX; ++k)
                    trial[k] = y[k] + lam * dy[k];
                if (q == 0) {
                    SG_INELASTIC_JAC(1, trial, L, pi, 0, ft, Jt, JLt);
                    st[2] += 1;
                    for (int k = 0; k < SG_NX; ++k)
                        Rt[k] = trial[k] - xp[k] - h * ft[k];
                } else {
                    sg_residual(trial, xp, L, pi, h, Rt);
                    st[3] += 1;
                }
                if (sg_scaled_norm(Rt, scale) < r) {
                    accepted = 1;
                    if (q == 0) {
                        memcpy(f, ft, sizeof f);
                        memcpy(J, Jt, sizeof J);
                        memcpy(JL, JLt, sizeof JL);
                        fresh = 1;
                    }
                    break;
                }
                lam *= 0.5;
            }
            for (int k = 0; k < SG_NX; ++k)     /* no decrease: the smallest step anyway (as numpy) */
                y[k] = accepted ? trial[k] : y[k] + lam * dy[k];
            st[1] += 1;
        }
        residual[i] = r;

        /* 3. projection B / det(B)^(1/3) and its derivative */
        int finite = 1;
        for (int k = 0; k < SG_NX; ++k)
            finite &= isfinite(y[k]);
        double dproj[SG_NXX];
        for (int e = 0; e < SG_NXX; ++e)
            dproj[e] = eye[e];
        double det = 1.0, s = 1.0, g[6];
        const int t0 = SG_HAS_TENSOR ? SG_TENSOR : 0;
        if (SG_HAS_TENSOR) {
            double Y[9];
            for (int k = 0; k < 6; ++k) {
                Y[3 * sg_sym_i[k] + sg_sym_j[k]] = y[t0 + k];
                Y[3 * sg_sym_j[k] + sg_sym_i[k]] = y[t0 + k];
            }
            double c0 = Y[4] * Y[8] - Y[5] * Y[7], c1 = Y[5] * Y[6] - Y[3] * Y[8], c2 = Y[3] * Y[7] - Y[4] * Y[6];
            det = Y[0] * c0 + Y[1] * c1 + Y[2] * c2;
            if (finite && det > 0.0) {
                double Binv[9];
                s = cbrt(det);
                Binv[0] = c0 / det; Binv[3] = c1 / det; Binv[6] = c2 / det;
                Binv[1] = (Y[2] * Y[7] - Y[1] * Y[8]) / det; Binv[4] = (Y[0] * Y[8] - Y[2] * Y[6]) / det;
                Binv[7] = (Y[1] * Y[6] - Y[0] * Y[7]) / det; Binv[2] = (Y[1] * Y[5] - Y[2] * Y[4]) / det;
                Binv[5] = (Y[2] * Y[3] - Y[0] * Y[5]) / det; Binv[8] = (Y[0] * Y[4] - Y[1] * Y[3]) / det;
                for (int k = 0; k < 6; ++k)
                    g[k] = Binv[3 * sg_sym_i[k] + sg_sym_j[k]] * (k < 3 ? 1.0 : 2.0);
            }
        }
        if (finite && det > 0.0) {
            for (int k = 0; k < SG_NX; ++k)
                xo[k] = (SG_HAS_TENSOR && k >= t0 && k < t0 + 6) ? y[k] / s : y[k];
            if (SG_HAS_TENSOR)
                for (int a = 0; a < 6; ++a)
                    for (int b = 0; b < 6; ++b)
                        dproj[SG_NX * (t0 + a) + t0 + b] = ((a == b ? 1.0 : 0.0) - y[t0 + a] * g[b] / 3.0) / s;
        } else {
            converged = 0;
            for (int k = 0; k < SG_NX; ++k)
                xo[k] = NAN;
        }
        double dT_dx[6 * SG_NX];
        SG_STRESS_JAC(1, xo, pi, 0, To, dT_dx);

        /* consistent tangent: (I - h df/dx) dy = dxp + h df/dL, then the projection.  J and JL are
           those of y: every exit from the Newton loop follows an evaluation at the final y. */
        if (tangent) {
            double rhs[SG_NX9];
            for (int e = 0; e < SG_NXX; ++e)
                M[e] = eye[e] - h * J[e];
            for (int e = 0; e < SG_NX9; ++e)
                rhs[e] = dxp[e] + h * JL[e];
            if (sg_lu(M, SG_NX, piv)) {
                sg_lu_solve(M, SG_NX, piv, rhs, 9);
            } else {
                for (int e = 0; e < SG_NX9; ++e)
                    rhs[e] = NAN;
            }
            for (int a = 0; a < SG_NX; ++a)
                for (int q = 0; q < 9; ++q) {
                    double v = 0.0;
                    for (int b = 0; b < SG_NX; ++b)
                        v += dproj[SG_NX * a + b] * rhs[9 * b + q];
                    dxo[9 * a + q] = v;
                }
            for (int a = 0; a < 6; ++a)
                for (int q = 0; q < 9; ++q) {
                    double v = 0.0;
                    for (int b = 0; b < SG_NX; ++b)
                        v += dT_dx[SG_NX * a + b] * dxo[9 * b + q];
                    dTo[9 * a + q] = v;
                }
        } else {
            for (int e = 0; e < SG_NX9; ++e)
                dxo[e] = NAN;
            for (int e = 0; e < 54; ++e)
                dTo[e] = NAN;
        }
        for (int k = 0; k < SG_NX; ++k)
            converged &= isfinite(xo[k]);
        st[0] = converged;
    }
}
