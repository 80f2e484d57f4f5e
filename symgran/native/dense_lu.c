/*
 * Dense LU with partial pivoting, for the small Newton systems of the fused implicit step
 * (material_point.c).
 * Included by concatenation before the file that uses it.
 */

#include <math.h>

/* LU with partial pivoting of the n x n matrix a (in place); 0 if a pivot is zero or not finite. */
static int sg_lu(double *a, int n, int *piv)
{
    for (int c = 0; c < n; ++c) {
        int r = c;
        double best = fabs(a[n * c + c]);
        for (int i = c + 1; i < n; ++i)
            if (fabs(a[n * i + c]) > best) {
                best = fabs(a[n * i + c]);
                r = i;
            }
        if (!(best > 0.0) || !isfinite(best))
            return 0;
        piv[c] = r;
        if (r != c)
            for (int j = 0; j < n; ++j) {
                double t = a[n * c + j];
                a[n * c + j] = a[n * r + j];
                a[n * r + j] = t;
            }
        for (int i = c + 1; i < n; ++i) {
            double m = a[n * i + c] / a[n * c + c];
            a[n * i + c] = m;
            for (int j = c + 1; j < n; ++j)
                a[n * i + j] -= m * a[n * c + j];
        }
    }
    return 1;
}

/* Solve with the factors for m right-hand sides b (n x m, row-major), in place.  The row swaps of
   sg_lu moved whole rows, multipliers included, so all of them are applied to b first (as LAPACK). */
static void sg_lu_solve(const double *a, int n, const int *piv, double *b, int m)
{
    for (int c = 0; c < n; ++c)
        if (piv[c] != c)
            for (int j = 0; j < m; ++j) {
                double t = b[m * c + j];
                b[m * c + j] = b[m * piv[c] + j];
                b[m * piv[c] + j] = t;
            }
    for (int c = 0; c < n; ++c)
        for (int i = c + 1; i < n; ++i)
            for (int j = 0; j < m; ++j)
                b[m * i + j] -= a[n * i + c] * b[m * c + j];
    for (int c = n - 1; c >= 0; --c)
        for (int j = 0; j < m; ++j) {
            double v = b[m * c + j];
            for (int k = c + 1; k < n; ++k)
                v -= a[n * c + k] * b[m * k + j];
            b[m * c + j] = v / a[n * c + c];
        }
}
