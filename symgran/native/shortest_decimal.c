/*
 * Shortest round-trip decimal of a double, formatted exactly as Python's repr(float), and CSV rows
 * of such decimals.  Not model code: the CSV writer's formatter (symgran.runtime.fast_csv).
 *
 * The digits are Ryu's (Ulf Adams, "Ryu: fast float-to-string conversion", PLDI 2018): the
 * interval of decimals that round to the double is scaled by a 125-bit power of 5 (tables
 * SG_POW5_SPLIT and SG_POW5_INV_SPLIT, computed exactly by the Python that compiles this file),
 * and digits are removed while the interval still holds a shorter decimal; of the shortest,
 * the nearest is kept (ties to even).  That is the same number CPython's dtoa (mode 0) gives,
 * and the layout below is CPython's 'r' format: exponent form when the decimal point position
 * is <= -4 or > 16, at least two exponent digits, ".0" after an integer, "inf", "nan", "-0.0".
 * The tests compare it with repr on millions of doubles across every exponent.
 *
 * Needs unsigned __int128 (GCC, Clang); without it compilation fails and symgran formats in
 * Python instead.
 */
#include <stdint.h>
#include <string.h>

typedef unsigned __int128 sg_u128;

#define SG_POW5_INV_BITCOUNT 125
#define SG_POW5_BITCOUNT 125

/* SG_POW5_INV_SPLIT[342][2] and SG_POW5_SPLIT[326][2] ({low, high} 64-bit words) are defined above. */

static inline int32_t sg_pow5bits(int32_t e)     /* ceil(log2(5^e)) for 0 <= e <= 3528 (1 for e = 0) */
{
    return (int32_t)(((uint32_t)e * 1217359u) >> 19) + 1;
}

static inline uint32_t sg_log10pow2(int32_t e)   /* floor(log10(2^e)), 0 <= e <= 1650 */
{
    return ((uint32_t)e * 78913u) >> 18;
}

static inline uint32_t sg_log10pow5(int32_t e)   /* floor(log10(5^e)), 0 <= e <= 2620 */
{
    return ((uint32_t)e * 732923u) >> 20;
}

static inline int sg_multiple_of_pow5(uint64_t v, uint32_t p)
{
    uint32_t count = 0;
    while (v != 0 && v % 5 == 0) {
        v /= 5;
        ++count;
    }
    return count >= p;
}

static inline int sg_multiple_of_pow2(uint64_t v, uint32_t p)
{
    return (v & ((1ull << p) - 1)) == 0;
}

static inline uint64_t sg_mulshift(uint64_t m, const uint64_t *mul, int32_t j)   /* (m * mul) >> j, j >= 64 */
{
    sg_u128 b0 = (sg_u128)m * mul[0];
    sg_u128 b2 = (sg_u128)m * mul[1];
    return (uint64_t)(((b0 >> 64) + b2) >> (j - 64));
}

/* The shortest decimal digits * 10^exponent of the finite, nonzero double with these IEEE fields. */
static void sg_shortest(uint64_t mantissa, uint32_t biased_exponent, uint64_t *digits, int32_t *exponent)
{
    int32_t e2;
    uint64_t m2;
    if (biased_exponent == 0) {
        e2 = 1 - 1023 - 52 - 2;
        m2 = mantissa;
    } else {
        e2 = (int32_t)biased_exponent - 1023 - 52 - 2;
        m2 = (1ull << 52) | mantissa;
    }
    const int accept_bounds = (m2 & 1) == 0;          /* round half to even when reading back */
    const uint64_t mv = 4 * m2;
    const uint32_t mm_shift = mantissa != 0 || biased_exponent <= 1;
    uint64_t vr, vp, vm;
    int32_t e10;
    int vm_trailing_zeros = 0, vr_trailing_zeros = 0;
    if (e2 >= 0) {
        const uint32_t q = sg_log10pow2(e2) - (e2 > 3);
        e10 = (int32_t)q;
        const int32_t k = SG_POW5_INV_BITCOUNT + sg_pow5bits((int32_t)q) - 1;
        const int32_t i = -e2 + (int32_t)q + k;
        vr = sg_mulshift(4 * m2, SG_POW5_INV_SPLIT[q], i);
        vp = sg_mulshift(4 * m2 + 2, SG_POW5_INV_SPLIT[q], i);
        vm = sg_mulshift(4 * m2 - 1 - mm_shift, SG_POW5_INV_SPLIT[q], i);
        if (q <= 21) {
            if (mv % 5 == 0)
                vr_trailing_zeros = sg_multiple_of_pow5(mv, q);
            else if (accept_bounds)
                vm_trailing_zeros = sg_multiple_of_pow5(mv - 1 - mm_shift, q);
            else
                vp -= sg_multiple_of_pow5(mv + 2, q);
        }
    } else {
        const uint32_t q = sg_log10pow5(-e2) - (-e2 > 1);
        e10 = (int32_t)q + e2;
        const int32_t i = -e2 - (int32_t)q;
        const int32_t k = sg_pow5bits(i) - SG_POW5_BITCOUNT;
        const int32_t j = (int32_t)q - k;
        vr = sg_mulshift(4 * m2, SG_POW5_SPLIT[i], j);
        vp = sg_mulshift(4 * m2 + 2, SG_POW5_SPLIT[i], j);
        vm = sg_mulshift(4 * m2 - 1 - mm_shift, SG_POW5_SPLIT[i], j);
        if (q <= 1) {
            vr_trailing_zeros = 1;
            if (accept_bounds)
                vm_trailing_zeros = mm_shift == 1;
            else
                --vp;
        } else if (q < 63) {
            vr_trailing_zeros = sg_multiple_of_pow2(mv, q);
        }
    }
    int32_t removed = 0;
    uint64_t output;
    if (vm_trailing_zeros || vr_trailing_zeros) {      /* the rare general case */
        uint32_t last = 0;
        while (vp / 10 > vm / 10) {
            vm_trailing_zeros &= vm % 10 == 0;
            vr_trailing_zeros &= last == 0;
            last = (uint32_t)(vr % 10);
            vr /= 10; vp /= 10; vm /= 10;
            ++removed;
        }
        if (vm_trailing_zeros)
            while (vm % 10 == 0) {
                vr_trailing_zeros &= last == 0;
                last = (uint32_t)(vr % 10);
                vr /= 10; vp /= 10; vm /= 10;
                ++removed;
            }
        if (vr_trailing_zeros && last == 5 && vr % 2 == 0)
            last = 4;                                   /* exactly ...50...0: round to even */
        output = vr + ((vr == vm && (!accept_bounds || !vm_trailing_zeros)) || last >= 5);
    } else {
        int round_up = 0;
        while (vp / 10 > vm / 10) {
            round_up = vr % 10 >= 5;
            vr /= 10; vp /= 10; vm /= 10;
            ++removed;
        }
        output = vr + (vr == vm || round_up);
    }
    *digits = output;
    *exponent = e10 + removed;
}

/* repr(v) into out (at least 32 bytes); returns its length. */
static int sg_repr(double v, char *out)
{
    uint64_t bits;
    memcpy(&bits, &v, 8);
    const int negative = (int)(bits >> 63);
    const uint64_t mantissa = bits & ((1ull << 52) - 1);
    const uint32_t biased = (uint32_t)((bits >> 52) & 0x7ffu);
    int at = 0;
    if (biased == 0x7ffu) {
        if (mantissa) {
            memcpy(out, "nan", 3);
            return 3;
        }
        if (negative)
            out[at++] = '-';
        memcpy(out + at, "inf", 3);
        return at + 3;
    }
    if (negative)
        out[at++] = '-';
    if (biased == 0 && mantissa == 0) {
        memcpy(out + at, "0.0", 3);
        return at + 3;
    }
    uint64_t digits;
    int32_t exponent;
    sg_shortest(mantissa, biased, &digits, &exponent);
    char d[20] = {0};
    int n = 0;
    for (uint64_t t = digits; t; t /= 10)
        d[n++] = (char)('0' + t % 10);
    for (int a = 0, b = n - 1; a < b; ++a, --b) {      /* most significant first */
        char c = d[a];
        d[a] = d[b];
        d[b] = c;
    }
    const int decpt = n + exponent;                     /* v = 0.d1 d2 ... dn x 10^decpt */
    if (decpt <= -4 || decpt > 16) {
        out[at++] = d[0];
        if (n > 1) {
            out[at++] = '.';
            memcpy(out + at, d + 1, (size_t)(n - 1));
            at += n - 1;
        }
        int e = decpt - 1;
        out[at++] = 'e';
        out[at++] = e < 0 ? '-' : '+';
        if (e < 0)
            e = -e;
        if (e >= 100)
            out[at++] = (char)('0' + e / 100);
        out[at++] = (char)('0' + (e / 10) % 10);
        out[at++] = (char)('0' + e % 10);
    } else if (decpt <= 0) {
        out[at++] = '0';
        out[at++] = '.';
        for (int k = 0; k < -decpt; ++k)
            out[at++] = '0';
        memcpy(out + at, d, (size_t)n);
        at += n;
    } else if (decpt >= n) {
        memcpy(out + at, d, (size_t)n);
        at += n;
        for (int k = 0; k < decpt - n; ++k)
            out[at++] = '0';
        out[at++] = '.';
        out[at++] = '0';
    } else {
        memcpy(out + at, d, (size_t)decpt);
        at += decpt;
        out[at++] = '.';
        memcpy(out + at, d + decpt, (size_t)(n - decpt));
        at += n - decpt;
    }
    return at;
}

/*
 * CSV rows of a (nrows x ncols, row-major): prefix, the values as repr separated by ',', then
 * "\r\n".  Returns the number of bytes written, or -1 if cap would be exceeded (nothing is
 * written past out + cap).
 */
long sg_csv_rows(const double *a, long nrows, long ncols, const char *prefix, long plen, char *out, long cap)
{
    long at = 0;
    for (long i = 0; i < nrows; ++i) {
        if (at + plen + ncols * 33 + 2 > cap)
            return -1;
        memcpy(out + at, prefix, (size_t)plen);
        at += plen;
        for (long j = 0; j < ncols; ++j) {
            at += sg_repr(a[i * ncols + j], out + at);
            out[at++] = j + 1 < ncols ? ',' : '\r';
        }
        out[at++] = '\n';
    }
    return at;
}

/* repr of each value, for the tests: out holds n slots of 32 bytes, lengths in len. */
void sg_repr_many(const double *v, long n, char *out, int *len)
{
    for (long i = 0; i < n; ++i)
        len[i] = sg_repr(v[i], out + 32 * i);
}
