/*
 * smartwing plant: the reduced aeroelastic wing of one case, stepped exactly.
 *
 * State x = [phi, dP, chi (n), chi' (n)] (N = 2 + 2n), input V (ne electrode voltages),
 * dV = V - V_trim (V_trim: the trim of the design roll rate P_d):
 *
 *     phi'  = dP + P_d                                  roll angle (P = dP + P_d)
 *     dP'   = -a dP + b . dV                             roll (Section III corrected)
 *     chi'' = -Lambda chi - C_chi chi' + F_chi dV        retained modes (Eqs 94-98)
 *
 * i.e. x' = A x + B dV + c.  The input is held over a communication step (zero-order
 * hold), so the step is exact for any h:
 *
 *     x(t + h) = Phi(h) x(t) + Gamma(h) [dV; 1],
 *     [[Phi, Gamma], [0, I]] = expm([[A, [B c]], [0, 0]] h)          (cached per h)
 *
 * Outputs y = C_out x + D_out u + y0 (u = [dV; noise], the inputs), written to the value
 * references vr_out: roll angle, rate and acceleration, chi, chi', chi'', the tip
 * displacements and accelerations, V_held and the sensor signals (rows built by
 * builder/fmi/content.py, fmu_data).  They are latched (docs/model.md, "Ports that do not
 * depend on the master's ordering"): in Initialization Mode they follow the inputs; from
 * fmi2ExitInitializationMode on they are computed only at the end of each doStep, from the
 * new state and the inputs held over that step (the left limit at t_k+1), so a master that
 * sets V before it reads the outputs reads the same numbers as one that reads first.  The initial
 * state is x0 = x0_map values[x0_vr] + x0_offset (the parameters roll_angle_0, roll_rate_0 - P_d,
 * chi_0[i], chi_dot_0[i]; each sensor's low-pass starts at the steady state of its signal).
 *
 * Flight envelope (docs/model.md, "Flight envelope"; n_terms P = 5): every array above is
 * affine in the flight basis of the inputs mach and altitude (held over a step like V):
 *
 *     X(mach, z) = X_0 + sum_k>=1 (phi_k - 1) X_k,
 *     phi = [1, theta_K / theta_K,ref, theta_C / theta_C,ref, theta_a / theta_a,ref, U_ref / U]
 *     theta_K = 2 q / beta,  theta_C = 2 q (M^2 - 2) / (beta^3 U),  theta_a = 2 q / (beta U)
 *
 * (piston theory's stiffness, damping and the roll damping; the roll moment per volt goes
 * with theta_K, the trim voltage with 1 / U; X_0 is the reference condition's arrays, so
 * that the plant there is the build's exactly), with q = rho U^2 / 2, U = M a and rho, a of
 * the 1976 standard atmosphere at the geometric altitude z.  The arrays are assembled and
 * (Phi, Gamma) computed again whenever the held condition changes (cached per h and
 * condition); a condition outside the envelope is refused (fmi2Error naming the input).
 * A condition that changes every step (a flight path) interpolates (Phi, Gamma) between
 * exact anchors instead (path_step below; error bound TOL); held and jumping conditions
 * stay exact.  P = 1: the arrays as they are, no flight inputs.
 *
 * Data (resources/smartwing_data.bin), each of the first seven and x0_map, x0_offset as P
 * stacked blocks: A (N x N), B (N x ne), c (N), V_trim (ne), C_out (ny x N), D_out (ny x ne),
 * y0 (ny), vr_V (ne), vr_out (ny), x0_vr (np), x0_map (N x np), x0_offset (N),
 * vr_sample_index (1: the output sample_index, the step count of the latched outputs, 0 at
 * initialisation), n_terms (1), envelope (4), flight_reference (4), vr_flight (2).
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "smartwing_runtime.h"

const char SMW_MODEL_KIND[] = "plant";

#define CACHE 8                  /* (step, condition)s whose (Phi, Gamma) are kept */
#define TERMS 5                  /* the flight basis phi */
#define NARR 9                   /* the arrays assembled from the terms */
/* the flight path (path_step): */
#define TOL 5e-4                 /* the interpolation's error bound, relative to each row's one-step change */
#define MACH_SCALE 5000.0        /* m of altitude per unit Mach in the path's plane */
#define SEG0 50.0                /* the first segment after a jump [scaled m] */
#define SEG_MIN 0.78125          /* SEG0 / 64 */
#define SEG_MAX 3200.0           /* SEG0 2^6; the segments are SEG0 2^j */
#define OFF_LINE 1e-4            /* the path's largest distance from the segment's line, of its length */
#define JUMP 0.0625              /* a change longer than JUMP of the segment is a jump (exact) */

enum { T_A, T_B, T_C, T_VTRIM, T_COUT, T_DOUT, T_Y0, T_X0MAP, T_X0OFF };

struct smw_model {
    size_t N, ne, ny, M, np, P;  /* M = ne + 1 augmented inputs [dV; 1]; np start parameters; P terms */
    const double *term[NARR];    /* the shipped terms, P blocks each */
    size_t size[NARR];           /* elements of one block */
    double *arr[NARR];           /* the arrays at the held condition */
    double *A, *B, *c, *V_trim, *C_out, *D_out, *y0, *x0_offset, *x0_map;
    const double *envelope, *reference;
    double mach, altitude;       /* the condition the arrays are assembled at */
    int valid;                   /* the inputs' condition is inside the envelope */
    size_t *vr_V, *vr_out, *x0_vr, vr_index, vr_flight[2];
    double *x, *x_new, *u, *y;   /* state, scratch state, [dV; 1], scratch outputs */
    double cache_h[CACHE], cache_mach[CACHE], cache_alt[CACHE];
    double *cache_Phi[CACHE], *cache_Gam[CACHE];
    int cache_n, cache_next;
    double *Z, *E, *work;        /* (N + M)^2 each; work 6 (N + M)^2 + N + M */
    size_t *piv;
    /* the flight path (PATH below): sparse terms, the anchors and the path's last step */
    size_t *nz[NARR][TERMS];     /* runs [start, end) of the nonzero elements of term t >= 1 (t = 0: of any) */
    size_t nnz[NARR][TERMS];     /* the number of runs */
    double phi[TERMS];           /* the flight basis at (mach, altitude) */
    int dyn_dirty;               /* A, B, c, x0_map, x0_offset not yet assembled at (mach, altitude) */
    double *anc[3];              /* E[:N] (N x (N + M)) at the anchors a, b, c (exact ZOH) */
    double anc_p[3][2];          /* their points (mach, altitude) */
    double *rown;                /* row 1-norms of E_b - [I 0] */
    int n_anc;                   /* 0: none, 1: b, 2: b and c, 3: a, b and c */
    double anc_h, seg, est;      /* the anchors' step; the segment length (scaled m); the last estimate */
    double prev_mach, prev_alt;  /* the condition of the previous step */
    int prev_changed;            /* the previous step changed the condition */
    double *w, *yb, *yc;         /* [x; dV; 1] (N + M), E_b w, D w (N) */
    double *D, *wd;              /* D = E_c - E_b on its nonzero columns dcol (N x nd), w there (nd) */
    size_t *dcol, nd;
    size_t *out_row, *out_col;   /* the outputs' sparse pattern: row i of [C_out D_out] nonzero in some term at
                                    out_col[out_row[i] .. out_row[i + 1]) (j < N: C_out, N + j: D_out's j) */
};

void smw_model_free(smw_model *m, const smw_alloc *a)
{
    int k;
    if (!m) return;
    for (k = 0; k < CACHE; k++) {
        a->free_fn(m->cache_Phi[k]);
        a->free_fn(m->cache_Gam[k]);
    }
    for (k = 0; k < NARR; k++) {
        int t;
        a->free_fn(m->arr[k]);
        for (t = 0; t < TERMS; t++) a->free_fn(m->nz[k][t]);
    }
    for (k = 0; k < 3; k++) a->free_fn(m->anc[k]);
    a->free_fn(m->rown);
    a->free_fn(m->w);
    a->free_fn(m->yb);
    a->free_fn(m->yc);
    a->free_fn(m->D);
    a->free_fn(m->wd);
    a->free_fn(m->dcol);
    a->free_fn(m->out_row);
    a->free_fn(m->out_col);
    a->free_fn(m->vr_V);
    a->free_fn(m->vr_out);
    a->free_fn(m->x0_vr);
    a->free_fn(m->x);
    a->free_fn(m->x_new);
    a->free_fn(m->y);
    a->free_fn(m->u);
    a->free_fn(m->Z);
    a->free_fn(m->E);
    a->free_fn(m->work);
    a->free_fn(m->piv);
    a->free_fn(m);
}

/* some term t >= 1 of array k is nonzero at element i */
static int nonzero_term(const smw_model *m, int k, size_t i)
{
    int t;
    for (t = 1; t < TERMS; t++)
        if (m->term[k][t * m->size[k] + i] != 0.0) return 1;
    return 0;
}

int smw_model_new(smw_model **out, const smw_data *d, size_t nv, const smw_alloc *a, char *err, size_t len)
{
    smw_model *m = (smw_model *)a->calloc_fn(1, sizeof(smw_model));
    size_t N = 0, ne = 0, ny = 0, np = 0, one = 1, K;
    int k;
    *out = NULL;
    if (!m) {
        snprintf(err, len, "out of memory");
        return 1;
    }
    {
        size_t one1 = 1, four = 4, rows = 0, P;
        const double *pt = smw_data_matrix(d, "n_terms", &one1, &one, err, len);
        if (!pt) goto fail;
        if (!(pt[0] == 1.0 || pt[0] == (double)TERMS)) {
            snprintf(err, len, "model data: n_terms = %g, 1 or %d expected", pt[0], TERMS);
            goto fail;
        }
        P = m->P = (size_t)pt[0];
        if (!(m->term[T_A] = smw_data_matrix(d, "A", &rows, &N, err, len))) goto fail;
        if (N < 2 || rows != P * N) {
            snprintf(err, len, "model data: A is %lu x %lu, %lu blocks of N x N expected", (unsigned long)rows,
                     (unsigned long)N, (unsigned long)P);
            goto fail;
        }
        rows = P * N;
        if (!(m->term[T_B] = smw_data_matrix(d, "B", &rows, &ne, err, len))) goto fail;
        if (!(m->term[T_C] = smw_data_matrix(d, "c", &rows, &one, err, len))) goto fail;
        if (!(m->term[T_X0OFF] = smw_data_matrix(d, "x0_offset", &rows, &one, err, len))) goto fail;
        if (!(m->term[T_X0MAP] = smw_data_matrix(d, "x0_map", &rows, &np, err, len))) goto fail;
        rows = P * ne;
        if (!(m->term[T_VTRIM] = smw_data_matrix(d, "V_trim", &rows, &one, err, len))) goto fail;
        rows = 0;
        if (!(m->term[T_COUT] = smw_data_matrix(d, "C_out", &rows, &N, err, len))) goto fail;
        if (rows % P) {
            snprintf(err, len, "model data: C_out has %lu rows, not %lu blocks", (unsigned long)rows, (unsigned long)P);
            goto fail;
        }
        ny = rows / P;
        if (!(m->term[T_DOUT] = smw_data_matrix(d, "D_out", &rows, &ne, err, len))) goto fail;
        if (!(m->term[T_Y0] = smw_data_matrix(d, "y0", &rows, &one, err, len))) goto fail;
        if (!(m->envelope = smw_data_matrix(d, "envelope", &four, &one, err, len))) goto fail;
        if (!(m->reference = smw_data_matrix(d, "flight_reference", &four, &one, err, len))) goto fail;
        if (P > 1 && !(m->envelope[0] >= 1.0 && m->envelope[0] <= m->envelope[1] && m->envelope[2] >= 0.0 &&
                       m->envelope[2] <= m->envelope[3] && m->reference[0] > 0.0 && m->reference[2] > 0.0 &&
                       m->reference[3] > 0.0)) {
            snprintf(err, len, "model data: envelope or flight_reference out of range");
            goto fail;
        }
    }
    m->np = np;
    m->N = N;
    m->ne = ne;
    m->ny = ny;
    m->M = ne + 1;
    K = N + m->M;
    m->size[T_A] = N * N;
    m->size[T_B] = N * ne;
    m->size[T_C] = N;
    m->size[T_VTRIM] = ne;
    m->size[T_COUT] = ny * N;
    m->size[T_DOUT] = ny * ne;
    m->size[T_Y0] = ny;
    m->size[T_X0MAP] = N * np;
    m->size[T_X0OFF] = N;
    for (k = 0; k < NARR; k++) {
        m->arr[k] = (double *)a->calloc_fn(m->size[k] ? m->size[k] : 1, sizeof(double));
        if (!m->arr[k]) {
            snprintf(err, len, "out of memory");
            goto fail;
        }
        memcpy(m->arr[k], m->term[k], m->size[k] * sizeof(double));   /* P = 1: the arrays as they are */
    }
    m->A = m->arr[T_A];
    m->B = m->arr[T_B];
    m->c = m->arr[T_C];
    m->V_trim = m->arr[T_VTRIM];
    m->C_out = m->arr[T_COUT];
    m->D_out = m->arr[T_DOUT];
    m->y0 = m->arr[T_Y0];
    m->x0_map = m->arr[T_X0MAP];
    m->x0_offset = m->arr[T_X0OFF];
    m->mach = m->altitude = -1.0;
    m->valid = 1;
    {   /* the columns of [C_out D_out] that some flight term has nonzero, row by row */
        size_t i, j, c = 0, pass;
        const size_t P = m->P, W = N + ne;
        if (!(m->out_row = (size_t *)a->calloc_fn(ny + 1, sizeof(size_t)))) {
            snprintf(err, len, "out of memory");
            goto fail;
        }
        for (pass = 0; pass < 2; pass++) {
            for (i = 0, c = 0; i < ny; i++) {
                if (pass) m->out_row[i] = c;
                for (j = 0; j < W; j++) {
                    size_t t;
                    int nz = 0;
                    for (t = 0; t < P && !nz; t++)
                        nz = j < N ? m->term[T_COUT][t * ny * N + i * N + j] != 0.0
                                   : m->term[T_DOUT][t * ny * ne + i * ne + (j - N)] != 0.0;
                    if (!nz) continue;
                    if (pass) m->out_col[c] = j;
                    c++;
                }
            }
            if (!pass && !(m->out_col = (size_t *)a->calloc_fn(c ? c : 1, sizeof(size_t)))) {
                snprintf(err, len, "out of memory");
                goto fail;
            }
        }
        m->out_row[ny] = c;
    }
    m->vr_V = (size_t *)a->calloc_fn(ne ? ne : 1, sizeof(size_t));
    m->vr_out = (size_t *)a->calloc_fn(ny ? ny : 1, sizeof(size_t));
    m->x0_vr = (size_t *)a->calloc_fn(np ? np : 1, sizeof(size_t));
    m->x = (double *)a->calloc_fn(N, sizeof(double));
    m->x_new = (double *)a->calloc_fn(N, sizeof(double));
    m->y = (double *)a->calloc_fn(ny ? ny : 1, sizeof(double));
    m->u = (double *)a->calloc_fn(m->M, sizeof(double));
    m->Z = (double *)a->calloc_fn(K * K, sizeof(double));
    m->E = (double *)a->calloc_fn(K * K, sizeof(double));
    m->work = (double *)a->calloc_fn(6 * K * K + K, sizeof(double));
    m->piv = (size_t *)a->calloc_fn(K, sizeof(size_t));
    if (!m->vr_V || !m->vr_out || !m->x0_vr || !m->x || !m->x_new || !m->y || !m->u || !m->Z || !m->E || !m->work || !m->piv) {
        snprintf(err, len, "out of memory");
        goto fail;
    }
    for (k = 0; k < 3; k++)
        if (!(m->anc[k] = (double *)a->calloc_fn(N * K, sizeof(double)))) {
            snprintf(err, len, "out of memory");
            goto fail;
        }
    m->rown = (double *)a->calloc_fn(N, sizeof(double));
    m->w = (double *)a->calloc_fn(K, sizeof(double));
    m->yb = (double *)a->calloc_fn(N, sizeof(double));
    m->yc = (double *)a->calloc_fn(N, sizeof(double));
    m->D = (double *)a->calloc_fn(N * K, sizeof(double));
    m->wd = (double *)a->calloc_fn(K, sizeof(double));
    m->dcol = (size_t *)a->calloc_fn(K, sizeof(size_t));
    if (!m->rown || !m->w || !m->yb || !m->yc || !m->D || !m->wd || !m->dcol) {
        snprintf(err, len, "out of memory");
        goto fail;
    }
    for (k = 0; k < NARR && m->P == TERMS; k++) {      /* the nonzero elements of each flight term */
        int t;
        size_t i, c;
        for (t = 0; t < TERMS; t++) {   /* t = 0: where any term t >= 1 is nonzero; runs [start, end) */
            int pass;
            for (pass = 0; pass < 2; pass++) {
                size_t *run = pass ? m->nz[k][t] : NULL;
                int on = 0;
                for (i = 0, c = 0; i <= m->size[k]; i++) {
                    const int nz = i < m->size[k] &&
                                   (t ? m->term[k][t * m->size[k] + i] != 0.0 : nonzero_term(m, k, i));
                    if (nz && !on) {
                        if (run) run[2 * c] = i;
                        on = 1;
                    } else if (!nz && on) {
                        if (run) run[2 * c + 1] = i;
                        c++;
                        on = 0;
                    }
                }
                if (!pass && !(m->nz[k][t] = (size_t *)a->calloc_fn(c ? 2 * c : 1, sizeof(size_t)))) {
                    snprintf(err, len, "out of memory");
                    goto fail;
                }
            }
            m->nnz[k][t] = c;
        }
        for (i = 0; i < m->size[k]; i++) m->arr[k][i] = 0.0 + 1.0 * m->term[k][i];   /* the constant elements */
    }
    m->seg = SEG0;
    m->prev_mach = m->prev_alt = -1.0;
    for (k = 0; k < CACHE; k++) {
        m->cache_Phi[k] = (double *)a->calloc_fn(N * N, sizeof(double));
        m->cache_Gam[k] = (double *)a->calloc_fn(N * m->M, sizeof(double));
        if (!m->cache_Phi[k] || !m->cache_Gam[k]) {
            snprintf(err, len, "out of memory");
            goto fail;
        }
    }
    if (smw_data_vrs(d, "vr_V", ne, nv, m->vr_V, err, len) || smw_data_vrs(d, "vr_out", ny, nv, m->vr_out, err, len) ||
        smw_data_vrs(d, "x0_vr", np, nv, m->x0_vr, err, len) ||
        smw_data_vrs(d, "vr_sample_index", 1, nv, &m->vr_index, err, len) ||
        smw_data_vrs(d, "vr_flight", 2, nv, m->vr_flight, err, len))
        goto fail;
    *out = m;
    return 0;
fail:
    smw_model_free(m, a);
    return 1;
}

/* The 1976 standard atmosphere (builder/config/atmosphere.py, the same layers): density
   [kg/m^3] and speed of sound [m/s] at geometric altitude z [m], 0 <= z <= 86 km. */
static void atmosphere(double z, double *rho, double *a_sound)
{
    static const double Hb[7] = {0.0, 11000.0, 20000.0, 32000.0, 47000.0, 51000.0, 71000.0};
    static const double Tb[7] = {288.15, 216.65, 216.65, 228.65, 270.65, 270.65, 214.65};
    static const double Lb[7] = {-0.0065, 0.0, 0.001, 0.0028, 0.0, -0.0028, -0.002};
    static const double pb[7] = {101325.0, 22632.06, 5474.889, 868.0187, 110.9063, 66.93887, 3.956420};
    const double g0 = 9.80665, R = 8.31432, M0 = 0.0289644, gamma = 1.4, r0 = 6356766.0;
    double H = r0 * z / (r0 + z), T, p;
    int i = 6;
    while (i > 0 && H < Hb[i]) i--;
    T = Tb[i] + Lb[i] * (H - Hb[i]);
    p = Lb[i] == 0.0 ? pb[i] * exp(-g0 * M0 * (H - Hb[i]) / (R * Tb[i])) : pb[i] * pow(Tb[i] / T, g0 * M0 / (R * Lb[i]));
    *rho = p * M0 / (R * T);
    *a_sound = sqrt(gamma * R * T / M0);
}

/* 0 if (mach, z) is inside the envelope, else 1 with the message naming the input */
static int check_flight(const smw_model *m, double mach, double z, char *err, size_t len)
{
    const double *e = m->envelope;
    if (!(mach >= e[0] && mach <= e[1])) {
        snprintf(err, len, "input mach = %g is outside the envelope [%g, %g] of this plant FMU", mach, e[0], e[1]);
        return 1;
    }
    if (!(z >= e[2] && z <= e[3])) {
        snprintf(err, len, "input altitude = %g m is outside the envelope [%g, %g] m of this plant FMU", z, e[2], e[3]);
        return 1;
    }
    return 0;
}

/* The flight basis phi at (mach, z) (inside the envelope) */
static void flight_basis(const smw_model *m, double mach, double z, double *phi)
{
    double rho, a_sound, U, q, beta;
    atmosphere(z, &rho, &a_sound);
    U = mach * a_sound;
    q = 0.5 * rho * U * U;
    beta = sqrt(mach * mach - 1.0);
    phi[0] = 1.0;
    phi[1] = 2.0 * q / beta / m->reference[0];
    phi[2] = m->reference[1] != 0.0 ? 2.0 * q * (mach * mach - 2.0) / (beta * beta * beta * U) / m->reference[1] : 0.0;
    phi[3] = 2.0 * q / (beta * U) / m->reference[2];
    phi[4] = m->reference[3] / U;
}

/* Array k at phi: X = 0 + 1 X_0 + sum_t>=1 (phi_t - 1) X_t in this order, element by
   element.  Only the elements where some X_t (t >= 1) is nonzero (nz[k][0]) depend on phi;
   the others hold 0 + 1 X_0 from smw_model_new.  The zeros of each X_t are skipped (adding
   f 0 = +-0 to X[i], never -0 after the first term, leaves it as it is): the same bits as
   the dense sum. */
static void combine(smw_model *m, int k, const double *phi)
{
    double *X = m->arr[k];
    const size_t n = m->size[k];
    const double *X0 = m->term[k];
    const size_t *run = m->nz[k][0];
    size_t i, j, t, c = m->nnz[k][0];
    for (i = 0; i < c; i++)
        for (j = run[2 * i]; j < run[2 * i + 1]; j++) X[j] = 0.0 + 1.0 * X0[j];
    for (t = 1; t < TERMS; t++) {
        const double *Xt = m->term[k] + t * n, f = phi[t] - 1.0;
        run = m->nz[k][t];
        c = m->nnz[k][t];
        for (i = 0; i < c; i++)
            for (j = run[2 * i]; j < run[2 * i + 1]; j++) X[j] += f * Xt[j];
    }
}

/* The dynamics' arrays (A, B, c, the start map) at the held condition, when stale */
static void dynamics(smw_model *m)
{
    if (m->P == 1 || !m->dyn_dirty) return;
    combine(m, T_A, m->phi);
    combine(m, T_B, m->phi);
    combine(m, T_C, m->phi);
    combine(m, T_X0MAP, m->phi);
    combine(m, T_X0OFF, m->phi);
    m->dyn_dirty = 0;
}

/* The output arrays at the inputs' flight condition (P = 5), when it changed (the dynamics'
   arrays when they are needed: dynamics()); m->valid = 0 (the arrays left as they were)
   outside the envelope. */
static void assemble(smw_model *m, const double *values)
{
    double mach, z;
    if (m->P == 1) return;
    mach = values[m->vr_flight[0]];
    z = values[m->vr_flight[1]];
    m->valid = !check_flight(m, mach, z, NULL, 0);   /* the message is doStep's (C99: snprintf(NULL, 0) counts only) */
    if (!m->valid || (mach == m->mach && z == m->altitude)) return;
    flight_basis(m, mach, z, m->phi);
    combine(m, T_VTRIM, m->phi);
    combine(m, T_COUT, m->phi);
    combine(m, T_DOUT, m->phi);
    combine(m, T_Y0, m->phi);
    m->dyn_dirty = 1;
    m->mach = mach;
    m->altitude = z;
}

/* y = C_out x + D_out u + y0 from the state and the inputs now in values, into values: each
   y_i = y0_i + sum_j C_ij x_j (j ascending) + sum_j D_ij u_j (j ascending), the terms whose entry
   is zero in every flight term skipped (a zero term leaves a finite sum unchanged; C_out is about
   5 % nonzero: most outputs are one state or a few) */
static void latch(smw_model *m, double *values)
{
    const size_t N = m->N, ne = m->ne, *row = m->out_row, *col = m->out_col;
    const double *C = m->C_out, *D = m->D_out, *x = m->x, *u = m->u;
    size_t i, j, p;
    for (j = 0; j < ne; j++) m->u[j] = values[m->vr_V[j]] - m->V_trim[j];
    for (i = 0; i < m->ny; i++) {
        double s = m->y0[i];
        for (p = row[i]; p < row[i + 1] && col[p] < N; p++) s += C[i * N + col[p]] * x[col[p]];
        for (; p < row[i + 1]; p++) s += D[i * ne + col[p] - N] * u[col[p] - N];
        values[m->vr_out[i]] = s;
    }
}

void smw_model_start(smw_model *m, double *values)
{
    size_t i, j;
    assemble(m, values);         /* outside the envelope: the last condition's arrays; doStep refuses */
    dynamics(m);
    m->n_anc = 0;                /* the first step is exact (a jump or a held condition) */
    m->prev_mach = m->prev_alt = -1.0;
    m->prev_changed = 0;
    for (i = 0; i < m->N; i++) {
        double x = m->x0_offset[i];
        for (j = 0; j < m->np; j++) x += m->x0_map[i * m->np + j] * values[m->x0_vr[j]];
        m->x[i] = x;
    }
    latch(m, values);            /* the outputs at t0 with the inputs at the end of initialisation */
    values[m->vr_index] = 0.0;
}

void smw_model_outputs(smw_model *m, double *values, int phase)
{
    /* Initialization Mode: the outputs follow the inputs; after it they are latched */
    if (phase == SMW_PHASE_INIT) {
        assemble(m, values);
        latch(m, values);
    }
}

/* E = expm([[A B c] h; 0]) of the current A, B, c (the augmented matrix of the ZOH with the
   constant term c): its first N rows are [Phi Gamma]. */
static int augmented_expm(smw_model *m, double h)
{
    const size_t N = m->N, K = N + m->M;
    size_t i, j;
    memset(m->Z, 0, K * K * sizeof(double));
    for (i = 0; i < N; i++) {
        for (j = 0; j < N; j++) m->Z[i * K + j] = m->A[i * N + j] * h;
        for (j = 0; j < m->ne; j++) m->Z[i * K + N + j] = m->B[i * m->ne + j] * h;
        m->Z[i * K + N + m->ne] = m->c[i] * h;
    }
    if (smw_expm(K, m->Z, m->E, m->work, m->piv)) return 1;
    return 0;
}

/* (Phi, Gamma) for step h: from the cache, or expm of the augmented matrix. */
static int discretise(smw_model *m, double h, const double **Phi, const double **Gam)
{
    const size_t N = m->N, M = m->M, K = N + M;
    size_t i, j;
    int k;
    for (k = 0; k < m->cache_n; k++) {
        if (m->cache_h[k] == h && m->cache_mach[k] == m->mach && m->cache_alt[k] == m->altitude) {
            *Phi = m->cache_Phi[k];
            *Gam = m->cache_Gam[k];
            return 0;
        }
    }
    dynamics(m);
    if (augmented_expm(m, h)) return 1;
    k = m->cache_next;
    m->cache_next = (m->cache_next + 1) % CACHE;
    if (m->cache_n < CACHE) m->cache_n++;
    m->cache_h[k] = h;
    m->cache_mach[k] = m->mach;
    m->cache_alt[k] = m->altitude;
    for (i = 0; i < N; i++) {
        for (j = 0; j < N; j++) m->cache_Phi[k][i * N + j] = m->E[i * K + j];
        for (j = 0; j < M; j++) m->cache_Gam[k][i * M + j] = m->E[i * K + N + j];
    }
    *Phi = m->cache_Phi[k];
    *Gam = m->cache_Gam[k];
    return 0;
}

/* ---- A condition that changes every step (a flight path; docs/model.md, "Flight envelope").
 * Along a path the ZOH is interpolated, not recomputed: between two exact anchors b and c
 * on the path's line in the scaled plane r = (MACH_SCALE mach, altitude) [m],
 *     E(p) ~ E_b + s (E_c - E_b),   s = (r - r_b).(r_c - r_b) / |r_c - r_b|^2 in [0, 1],
 * (E = [Phi Gamma], the first N rows of the augmented exponential; E_c - E_b is kept on its
 * nonzero columns only: 63 of 118 on the default wing), with c placed ahead of
 * the path (along the step's direction, SEG scaled m); when the path passes c, c becomes b
 * and the next anchor is placed.  The error of the interpolation on a straight segment of
 * length l is at most l^2 / 8 max |E''|; E'' is estimated from the three anchors a, b, c (a
 * divided second difference), row by row relative to the row's one-step change
 * |(E_b - [I 0])_i|_1, and the segment is chosen so that this estimate is at most TOL / 2
 * (shortened, with one more expm, when it is not).  Exact (the cached ZOH at the condition,
 * as without a path): a held condition, the first change after a held step, a change longer
 * than JUMP of the segment (a jump), a new h, and a path that leaves the line (distance
 * from it above OFF_LINE of the segment) or goes back behind b; each re-anchors there. */

/* scaled position [m] of (mach, z) */
static double rx(double mach) { return MACH_SCALE * mach; }

/* the exact E[:N] at (mach, z) for step h into out (the cache untouched) */
static int zoh_at(smw_model *m, double mach, double z, double h, double *out)
{
    const size_t N = m->N, K = N + m->M;
    double phi[TERMS];
    flight_basis(m, mach, z, phi);
    combine(m, T_A, phi);
    combine(m, T_B, phi);
    combine(m, T_C, phi);
    m->dyn_dirty = 1;            /* A, B, c are the anchor's now */
    if (augmented_expm(m, h)) return 1;
    memcpy(out, m->E, N * K * sizeof(double));
    return 0;
}

/* The estimate of the interpolation error on [b, c] (module comment) */
static double segment_estimate(const smw_model *m, const double *Ea, const double *Eb, const double *Ec, double l1,
                               double l2)
{
    const size_t N = m->N, K = N + m->M;
    size_t i, j;
    double worst = 0.0;
    for (i = 0; i < N; i++) {
        double d = 0.0, r = 0.0;
        for (j = 0; j < K; j++) {
            const double e = Eb[i * K + j];
            d += fabs((Ec[i * K + j] - e) / l2 - (e - Ea[i * K + j]) / l1);
            r += fabs(e - (i == j ? 1.0 : 0.0));
        }
        d *= l2 * l2 / (4.0 * (l1 + l2));
        if (d > worst * r) worst = r > 0.0 ? d / r : HUGE_VAL;
    }
    return worst;
}

/* Place the anchor c at b + l dir (dir: unit, scaled), inside the envelope: 0, 1 (expm),
   2 (b is on the envelope's edge in the direction dir) */
static int place_c(smw_model *m, double h, const double *dir, double l)
{
    const double *e = m->envelope, *b = m->anc_p[1];
    double mach, z;
    /* the envelope along dir */
    if (dir[0] > 0.0 && b[0] + l * dir[0] / MACH_SCALE > e[1]) l = (e[1] - b[0]) * MACH_SCALE / dir[0];
    if (dir[0] < 0.0 && b[0] + l * dir[0] / MACH_SCALE < e[0]) l = (e[0] - b[0]) * MACH_SCALE / dir[0];
    if (dir[1] > 0.0 && b[1] + l * dir[1] > e[3]) l = (e[3] - b[1]) / dir[1];
    if (dir[1] < 0.0 && b[1] + l * dir[1] < e[2]) l = (e[2] - b[1]) / dir[1];
    if (!(l > 0.0)) return 2;
    mach = b[0] + l * dir[0] / MACH_SCALE;
    z = b[1] + l * dir[1];
    mach = mach < e[0] ? e[0] : mach > e[1] ? e[1] : mach;
    z = z < e[2] ? e[2] : z > e[3] ? e[3] : z;
    if (zoh_at(m, mach, z, h, m->anc[2])) return 1;
    m->anc_p[2][0] = mach;
    m->anc_p[2][1] = z;
    {                            /* D = E_c - E_b on the columns where they differ (about half) */
        const size_t N = m->N, K = N + m->M;
        const double *Eb = m->anc[1], *Ec = m->anc[2];
        size_t i, j, q;
        for (j = 0, m->nd = 0; j < K; j++) {
            for (i = 0; i < N && Ec[i * K + j] == Eb[i * K + j]; i++) {}
            if (i < N) m->dcol[m->nd++] = j;
        }
        for (i = 0; i < N; i++)
            for (q = 0; q < m->nd; q++) m->D[i * m->nd + q] = Ec[i * K + m->dcol[q]] - Eb[i * K + m->dcol[q]];
    }
    return 0;
}

/* s and the distance from the line b-c of the scaled point r; the segment's length */
static void segment_position(const smw_model *m, const double *r, double *s, double *off, double *l)
{
    const double bx = rx(m->anc_p[1][0]), bz = m->anc_p[1][1];
    const double cx = rx(m->anc_p[2][0]) - bx, cz = m->anc_p[2][1] - bz, px = r[0] - bx, pz = r[1] - bz;
    const double l2 = cx * cx + cz * cz;
    *l = sqrt(l2);
    *s = l2 > 0.0 ? (px * cx + pz * cz) / l2 : HUGE_VAL;
    *off = l2 > 0.0 ? fabs(px * cz - pz * cx) / *l : HUGE_VAL;
}

/* The step along a path: x_new interpolated (0), an expm failed (1), or exact instead (2) */
static int path_step(smw_model *m, double h, const double *dir, double *x_new)
{
    const size_t N = m->N, K = N + m->M;
    const double r[2] = {rx(m->mach), m->altitude};
    double s, off, l, *tmp;
    size_t i;
    int tries, rc;
    if (m->n_anc == 1) {         /* b only (the step after a jump): the first segment ahead */
        if ((rc = place_c(m, h, dir, m->seg))) return rc;
        m->n_anc = 2;
    }
    for (tries = 0;; tries++) {
        segment_position(m, r, &s, &off, &l);
        if (!(off <= OFF_LINE * l) || !(s >= 0.0) || tries > 1) return 2;
        if (s <= 1.0) break;
        /* past c: a <- b, b <- c, and the next c, its length from the estimate */
        {
            const double l1 = l, l2 = m->seg;
            double est;
            tmp = m->anc[0];
            m->anc[0] = m->anc[1];
            m->anc[1] = m->anc[2];
            m->anc[2] = tmp;
            memcpy(m->anc_p[0], m->anc_p[1], sizeof m->anc_p[0]);
            memcpy(m->anc_p[1], m->anc_p[2], sizeof m->anc_p[1]);
            m->n_anc = 2;        /* (c is to be placed) */
            if ((rc = place_c(m, h, dir, l2))) return rc;
            m->n_anc = 3;
            segment_position(m, r, &s, &off, &l);
            est = segment_estimate(m, m->anc[0], m->anc[1], m->anc[2], l1, l);
            while (est > 0.5 * TOL && m->seg > SEG_MIN) {   /* too long: halved (the estimate ~ l^2) */
                m->seg *= 0.5;
                if ((rc = place_c(m, h, dir, m->seg))) return rc;
                segment_position(m, r, &s, &off, &l);
                est = segment_estimate(m, m->anc[0], m->anc[1], m->anc[2], l1, l);
            }
            m->est = est;
            if (4.0 * est <= 0.5 * TOL && 2.0 * m->seg <= SEG_MAX) m->seg *= 2.0;   /* the next: doubled */
        }
    }
    for (i = 0; i < N; i++) m->w[i] = m->x[i];
    memcpy(m->w + N, m->u, m->M * sizeof(double));
    for (i = 0; i < m->nd; i++) m->wd[i] = m->w[m->dcol[i]];
    for (i = 0; i < N; i++) m->yb[i] = m->yc[i] = 0.0;
    smw_gemv(N, K, m->anc[1], m->w, m->yb, 1);             /* x_new = E_b w + s (E_c - E_b) w */
    smw_gemv(N, m->nd, m->D, m->wd, m->yc, 1);
    for (i = 0; i < N; i++) x_new[i] = m->yb[i] + s * m->yc[i];
    return 0;
}

/* After an exact step at a changed condition: the anchor b is this step's ZOH */
static void anchor_here(smw_model *m, double h, const double *Phi, const double *Gam)
{
    const size_t N = m->N, M = m->M, K = N + M;
    size_t i;
    for (i = 0; i < N; i++) {
        memcpy(m->anc[1] + i * K, Phi + i * N, N * sizeof(double));
        memcpy(m->anc[1] + i * K + N, Gam + i * M, M * sizeof(double));
    }
    m->anc_p[1][0] = m->mach;
    m->anc_p[1][1] = m->altitude;
    m->anc_h = h;
    m->n_anc = 1;
    m->seg = SEG0;               /* the first segment is short: no estimate yet */
}

int smw_model_step(smw_model *m, double *values, double t, double h, char *err, size_t len)
{
    const double *Phi, *Gam;
    double *swap;
    size_t i, j;
    int changed = 0, path = 2;
    (void)t;
    if (m->P > 1) {
        if (check_flight(m, values[m->vr_flight[0]], values[m->vr_flight[1]], err, len)) return 1;
        assemble(m, values);
    }
    for (j = 0; j < m->ne; j++) m->u[j] = values[m->vr_V[j]] - m->V_trim[j];
    m->u[m->ne] = 1.0;
    if (m->P > 1) {
        const double dir0 = rx(m->mach) - rx(m->prev_mach), dir1 = m->altitude - m->prev_alt;
        const double dist = sqrt(dir0 * dir0 + dir1 * dir1);
        changed = m->mach != m->prev_mach || m->altitude != m->prev_alt;
        if (changed && m->prev_changed && m->n_anc >= 1 && h == m->anc_h && dist > 0.0 && dist <= JUMP * m->seg) {
            const double dir[2] = {dir0 / dist, dir1 / dist};
            path = path_step(m, h, dir, m->x_new);
            if (path == 1) {
                snprintf(err, len, "the matrix exponential of the step is not finite");
                return 1;
            }
        }
    }
    if (path == 2) {             /* exact: the cached ZOH at the condition */
        if (discretise(m, h, &Phi, &Gam)) {
            snprintf(err, len, "the matrix exponential of the step is not finite");
            return 1;
        }
        for (i = 0; i < m->N; i++) m->x_new[i] = 0.0;
        smw_gemv(m->N, m->N, Phi, m->x, m->x_new, 1);          /* x_new = Phi x + Gamma [dV; 1] */
        smw_gemv(m->N, m->M, Gam, m->u, m->x_new, 1);
        if (changed) anchor_here(m, h, Phi, Gam);
        else m->n_anc = 0;
    }
    for (i = 0; i < m->N; i++)
        if (!isfinite(m->x_new[i])) {
            snprintf(err, len, "the new state is not finite (x[%lu] = %g)", (unsigned long)i, m->x_new[i]);
            return 1;
        }
    m->prev_mach = m->mach;
    m->prev_alt = m->altitude;
    m->prev_changed = changed;
    swap = m->x;
    m->x = m->x_new;
    m->x_new = swap;
    latch(m, values);            /* t_k+1 minus: the new state with the inputs held over the step */
    values[m->vr_index] += 1.0;  /* sample_index: the steps behind these outputs */
    return 0;
}

/* the plant has no health: a refused step's message is the runtime's alone */
void smw_model_host_fault(smw_model *m, double *values, int ahead, char *why, size_t len)
{
    (void)m, (void)values, (void)ahead;
    if (len) why[0] = '\0';
}

size_t smw_model_state_size(const smw_model *m) { return m->N; }
double *smw_model_state(smw_model *m) { return m->x; }
