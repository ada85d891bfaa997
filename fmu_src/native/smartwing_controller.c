/*
 * smartwing controller: the reciprocal state-space (RSS) LQR (paper Section VI, Eq 120
 * with ERRATA 11), a sampled law.
 *
 * Inputs: the roll-rate command P_cmd, the measured state derivative
 * m = [dP/dt, chi' (n), chi'' (n)] and the voltages V_held that the plant computed them
 * with.  Output: the electrode voltages V, computed in fmi2DoStep from the inputs at the
 * start of the step and held over it (no direct feedthrough, so no algebraic loop
 * between the FMUs), clipped to the field limit:
 *
 *     V = clip(T P_cmd - K1 m + K2 V_held + K3 V_prev, +-V_limit)
 *
 * with V_prev the controller's own previous output.  The builder (builder/control/sampled.py)
 * sets the gains for the law and master ordering of the case:
 *   - sampled (default): the RSS-LQR optimal for the sampled loop of step h (the paper's
 *     cost discretised exactly over the hold); K3 != 0 for a Jacobi master, whose
 *     voltages reach the plant one step late;
 *   - continuous: the paper's law u = -K x', exact at the sampling instants because the
 *     plant's feedthrough is removed with V_held: K1 = (I + K B)^-1 K, K2 = K1 B, K3 = 0.
 * With compensate_feedthrough = false the *_naive gains are used (the law on m as it is).
 * Before the first step (Initialization Mode and after it) V = clip(trim_per_rate P_cmd),
 * from the command set there.
 *
 * Sensor feedback (n_est > 0, builder/control/estimator.py): m are the sensor signals and the
 * controller runs a discrete filter of x = [dP, chi, chi'] (hidden state x^, saved with the
 * FMU state), dV = V_held - V_trim_d the voltage held over the last step:
 *
 *     x^- = J (m - m_offset)                           first step
 *     x^- = Phi x^ + Gamma dV                          after it
 *     x^  = x^- + L (m - m_offset - C x^- - D dV)      (D dV dropped with compensate_feedthrough = false)
 *     V   = clip(T P_cmd + v0 - K_est x^ + K3 V_prev, +-V_limit)
 *
 * and roll_rate_estimate = x^[0] + P_design.
 *
 * The step: a sampled law holds only at its design step, so an h outside step_range is
 * refused (fmi2Error, message with both values), as is, for the continuous law, an h
 * beyond the largest stable step found at build.
 *
 * Data (resources/smartwing_data.bin): T (ne), K1 (ne x nm), K2, K3 (ne x ne), the same
 * with _naive, trim_per_rate (ne) [V s/rad], V_limit (1) [V], step_range (2) [s],
 * law and master (text), vr_cmd, vr_m (nm), vr_held (ne), vr_V (ne), vr_compensate,
 * vr_saturated, vr_saturated_steps; n_est (1) and, when it is > 0, est_Phi (nx x nx),
 * est_Gamma (nx x ne), est_C (nm x nx), est_D (nm x ne), est_L, est_J (nx x nm), m_offset
 * (nm), K_est (ne x nx), v0, V_trim_d (ne), P_design (1), vr_estimate.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "smartwing_runtime.h"

const char SMW_MODEL_KIND[] = "controller";

typedef struct {
    const double *T, *K1, *K2, *K3;
} Law;

typedef struct {
    size_t nx;                   /* estimator states; 0: state-derivative feedback */
    const double *Phi, *Gamma, *C, *D, *L, *J, *offset, *K, *v0, *V_trim, *P_design;
} Estimator;

struct smw_model {
    size_t ne, nm;
    Law law[2];                  /* [0]: compensated, [1]: naive */
    Estimator est;
    const double *trim;
    double V_limit, h_min, h_max;
    const char *law_name, *master;
    double *V_new;
    double *state;               /* [first step pending (1/0), x^ (nx)] */
    double *xp, *xi, *innov, *du;  /* scratch: prior, new estimate (nx), innovation (nm), dV (ne) */
    size_t vr_cmd, vr_comp, vr_sat, vr_nsat, vr_est, *vr_m, *vr_held, *vr_V;
};

void smw_model_free(smw_model *m, const smw_alloc *a)
{
    if (!m) return;
    a->free_fn(m->state);
    a->free_fn(m->xp);
    a->free_fn(m->xi);
    a->free_fn(m->innov);
    a->free_fn(m->du);
    a->free_fn(m->V_new);
    a->free_fn(m->vr_m);
    a->free_fn(m->vr_held);
    a->free_fn(m->vr_V);
    a->free_fn(m);
}

static int read_law(const smw_data *d, const char *suffix, size_t ne, size_t nm, Law *law, char *err, size_t len)
{
    char name[32];
    size_t one = 1, r, c;
    snprintf(name, sizeof name, "T%s", suffix);
    if (!(law->T = smw_data_matrix(d, name, &ne, &one, err, len))) return 1;
    snprintf(name, sizeof name, "K1%s", suffix);
    r = ne, c = nm;
    if (!(law->K1 = smw_data_matrix(d, name, &r, &c, err, len))) return 1;
    snprintf(name, sizeof name, "K2%s", suffix);
    r = ne, c = ne;
    if (!(law->K2 = smw_data_matrix(d, name, &r, &c, err, len))) return 1;
    snprintf(name, sizeof name, "K3%s", suffix);
    if (!(law->K3 = smw_data_matrix(d, name, &r, &c, err, len))) return 1;
    return 0;
}

static int read_estimator(const smw_data *d, size_t ne, size_t nm, Estimator *e, char *err, size_t len)
{
    size_t one = 1, nx, r, c;
    const double *n = smw_data_matrix(d, "n_est", &one, &one, err, len);
    if (!n) return 1;
    if (!(n[0] >= 0.0 && n[0] <= 100000.0 && n[0] == floor(n[0]))) {
        snprintf(err, len, "model data: n_est = %g is not a count", n[0]);
        return 1;
    }
    e->nx = nx = (size_t)n[0];
    if (nx == 0) return 0;
    r = nx, c = nx;
    if (!(e->Phi = smw_data_matrix(d, "est_Phi", &r, &c, err, len))) return 1;
    c = ne;
    if (!(e->Gamma = smw_data_matrix(d, "est_Gamma", &r, &c, err, len))) return 1;
    r = nm, c = nx;
    if (!(e->C = smw_data_matrix(d, "est_C", &r, &c, err, len))) return 1;
    c = ne;
    if (!(e->D = smw_data_matrix(d, "est_D", &r, &c, err, len))) return 1;
    r = nx, c = nm;
    if (!(e->L = smw_data_matrix(d, "est_L", &r, &c, err, len))) return 1;
    if (!(e->J = smw_data_matrix(d, "est_J", &r, &c, err, len))) return 1;
    if (!(e->offset = smw_data_matrix(d, "m_offset", &nm, &one, err, len))) return 1;
    r = ne, c = nx;
    if (!(e->K = smw_data_matrix(d, "K_est", &r, &c, err, len))) return 1;
    if (!(e->v0 = smw_data_matrix(d, "v0", &ne, &one, err, len))) return 1;
    if (!(e->V_trim = smw_data_matrix(d, "V_trim_d", &ne, &one, err, len))) return 1;
    if (!(e->P_design = smw_data_matrix(d, "P_design", &one, &one, err, len))) return 1;
    return 0;
}

int smw_model_new(smw_model **out, const smw_data *d, size_t nv, const smw_alloc *a, char *err, size_t len)
{
    smw_model *m = (smw_model *)a->calloc_fn(1, sizeof(smw_model));
    size_t ne = 0, nm = 0, one = 1, two = 2;
    const double *lim, *range;
    *out = NULL;
    if (!m) {
        snprintf(err, len, "out of memory");
        return 1;
    }
    if (!smw_data_matrix(d, "K1", &ne, &nm, err, len)) goto fail;
    if (ne == 0 || nm == 0) {
        snprintf(err, len, "model data: K1 is %lu x %lu", (unsigned long)ne, (unsigned long)nm);
        goto fail;
    }
    m->ne = ne;
    m->nm = nm;
    if (read_law(d, "", ne, nm, &m->law[0], err, len) || read_law(d, "_naive", ne, nm, &m->law[1], err, len))
        goto fail;
    if (!(m->trim = smw_data_matrix(d, "trim_per_rate", &ne, &one, err, len))) goto fail;
    if (!(lim = smw_data_matrix(d, "V_limit", &one, &one, err, len))) goto fail;
    if (!(range = smw_data_matrix(d, "step_range", &two, &one, err, len))) goto fail;
    m->V_limit = lim[0];
    m->h_min = range[0];
    m->h_max = range[1];
    if (!(m->V_limit > 0.0) || !(m->h_min >= 0.0 && m->h_max > m->h_min)) {
        snprintf(err, len, "model data: V_limit = %g V or step_range [%g, %g] s is invalid", m->V_limit, m->h_min,
                 m->h_max);
        goto fail;
    }
    m->law_name = smw_data_text(d, "law");
    m->master = smw_data_text(d, "master");
    if (!m->law_name || !m->master) {
        snprintf(err, len, "model data: no text law or master");
        goto fail;
    }
    if (read_estimator(d, ne, nm, &m->est, err, len)) goto fail;
    m->V_new = (double *)a->calloc_fn(ne, sizeof(double));
    m->vr_m = (size_t *)a->calloc_fn(nm, sizeof(size_t));
    m->vr_held = (size_t *)a->calloc_fn(ne, sizeof(size_t));
    m->vr_V = (size_t *)a->calloc_fn(ne, sizeof(size_t));
    m->state = (double *)a->calloc_fn(m->est.nx + 1, sizeof(double));
    m->xp = (double *)a->calloc_fn(m->est.nx + 1, sizeof(double));
    m->xi = (double *)a->calloc_fn(m->est.nx + 1, sizeof(double));
    m->innov = (double *)a->calloc_fn(nm, sizeof(double));
    m->du = (double *)a->calloc_fn(ne, sizeof(double));
    if (!m->V_new || !m->vr_m || !m->vr_held || !m->vr_V || !m->state || !m->xp || !m->xi || !m->innov || !m->du) {
        snprintf(err, len, "out of memory");
        goto fail;
    }
    if (m->est.nx > 0 && smw_data_vrs(d, "vr_estimate", 1, nv, &m->vr_est, err, len)) goto fail;
    if (smw_data_vrs(d, "vr_cmd", 1, nv, &m->vr_cmd, err, len) ||
        smw_data_vrs(d, "vr_compensate", 1, nv, &m->vr_comp, err, len) ||
        smw_data_vrs(d, "vr_saturated", 1, nv, &m->vr_sat, err, len) ||
        smw_data_vrs(d, "vr_saturated_steps", 1, nv, &m->vr_nsat, err, len) ||
        smw_data_vrs(d, "vr_m", nm, nv, m->vr_m, err, len) || smw_data_vrs(d, "vr_held", ne, nv, m->vr_held, err, len) ||
        smw_data_vrs(d, "vr_V", ne, nv, m->vr_V, err, len))
        goto fail;
    *out = m;
    return 0;
fail:
    smw_model_free(m, a);
    return 1;
}

/* clip to +-V_limit; returns 1 if it clipped */
static int clip(double *v, double limit)
{
    if (*v > limit) {
        *v = limit;
        return 1;
    }
    if (*v < -limit) {
        *v = -limit;
        return 1;
    }
    return 0;
}

void smw_model_start(smw_model *m, double *values)
{
    size_t j;
    int sat = 0;
    for (j = 0; j < m->ne; j++) {
        double v = m->trim[j] * values[m->vr_cmd];
        sat |= clip(&v, m->V_limit);
        values[m->vr_V[j]] = v;
    }
    values[m->vr_sat] = sat ? 1.0 : 0.0;
    values[m->vr_nsat] = 0.0;
    if (m->est.nx > 0) {
        memset(m->state, 0, (m->est.nx + 1) * sizeof(double));
        m->state[0] = 1.0;                           /* the first step takes its prior from J */
        values[m->vr_est] = m->est.P_design[0];
    }
}

void smw_model_outputs(smw_model *m, double *values, int phase)
{
    /* the outputs are discrete: they change in fmi2DoStep only; before the first step V
       is the trim of the command */
    if (phase == SMW_PHASE_INIT) smw_model_start(m, values);
}

static int estimate(smw_model *m, const double *values, int compensate);

int smw_model_step(smw_model *m, double *values, double t, double h, char *err, size_t len)
{
    const size_t ne = m->ne, nm = m->nm;
    const Law *L = &m->law[values[m->vr_comp] != 0.0 ? 0 : 1];
    const double cmd = values[m->vr_cmd];
    size_t i, j;
    int sat = 0;
    (void)t;
    if (h < m->h_min || h > m->h_max) {
        if (m->h_min > 0.0)
            snprintf(err, len, "communicationStepSize = %.17g s, but this %s controller is designed for h = "
                     "%.17g s (relative tolerance 1e-9); rebuild it with [fmu] step_size = %g", h,
                     m->est.nx > 0 ? "estimator's" : "sampled", 0.5 * (m->h_min + m->h_max), h);
        else
            snprintf(err, len, "communicationStepSize = %.17g s exceeds %.17g s, the largest step at which this "
                     "controller (%s law, %s master) is stable", h, m->h_max, m->law_name, m->master);
        return 1;
    }
    if (m->est.nx > 0 && estimate(m, values, values[m->vr_comp] != 0.0)) {
        snprintf(err, len, "the estimate is not finite (a sensor signal or V_held is not finite)");
        return 1;
    }
    for (i = 0; i < ne; i++) {
        double s = L->T[i] * cmd;
        for (j = 0; j < nm; j++) s -= L->K1[i * nm + j] * values[m->vr_m[j]];
        for (j = 0; j < ne; j++) s += L->K2[i * ne + j] * values[m->vr_held[j]] + L->K3[i * ne + j] * values[m->vr_V[j]];
        if (m->est.nx > 0) {
            s += m->est.v0[i];
            for (j = 0; j < m->est.nx; j++) s -= m->est.K[i * m->est.nx + j] * m->xi[j];
        }
        if (!isfinite(s)) {
            snprintf(err, len, "the voltage V[%lu] is not finite", (unsigned long)i + 1);
            return 1;
        }
        sat |= clip(&s, m->V_limit);
        m->V_new[i] = s;
    }
    for (i = 0; i < ne; i++) values[m->vr_V[i]] = m->V_new[i];
    values[m->vr_sat] = sat ? 1.0 : 0.0;
    values[m->vr_nsat] += sat ? 1.0 : 0.0;
    if (m->est.nx > 0) {                             /* commit the estimate */
        m->state[0] = 0.0;
        memcpy(m->state + 1, m->xi, m->est.nx * sizeof(double));
        values[m->vr_est] = m->xi[0] + m->est.P_design[0];
    }
    return 0;
}

/* The filter's new estimate into m->xi from the sensors and V_held in values (nothing
 * committed); nonzero if it is not finite. */
static int estimate(smw_model *m, const double *values, int compensate)
{
    const Estimator *e = &m->est;
    const size_t nx = e->nx, nm = m->nm, ne = m->ne;
    const double *xi = m->state + 1;
    size_t i, j;
    for (j = 0; j < ne; j++) m->du[j] = values[m->vr_held[j]] - e->V_trim[j];
    for (j = 0; j < nm; j++) m->innov[j] = values[m->vr_m[j]] - e->offset[j];
    for (i = 0; i < nx; i++) {
        double s = 0.0;
        if (m->state[0] != 0.0) {
            for (j = 0; j < nm; j++) s += e->J[i * nm + j] * m->innov[j];
        } else {
            for (j = 0; j < nx; j++) s += e->Phi[i * nx + j] * xi[j];
            for (j = 0; j < ne; j++) s += e->Gamma[i * ne + j] * m->du[j];
        }
        m->xp[i] = s;
    }
    for (i = 0; i < nm; i++) {
        double s = m->innov[i];
        for (j = 0; j < nx; j++) s -= e->C[i * nx + j] * m->xp[j];
        if (compensate)
            for (j = 0; j < ne; j++) s -= e->D[i * ne + j] * m->du[j];
        m->innov[i] = s;
    }
    for (i = 0; i < nx; i++) {
        double s = m->xp[i];
        for (j = 0; j < nm; j++) s += e->L[i * nm + j] * m->innov[j];
        if (!isfinite(s)) return 1;
        m->xi[i] = s;
    }
    return 0;
}

size_t smw_model_state_size(const smw_model *m)
{
    return m->est.nx > 0 ? m->est.nx + 1 : 0;   /* V, saturated and the count live among the values */
}

double *smw_model_state(smw_model *m)
{
    return m->est.nx > 0 ? m->state : NULL;
}
