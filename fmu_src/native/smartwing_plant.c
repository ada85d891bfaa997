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
 * Data (resources/smartwing_data.bin): A (N x N), B (N x ne), c (N), V_trim (ne),
 * C_out (ny x N), D_out (ny x ne), y0 (ny), vr_V (ne), vr_out (ny), x0_vr (np), x0_map (N x np),
 * x0_offset (N), vr_sample_index (1: the output sample_index, the step count of the latched
 * outputs, 0 at initialisation).
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "smartwing_runtime.h"

const char SMW_MODEL_KIND[] = "plant";

#define CACHE 8                  /* step sizes whose (Phi, Gamma) are kept */

struct smw_model {
    size_t N, ne, ny, M, np;     /* M = ne + 1 augmented inputs [dV; 1]; np start parameters */
    const double *A, *B, *c, *V_trim, *C_out, *D_out, *y0, *x0_offset, *x0_map;
    size_t *vr_V, *vr_out, *x0_vr, vr_index;
    double *x, *x_new, *u;       /* state, scratch state, [dV; 1] */
    double cache_h[CACHE];
    double *cache_Phi[CACHE], *cache_Gam[CACHE];
    int cache_n, cache_next;
    double *Z, *E, *work;        /* (N + M)^2 each; work 6 (N + M)^2 + N + M */
    size_t *piv;
};

void smw_model_free(smw_model *m, const smw_alloc *a)
{
    int k;
    if (!m) return;
    for (k = 0; k < CACHE; k++) {
        a->free_fn(m->cache_Phi[k]);
        a->free_fn(m->cache_Gam[k]);
    }
    a->free_fn(m->vr_V);
    a->free_fn(m->vr_out);
    a->free_fn(m->x0_vr);
    a->free_fn(m->x);
    a->free_fn(m->x_new);
    a->free_fn(m->u);
    a->free_fn(m->Z);
    a->free_fn(m->E);
    a->free_fn(m->work);
    a->free_fn(m->piv);
    a->free_fn(m);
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
    if (!(m->A = smw_data_matrix(d, "A", &N, &N, err, len))) goto fail;
    if (N < 2) {
        snprintf(err, len, "model data: A is %lu x %lu", (unsigned long)N, (unsigned long)N);
        goto fail;
    }
    if (!(m->B = smw_data_matrix(d, "B", &N, &ne, err, len))) goto fail;
    if (!(m->c = smw_data_matrix(d, "c", &N, &one, err, len))) goto fail;
    if (!(m->V_trim = smw_data_matrix(d, "V_trim", &ne, &one, err, len))) goto fail;
    if (!(m->C_out = smw_data_matrix(d, "C_out", &ny, &N, err, len))) goto fail;
    if (!(m->D_out = smw_data_matrix(d, "D_out", &ny, &ne, err, len))) goto fail;
    if (!(m->y0 = smw_data_matrix(d, "y0", &ny, &one, err, len))) goto fail;
    if (!(m->x0_offset = smw_data_matrix(d, "x0_offset", &N, &one, err, len))) goto fail;
    if (!(m->x0_map = smw_data_matrix(d, "x0_map", &N, &np, err, len))) goto fail;
    m->np = np;
    m->N = N;
    m->ne = ne;
    m->ny = ny;
    m->M = ne + 1;
    K = N + m->M;
    m->vr_V = (size_t *)a->calloc_fn(ne ? ne : 1, sizeof(size_t));
    m->vr_out = (size_t *)a->calloc_fn(ny ? ny : 1, sizeof(size_t));
    m->x0_vr = (size_t *)a->calloc_fn(np ? np : 1, sizeof(size_t));
    m->x = (double *)a->calloc_fn(N, sizeof(double));
    m->x_new = (double *)a->calloc_fn(N, sizeof(double));
    m->u = (double *)a->calloc_fn(m->M, sizeof(double));
    m->Z = (double *)a->calloc_fn(K * K, sizeof(double));
    m->E = (double *)a->calloc_fn(K * K, sizeof(double));
    m->work = (double *)a->calloc_fn(6 * K * K + K, sizeof(double));
    m->piv = (size_t *)a->calloc_fn(K, sizeof(size_t));
    if (!m->vr_V || !m->vr_out || !m->x0_vr || !m->x || !m->x_new || !m->u || !m->Z || !m->E || !m->work || !m->piv) {
        snprintf(err, len, "out of memory");
        goto fail;
    }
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
        smw_data_vrs(d, "vr_sample_index", 1, nv, &m->vr_index, err, len))
        goto fail;
    *out = m;
    return 0;
fail:
    smw_model_free(m, a);
    return 1;
}

/* y = C_out x + D_out u + y0 from the state and the inputs now in values, into values */
static void latch(smw_model *m, double *values)
{
    size_t i, j;
    for (j = 0; j < m->ne; j++) m->u[j] = values[m->vr_V[j]] - m->V_trim[j];
    for (i = 0; i < m->ny; i++) {
        const double *C = m->C_out + i * m->N, *D = m->D_out + i * m->ne;
        double y = m->y0[i];
        for (j = 0; j < m->N; j++) y += C[j] * m->x[j];
        for (j = 0; j < m->ne; j++) y += D[j] * m->u[j];
        values[m->vr_out[i]] = y;
    }
}

void smw_model_start(smw_model *m, double *values)
{
    size_t i, j;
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
    if (phase == SMW_PHASE_INIT) latch(m, values);
}

/* (Phi, Gamma) for step h: from the cache, or expm of the augmented matrix. */
static int discretise(smw_model *m, double h, const double **Phi, const double **Gam)
{
    const size_t N = m->N, M = m->M, K = N + M;
    size_t i, j;
    int k;
    for (k = 0; k < m->cache_n; k++) {
        if (m->cache_h[k] == h) {
            *Phi = m->cache_Phi[k];
            *Gam = m->cache_Gam[k];
            return 0;
        }
    }
    memset(m->Z, 0, K * K * sizeof(double));
    for (i = 0; i < N; i++) {
        for (j = 0; j < N; j++) m->Z[i * K + j] = m->A[i * N + j] * h;
        for (j = 0; j < m->ne; j++) m->Z[i * K + N + j] = m->B[i * m->ne + j] * h;
        m->Z[i * K + N + m->ne] = m->c[i] * h;
    }
    if (smw_expm(K, m->Z, m->E, m->work, m->piv)) return 1;
    k = m->cache_next;
    m->cache_next = (m->cache_next + 1) % CACHE;
    if (m->cache_n < CACHE) m->cache_n++;
    m->cache_h[k] = h;
    for (i = 0; i < N; i++) {
        for (j = 0; j < N; j++) m->cache_Phi[k][i * N + j] = m->E[i * K + j];
        for (j = 0; j < M; j++) m->cache_Gam[k][i * M + j] = m->E[i * K + N + j];
    }
    *Phi = m->cache_Phi[k];
    *Gam = m->cache_Gam[k];
    return 0;
}

int smw_model_step(smw_model *m, double *values, double t, double h, char *err, size_t len)
{
    const double *Phi, *Gam;
    double *swap;
    size_t i, j;
    (void)t;
    if (discretise(m, h, &Phi, &Gam)) {
        snprintf(err, len, "the matrix exponential of the step is not finite");
        return 1;
    }
    for (j = 0; j < m->ne; j++) m->u[j] = values[m->vr_V[j]] - m->V_trim[j];
    m->u[m->ne] = 1.0;
    for (i = 0; i < m->N; i++) {
        double s = 0.0;
        for (j = 0; j < m->N; j++) s += Phi[i * m->N + j] * m->x[j];
        for (j = 0; j < m->M; j++) s += Gam[i * m->M + j] * m->u[j];
        if (!isfinite(s)) {
            snprintf(err, len, "the new state is not finite (x[%lu] = %g)", (unsigned long)i, s);
            return 1;
        }
        m->x_new[i] = s;
    }
    swap = m->x;
    m->x = m->x_new;
    m->x_new = swap;
    latch(m, values);            /* t_k+1 minus: the new state with the inputs held over the step */
    values[m->vr_index] += 1.0;  /* sample_index: the steps behind these outputs */
    return 0;
}

size_t smw_model_state_size(const smw_model *m) { return m->N; }
double *smw_model_state(smw_model *m) { return m->x; }
