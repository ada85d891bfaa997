/*
 * Small dense linear algebra for the native runtime (row-major, no BLAS): matrix
 * product, LU solve with partial pivoting, and the matrix exponential.
 *
 * expm: scaling and squaring with the [13/13] Pade approximant (Higham 2005, "The
 * scaling and squaring method for the matrix exponential revisited", SIAM J. Matrix
 * Anal. Appl. 26, Alg. 2.3 at its top degree): with s = max(0, ceil(log2(|A|_1 / 5.37)))
 * and B = A / 2^s,
 *     U = B (B6 (b13 B6 + b11 B4 + b9 B2) + b7 B6 + b5 B4 + b3 B2 + b1 I)
 *     V =    B6 (b12 B6 + b10 B4 + b8 B2) + b6 B6 + b4 B4 + b2 B2 + b0 I
 *     e^A = ((V - U)^-1 (V + U))^(2^s).
 * The same algorithm as the pythonfmu backend (fmu_src/smartwing_fmu_common.py), so both
 * backends step with the same Phi, Gamma to round-off.
 */
#include <math.h>
#include <string.h>

#include "smartwing_runtime.h"

/* The products below accumulate each element over l in ascending order, exactly as the
   plain triple loop c_ij = sum_l a_il b_lj does (terms with a zero factor a_il skipped,
   which leaves a finite sum unchanged), eight columns at a time in registers: the same
   result to the last bit, about four times fewer instructions than one element at a time
   (benchmarks/first_step.py).  C must not overlap A or B (restrict). */
#define SMW_BLOCK 8

void smw_matmul(size_t n, size_t k, size_t m, const double *restrict A, const double *restrict B,
                double *restrict C)
{
    size_t i, j, l, q;
    for (i = 0; i < n; i++) {
        const double *a = A + i * k;
        double *c = C + i * m;
        for (j = 0; j + SMW_BLOCK <= m; j += SMW_BLOCK) {
            double s[SMW_BLOCK] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
            for (l = 0; l < k; l++) {
                const double al = a[l];
                const double *b = B + l * m + j;
                if (al == 0.0) continue;
                for (q = 0; q < SMW_BLOCK; q++) s[q] += al * b[q];
            }
            for (q = 0; q < SMW_BLOCK; q++) c[j + q] = s[q];
        }
        for (; j < m; j++) {
            double t = 0.0;
            for (l = 0; l < k; l++)
                if (a[l] != 0.0) t += a[l] * B[l * m + j];
            c[j] = t;
        }
    }
}

/* y_i += sum_j A_ij x_j (sign > 0) or y_i -= A_ij x_j term by term (sign < 0), j ascending
   as in the plain loop, four rows at a time: four independent chains of additions instead of
   one, whose latency bounds a matrix-vector product (the plant's and the controller's steps). */
void smw_gemv(size_t n, size_t k, const double *restrict A, const double *restrict x, double *restrict y,
              int sign)
{
    size_t i, j;
    for (i = 0; i + 4 <= n; i += 4) {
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

int smw_solve(size_t n, size_t m, double *A, double *B, size_t *piv)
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
        if (p != k) {
            for (j = 0; j < n; j++) { double t = A[k * n + j]; A[k * n + j] = A[p * n + j]; A[p * n + j] = t; }
            for (j = 0; j < m; j++) { double t = B[k * m + j]; B[k * m + j] = B[p * m + j]; B[p * m + j] = t; }
        }
        for (i = k + 1; i < n; i++) {
            double *restrict ai = A + i * n, *restrict bi = B + i * m;     /* row i: never row k */
            const double *restrict ak = A + k * n, *restrict bk = B + k * m;
            const double f = ai[k] / ak[k];
            if (f == 0.0) continue;
            ai[k] = f;
            for (j = k + 1; j < n; j++) ai[j] -= f * ak[j];
            for (j = 0; j < m; j++) bi[j] -= f * bk[j];
        }
    }
    for (k = n; k-- > 0;) {                             /* back substitution, row by row: */
        double *restrict bk = B + k * m;                /* each b_kj -= a_ki b_ij in ascending i */
        const double d = A[k * n + k];
        for (i = k + 1; i < n; i++) {
            const double a = A[k * n + i];
            const double *restrict bi = B + i * m;
            for (j = 0; j < m; j++) bk[j] -= a * bi[j];
        }
        for (j = 0; j < m; j++) bk[j] /= d;
    }
    return 0;
}

static const double PADE13[14] = {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                                  1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
                                  33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0};
static const double THETA13 = 5.371920351148152;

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

int smw_expm(size_t n, const double *A, double *E, double *work, size_t *piv)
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
    if (norm > THETA13) s = (int)ceil(log2(norm / THETA13));
    if (s < 0) s = 0;
    scale = ldexp(1.0, -s);
    for (i = 0; i < nn; i++) B[i] *= scale;
    smw_matmul(n, n, n, B, B, B2);
    smw_matmul(n, n, n, B2, B2, B4);
    smw_matmul(n, n, n, B4, B2, B6);

    /* U = B (B6 (b13 B6 + b11 B4 + b9 B2) + b7 B6 + b5 B4 + b3 B2 + b1 I) */
    for (i = 0; i < nn; i++) T[i] = b[13] * B6[i] + b[11] * B4[i] + b[9] * B2[i];
    smw_matmul(n, n, n, B6, T, E);                      /* E used as scratch */
    for (i = 0; i < nn; i++) E[i] += b[7] * B6[i] + b[5] * B4[i] + b[3] * B2[i];
    for (i = 0; i < n; i++) E[i * n + i] += b[1];
    smw_matmul(n, n, n, B, E, U);
    /* V = B6 (b12 B6 + b10 B4 + b8 B2) + b6 B6 + b4 B4 + b2 B2 + b0 I   (into E) */
    for (i = 0; i < nn; i++) T[i] = b[12] * B6[i] + b[10] * B4[i] + b[8] * B2[i];
    smw_matmul(n, n, n, B6, T, E);
    for (i = 0; i < nn; i++) E[i] += b[6] * B6[i] + b[4] * B4[i] + b[2] * B2[i];
    for (i = 0; i < n; i++) E[i * n + i] += b[0];
    /* (V - U) X = (V + U): T = V - U, E = V + U */
    for (i = 0; i < nn; i++) {
        T[i] = E[i] - U[i];
        E[i] = E[i] + U[i];
    }
    if (smw_solve(n, n, T, E, piv)) return 1;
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

/* C = A^T B, A (k x n), B (k x m). */
void smw_matmul_tn(size_t n, size_t k, size_t m, const double *restrict A, const double *restrict B,
                   double *restrict C)
{
    size_t i, j, l, q;
    for (i = 0; i < n; i++) {
        double *c = C + i * m;
        for (j = 0; j + SMW_BLOCK <= m; j += SMW_BLOCK) {
            double s[SMW_BLOCK] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
            for (l = 0; l < k; l++) {
                const double al = A[l * n + i];
                const double *b = B + l * m + j;
                if (al == 0.0) continue;
                for (q = 0; q < SMW_BLOCK; q++) s[q] += al * b[q];
            }
            for (q = 0; q < SMW_BLOCK; q++) c[j + q] = s[q];
        }
        for (; j < m; j++) {
            double t = 0.0;
            for (l = 0; l < k; l++)
                if (A[l * n + i] != 0.0) t += A[l * n + i] * B[l * m + j];
            c[j] = t;
        }
    }
}

/* C = A B^T, A (n x k), B (m x k): dot products in ascending l, four at a time. */
void smw_matmul_nt(size_t n, size_t k, size_t m, const double *restrict A, const double *restrict B,
                   double *restrict C)
{
    size_t i, j, l;
    for (i = 0; i < n; i++) {
        const double *a = A + i * k;
        for (j = 0; j + 4 <= m; j += 4) {
            const double *b0 = B + j * k, *b1 = b0 + k, *b2 = b1 + k, *b3 = b2 + k;
            double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
            for (l = 0; l < k; l++) {
                const double al = a[l];
                s0 += al * b0[l];
                s1 += al * b1[l];
                s2 += al * b2[l];
                s3 += al * b3[l];
            }
            C[i * m + j] = s0, C[i * m + j + 1] = s1, C[i * m + j + 2] = s2, C[i * m + j + 3] = s3;
        }
        for (; j < m; j++) {
            double s = 0.0;
            for (l = 0; l < k; l++) s += a[l] * B[j * k + l];
            C[i * m + j] = s;
        }
    }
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

/*
 * The discrete Riccati equation X = A'XA - (A'XB + S)(R + B'XB)^-1 (B'XA + S') + Q by the
 * structure-preserving doubling algorithm (Chu, Fan and Lin 2005), on the equivalent
 * equation without cross term (A - B R^-1 S', Q - S R^-1 S'):
 *     W = I + G_k H_k,  A_k+1 = A_k W^-1 A_k,  G_k+1 = G_k + A_k W^-1 G_k A_k',
 *     H_k+1 = H_k + A_k' H_k W^-1 A_k,   G_0 = B R^-1 B',  H_0 = Q,  H_k -> X.
 * The same algorithm as the pythonfmu runtime's dare (smartwing_fmu_common.py).  S may be
 * NULL.  Returns 0 and X (n x n), or nonzero if a solve is singular, a number is not finite
 * or it does not converge in 60 doublings.
 */
int smw_dare(size_t n, size_t m, const double *A0, const double *B, const double *Q0, const double *R,
             const double *S, double *X, const smw_alloc *a)
{
    const size_t nn = n * n;
    double *blk = (double *)a->calloc_fn(9 * nn + 3 * n * m + 2 * m * m + 2 * n * n, sizeof(double));
    size_t *piv = (size_t *)a->calloc_fn(2 * n + m + 1, sizeof(size_t));
    double *A, *G, *H, *W, *WAG, *T1, *T2, *Hn, *At, *RB, *Rc, *RS, *T3;
    size_t i, j, it;
    int rc = 1;
    if (!blk || !piv) goto done;
    A = blk; G = A + nn; H = G + nn; W = H + nn; WAG = W + nn; /* n x 2n */
    T1 = WAG + 2 * nn; T2 = T1 + nn; Hn = T2 + nn; At = Hn + nn;
    RB = At + nn; RS = RB + n * m; T3 = RS + n * m; Rc = T3 + n * m;
    memcpy(A, A0, nn * sizeof(double));
    memcpy(H, Q0, nn * sizeof(double));
    /* RB = R^-1 B' (m x n), RS = R^-1 S' */
    for (i = 0; i < m; i++)
        for (j = 0; j < n; j++) RB[i * n + j] = B[j * m + i];
    memcpy(Rc, R, m * m * sizeof(double));
    if (smw_solve(m, n, Rc, RB, piv)) goto done;
    if (S) {
        for (i = 0; i < m; i++)
            for (j = 0; j < n; j++) RS[i * n + j] = S[j * m + i];
        memcpy(Rc, R, m * m * sizeof(double));
        if (smw_solve(m, n, Rc, RS, piv)) goto done;
        smw_matmul(n, m, n, B, RS, T1);                      /* A -= B R^-1 S' */
        for (i = 0; i < nn; i++) A[i] -= T1[i];
        smw_matmul(n, m, n, S, RS, T1);                      /* Q -= S R^-1 S' */
        for (i = 0; i < nn; i++) H[i] -= T1[i];
    }
    smw_matmul(n, m, n, B, RB, G);
    symmetrise(n, G);
    symmetrise(n, H);
    for (it = 0; it < 60; it++) {
        double diff = 0.0, big = 0.0;
        smw_matmul(n, n, n, G, H, W);                        /* W = I + G H */
        for (i = 0; i < n; i++) W[i * n + i] += 1.0;
        for (i = 0; i < n; i++)                              /* WAG = W^-1 [A G] */
            for (j = 0; j < n; j++) {
                WAG[i * 2 * n + j] = A[i * n + j];
                WAG[i * 2 * n + n + j] = G[i * n + j];
            }
        if (smw_solve(n, 2 * n, W, WAG, piv)) goto done;
        for (i = 0; i < n; i++)                              /* T1 = W^-1 A, T2 = W^-1 G */
            for (j = 0; j < n; j++) {
                T1[i * n + j] = WAG[i * 2 * n + j];
                T2[i * n + j] = WAG[i * 2 * n + n + j];
            }
        smw_matmul(n, n, n, H, T1, W);                       /* Hn = H + A' (H W^-1 A) */
        smw_matmul_tn(n, n, n, A, W, Hn);
        for (i = 0; i < nn; i++) Hn[i] += H[i];
        smw_matmul(n, n, n, A, T2, W);                       /* G += (A W^-1 G) A' */
        smw_matmul_nt(n, n, n, W, A, At);
        for (i = 0; i < nn; i++) G[i] += At[i];
        smw_matmul(n, n, n, A, T1, W);                       /* A = A W^-1 A */
        memcpy(A, W, nn * sizeof(double));
        symmetrise(n, Hn);
        symmetrise(n, G);
        for (i = 0; i < nn; i++) {
            if (!isfinite(Hn[i])) goto done;
            if (fabs(Hn[i] - H[i]) > diff) diff = fabs(Hn[i] - H[i]);
            if (fabs(Hn[i]) > big) big = fabs(Hn[i]);
        }
        memcpy(H, Hn, nn * sizeof(double));
        if (diff <= 1e-15 * (big > 1e-300 ? big : 1e-300)) {
            memcpy(X, H, nn * sizeof(double));
            rc = 0;
            goto done;
        }
    }
done:
    a->free_fn(blk);
    a->free_fn(piv);
    return rc;
}
