/* CVODE on a step's compiled oracle, with no CasADi layer in between (native_cvode.py).
 *
 * The oracle is the C that CasADi's code generator wrote for a step's ODE and its
 * assembled Jacobian (step_library.py): f(t, x, z, p, u) -> (ode, alg, quad, zero) and
 * jac_f(t, x, z, p, u, out_ode, out_alg, out_quad, out_zero) -> 20 blocks, of which block 1
 * is d ode / d x.  CVODE is the SUNDIALS 2.x C API bundled in CasADi's CVODES plugin
 * (its exported symbols; the wheel ships no headers, so the declarations are here).
 *
 * Compiled after ../integrate/dense_lu.c (native_cvode.py concatenates them).
 *
 * Newton's linear systems (I - gamma J) v = r are solved directly: the preconditioner
 * is the LU factorisation of I - gamma J with J evaluated when CVODE asks for it (a
 * modified Newton, as CVODE's dense solver does), and GMRES, given J v from the same J,
 * converges in one iteration.  Only the scalar tolerances, the maximum number of steps
 * per output, the output grid and the stop time tau = 1 are set (CVODE never evaluates the
 * step's ODE past its end, where the next step's L may hold); the rest are CVODE's defaults
 * (BDF up to order 5).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef double realtype;
typedef int booleantype;
typedef struct _generic_N_Vector *N_Vector;
typedef long long casadi_int;

typedef int (*CVRhsFn)(realtype t, N_Vector y, N_Vector ydot, void *user_data);
typedef int (*CVSpilsPrecSetupFn)(realtype t, N_Vector y, N_Vector fy, booleantype jok, booleantype *jcurPtr,
                                  realtype gamma, void *user_data, N_Vector tmp1, N_Vector tmp2, N_Vector tmp3);
typedef int (*CVSpilsPrecSolveFn)(realtype t, N_Vector y, N_Vector fy, N_Vector r, N_Vector z, realtype gamma,
                                  realtype delta, int lr, void *user_data, N_Vector tmp);
typedef int (*CVSpilsJacTimesVecFn)(N_Vector v, N_Vector Jv, realtype t, N_Vector y, N_Vector fy, void *user_data,
                                    N_Vector tmp);
typedef void (*CVErrHandlerFn)(int error_code, const char *module, const char *function, char *msg, void *data);

extern void *CVodeCreate(int lmm, int iter);
extern int CVodeInit(void *mem, CVRhsFn f, realtype t0, N_Vector y0);
extern int CVodeSStolerances(void *mem, realtype rtol, realtype atol);
extern int CVodeSetUserData(void *mem, void *data);
extern int CVodeSetMaxNumSteps(void *mem, long mxsteps);
extern int CVodeSetStopTime(void *mem, realtype tstop);
extern int CVodeSetErrHandlerFn(void *mem, CVErrHandlerFn f, void *data);
extern int CVSpgmr(void *mem, int pretype, int maxl);
extern int CVSpilsSetPreconditioner(void *mem, CVSpilsPrecSetupFn pset, CVSpilsPrecSolveFn psolve);
extern int CVSpilsSetJacTimesVecFn(void *mem, CVSpilsJacTimesVecFn jtv);
extern int CVode(void *mem, realtype tout, N_Vector yout, realtype *tret, int itask);
extern int CVodeGetNumSteps(void *mem, long *n);
extern int CVodeGetNumRhsEvals(void *mem, long *n);
extern int CVodeGetNumErrTestFails(void *mem, long *n);
extern void CVodeFree(void **mem);
extern N_Vector N_VMake_Serial(long length, realtype *data);
extern void N_VDestroy_Serial(N_Vector v);
extern realtype *N_VGetArrayPointer_Serial(N_Vector v);

enum { CV_BDF = 2, CV_NEWTON = 2, CV_NORMAL = 1, PREC_LEFT = 1, GMRES_MAXL = 5 };
enum { SETUP_FAILED = -100 };       /* beside CVODE's own flags (all > -100) */

typedef int (*casadi_fn)(const double **arg, double **res, casadi_int *iw, double *w, int mem);
typedef int (*casadi_work_fn)(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);
typedef const casadi_int *(*casadi_sparsity_fn)(casadi_int i);

typedef struct {
    casadi_fn f, jac;
    const casadi_int *jac_sparsity;    /* d ode / d x: [nrow, ncol, colind (ncol + 1), row (nnz)] */
    const double *p;
    int n;
    const double **arg;
    double **res;
    casadi_int *iw;
    double *w;
    double *jac_nz;                    /* the block's nonzeros */
    double *J, *M;                     /* n x n: J column-major, the LU factors of I - gamma J row-major */
    int *pivot;
    long jacobians;
} Oracle;

static void clear_args(Oracle *o, double *t, const double *x) {
    int k;
    for (k = 0; k < 9; k++) o->arg[k] = 0;
    for (k = 0; k < 20; k++) o->res[k] = 0;
    o->arg[0] = t;
    o->arg[1] = x;
    o->arg[3] = o->p;
}

static int all_finite(const double *v, int n) {
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

/* CVODE's right-hand side; a non-finite value is a recoverable failure (CVODE retries a smaller step) */
static int rhs(realtype t, N_Vector y, N_Vector ydot, void *user_data) {
    Oracle *o = (Oracle *)user_data;
    double tt = t;
    clear_args(o, &tt, N_VGetArrayPointer_Serial(y));
    o->res[0] = N_VGetArrayPointer_Serial(ydot);
    if (o->f(o->arg, o->res, o->iw, o->w, 0)) return -1;
    return all_finite(o->res[0], o->n) ? 0 : 1;
}

static int evaluate_jacobian(Oracle *o, double t, const double *y) {
    const casadi_int *sp = o->jac_sparsity;
    casadi_int ncol = sp[1], c, e;
    const casadi_int *colind = sp + 2, *row = sp + 3 + ncol;
    double tt = t;
    clear_args(o, &tt, y);
    o->res[1] = o->jac_nz;
    if (o->jac(o->arg, o->res, o->iw, o->w, 0)) return -1;
    memset(o->J, 0, sizeof(double) * o->n * o->n);
    for (c = 0; c < ncol; c++)
        for (e = colind[c]; e < colind[c + 1]; e++) o->J[c * o->n + row[e]] = o->jac_nz[e];
    o->jacobians++;
    return all_finite(o->J, o->n * o->n) ? 0 : 1;
}

/* the LU factors of I - gamma J (dense_lu.c's sg_lu, row-major M; 1: singular, CVODE retries) */
static int psetup(realtype t, N_Vector y, N_Vector fy, booleantype jok, booleantype *jcur, realtype gamma,
                  void *user_data, N_Vector tmp1, N_Vector tmp2, N_Vector tmp3) {
    Oracle *o = (Oracle *)user_data;
    int n = o->n, i, j, flag;
    *jcur = 0;
    if (!jok) {
        flag = evaluate_jacobian(o, t, N_VGetArrayPointer_Serial(y));
        if (flag) return flag;
        *jcur = 1;
    }
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) o->M[i * n + j] = (i == j ? 1.0 : 0.0) - gamma * o->J[j * n + i];
    return sg_lu(o->M, n, o->pivot) ? 0 : 1;
}

static int psolve(realtype t, N_Vector y, N_Vector fy, N_Vector r, N_Vector z, realtype gamma, realtype delta,
                  int lr, void *user_data, N_Vector tmp) {
    Oracle *o = (Oracle *)user_data;
    double *b = N_VGetArrayPointer_Serial(z);
    memcpy(b, N_VGetArrayPointer_Serial(r), sizeof(double) * o->n);
    sg_lu_solve(o->M, o->n, o->pivot, b, 1);
    return 0;
}

static int jtimes(N_Vector v, N_Vector Jv, realtype t, N_Vector y, N_Vector fy, void *user_data, N_Vector tmp) {
    Oracle *o = (Oracle *)user_data;
    int n = o->n, i, j;
    const double *a = N_VGetArrayPointer_Serial(v);
    double *b = N_VGetArrayPointer_Serial(Jv);
    for (i = 0; i < n; i++) b[i] = 0.0;
    for (j = 0; j < n; j++)
        for (i = 0; i < n; i++) b[i] += o->J[j * n + i] * a[j];
    return 0;
}

static void silent(int error_code, const char *module, const char *function, char *msg, void *data) {
    /* the flag is returned and named by the caller */
}

static casadi_int larger(casadi_int a, casadi_int b) { return a > b ? a : b; }

/* Integrate x' = f(tau, x, p) from x0 at tau = 0 to the outputs tau_k = k / n_out, k = 1 ... n_out,
 * written to out (n_out rows of n).  Returns the number of outputs written (n_out on success), or
 * a negative CVODE flag; then *tau_reached is where CVODE stopped.  stats: steps, rhs calls,
 * Jacobians, error-test failures, outputs written. */
int symgran_cvode_run(casadi_fn f, casadi_work_fn f_work, casadi_fn jac, casadi_work_fn jac_work,
                      casadi_sparsity_fn jac_sparsity_out, int n, const double *x0, const double *p, double rtol,
                      double atol, long max_steps, int n_out, double *out, long *stats, double *tau_reached) {
    Oracle o;
    casadi_int a1, r1, i1, w1, a2, r2, i2, w2;
    const casadi_int *sp = jac_sparsity_out(1);
    double *y_data = NULL, tret = 0.0;
    void *mem = NULL;
    N_Vector y = NULL;
    int k = 0, flag = 0;
    memset(&o, 0, sizeof o);
    stats[0] = stats[1] = stats[2] = stats[3] = stats[4] = 0;
    *tau_reached = 0.0;
    if (sp == NULL || sp[0] != n || sp[1] != n) return SETUP_FAILED;
    f_work(&a1, &r1, &i1, &w1);
    jac_work(&a2, &r2, &i2, &w2);
    if (larger(a1, a2) < 9 || larger(r1, r2) < 20) return SETUP_FAILED;
    o.f = f;
    o.jac = jac;
    o.jac_sparsity = sp;
    o.p = p;
    o.n = n;
    o.arg = malloc(sizeof(double *) * larger(a1, a2));
    o.res = malloc(sizeof(double *) * larger(r1, r2));
    o.iw = malloc(sizeof(casadi_int) * (larger(i1, i2) + 1));
    o.w = malloc(sizeof(double) * (larger(w1, w2) + 1));
    o.jac_nz = malloc(sizeof(double) * (sp[2 + n] + 1));
    o.J = malloc(sizeof(double) * n * n);
    o.M = malloc(sizeof(double) * n * n);
    o.pivot = malloc(sizeof(int) * n);
    y_data = malloc(sizeof(double) * n);
    if (!o.arg || !o.res || !o.iw || !o.w || !o.jac_nz || !o.J || !o.M || !o.pivot || !y_data) {
        flag = SETUP_FAILED;
        goto done;
    }
    memcpy(y_data, x0, sizeof(double) * n);
    y = N_VMake_Serial(n, y_data);
    mem = CVodeCreate(CV_BDF, CV_NEWTON);
    if (!y || !mem || CVodeInit(mem, rhs, 0.0, y) || CVodeSStolerances(mem, rtol, atol) ||
        CVodeSetUserData(mem, &o) || CVodeSetMaxNumSteps(mem, max_steps) || CVodeSetStopTime(mem, 1.0) ||
        CVodeSetErrHandlerFn(mem, silent, NULL) || CVSpgmr(mem, PREC_LEFT, GMRES_MAXL) ||
        CVSpilsSetPreconditioner(mem, psetup, psolve) || CVSpilsSetJacTimesVecFn(mem, jtimes)) {
        flag = SETUP_FAILED;
        goto done;
    }
    for (k = 0; k < n_out; k++) {
        flag = CVode(mem, (double)(k + 1) / n_out, y, &tret, CV_NORMAL);
        if (flag < 0) break;
        memcpy(out + (long)k * n, y_data, sizeof(double) * n);
    }
    *tau_reached = tret;
    CVodeGetNumSteps(mem, &stats[0]);
    CVodeGetNumRhsEvals(mem, &stats[1]);
    stats[2] = o.jacobians;
    CVodeGetNumErrTestFails(mem, &stats[3]);
    stats[4] = k;
done:
    if (mem) CVodeFree(&mem);
    if (y) N_VDestroy_Serial(y);
    free(o.arg);
    free(o.res);
    free(o.iw);
    free(o.w);
    free(o.jac_nz);
    free(o.J);
    free(o.M);
    free(o.pivot);
    free(y_data);
    return flag < 0 ? flag : k;
}
