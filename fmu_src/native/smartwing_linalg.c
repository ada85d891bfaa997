/*
 * Small dense linear algebra for the native runtime (row-major, no BLAS): matrix
 * product, LU solve with partial pivoting, and the matrix exponential.
 *
 * expm: Higham 2005, "The scaling and squaring method for the matrix exponential
 * revisited", SIAM J. Matrix Anal. Appl. 26, Alg. 2.3: the [m/m] Pade approximant of the
 * lowest degree m in {3, 5, 7, 9} whose theta_m bounds |A|_1 (backward error below the unit
 * round-off), without scaling,
 *     U = A (b_m A^(m-1) + ... + b3 A2 + b1 I),   V = b_(m-1) A^(m-1) + ... + b2 A2 + b0 I;
 * else m = 13 with s = max(0, ceil(log2(|A|_1 / 5.37))) and B = A / 2^s,
 *     U = B (B6 (b13 B6 + b11 B4 + b9 B2) + b7 B6 + b5 B4 + b3 B2 + b1 I)
 *     V =    B6 (b12 B6 + b10 B4 + b8 B2) + b6 B6 + b4 B4 + b2 B2 + b0 I
 *     e^A = ((V - U)^-1 (V + U))^(2^s).
 * (The controller's 208-state Van Loan matrix at 1 ms has |A|_1 = 1.6: m = 9, five products
 * instead of six; at 0.5 ms 0.8: m = 7, four.)
 * The same algorithm as the pythonfmu backend (fmu_src/smartwing_fmu_common.py), so both
 * backends step with the same Phi, Gamma to round-off.
 */
#include <math.h>
#include <string.h>

#include "smartwing_runtime.h"

/* The products below (smw_matmul, smw_matmul_tn, smw_matmul_nt) accumulate each element over l
   in ascending order from 0.0, exactly as the plain triple loop c_ij = sum_l a_il b_lj does
   (terms with a zero factor skipped, which leaves a finite sum unchanged: the sum starts at +0
   and never becomes -0), so they give the same result to the last bit as that loop.  The work
   is done two rows by SMW_W columns at a time, the 2 x SMW_W sums held in registers: each b_lj
   loaded serves two rows and the twelve independent chains of additions hide their latency
   (about 1.5 times the eight-column single-row loop, benchmarks/first_step.py).  Rows l of a
   column panel of B that are zero throughout are skipped as a range (the zero blocks of a
   block-triangular Van Loan matrix cost nothing), a pair of rows whose a_il are both zero term
   by term.  C must not overlap A or B (restrict). */
#define SMW_W 12
#define SMW_LC 128                                  /* rows of a packed panel (stack: 12 KiB) */

/* c0[q] (c1[q]) = s + sum_l a0[l acs] b[l bs + q] for l in [0, len), q < SMW_W; s = 0 or
   (carry) the value in c */
static void tile2(size_t len, const double *restrict a0, const double *restrict a1, size_t acs,
                  const double *restrict b, size_t bs, double *restrict c0, double *restrict c1, int carry)
{
    double s0[SMW_W], s1[SMW_W];
    size_t l, q;
    for (q = 0; q < SMW_W; q++) s0[q] = carry ? c0[q] : 0.0, s1[q] = carry ? c1[q] : 0.0;
    for (l = 0; l < len; l++) {
        const double x0 = a0[l * acs], x1 = a1[l * acs];
        const double *restrict p = b + l * bs;
        if (x0 != 0.0 || x1 != 0.0) {
            for (q = 0; q < SMW_W; q++) s0[q] += x0 * p[q];
            for (q = 0; q < SMW_W; q++) s1[q] += x1 * p[q];
        }
    }
    for (q = 0; q < SMW_W; q++) c0[q] = s0[q], c1[q] = s1[q];
}

static void tile1(size_t len, const double *restrict a0, size_t acs, const double *restrict b, size_t bs,
                  double *restrict c0, int carry)
{
    double s0[SMW_W];
    size_t l, q;
    for (q = 0; q < SMW_W; q++) s0[q] = carry ? c0[q] : 0.0;
    for (l = 0; l < len; l++) {
        const double x0 = a0[l * acs];
        const double *restrict p = b + l * bs;
        if (x0 != 0.0)
            for (q = 0; q < SMW_W; q++) s0[q] += x0 * p[q];
    }
    for (q = 0; q < SMW_W; q++) c0[q] = s0[q];
}

/* C (n x m, row-major) = op(A) op(B) with op(A)_il = A[i ars + l acs] and op(B)_lj =
   B[l brs + j bcs]; upper: only the elements j >= i are needed (a symmetric product: the
   tiles wholly below the diagonal are skipped, the others computed whole). */
static void gemm(size_t n, size_t k, size_t m, const double *A, size_t ars, size_t acs, const double *B,
                 size_t brs, size_t bcs, double *restrict C, int upper)
{
    double P[SMW_LC * SMW_W], T[2 * SMW_W];
    size_t i, j, l, q;
    for (j = 0; j < m; j += SMW_W) {
        const size_t w = m - j < SMW_W ? m - j : SMW_W;
        const int direct = w == SMW_W && bcs == 1;   /* the panel read in place, else packed */
        size_t l0, lo = 0, hi = k;
        if (direct) {                                /* the panel's nonzero rows [lo, hi) */
            while (lo < k) {
                for (q = 0; q < SMW_W && B[lo * brs + j + q] == 0.0; q++) {}
                if (q < SMW_W) break;
                lo++;
            }
            while (hi > lo) {
                for (q = 0; q < SMW_W && B[(hi - 1) * brs + j + q] == 0.0; q++) {}
                if (q < SMW_W) break;
                hi--;
            }
        }
        for (l0 = lo; l0 < hi || l0 == lo; l0 += direct ? hi - lo : SMW_LC) {
            const size_t len = direct ? hi - lo : (hi - l0 < SMW_LC ? hi - l0 : SMW_LC);
            const double *b = B + l0 * brs + j;
            size_t bs = brs;
            const int carry = l0 > lo;
            if (!direct) {                           /* pack, zero-padded to SMW_W columns */
                for (l = 0; l < len; l++)
                    for (q = 0; q < SMW_W; q++) P[l * SMW_W + q] = q < w ? B[(l0 + l) * brs + (j + q) * bcs] : 0.0;
                b = P, bs = SMW_W;
            }
            for (i = 0; i < n && (!upper || i < j + w); i += 2) {   /* upper: the tiles that reach j >= i */
                const double *a = A + i * ars + l0 * acs;
                double *c = C + i * m + j;
                if (i + 1 < n) {
                    if (w == SMW_W) {
                        tile2(len, a, a + ars, acs, b, bs, c, c + m, carry);
                    } else {
                        for (q = 0; q < w; q++) T[q] = c[q], T[SMW_W + q] = c[m + q];
                        tile2(len, a, a + ars, acs, b, bs, T, T + SMW_W, carry);
                        for (q = 0; q < w; q++) c[q] = T[q], c[m + q] = T[SMW_W + q];
                    }
                } else if (w == SMW_W) {
                    tile1(len, a, acs, b, bs, c, carry);
                } else {
                    for (q = 0; q < w; q++) T[q] = c[q];
                    tile1(len, a, acs, b, bs, T, carry);
                    for (q = 0; q < w; q++) c[q] = T[q];
                }
            }
            if (l0 >= hi) break;                     /* k == 0 or an all-zero panel: C = 0 */
        }
    }
}

void smw_matmul(size_t n, size_t k, size_t m, const double *restrict A, const double *restrict B,
                double *restrict C)
{
    gemm(n, k, m, A, k, 1, B, m, 1, C, 0);
}

/* y_i += sum_j A_ij x_j (sign > 0) or y_i -= A_ij x_j term by term (sign < 0), j ascending
   as in the plain loop, eight rows at a time: eight independent chains of additions instead of
   one, whose latency bounds a matrix-vector product (the plant's and the controller's steps). */
void smw_gemv(size_t n, size_t k, const double *restrict A, const double *restrict x, double *restrict y,
              int sign)
{
    size_t i, j;
    for (i = 0; i + 8 <= n; i += 8) {
        const double *a0 = A + i * k, *a1 = a0 + k, *a2 = a1 + k, *a3 = a2 + k, *a4 = a3 + k, *a5 = a4 + k,
                     *a6 = a5 + k, *a7 = a6 + k;
        double s0 = y[i], s1 = y[i + 1], s2 = y[i + 2], s3 = y[i + 3], s4 = y[i + 4], s5 = y[i + 5],
               s6 = y[i + 6], s7 = y[i + 7];
        if (sign > 0)
            for (j = 0; j < k; j++) {
                const double xj = x[j];
                s0 += a0[j] * xj, s1 += a1[j] * xj, s2 += a2[j] * xj, s3 += a3[j] * xj;
                s4 += a4[j] * xj, s5 += a5[j] * xj, s6 += a6[j] * xj, s7 += a7[j] * xj;
            }
        else
            for (j = 0; j < k; j++) {
                const double xj = x[j];
                s0 -= a0[j] * xj, s1 -= a1[j] * xj, s2 -= a2[j] * xj, s3 -= a3[j] * xj;
                s4 -= a4[j] * xj, s5 -= a5[j] * xj, s6 -= a6[j] * xj, s7 -= a7[j] * xj;
            }
        y[i] = s0, y[i + 1] = s1, y[i + 2] = s2, y[i + 3] = s3, y[i + 4] = s4, y[i + 5] = s5, y[i + 6] = s6,
        y[i + 7] = s7;
    }
    for (; i + 4 <= n; i += 4) {
        const double *a0 = A + i * k, *a1 = a0 + k, *a2 = a1 + k, *a3 = a2 + k;
        double s0 = y[i], s1 = y[i + 1], s2 = y[i + 2], s3 = y[i + 3];
        if (sign > 0)
            for (j = 0; j < k; j++) {
                const double xj = x[j];
                s0 += a0[j] * xj, s1 += a1[j] * xj, s2 += a2[j] * xj, s3 += a3[j] * xj;
            }
        else
            for (j = 0; j < k; j++) {
                const double xj = x[j];
                s0 -= a0[j] * xj, s1 -= a1[j] * xj, s2 -= a2[j] * xj, s3 -= a3[j] * xj;
            }
        y[i] = s0, y[i + 1] = s1, y[i + 2] = s2, y[i + 3] = s3;
    }
    for (; i < n; i++) {
        const double *a = A + i * k;
        double s = y[i];
        if (sign > 0)
            for (j = 0; j < k; j++) s += a[j] * x[j];
        else
            for (j = 0; j < k; j++) s -= a[j] * x[j];
        y[i] = s;
    }
}

/* b[q] -= f_l c_l[q] (q < m) for l in [0, len) ascending, f_l = f[l], c_l = c + l cs, the terms
   with f_l = 0 skipped if skip (the elimination's "if (f == 0.0) continue"): the same operations
   on each element, in the same order, as one axpy of a row at a time, four rows of c a pass
   (each b[q] loaded and stored once for four updates). */
static void row_update(size_t m, size_t len, const double *restrict f, const double *restrict c, size_t cs,
                       double *restrict b, int skip)
{
    size_t l = 0, q;
    for (; l + 4 <= len; l += 4) {
        const double f0 = f[l], f1 = f[l + 1], f2 = f[l + 2], f3 = f[l + 3];
        const double *restrict c0 = c + l * cs, *restrict c1 = c0 + cs, *restrict c2 = c1 + cs,
                     *restrict c3 = c2 + cs;
        if (!skip || (f0 != 0.0 && f1 != 0.0 && f2 != 0.0 && f3 != 0.0)) {
            for (q = 0; q < m; q++) {
                double t = b[q];
                t -= f0 * c0[q];
                t -= f1 * c1[q];
                t -= f2 * c2[q];
                t -= f3 * c3[q];
                b[q] = t;
            }
        } else {
            size_t r;
            for (r = 0; r < 4; r++) {
                const double x = f[l + r];
                const double *restrict p = c + (l + r) * cs;
                if (x == 0.0) continue;
                for (q = 0; q < m; q++) b[q] -= x * p[q];
            }
        }
    }
    for (; l < len; l++) {
        const double x = f[l];
        const double *restrict p = c + l * cs;
        if (skip && x == 0.0) continue;
        for (q = 0; q < m; q++) b[q] -= x * p[q];
    }
}

/* LU with partial pivoting (the multipliers stored below the diagonal, piv[k] the row swapped
   with k at step k), then the forward and back substitutions on B row by row.  Each element of
   B sees exactly the operations of the elimination that updates B alongside A (the swaps first,
   then b_ij -= l_ik b_kj in ascending k, skipping l_ik = 0; then b_kj -= u_ki x_ij in ascending i
   and the division by u_kk), so the result is the same to the last bit; the row updates run
   with the sums in registers instead of one pass over the rows of B per step. */
static int lu_factor(size_t n, double *A, size_t *piv)
{
    size_t i, j, k;
    for (k = 0; k < n; k++) {
        size_t p = k;
        double big = fabs(A[k * n + k]);
        for (i = k + 1; i < n; i++) {
            if (fabs(A[i * n + k]) > big) {
                big = fabs(A[i * n + k]);
                p = i;
            }
        }
        if (!(big > 0.0)) return 1;                    /* singular (or NaN) */
        piv[k] = p;
        if (p != k)
            for (j = 0; j < n; j++) { double t = A[k * n + j]; A[k * n + j] = A[p * n + j]; A[p * n + j] = t; }
        for (i = k + 1; i < n; i++) {
            double *restrict ai = A + i * n;             /* row i: never row k */
            const double *restrict ak = A + k * n;
            const double f = ai[k] / ak[k];
            if (f == 0.0) {
                ai[k] = 0.0;                           /* the multiplier: 0 (or -0: skipped alike) */
                continue;
            }
            ai[k] = f;
            for (j = k + 1; j < n; j++) ai[j] -= f * ak[j];
        }
    }
    return 0;
}

/* X = A^-1 B in place in B (n x m, rows ldb apart) from lu_factor's LU and piv; column by column
   the same operations whatever m, so B may be solved for in parts. */
static void lu_solve(size_t n, size_t m, const double *A, const size_t *piv, double *B, size_t ldb)
{
    size_t i, j, k;
    for (k = 0; k < n; k++)                             /* the swaps, in order */
        if (piv[k] != k)
            for (j = 0; j < m; j++) {
                double t = B[k * ldb + j];
                B[k * ldb + j] = B[piv[k] * ldb + j];
                B[piv[k] * ldb + j] = t;
            }
    for (i = 1; i < n; i++)                             /* forward: b_i -= l_ik b_k, k < i */
        row_update(m, i, A + i * n, B, ldb, B + i * ldb, 1);
    for (k = n; k-- > 0;) {                             /* back substitution, row by row: */
        double *restrict bk = B + k * ldb;              /* each b_kj -= a_ki b_ij in ascending i */
        const double d = A[k * n + k];
        row_update(m, n - k - 1, A + k * n + k + 1, B + (k + 1) * ldb, ldb, bk, 0);
        for (j = 0; j < m; j++) bk[j] /= d;
    }
}

int smw_solve(size_t n, size_t m, double *A, double *B, size_t *piv)
{
    if (lu_factor(n, A, piv)) return 1;
    lu_solve(n, m, A, piv, B, m);
    return 0;
}

static const double PADE13[14] = {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                                  1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
                                  33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0};
static const double THETA13 = 5.371920351148152;
/* the degrees below 13 (Higham 2005, Table 2.3): b of [m/m] for m = 3, 5, 7, 9, and theta_m */
static const double PADE_LOW[4][10] = {
    {120.0, 60.0, 12.0, 1.0},
    {30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0},
    {17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0},
    {17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0, 110880.0, 3960.0, 90.0, 1.0}};
static const double THETA_LOW[4] = {1.495585217958292e-2, 2.539398330063230e-1, 9.504178996162932e-1,
                                    2.097847961257068e0};

/* Parlett-Reinsch balancing in radix 2 (exact in floating point): B <- D^-1 B D, d the
   diagonal of D.  The plant's low-pass states couple to the modes with entries of 1e9 and
   more beside entries of order 1; without it the scaling and squaring works on that norm
   and loses the small entries (the roll angle's integral drifted by 1e-4). */
static void balance(size_t n, double *B, double *d)
{
    size_t i, j;
    int it, done = 0;
    for (i = 0; i < n; i++) d[i] = 1.0;
    for (it = 0; it < 60 && !done; it++) {
        done = 1;
        for (i = 0; i < n; i++) {
            double c = 0.0, r = 0.0, f = 1.0, g, s;
            for (j = 0; j < n; j++)
                if (j != i) {
                    c += fabs(B[j * n + i]);
                    r += fabs(B[i * n + j]);
                }
            if (c == 0.0 || r == 0.0) continue;
            s = c + r;
            g = r / 2.0;
            while (c < g) {
                f *= 2.0;
                c *= 4.0;
            }
            g = r * 2.0;
            while (c >= g) {
                f /= 2.0;
                c /= 4.0;
            }
            if ((c + r) / f < 0.95 * s) {
                done = 0;
                d[i] *= f;
                for (j = 0; j < n; j++) {
                    B[i * n + j] /= f;
                    B[j * n + i] *= f;
                }
            }
        }
    }
}

/* e^A; c0 > 0: only the columns c0.. of the result are wanted, and without squarings (a small
   norm) only those are solved for (the others are then zero), column by column the same
   operations: the Van Loan integrals need the right-hand blocks alone. */
static int expm_cols(size_t n, const double *A, double *E, double *work, size_t *piv, size_t c0)
{
    const size_t nn = n * n;
    double *B = work, *B2 = work + nn, *B4 = work + 2 * nn, *B6 = work + 3 * nn, *T = work + 4 * nn,
           *U = work + 5 * nn, *d = work + 6 * nn;
    double norm = 0.0, scale;
    const double *b = PADE13;
    size_t i, j;
    int s = 0, q;

    for (i = 0; i < nn; i++) B[i] = A[i];
    for (i = 0; i < nn; i++)
        if (!isfinite(B[i])) return 1;
    balance(n, B, d);                                   /* e^A = D e^(D^-1 A D) D^-1 */
    for (j = 0; j < n; j++) {                           /* 1-norm: largest column sum */
        double c = 0.0;
        for (i = 0; i < n; i++) c += fabs(B[i * n + j]);
        if (c > norm) norm = c;
    }
    if (!isfinite(norm)) return 1;
    for (q = 0; q < 4 && norm > THETA_LOW[q]; q++) {}
    if (q < 4) {                                        /* m = 2q + 3, no scaling */
        const int mdeg = 2 * q + 3;
        const double *c = PADE_LOW[q];
        double *P[5];                                   /* B^0 (unused), B2, B4, B6, B8 (in T) */
        int k;
        P[0] = NULL, P[1] = B2, P[2] = B4, P[3] = B6, P[4] = T;
        smw_matmul(n, n, n, B, B, B2);
        for (k = 2; 2 * k <= mdeg - 1; k++) smw_matmul(n, n, n, P[k - 1], B2, P[k]);
        /* U = B (b_m B^(m-1) + ... + b3 B2 + b1 I): the sum into E (scratch) */
        for (i = 0; i < nn; i++) {
            double acc = 0.0;
            for (k = (mdeg - 1) / 2; k >= 1; k--) acc += c[2 * k + 1] * P[k][i];
            E[i] = acc;
        }
        for (i = 0; i < n; i++) E[i * n + i] += c[1];
        smw_matmul(n, n, n, B, E, U);
        /* V = b_(m-1) B^(m-1) + ... + b2 B2 + b0 I   (into E) */
        for (i = 0; i < nn; i++) {
            double acc = 0.0;
            for (k = (mdeg - 1) / 2; k >= 1; k--) acc += c[2 * k] * P[k][i];
            E[i] = acc;
        }
        for (i = 0; i < n; i++) E[i * n + i] += c[0];
    } else {
        if (norm > THETA13) s = (int)ceil(log2(norm / THETA13));
        if (s < 0) s = 0;
        scale = ldexp(1.0, -s);
        for (i = 0; i < nn; i++) B[i] *= scale;
        smw_matmul(n, n, n, B, B, B2);
        smw_matmul(n, n, n, B2, B2, B4);
        smw_matmul(n, n, n, B4, B2, B6);

        /* U = B (B6 (b13 B6 + b11 B4 + b9 B2) + b7 B6 + b5 B4 + b3 B2 + b1 I) */
        for (i = 0; i < nn; i++) T[i] = b[13] * B6[i] + b[11] * B4[i] + b[9] * B2[i];
        smw_matmul(n, n, n, B6, T, E);                  /* E used as scratch */
        for (i = 0; i < nn; i++) E[i] += b[7] * B6[i] + b[5] * B4[i] + b[3] * B2[i];
        for (i = 0; i < n; i++) E[i * n + i] += b[1];
        smw_matmul(n, n, n, B, E, U);
        /* V = B6 (b12 B6 + b10 B4 + b8 B2) + b6 B6 + b4 B4 + b2 B2 + b0 I   (into E) */
        for (i = 0; i < nn; i++) T[i] = b[12] * B6[i] + b[10] * B4[i] + b[8] * B2[i];
        smw_matmul(n, n, n, B6, T, E);
        for (i = 0; i < nn; i++) E[i] += b[6] * B6[i] + b[4] * B4[i] + b[2] * B2[i];
        for (i = 0; i < n; i++) E[i * n + i] += b[0];
    }
    /* (V - U) X = (V + U): T = V - U, E = V + U */
    for (i = 0; i < nn; i++) {
        T[i] = E[i] - U[i];
        E[i] = E[i] + U[i];
    }
    if (s > 0) c0 = 0;                                  /* the squarings need every column */
    if (lu_factor(n, T, piv)) return 1;
    lu_solve(n, n - c0, T, piv, E + c0, n);
    for (i = 0; i < n; i++)
        for (j = 0; j < c0; j++) E[i * n + j] = 0.0;
    for (q = 0; q < s; q++) {                           /* square s times */
        memcpy(T, E, nn * sizeof(double));
        smw_matmul(n, n, n, T, T, E);
    }
    for (i = 0; i < n; i++)                             /* undo the balancing */
        for (j = 0; j < n; j++) E[i * n + j] *= d[i] / d[j];
    for (i = 0; i < nn; i++)
        if (!isfinite(E[i])) return 1;
    return 0;
}

int smw_expm(size_t n, const double *A, double *E, double *work, size_t *piv)
{
    return expm_cols(n, A, E, work, piv, 0);
}

int smw_expm_right(size_t n, size_t c0, const double *A, double *E, double *work, size_t *piv)
{
    return expm_cols(n, A, E, work, piv, c0 < n ? c0 : n);
}

/* C = A^T B, A (k x n), B (k x m). */
void smw_matmul_tn(size_t n, size_t k, size_t m, const double *restrict A, const double *restrict B,
                   double *restrict C)
{
    gemm(n, k, m, A, 1, n, B, m, 1, C, 0);
}

/* C = A B^T, A (n x k), B (m x k). */
void smw_matmul_nt(size_t n, size_t k, size_t m, const double *restrict A, const double *restrict B,
                   double *restrict C)
{
    gemm(n, k, m, A, k, 1, B, 1, k, C, 0);
}

/* X += the upper triangle of Y (j >= i), mirrored: X stays exactly symmetric */
static void add_upper(size_t n, double *X, const double *Y)
{
    size_t i, j;
    for (i = 0; i < n; i++)
        for (j = i; j < n; j++) X[j * n + i] = X[i * n + j] = X[i * n + j] + Y[i * n + j];
}

static void symmetrise(size_t n, double *X)
{
    size_t i, j;
    for (i = 0; i < n; i++)
        for (j = i + 1; j < n; j++) {
            const double s = 0.5 * (X[i * n + j] + X[j * n + i]);
            X[i * n + j] = X[j * n + i] = s;
        }
}

/* the doubling's convergence test on the step H -> Hn (relative to Hn's largest entry): the
   step below round-off, or (the convergence quadratic, r_k+1 ~ r_k^2 c with c = r_k / r_k-1^2
   measured) the next step predicted a hundredth of it, which would leave H unchanged to the
   last bit; then A and G are not needed.  -1: a number is not finite. */
static int dare_converged(size_t nn, const double *Hn, const double *H, double *r_prev)
{
    double diff = 0.0, big = 0.0, scale, r;
    size_t i;
    for (i = 0; i < nn; i++) {
        if (!isfinite(Hn[i])) return -1;
        if (fabs(Hn[i] - H[i]) > diff) diff = fabs(Hn[i] - H[i]);
        if (fabs(Hn[i]) > big) big = fabs(Hn[i]);
    }
    scale = big > 1e-300 ? big : 1e-300;
    r = diff / scale;
    if (diff <= 1e-15 * scale || (r <= 1e-9 && *r_prev > 0.0 && r * r * r <= 1e-17 * *r_prev * *r_prev)) return 1;
    *r_prev = r;
    return 0;
}

/* H_k+1 = H + A' (H T1), T1 = W^-1 A (the upper triangle, mirrored; T2, At, Hn scratch),
   dare_converged on the step, and H = H_k+1: the step both phases of smw_dare take */
static int dare_h_step(size_t n, const double *A, double *H, const double *T1, double *T2, double *At,
                       double *Hn, double *r_prev)
{
    int c;
    smw_matmul(n, n, n, H, T1, T2);
    gemm(n, n, n, A, 1, n, T2, n, 1, At, 1);
    memcpy(Hn, H, n * n * sizeof(double));
    add_upper(n, Hn, At);
    c = dare_converged(n * n, Hn, H, r_prev);
    memcpy(H, Hn, n * n * sizeof(double));
    return c;
}

/*
 * The discrete Riccati equation X = A'XA - (A'XB + S)(R + B'XB)^-1 (B'XA + S') + Q by the
 * structure-preserving doubling algorithm (Chu, Fan and Lin 2005), on the equivalent
 * equation without cross term (A - B R^-1 S', Q - S R^-1 S'):
 *     W = I + G_k H_k,  A_k+1 = A_k W^-1 A_k,  G_k+1 = G_k + A_k W^-1 G_k A_k',
 *     H_k+1 = H_k + A_k' H_k W^-1 A_k,   G_0 = B R^-1 B',  H_0 = Q,  H_k -> X.
 * While G_k has low rank it is kept as G_k = U_k Sinv_k^-1 U_k' (U_0 = B, Sinv_0 = R, U_k:
 * n x r, r = m 2^k) and W^-1 applied by Woodbury: with N = Sinv + U'HU (r x r),
 *     W^-1 A = A - U N^-1 (HU)'A,  W^-1 U = U N^-1 Sinv,  so
 *     G_k+1 = G_k + (AU) N^-1 (AU)':  U_k+1 = [U, AU],  Sinv_k+1 = diag(Sinv, N),
 * and a step's n x n factorisation and two n x n solves become r x r ones (the default
 * wing's Kalman filter, 103 states and 11 sensors: r = 11, 22, 44, three of its 12 steps,
 * before G is formed; callgrind, its Riccati equation at 1 ms: 242e6 -> 221e6 instructions).
 * Once 2r > n, G = U Sinv^-1 U' and the steps go on dense.  The same algorithm as the pythonfmu runtime's dare
 * (smartwing_fmu_common.py), with the same convergence test (dare_converged); H is updated
 * first, so the converged iteration skips G and A.  S may be NULL.  Returns 0 and X (n x n),
 * or nonzero if a solve is singular, a number is not finite or it does not converge in 60
 * doublings.
 */
size_t smw_dare_workspace(size_t n, size_t m)
{
    const size_t d = n > m ? n : m;                          /* U, Sinv and T2 also when m > n */
    return 8 * n * n + 6 * d * d + 2 * n * m + m * m + 1;
}

int smw_dare(size_t n, size_t m, const double *A0, const double *B, const double *Q0, const double *R,
             const double *S, double *X, const smw_alloc *a, double *ws)
{
    const size_t nn = n * n, d = n > m ? n : m, dd = d * d, nws = smw_dare_workspace(n, m);
    /* ws: the caller's workspace of smw_dare_workspace(n, m) doubles (the filter's, whose pages
       its Van Loan exponential has touched already: a fresh block costs a page fault per 4 KiB),
       or NULL: allocated here */
    double *blk = ws ? ws : (double *)a->calloc_fn(nws, sizeof(double));
    size_t *piv = (size_t *)a->calloc_fn(2 * n + m + 1, sizeof(size_t));
    double *A, *G, *H, *W, *T1, *T2, *Hn, *At, *RS, *Rc, *U, *U2, *Si, *S2, *HU, *Nf, r_prev = 0.0;
    size_t i, j, it = 0, r = m;
    int rc = 1, c;
    if (!blk || !piv) goto done;
    if (ws) memset(ws, 0, nws * sizeof(double));
    A = blk; G = A + nn; H = G + nn; W = H + nn;
    T1 = W + nn; Hn = T1 + nn; At = Hn + nn; HU = At + nn;
    T2 = HU + nn; U = T2 + dd; U2 = U + dd; Si = U2 + dd; S2 = Si + dd; Nf = S2 + dd;
    RS = Nf + dd; Rc = RS + n * m;
    memcpy(A, A0, nn * sizeof(double));
    memcpy(H, Q0, nn * sizeof(double));
    if (S) {                                                 /* A -= B R^-1 S', Q -= S R^-1 S' */
        for (i = 0; i < m; i++)
            for (j = 0; j < n; j++) RS[i * n + j] = S[j * m + i];
        memcpy(Rc, R, m * m * sizeof(double));
        if (smw_solve(m, n, Rc, RS, piv)) goto done;
        smw_matmul(n, m, n, B, RS, T1);
        for (i = 0; i < nn; i++) A[i] -= T1[i];
        smw_matmul(n, m, n, S, RS, T1);
        for (i = 0; i < nn; i++) H[i] -= T1[i];
    }
    symmetrise(n, H);
    memcpy(U, B, n * m * sizeof(double));                    /* U_0 = B (n x r), Sinv_0 = R (r x r) */
    memcpy(Si, R, m * m * sizeof(double));
    symmetrise(m, Si);
    for (; it < 60 && 2 * r <= n; it++) {                    /* the low-rank steps */
        smw_matmul(n, n, r, H, U, HU);                       /* HU */
        smw_matmul_tn(r, n, r, U, HU, Nf);                   /* N = Sinv + U'HU */
        for (i = 0; i < r * r; i++) Nf[i] += Si[i];
        symmetrise(r, Nf);
        memcpy(S2, Nf, r * r * sizeof(double));              /* N kept for Sinv_k+1 */
        smw_matmul_tn(r, n, n, HU, A, T2);                   /* T2 = N^-1 (HU)'A (r x n) */
        if (smw_solve(r, n, S2, T2, piv)) goto done;
        smw_matmul(n, r, n, U, T2, T1);                      /* T1 = W^-1 A = A - U T2 */
        for (i = 0; i < nn; i++) T1[i] = A[i] - T1[i];
        c = dare_h_step(n, A, H, T1, T2, At, Hn, &r_prev);
        if (c) goto converged;
        smw_matmul(n, n, r, A, U, T2);                       /* U_k+1 = [U, AU] */
        for (i = 0; i < n; i++) {
            memcpy(U2 + i * 2 * r, U + i * r, r * sizeof(double));
            memcpy(U2 + i * 2 * r + r, T2 + i * r, r * sizeof(double));
        }
        memcpy(U, U2, n * 2 * r * sizeof(double));
        memset(S2, 0, 4 * r * r * sizeof(double));           /* Sinv_k+1 = diag(Sinv, N) */
        for (i = 0; i < r; i++)
            for (j = 0; j < r; j++) {
                S2[i * 2 * r + j] = Si[i * r + j];
                S2[(r + i) * 2 * r + r + j] = Nf[i * r + j];
            }
        r *= 2;
        memcpy(Si, S2, r * r * sizeof(double));
        smw_matmul(n, n, n, A, T1, Hn);                      /* A = A W^-1 A */
        memcpy(A, Hn, nn * sizeof(double));
    }
    for (i = 0; i < r; i++)                                  /* G = U Sinv^-1 U' */
        for (j = 0; j < n; j++) T2[i * n + j] = U[j * r + i];
    if (smw_solve(r, n, Si, T2, piv)) goto done;
    smw_matmul(n, r, n, U, T2, G);
    symmetrise(n, G);
    for (; it < 60; it++) {
        smw_matmul(n, n, n, G, H, W);                        /* W = I + G H, factorised */
        for (i = 0; i < n; i++) W[i * n + i] += 1.0;
        if (lu_factor(n, W, piv)) goto done;
        memcpy(T1, A, nn * sizeof(double));                  /* T1 = W^-1 A */
        lu_solve(n, n, W, piv, T1, n);
        c = dare_h_step(n, A, H, T1, T2, At, Hn, &r_prev);
        if (c) goto converged;
        memcpy(T2, G, nn * sizeof(double));                  /* T2 = W^-1 G */
        lu_solve(n, n, W, piv, T2, n);
        smw_matmul(n, n, n, A, T2, Hn);                      /* G += (A W^-1 G) A' (symmetric, upper) */
        gemm(n, n, n, Hn, n, 1, A, 1, n, At, 1);
        add_upper(n, G, At);
        smw_matmul(n, n, n, A, T1, Hn);                      /* A = A W^-1 A */
        memcpy(A, Hn, nn * sizeof(double));
    }
    goto done;
converged:
    if (c < 0) goto done;
    memcpy(X, H, nn * sizeof(double));
    rc = 0;
done:
    if (!ws) a->free_fn(blk);
    a->free_fn(piv);
    return rc;
}
