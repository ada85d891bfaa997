/*
 * smartwing controller: the reciprocal state-space (RSS) LQR, u = -K x' (paper Section
 * VI, Eq 120 with ERRATA 11), a sampled law.
 *
 * Inputs: the roll-rate command P_cmd, the measured state derivative
 * m = [dP/dt, chi' (n), chi'' (n)] and the voltages V_held that the plant computed them
 * with.  Output: the electrode voltages V, computed in fmi2DoStep from the inputs at the
 * start of the step and held over it (no direct feedthrough, so no algebraic loop
 * between the FMUs):
 *
 *     V = V_trim(P_cmd) - K x',   V_trim(P_cmd) = P_cmd trim_per_rate
 *
 * The plant's accelerations depend directly on V; it reports them computed with V_held,
 * so x' = m + B (V - V_held), which solved for V gives
 *
 *     (I + K B) V = V_trim(P_cmd) - K m + K B V_held        (compensate_feedthrough)
 *
 * exactly u = -K x'(x, V) at the sampling instants, for a Gauss-Seidel or a Jacobi
 * master.  With compensate_feedthrough = false: V = V_trim(P_cmd) - K m.  Before the
 * first step (Initialization Mode and after it) V = V_trim(P_cmd), from the command set
 * there, so V depends on nothing but roll_rate_command at initialisation.
 *
 * Data (resources/smartwing_data.bin): K (ne x nm), B (nm x ne), W = (I + K B)^-1
 * (ne x ne), trim_per_rate (ne) [V s/rad], vr_cmd (1), vr_m (nm), vr_held (ne),
 * vr_V (ne), vr_compensate (1).
 */
#include <math.h>
#include <stdio.h>

#include "smartwing_runtime.h"

const char SMW_MODEL_KIND[] = "controller";

struct smw_model {
    size_t ne, nm;
    const double *K, *W, *trim;
    double *KB, *u, *V_new;
    size_t vr_cmd, vr_comp, *vr_m, *vr_held, *vr_V;
};

static int vr_list(const smw_data *d, const char *name, size_t n, size_t nv, size_t *out, char *err, size_t len)
{
    size_t one = 1, i;
    const double *v = smw_data_matrix(d, name, &n, &one, err, len);
    if (!v) return 1;
    for (i = 0; i < n; i++) {
        if (!(v[i] >= 0 && v[i] < (double)nv && v[i] == floor(v[i]))) {
            snprintf(err, len, "model data: %s[%lu] = %g is not a value reference (0..%lu)", name,
                     (unsigned long)i, v[i], (unsigned long)nv - 1);
            return 1;
        }
        out[i] = (size_t)v[i];
    }
    return 0;
}

void smw_model_free(smw_model *m, const smw_alloc *a)
{
    if (!m) return;
    a->free_fn(m->KB);
    a->free_fn(m->u);
    a->free_fn(m->V_new);
    a->free_fn(m->vr_m);
    a->free_fn(m->vr_held);
    a->free_fn(m->vr_V);
    a->free_fn(m);
}

int smw_model_new(smw_model **out, const smw_data *d, size_t nv, const smw_alloc *a, char *err, size_t len)
{
    smw_model *m = (smw_model *)a->calloc_fn(1, sizeof(smw_model));
    size_t ne = 0, nm = 0, one = 1;
    const double *B;
    *out = NULL;
    if (!m) {
        snprintf(err, len, "out of memory");
        return 1;
    }
    if (!(m->K = smw_data_matrix(d, "K", &ne, &nm, err, len))) goto fail;
    if (ne == 0 || nm == 0) {
        snprintf(err, len, "model data: K is %lu x %lu", (unsigned long)ne, (unsigned long)nm);
        goto fail;
    }
    if (!(B = smw_data_matrix(d, "B", &nm, &ne, err, len))) goto fail;
    if (!(m->W = smw_data_matrix(d, "W", &ne, &ne, err, len))) goto fail;
    if (!(m->trim = smw_data_matrix(d, "trim_per_rate", &ne, &one, err, len))) goto fail;
    m->ne = ne;
    m->nm = nm;
    m->KB = (double *)a->calloc_fn(ne * ne, sizeof(double));
    m->u = (double *)a->calloc_fn(ne, sizeof(double));
    m->V_new = (double *)a->calloc_fn(ne, sizeof(double));
    m->vr_m = (size_t *)a->calloc_fn(nm, sizeof(size_t));
    m->vr_held = (size_t *)a->calloc_fn(ne, sizeof(size_t));
    m->vr_V = (size_t *)a->calloc_fn(ne, sizeof(size_t));
    if (!m->KB || !m->u || !m->V_new || !m->vr_m || !m->vr_held || !m->vr_V) {
        snprintf(err, len, "out of memory");
        goto fail;
    }
    smw_matmul(ne, nm, ne, m->K, B, m->KB);
    if (vr_list(d, "vr_cmd", 1, nv, &m->vr_cmd, err, len) || vr_list(d, "vr_compensate", 1, nv, &m->vr_comp, err, len) ||
        vr_list(d, "vr_m", nm, nv, m->vr_m, err, len) || vr_list(d, "vr_held", ne, nv, m->vr_held, err, len) ||
        vr_list(d, "vr_V", ne, nv, m->vr_V, err, len))
        goto fail;
    *out = m;
    return 0;
fail:
    smw_model_free(m, a);
    return 1;
}

void smw_model_start(smw_model *m, double *values)
{
    size_t j;
    for (j = 0; j < m->ne; j++) values[m->vr_V[j]] = m->trim[j] * values[m->vr_cmd];
}

void smw_model_outputs(smw_model *m, double *values, int phase)
{
    /* V is discrete: it changes in fmi2DoStep only; before the first step it is the trim */
    if (phase == SMW_PHASE_INIT) smw_model_start(m, values);
}

int smw_model_step(smw_model *m, double *values, double t, double h, char *err, size_t len)
{
    const size_t ne = m->ne, nm = m->nm;
    const double cmd = values[m->vr_cmd];
    const int compensate = values[m->vr_comp] != 0.0;
    size_t i, j;
    (void)t;
    (void)h;
    for (i = 0; i < ne; i++) {
        double s = m->trim[i] * cmd;
        for (j = 0; j < nm; j++) s -= m->K[i * nm + j] * values[m->vr_m[j]];
        if (compensate)
            for (j = 0; j < ne; j++) s += m->KB[i * ne + j] * values[m->vr_held[j]];
        m->u[i] = s;
    }
    for (i = 0; i < ne; i++) {
        double s = m->u[i];
        if (compensate) {
            s = 0.0;
            for (j = 0; j < ne; j++) s += m->W[i * ne + j] * m->u[j];
        }
        if (!isfinite(s)) {
            snprintf(err, len, "the voltage V[%lu] is not finite", (unsigned long)i + 1);
            return 1;
        }
        m->V_new[i] = s;
    }
    for (i = 0; i < ne; i++) values[m->vr_V[i]] = m->V_new[i];
    return 0;
}

size_t smw_model_state_size(const smw_model *m)
{
    (void)m;
    return 0;            /* the law is static: V lives among the values */
}

double *smw_model_state(smw_model *m)
{
    (void)m;
    return NULL;
}
