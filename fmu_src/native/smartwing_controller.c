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
 * with V_prev the controller's own previous output.  The gains (defined in
 * builder/control/sampled.py, computed here for the host's step, see "Any step" below):
 *   - sampled (default): the RSS-LQR optimal for the sampled loop of step h (the paper's
 *     cost discretised exactly over the hold); K3 != 0 in the Jacobi timing class, whose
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
 *     x^- = J (m - m_offset - D dV)                    first step
 *     x^- = Phi x^ + Gamma dV                          after it
 *     x^  = x^- + L (m - m_offset - C x^- - D dV)      (D dV dropped with compensate_feedthrough = false)
 *     V   = clip(T P_cmd + v0 - K_est x^ + K3 V_prev, +-V_limit)
 *
 * and roll_rate_estimate = x^[0] + P_design.
 *
 * Any step, either ordering (docs/model.md): at the first doStep the law is designed for
 * the host's step h (an h outside step_range is refused, and so is a step that changes
 * later): the sampled LQR of both timing classes (exact ZOH and sampled cost, Riccati
 * equation by doubling: smw_dare), the steady Kalman filter at h, and the port gains; the
 * same algorithms as the pythonfmu runtime (smartwing_fmu_common.py).  The timing class is
 * found from V_held: the controller's output of one step ago (Gauss-Seidel, held from t_k)
 * or of two steps ago (Jacobi, OMSimulator: from t_k+1); `timing` is assumed until then,
 * and the finding is logged once.  A first sample of all zeros (a host that has not yet
 * propagated the plant) is not filtered: the voltages stay.
 *
 * Health (output health, docs/model.md "Health"): the mean normalised innovation squared
 * over health_window against nis_limits, the share of clipped steps, a noisy sensor that
 * repeats its value exactly, a V_held matching none of the outputs: health 1 or 2 and one
 * warning naming the likely causes.  An estimate outside estimate_bound is fmi2Error (health
 * 2); a doStep refused for the host's timing raises health too (smw_model_host_fault).
 *
 * Fault isolation (docs/model.md "Fault tolerance"): Baarda's w-test t_j = w_j^2 / (S^-1)_jj,
 * w = S^-1 nu, per step (an abrupt jump of one sensor, PERSIST_STEPS steps running, the others
 * consistent at its first) and per window (the largest mean t_j above nis_limits[0], the others'
 * NIS within it, the same sensor ISOLATE_WINDOWS windows running), and the frozen-sensor check,
 * isolate one sensor: it is dropped (output dropped_sensors), the filter re-designed without it
 * (kalman_design on the others' rows), the per-step run's estimate replayed, health 1 and a
 * warning naming it; a second fault, a jump no one sensor explains, or a sensor without which a
 * design mode is unobservable (drop_blind, from the build) is health 2.  The drop revokes the
 * window's verdict where that sensor alone explained it (revoke(): health 2 -> 1).  The pair
 * test (pair_window) flags two sensors whose innovations are opposite, as of swapped
 * connections: health 1 naming both, nothing dropped.  The growth test (growth) flags a loop
 * that diverges slowly: the NIS of the innovation window's halves rising GROWTH_RUN times
 * running, by more than the configured noise gives (health 1).
 *
 * Data (resources/smartwing_data.bin; every entry with its shape and meaning in
 * builder/fmi/interface.py, MODEL_DATA["controller"]): the design-step gains T, K1, K2, K3
 * and their _naive set (used as they are by the continuous law on state feedback), the
 * design's inputs design_A, design_B, design_Q, design_R, design_Qx, design_A_inv, K_x_fixed, g_trim,
 * est_place, the filter's est_A, est_B, est_Qc, est_C, est_D, est_M, noise_density,
 * sample_noise_density, sample_noise_std,
 * est_P0, m_offset, V_trim_d, P_design (est_Phi, est_Gamma, est_L, est_J as they are for
 * the identity estimator), trim_per_rate, V_limit, step_range, estimate_bound,
 * health_window, nis_limits, the texts law, est_kind, timing, and the value references.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "smartwing_runtime.h"

const char SMW_MODEL_KIND[] = "controller";

typedef struct {
    double *T, *K1, *K2, *K3;    /* (ne), (ne x nm), (ne x ne), (ne x ne) */
} Law;

typedef struct {
    Law law[2];                  /* [0]: compensated, [1]: naive */
    double *K_est, *v0;          /* (ne x nx), (ne) */
} Timed;

enum { GS = 0, JAC = 1 };
static const char *const TIMING[2] = {"gauss-seidel", "jacobi"};

/* the run's state saved with the FMU state: a header, then c_k-1, c_k-2 and the last V_held
   (ne each), the last sensor values, their repeat counts, the innovation at the last value's
   first sample and the largest change of the innovation since (nm each), x^ (nx), the fault
   isolation's window sums of w_j^2 / (S^-1)_jj (nm), the prior of a suspect run's first step (nx),
   the run's samples (PERSIST_STEPS x (nm + ne)) and the last step's w-test t_j (nm) */
enum { R_FIRST, R_H, R_TIMING, R_FOUND, R_VOTE0, R_VOTE1, R_UNMATCHED, R_NIS, R_NWIN, R_NSAT, R_WARNED, R_STEPS,
       R_STILL, R_DROP, R_CAND, R_CANDN, R_SUS, R_SUSC, R_BLAME, R_PCAND, R_PCANDN, R_HEAD };
/* R_DROP: the sensors dropped from the filter (bit j: sensor input j + 1); R_CAND, R_CANDN: the
   fault-isolation test's candidate (sensor index + 1, 0: none) and the consecutive windows it
   has been the one candidate; R_SUS, R_SUSC: the per-step test's consecutive suspect steps and
   their sensor (index + 1); R_BLAME: what the health raised so far is owed to (revoke()): 0
   nothing, j + 1 the innovation window's verdicts alone, each of them best explained by sensor
   input j + 1, -1 anything else (a cause no drop removes); R_PCAND, R_PCANDN: the pair test's
   candidate (pair index + 1, 0: none) and the consecutive windows it has been it */

#define FROZEN_S 0.05            /* a noisy sensor repeating its value this long is frozen [s], */
#define FROZEN_STEPS 10.0        /* and at least this many steps, while the filter's prediction of it
                                    moved by more than its noise std at a sample, or the others moved */
#define FROZEN_OTHERS 1e-3       /* ... by more than this share of their noise std at a sample: the
                                    anti-alias low-pass smooths the noise, so a live sensor's change
                                    from step to step is a small share of that std (median 0.012-0.026
                                    at 0.5 ms, below 1e-3 in 2-5 % of its steps, seed 33); a
                                    converged noise-free loop's last changes are round-off, ~1e-14 of it */
#define UNMATCHED_S 0.2          /* V_held matching no output this long [s]: noted */
#define SATURATED_SHARE 0.5      /* more of a window's steps clipped: suspect */
#define ROUNDOFF_STEP 1e-6       /* a step below this fraction of the run's: round-off, no sample */
#define VOTES 1.0                /* steps whose V_held matches one candidate and not the other */
#define ISOLATE_WINDOWS 2.0      /* consecutive windows with the same one candidate: isolated */
#define MAX_DROPPED 1            /* sensors the controller drops (one fault tolerated; a second is flagged) */
#define PERSIST_STEPS 3          /* consecutive steps the per-step test names the same sensor: isolated */
#define NPAIRS(nm) ((nm) * ((nm) - 1) / 2)   /* the sensor pairs (i < j) of the pair test */
/* The growth test (docs/model.md "Health", "A slowly diverging loop"): the mean NIS a sensor and step
   over each half of the innovation window (T = health_window / 2) of the sensors but the one of the
   largest w-test over it, x_i.  A sound loop's x_i are
   stationary (noise) or decaying (a kick, a command step, the filter settling on a new misfit
   level); a loop diverging at sigma [1/s] gives x_i+1 / x_i = exp(2 sigma T).  Flagged (health 1):
   GROWTH_RUN ratios x_i / x_i-1 running, each at least exp(2 GROWTH_SIGMA T) with x_i-1 at least
   GROWTH_FLOOR, and x_i / x_i-GROWTH_RUN above GROWTH_TOTAL. */
#define GROWTH_RUN 4             /* consecutive half-window ratios: under a stationary sequence the
                                    chance of GROWTH_RUN + 1 means rising, whatever their law, is
                                    1 / (GROWTH_RUN + 1)! = 1/120 */
#define GROWTH_SIGMA 1.386294361 /* the slowest growth worth flagging [1/s]: an innovation whose
                                    amplitude doubles within the 0.5 s detection target (ln 2 / 0.5) */
#define GROWTH_TOTAL 5.5         /* x_i / x_i-GROWTH_RUN of the noise: ln x_i has the variance 2 / nu
                                    of a chi-square of nu = 2 B T n degrees of freedom (B 31 Hz: the
                                    noise bandwidth of the sensors' 30 Hz 4th-order Butterworth
                                    low-pass; T 0.05 s, n = 10 of the 11 sensors: nu = 31; measured 47
                                    on the nominal noisy roll), so ln of the ratio of two has std
                                    2 / sqrt(nu) = 0.36; exp(4.75 x 0.36): a one-sided 1e-6 a
                                    half-window (1e-3 in a 60 s run of 1200 half-windows), before the
                                    1/120 of the rising run */
#define GROWTH_FLOOR 1e-6        /* NIS a sensor and step below which nothing is judged: four decades
                                    below that of the configured noise (0.006-0.05 at 1 ms), twenty
                                    above double round-off ((1e-16 y)^2 / R): a noise-free loop's
                                    round-off is not a growth */

struct smw_model {
    size_t ne, nm, nx, nd, nz;
    smw_alloc a;
    const char *law_name, *est_kind, *timing0;
    int kalman, sampled;
    const double *trim, *dA, *dB, *dQ, *dR, *dQx, *dAinv, *Kfix, *g_trim, *place, *fixed[8];
    const double *eA, *eB, *eQc, *eM, *noise, *snoise, *sstd, *P0, *C, *D, *offset, *V_trim, *P_design, *bound;
    const double *fPhi, *fGamma, *fL, *fJ, *health_window, *nis_lim, *drop_blind;
    const char **sensor_name;    /* the sensor table's name of each input m (its port without "sensor_") */
    char *names_buf;
    double designed_drop;        /* the R_DROP the filter was designed for */
    int restarted;               /* a sensor dropped at this step: its window restarts after it */
    double *w, *Sdiag;           /* S^-1 nu (nm); 1 / (S^-1)_jj of each active sensor (0 dropped) */
    double *sd_sample;           /* each sensor's noise std at a sample at the designed h, sqrt(N^2 / (2 h)
                                    + s^2) (nm; the frozen-sensor check, set by kalman_design) */
    double V_limit, h_min, h_max;
    Timed timed[2];
    double *Phi, *Gamma, *L, *J, *J1, *S_inv;  /* J1: the first prior of a sample one step ahead */
    double designed_h;
    double *V_new, *xp, *xi, *innov, *du, *sv;
    double *state;               /* STATE_SIZE(m) */
    size_t vr_cmd, vr_comp, vr_sat, vr_nsat, vr_est, vr_health, vr_nis, vr_index, vr_dropped, *vr_m, *vr_held, *vr_V;
};

static void free_timed(smw_model *m)
{
    int t, f;
    for (t = 0; t < 2; t++) {
        for (f = 0; f < 2; f++) {
            m->a.free_fn(m->timed[t].law[f].T);
            m->a.free_fn(m->timed[t].law[f].K1);
            m->a.free_fn(m->timed[t].law[f].K2);
            m->a.free_fn(m->timed[t].law[f].K3);
        }
        m->a.free_fn(m->timed[t].K_est);
        m->a.free_fn(m->timed[t].v0);
    }
}

void smw_model_free(smw_model *m, const smw_alloc *a)
{
    if (!m) return;
    free_timed(m);
    a->free_fn(m->Phi);
    a->free_fn(m->Gamma);
    a->free_fn(m->L);
    a->free_fn(m->J);
    a->free_fn(m->J1);
    a->free_fn(m->S_inv);
    a->free_fn(m->state);
    a->free_fn(m->xp);
    a->free_fn(m->xi);
    a->free_fn(m->innov);
    a->free_fn(m->du);
    a->free_fn(m->sv);
    a->free_fn(m->V_new);
    a->free_fn(m->vr_m);
    a->free_fn(m->vr_held);
    a->free_fn(m->vr_V);
    a->free_fn(m->w);
    a->free_fn(m->Sdiag);
    a->free_fn(m->sd_sample);
    a->free_fn((void *)m->sensor_name);
    a->free_fn(m->names_buf);
    a->free_fn(m);
}

static double *zeros(smw_model *m, size_t n) { return (double *)m->a.calloc_fn(n ? n : 1, sizeof(double)); }

#define MAT(dst, name, r, c)                                                          \
    do {                                                                              \
        size_t r_ = (r), c_ = (c);                                                    \
        if (!((dst) = smw_data_matrix(d, name, &r_, &c_, err, len))) goto fail;       \
    } while (0)

/* m->sensor_name[j]: the name of input m[j] in var_names, without its "sensor_" prefix (the
   sensor table's name) */
static int sensor_names(smw_model *m, const smw_data *d, size_t nv, char *err, size_t len)
{
    const char *names = smw_data_text(d, "var_names");
    size_t i, j, k = 0, n;
    char **start;
    if (!names) {
        snprintf(err, len, "model data: no text var_names");
        return 1;
    }
    n = strlen(names);
    if (!(m->names_buf = (char *)m->a.calloc_fn(n + 1, 1)) ||
        !(start = (char **)m->a.calloc_fn(nv ? nv : 1, sizeof(char *)))) {
        snprintf(err, len, "out of memory");
        return 1;
    }
    memcpy(m->names_buf, names, n + 1);
    for (i = 0; i < nv; i++) {
        start[i] = m->names_buf + k;
        while (m->names_buf[k] && m->names_buf[k] != '\n') k++;
        if (m->names_buf[k]) m->names_buf[k++] = '\0';
    }
    for (j = 0; j < m->nm; j++) {
        const char *s = start[m->vr_m[j]];
        m->sensor_name[j] = strncmp(s, "sensor_", 7) == 0 ? s + 7 : s;
    }
    m->a.free_fn(start);
    return 0;
}

int smw_model_new(smw_model **out, const smw_data *d, size_t nv, const smw_alloc *a, char *err, size_t len)
{
    static const char *const fixed_names[8] = {"T", "K1", "K2", "K3", "T_naive", "K1_naive", "K2_naive", "K3_naive"};
    smw_model *m = (smw_model *)a->calloc_fn(1, sizeof(smw_model));
    size_t ne = 0, nm = 0, nd = 0, nx, nz = 0, ex = 0, k;
    const double *lim, *range, *n_est;
    int t, f;
    *out = NULL;
    if (!m) {
        snprintf(err, len, "out of memory");
        return 1;
    }
    m->a = *a;
    if (!smw_data_matrix(d, "K1", &ne, &nm, err, len)) goto fail;
    if (!smw_data_matrix(d, "design_A", &nd, &nd, err, len)) goto fail;
    if (ne == 0 || nm == 0 || nd == 0) {
        snprintf(err, len, "model data: K1 is %lu x %lu, design_A %lu x %lu", (unsigned long)ne, (unsigned long)nm,
                 (unsigned long)nd, (unsigned long)nd);
        goto fail;
    }
    m->ne = ne, m->nm = nm, m->nd = nd;
    for (k = 0; k < 8; k++) MAT(m->fixed[k], fixed_names[k], ne, k % 4 == 0 ? 1 : k % 4 == 1 ? nm : ne);  /* T, K1, K2, K3 */
    MAT(m->trim, "trim_per_rate", ne, 1);
    MAT(lim, "V_limit", 1, 1);
    MAT(range, "step_range", 2, 1);
    m->V_limit = lim[0], m->h_min = range[0], m->h_max = range[1];
    if (!(m->V_limit > 0.0) || !(m->h_min > 0.0 && m->h_max > m->h_min)) {
        snprintf(err, len, "model data: V_limit = %g V or step_range [%g, %g] s is invalid", m->V_limit, m->h_min,
                 m->h_max);
        goto fail;
    }
    m->law_name = smw_data_text(d, "law");
    m->est_kind = smw_data_text(d, "est_kind");
    m->timing0 = smw_data_text(d, "timing");
    if (!m->law_name || !m->est_kind || !m->timing0) {
        snprintf(err, len, "model data: no text law, est_kind or timing");
        goto fail;
    }
    m->sampled = strcmp(m->law_name, "sampled") == 0;
    m->kalman = strcmp(m->est_kind, "kalman") == 0 || strcmp(m->est_kind, "modal") == 0;
    MAT(m->dA, "design_A", nd, nd);
    MAT(m->dB, "design_B", nd, ne);
    MAT(m->dQ, "design_Q", nd, nd);
    MAT(m->dR, "design_R", ne, ne);
    MAT(m->dQx, "design_Qx", nd, nd);
    MAT(m->dAinv, "design_A_inv", nd, nd);
    MAT(m->Kfix, "K_x_fixed", ne, nd);
    MAT(m->g_trim, "g_trim", nd, 1);
    MAT(m->place, "est_place", nd, 1);
    MAT(m->health_window, "health_window", 1, 1);
    MAT(m->nis_lim, "nis_limits", 2, 1);
    MAT(n_est, "n_est", 1, 1);
    if (!(n_est[0] >= 0.0 && n_est[0] <= 100000.0 && n_est[0] == floor(n_est[0]))) {
        snprintf(err, len, "model data: n_est = %g is not a count", n_est[0]);
        goto fail;
    }
    m->nx = nx = (size_t)n_est[0];
    if (nx > 0) {
        MAT(m->C, "est_C", nm, nx);
        MAT(m->D, "est_D", nm, ne);
        MAT(m->offset, "m_offset", nm, 1);
        MAT(m->V_trim, "V_trim_d", ne, 1);
        MAT(m->P_design, "P_design", 1, 1);
        MAT(m->bound, "estimate_bound", nx, 1);
        for (k = 0; k < nd; k++)
            if (!(m->place[k] >= 0.0 && m->place[k] < (double)nx)) {
                snprintf(err, len, "model data: est_place[%lu] = %g is outside 0..%lu", (unsigned long)k, m->place[k],
                         (unsigned long)nx - 1);
                goto fail;
            }
        if (m->kalman) {
            MAT(m->eA, "est_A", nx, nx);
            MAT(m->eB, "est_B", nx, ne);
            MAT(m->eQc, "est_Qc", nx, nx);
            if (!smw_data_matrix(d, "est_M", &nz, &ex, err, len)) goto fail;
            MAT(m->eM, "est_M", nz, nm);
            MAT(m->noise, "noise_density", nm, 1);
            MAT(m->snoise, "sample_noise_density", nm, 1);
            MAT(m->sstd, "sample_noise_std", nm, 1);
            MAT(m->P0, "est_P0", nx, nx);
            m->nz = nz;
        } else {
            MAT(m->fPhi, "est_Phi", nx, nx);
            MAT(m->fGamma, "est_Gamma", nx, ne);
            MAT(m->fL, "est_L", nx, nm);
            MAT(m->fJ, "est_J", nx, nm);
        }
    }
    for (t = 0; t < 2; t++) {
        for (f = 0; f < 2; f++) {
            Law *L = &m->timed[t].law[f];
            L->T = zeros(m, ne), L->K1 = zeros(m, ne * nm), L->K2 = zeros(m, ne * ne), L->K3 = zeros(m, ne * ne);
            if (!L->T || !L->K1 || !L->K2 || !L->K3) goto oom;
        }
        if (!(m->timed[t].K_est = zeros(m, ne * nx)) || !(m->timed[t].v0 = zeros(m, ne))) goto oom;
    }
    m->Phi = zeros(m, nx * nx), m->Gamma = zeros(m, nx * ne), m->L = zeros(m, nx * nm), m->J = zeros(m, nx * nm);
    m->J1 = zeros(m, nx * nm);
    m->S_inv = zeros(m, nm * nm);
    m->V_new = zeros(m, ne), m->xp = zeros(m, nx), m->xi = zeros(m, nx), m->innov = zeros(m, nm);
    m->du = zeros(m, ne), m->sv = zeros(m, nm);
    m->state = zeros(m, R_HEAD + 3 * ne + 6 * nm + 2 * nx + PERSIST_STEPS * (nm + ne) + NPAIRS(nm) + 3 +
                        GROWTH_RUN + 1 + nm);             /* STATE_SIZE(m) */
    m->w = zeros(m, nm), m->Sdiag = zeros(m, nm), m->sd_sample = zeros(m, nm);
    m->sensor_name = (const char **)a->calloc_fn(nm, sizeof(char *));
    m->vr_m = (size_t *)a->calloc_fn(nm, sizeof(size_t));
    m->vr_held = (size_t *)a->calloc_fn(ne, sizeof(size_t));
    m->vr_V = (size_t *)a->calloc_fn(ne, sizeof(size_t));
    if (!m->Phi || !m->Gamma || !m->L || !m->J || !m->J1 || !m->S_inv || !m->V_new || !m->xp || !m->xi || !m->innov || !m->du ||
        !m->sv || !m->state || !m->vr_m || !m->vr_held || !m->vr_V || !m->w || !m->Sdiag || !m->sd_sample || !m->sensor_name)
        goto oom;
    if (nx > 0 && (smw_data_vrs(d, "vr_estimate", 1, nv, &m->vr_est, err, len) ||
                   smw_data_vrs(d, "vr_nis", 1, nv, &m->vr_nis, err, len)))
        goto fail;
    if (smw_data_vrs(d, "vr_cmd", 1, nv, &m->vr_cmd, err, len) ||
        smw_data_vrs(d, "vr_compensate", 1, nv, &m->vr_comp, err, len) ||
        smw_data_vrs(d, "vr_saturated", 1, nv, &m->vr_sat, err, len) ||
        smw_data_vrs(d, "vr_saturated_steps", 1, nv, &m->vr_nsat, err, len) ||
        smw_data_vrs(d, "vr_health", 1, nv, &m->vr_health, err, len) ||
        smw_data_vrs(d, "vr_sample_index", 1, nv, &m->vr_index, err, len) ||
        smw_data_vrs(d, "vr_m", nm, nv, m->vr_m, err, len) || smw_data_vrs(d, "vr_held", ne, nv, m->vr_held, err, len) ||
        smw_data_vrs(d, "vr_V", ne, nv, m->vr_V, err, len) || smw_data_vrs(d, "vr_dropped", 1, nv, &m->vr_dropped, err, len))
        goto fail;
    MAT(m->drop_blind, "drop_blind", nm, 1);
    if (sensor_names(m, d, nv, err, len)) goto fail;
    *out = m;
    return 0;
oom:
    snprintf(err, len, "out of memory");
fail:
    smw_model_free(m, a);
    return 1;
}

/* ---------------------------------------------------------------------------------- */
/* the design for the host's step                                                      */
/* ---------------------------------------------------------------------------------- */

/* (Phi, Gamma, W) of the paper's cost over a hold of h (Van Loan; sampled_cost in
   smartwing_fmu_common.py).  Phi (n x n), Gam (n x q), W (k x k), k = n + q. */
static int sampled_cost(smw_model *m, size_t n, size_t q, const double *A, const double *B, const double *Q,
                        const double *R, const double *Qx, double h, double *Phi, double *Gam, double *W)
{
    const size_t k = n + q, z = 2 * k;
    double *Z = zeros(m, z * z), *E = zeros(m, z * z), *work = zeros(m, 6 * z * z + z), *Cm = zeros(m, k * k),
           *QC = zeros(m, k * k), *Mc = zeros(m, k * k);
    size_t *piv = (size_t *)m->a.calloc_fn(z, sizeof(size_t));
    size_t i, j;
    int rc = 1;
    if (!Z || !E || !work || !Cm || !QC || !Mc || !piv) goto done;
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) Cm[i * k + j] = A[i * n + j];
        for (j = 0; j < q; j++) Cm[i * k + n + j] = B[i * q + j];
    }
    for (i = 0; i < q; i++) Cm[(n + i) * k + n + i] = 1.0;
    for (i = 0; i < k; i++)                                  /* QC = diag(Q, R) Cm */
        for (j = 0; j < k; j++) {
            double s = 0.0;
            size_t l;
            if (i < n)
                for (l = 0; l < n; l++) s += Q[i * n + l] * Cm[l * k + j];
            else
                for (l = 0; l < q; l++) s += R[(i - n) * q + l] * Cm[(n + l) * k + j];
            QC[i * k + j] = s;
        }
    smw_matmul_tn(k, k, k, Cm, QC, Mc);                      /* Mc = Cm' diag(Q, R) Cm */
    for (i = 0; i < n; i++)                                  /* + x' Qx x: roll-rate and modal-energy weights */
        for (j = 0; j < n; j++) Mc[i * k + j] += Qx[i * n + j];
    /* Z = [[-F' h, Mc h], [0, F h]], F = [[A, B], [0, 0]] */
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            Z[j * z + i] = -A[i * n + j] * h;
            Z[(k + i) * z + k + j] = A[i * n + j] * h;
        }
        for (j = 0; j < q; j++) {
            Z[(n + j) * z + i] = -B[i * q + j] * h;
            Z[(k + i) * z + k + n + j] = B[i * q + j] * h;
        }
    }
    for (i = 0; i < k; i++)
        for (j = 0; j < k; j++) Z[i * z + k + j] = Mc[i * k + j] * h;
    if (smw_expm_right(z, z / 2, Z, E, work, piv)) goto done;
    /* E22 = E[k:, k:], E12 = E[:k, k:], W = E22' E12 */
    for (i = 0; i < k; i++)
        for (j = 0; j < k; j++) {
            Cm[i * k + j] = E[(k + i) * z + k + j];
            QC[i * k + j] = E[i * z + k + j];
        }
    smw_matmul_tn(k, k, k, Cm, QC, W);
    for (i = 0; i < k; i++)
        for (j = i + 1; j < k; j++) W[i * k + j] = W[j * k + i] = 0.5 * (W[i * k + j] + W[j * k + i]);
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) Phi[i * n + j] = Cm[i * k + j];
        for (j = 0; j < q; j++) Gam[i * q + j] = Cm[i * k + n + j];
    }
    rc = 0;
done:
    m->a.free_fn(Z), m->a.free_fn(E), m->a.free_fn(work), m->a.free_fn(Cm), m->a.free_fn(QC), m->a.free_fn(Mc);
    m->a.free_fn(piv);
    return rc;
}

/* K = (r + b'Xb)^-1 (b'Xa + s') of the LQR (na states, q inputs) into K (q x na). */
static int lqr_gain(smw_model *m, size_t na, size_t q, const double *A, const double *B, const double *Qa,
                    const double *R, const double *S, double *K)
{
    double *X = zeros(m, na * na), *XB = zeros(m, na * q), *M = zeros(m, q * q), *XA = zeros(m, na * na);
    size_t *piv = (size_t *)m->a.calloc_fn(q, sizeof(size_t));
    size_t i, j;
    int rc = 1;
    if (!X || !XB || !M || !XA || !piv) goto done;
    if (smw_dare(na, q, A, B, Qa, R, S, X, &m->a, NULL)) goto done;
    smw_matmul(na, na, q, X, B, XB);
    smw_matmul_tn(q, na, q, B, XB, M);                       /* r + b'Xb */
    for (i = 0; i < q * q; i++) M[i] += R[i];
    smw_matmul(na, na, na, X, A, XA);
    smw_matmul_tn(q, na, na, B, XA, K);                      /* b'Xa + s' */
    for (i = 0; i < q; i++)
        for (j = 0; j < na; j++) K[i * na + j] += S[j * q + i];
    rc = smw_solve(q, na, M, K, piv);
done:
    m->a.free_fn(X), m->a.free_fn(XB), m->a.free_fn(M), m->a.free_fn(XA), m->a.free_fn(piv);
    return rc;
}

/* (K_x, K_u) of the sampled RSS-LQR for the timing class (sampled_lqr in Python) from the cost
   over the hold (Phi, Gam, W of sampled_cost: the same for both classes, computed once). */
static int sampled_lqr(smw_model *m, int timing, const double *Phi, const double *Gam, const double *W,
                       double *Kx, double *Ku)
{
    const size_t n = m->nd, q = m->ne, k = n + q;
    const size_t na = timing == GS ? n : k;
    double *a = zeros(m, na * na), *b = zeros(m, na * q), *Qa = zeros(m, na * na), *R = zeros(m, q * q),
           *S = zeros(m, na * q), *K = zeros(m, q * na), *T = zeros(m, k * k);
    size_t i, j;
    int rc = 1;
    if (!a || !b || !Qa || !R || !S || !K || !T) goto done;
    for (i = 0; i < q; i++)
        for (j = 0; j < q; j++) R[i * q + j] = W[(n + i) * k + n + j];
    if (timing == GS) {
        memcpy(a, Phi, n * n * sizeof(double));
        memcpy(b, Gam, n * q * sizeof(double));
        for (i = 0; i < n; i++) {
            for (j = 0; j < n; j++) Qa[i * n + j] = W[i * k + j];
            for (j = 0; j < q; j++) S[i * q + j] = W[i * k + n + j];
        }
    } else {                                                 /* a = [[Phi, Gam], [0, 0]], b = [0; I] */
        for (i = 0; i < n; i++) {
            for (j = 0; j < n; j++) a[i * k + j] = Phi[i * n + j];
            for (j = 0; j < q; j++) a[i * k + n + j] = Gam[i * q + j];
        }
        for (i = 0; i < q; i++) b[(n + i) * q + i] = 1.0;
        smw_matmul(k, k, k, W, a, T);                        /* Qa = a' W a, S = a' W b = a' W[:, n:] */
        smw_matmul_tn(k, k, k, a, T, Qa);
        for (i = 0; i < k; i++)
            for (j = 0; j < q; j++) {
                double s = 0.0;
                size_t l;
                for (l = 0; l < k; l++) s += a[l * k + i] * W[l * k + n + j];
                S[i * q + j] = s;
            }
    }
    if (lqr_gain(m, na, q, a, b, Qa, R, S, K)) goto done;
    for (i = 0; i < q; i++) {
        for (j = 0; j < n; j++) Kx[i * n + j] = K[i * na + j];
        for (j = 0; j < q; j++) Ku[i * q + j] = timing == GS ? 0.0 : K[i * na + n + j];
    }
    rc = 0;
done:
    m->a.free_fn(a), m->a.free_fn(b), m->a.free_fn(Qa);
    m->a.free_fn(R), m->a.free_fn(S), m->a.free_fn(K), m->a.free_fn(T);
    return rc;
}

/* The port gains of one timing class from (K_x, K_u) (law_gains in Python). */
static void law_gains(smw_model *m, const double *Kx, const double *Ku, Timed *td)
{
    const size_t ne = m->ne, nd = m->nd, nm = m->nm, nx = m->nx;
    size_t i, j, l;
    int f;
    if (nx > 0) {
        for (i = 0; i < ne; i++) {
            double xg = 0.0;
            for (j = 0; j < nd; j++) xg += Kx[i * nd + j] * m->g_trim[j];
            for (f = 0; f < 2; f++) {
                Law *L = &td->law[f];
                double s = m->trim[i] + xg;
                for (j = 0; j < ne; j++) s += Ku[i * ne + j] * m->trim[j];
                L->T[i] = s;
                for (j = 0; j < nm; j++) L->K1[i * nm + j] = 0.0;
                for (j = 0; j < ne; j++) L->K2[i * ne + j] = 0.0, L->K3[i * ne + j] = -Ku[i * ne + j];
            }
            td->v0[i] = -xg * m->P_design[0];
            for (j = 0; j < nx; j++) td->K_est[i * nx + j] = 0.0;
            for (j = 0; j < nd; j++) td->K_est[i * nx + (size_t)m->place[j]] = Kx[i * nd + j];
        }
        return;
    }
    /* state-derivative feedback: K1 = K_x A^-1, K2 = K1 B, T = (I - K2 + K_u) trim, K3 = -K_u */
    smw_matmul(ne, nd, nd, Kx, m->dAinv, td->law[0].K1);
    smw_matmul(ne, nd, ne, td->law[0].K1, m->dB, td->law[0].K2);
    for (i = 0; i < ne; i++) {
        double s = m->trim[i];
        for (j = 0; j < ne; j++) s += (Ku[i * ne + j] - td->law[0].K2[i * ne + j]) * m->trim[j];
        td->law[0].T[i] = s;
        td->law[1].T[i] = m->trim[i];
        for (j = 0; j < ne; j++) {
            td->law[0].K3[i * ne + j] = td->law[1].K3[i * ne + j] = -Ku[i * ne + j];
            td->law[1].K2[i * ne + j] = 0.0;
        }
        for (l = 0; l < nm; l++) td->law[1].K1[i * nm + l] = td->law[0].K1[i * nm + l];
    }
}

/* The steady Kalman filter at h (kalman_design in Python): Phi, Gamma, L, J, S^-1, on the sensors
   not in drop (bit j: input j + 1 dropped: the filter on the others' rows, M their selection;
   the dropped sensors' columns of L and rows and columns of S^-1 zero). */
static int kalman_design(smw_model *m, double h, unsigned drop)
{
    const size_t nx = m->nx, ne = m->ne, nm = m->nm, nz = m->nz > nm ? m->nz : nm, z = 2 * nx, v = z + ne;
    size_t nzz = m->nz, na = 0, *act = (size_t *)m->a.calloc_fn(nm, sizeof(size_t));
    double *Msel = zeros(m, nm * nm), *Sa = zeros(m, nm * nm), *Sai = zeros(m, nm * nm);
    const double *Mz = m->eM;
    /* work: the Van Loan exponential's scratch, then the Riccati equation's (its pages touched
       once); E: the Van Loan matrix, overwritten by its exponential (expm reads it first) */
    const size_t nwork = 6 * v * v + v > smw_dare_workspace(nx, nz) ? 6 * v * v + v : smw_dare_workspace(nx, nz);
    double *E = zeros(m, v * v), *work = zeros(m, nwork), *Qd = zeros(m, nx * nx), *R = zeros(m, nm * nm),
           *Cz = zeros(m, nz * nx), *Rz = zeros(m, nz * nz), *MR = zeros(m, nz * nm), *P = zeros(m, nx * nx),
           *PhiT = zeros(m, nx * nx), *CzT = zeros(m, nx * nz),
           *Sz = zeros(m, (nz > nm ? nz : nm) * (nz > nm ? nz : nm)), *Lz = zeros(m, nx * nz),
           *CP = zeros(m, (nz > nm ? nz : nm) * nx);
    size_t *piv = (size_t *)m->a.calloc_fn(v, sizeof(size_t));
    size_t i, j;
    double vmax = 0.0;
    int rc = 1;
    if (!E || !work || !Qd || !R || !Cz || !Rz || !MR || !P || !PhiT || !CzT || !Sz || !Lz || !CP || !piv ||
        !act || !Msel || !Sa || !Sai)
        goto done;
    for (j = 0; j < nm; j++)
        if (!(j < 32 && (drop >> j) & 1u)) act[na++] = j;
    if (drop) {                                          /* the others' selection */
        for (i = 0; i < na; i++) Msel[i * nm + act[i]] = 1.0;
        Mz = Msel, nzz = na;
    }
    /* Phi, Gamma and Qd from one Van Loan exponential (zoh_process_noise in Python):
       expm([[-A h, Qc h, 0], [0, A' h, 0], [0, B' h, 0]]) = [[., E12, 0], [0, Phi', 0], [0, Gamma', I]]
       (its lower right block is expm([[A, B], [0, 0]] h)' = [[Phi, Gamma], [0, I]]'), Qd = Phi E12 */
    for (i = 0; i < nx; i++)
        for (j = 0; j < nx; j++) {
            E[i * v + j] = -m->eA[i * nx + j] * h;
            E[i * v + nx + j] = m->eQc[i * nx + j] * h;
            E[(nx + i) * v + nx + j] = m->eA[j * nx + i] * h;
        }
    for (i = 0; i < ne; i++)
        for (j = 0; j < nx; j++) E[(z + i) * v + nx + j] = m->eB[j * ne + i] * h;
    if (smw_expm_right(v, nx, E, E, work, piv)) goto done;
    for (i = 0; i < nx; i++) {
        for (j = 0; j < nx; j++) {
            m->Phi[i * nx + j] = E[(nx + j) * v + nx + i];
            P[i * nx + j] = E[i * v + nx + j];               /* E12 (scratch) */
        }
        for (j = 0; j < ne; j++) m->Gamma[i * ne + j] = E[(z + j) * v + nx + i];
    }
    smw_matmul(nx, nx, nx, m->Phi, P, Qd);
    for (i = 0; i < nx; i++)
        for (j = i + 1; j < nx; j++) Qd[i * nx + j] = Qd[j * nx + i] = 0.5 * (Qd[i * nx + j] + Qd[j * nx + i]);
    /* R = diag(max(N^2 / 2h + s^2, floor)), Cz = M C, Rz = M R M' */
    for (i = 0; i < nm; i++) {
        const double v = m->snoise[i] * m->snoise[i] / (2.0 * h) + m->sstd[i] * m->sstd[i];
        if (v > vmax) vmax = v;
    }
    for (i = 0; i < nm; i++) {
        const double v = m->snoise[i] * m->snoise[i] / (2.0 * h) + m->sstd[i] * m->sstd[i],
                     fl = 1e-12 * (vmax > 1e-30 ? vmax : 1e-30);
        R[i * nm + i] = v > fl ? v : fl;
        m->sd_sample[i] = sqrt(v);
    }
    smw_matmul(nzz, nm, nx, Mz, m->C, Cz);
    smw_matmul(nzz, nm, nm, Mz, R, MR);
    smw_matmul_nt(nzz, nm, nzz, MR, Mz, Rz);
    for (i = 0; i < nzz; i++)
        for (j = i + 1; j < nzz; j++) Rz[i * nzz + j] = Rz[j * nzz + i] = 0.5 * (Rz[i * nzz + j] + Rz[j * nzz + i]);
    /* P = dare(Phi', Cz', Qd, Rz) */
    for (i = 0; i < nx; i++)
        for (j = 0; j < nx; j++) PhiT[i * nx + j] = m->Phi[j * nx + i];
    for (i = 0; i < nx; i++)
        for (j = 0; j < nzz; j++) CzT[i * nzz + j] = Cz[j * nx + i];
    if (smw_dare(nx, nzz, PhiT, CzT, Qd, Rz, NULL, P, &m->a, work)) goto done;
    /* Lz = (Cz P Cz' + Rz)^-1 (Cz P) transposed; L = Lz M */
    smw_matmul(nzz, nx, nx, Cz, P, CP);
    smw_matmul_nt(nzz, nx, nzz, CP, Cz, Sz);
    for (i = 0; i < nzz * nzz; i++) Sz[i] += Rz[i];
    if (smw_solve(nzz, nx, Sz, CP, piv)) goto done;
    for (i = 0; i < nx; i++)
        for (j = 0; j < nzz; j++) Lz[i * nzz + j] = CP[j * nx + i];
    smw_matmul(nx, nzz, nm, Lz, Mz, m->L);
    /* J = (C P0 C' + R)^-1 (C P0) transposed */
    smw_matmul(nm, nx, nx, m->C, m->P0, CP);
    smw_matmul_nt(nm, nx, nm, CP, m->C, Sz);
    for (i = 0; i < nm; i++) Sz[i * nm + i] += R[i * nm + i];
    if (smw_solve(nm, nx, Sz, CP, piv)) goto done;
    for (i = 0; i < nx; i++)
        for (j = 0; j < nm; j++) m->J[i * nm + j] = CP[j * nx + i];
    /* S^-1 of the active sensors, S = C P C' + R: the innovations' predicted covariance; and
       1 / (S^-1)_jj, the scale of the isolation test's w_j = (S^-1 nu)_j */
    smw_matmul(nm, nx, nx, m->C, P, CP);
    smw_matmul_nt(nm, nx, nm, CP, m->C, Sz);
    for (i = 0; i < nm * nm; i++) Sz[i] += R[i];
    for (i = 0; i < na; i++) {
        for (j = 0; j < na; j++) Sa[i * na + j] = Sz[act[i] * nm + act[j]];
        Sai[i * na + i] = 1.0;
    }
    if (smw_solve(na, na, Sa, Sai, piv)) goto done;
    memset(m->S_inv, 0, nm * nm * sizeof(double));
    memset(m->Sdiag, 0, nm * sizeof(double));
    for (i = 0; i < na; i++) {
        for (j = 0; j < na; j++) m->S_inv[act[i] * nm + act[j]] = Sai[i * na + j];
        m->Sdiag[act[i]] = 1.0 / Sai[i * na + i];
    }
    /* J1 = (C P1 C' + R)^-1 (C P1) transposed, P1 = Phi P0 Phi' (at rest one step before) */
    smw_matmul(nx, nx, nx, m->Phi, m->P0, PhiT);                                   /* Phi P0 */
    smw_matmul_nt(nx, nx, nx, PhiT, m->Phi, P);                                    /* P1 (P: scratch, after S) */
    smw_matmul(nm, nx, nx, m->C, P, CP);
    smw_matmul_nt(nm, nx, nm, CP, m->C, Sz);
    for (i = 0; i < nm; i++) Sz[i * nm + i] += R[i * nm + i];
    if (smw_solve(nm, nx, Sz, CP, piv)) goto done;
    for (i = 0; i < nx; i++)
        for (j = 0; j < nm; j++) m->J1[i * nm + j] = CP[j * nx + i];
    rc = 0;
done:
    m->a.free_fn(E), m->a.free_fn(work), m->a.free_fn(Qd), m->a.free_fn(R), m->a.free_fn(Cz);
    m->a.free_fn(Rz), m->a.free_fn(MR), m->a.free_fn(P), m->a.free_fn(PhiT), m->a.free_fn(CzT);
    m->a.free_fn(Sz), m->a.free_fn(Lz), m->a.free_fn(CP), m->a.free_fn(piv);
    m->a.free_fn(act), m->a.free_fn(Msel), m->a.free_fn(Sa), m->a.free_fn(Sai);
    return rc;
}

/* Both timing classes and the estimator for step h; nonzero (message) if a design fails. */
static int design(smw_model *m, double h, char *err, size_t len)
{
    const size_t ne = m->ne, nd = m->nd, k = nd + ne;
    double *Kx = zeros(m, ne * nd), *Ku = zeros(m, ne * ne), *Phi = zeros(m, nd * nd), *Gam = zeros(m, nd * ne),
           *W = zeros(m, k * k);
    int t, f, rc = 1;
    size_t i;
    if (!Kx || !Ku || !Phi || !Gam || !W) {
        snprintf(err, len, "out of memory");
        goto done;
    }
    if (m->sampled && sampled_cost(m, nd, ne, m->dA, m->dB, m->dQ, m->dR, m->dQx, h, Phi, Gam, W)) {
        snprintf(err, len, "no design for h = %.17g s: the cost over the hold (the Van Loan matrix exponential "
                 "of the design model) is not finite, or out of memory", h);
        goto done;
    }
    for (t = 0; t < 2; t++) {
        if (m->sampled) {
            if (sampled_lqr(m, t, Phi, Gam, W, Kx, Ku)) {
                snprintf(err, len, "no stabilising %s design for h = %.17g s (the Riccati equation did not converge)",
                         TIMING[t], h);
                goto done;
            }
        } else {
            memcpy(Kx, m->Kfix, ne * nd * sizeof(double));
            memset(Ku, 0, ne * ne * sizeof(double));
        }
        if (!m->sampled && m->nx == 0) {                     /* the continuous law's fixed gains */
            for (f = 0; f < 2; f++) {
                Law *L = &m->timed[t].law[f];
                memcpy(L->T, m->fixed[4 * f], ne * sizeof(double));
                memcpy(L->K1, m->fixed[4 * f + 1], ne * m->nm * sizeof(double));
                memcpy(L->K2, m->fixed[4 * f + 2], ne * ne * sizeof(double));
                memcpy(L->K3, m->fixed[4 * f + 3], ne * ne * sizeof(double));
            }
        } else {
            law_gains(m, Kx, Ku, &m->timed[t]);
        }
    }
    if (m->nx > 0 && m->kalman) {
        if (kalman_design(m, h, 0u)) {
            snprintf(err, len, "no steady Kalman filter for h = %.17g s (the Riccati equation did not converge)", h);
            goto done;
        }
    } else if (m->nx > 0) {
        memcpy(m->Phi, m->fPhi, m->nx * m->nx * sizeof(double));
        memcpy(m->Gamma, m->fGamma, m->nx * ne * sizeof(double));
        memcpy(m->L, m->fL, m->nx * m->nm * sizeof(double));
        memcpy(m->J, m->fJ, m->nx * m->nm * sizeof(double));
        memcpy(m->J1, m->fJ, m->nx * m->nm * sizeof(double));
        for (i = 0; i < m->nm * m->nm; i++) m->S_inv[i] = 0.0;
    }
    m->designed_h = h;
    m->designed_drop = 0.0;
    rc = 0;
done:
    m->a.free_fn(Kx), m->a.free_fn(Ku), m->a.free_fn(Phi), m->a.free_fn(Gam), m->a.free_fn(W);
    return rc;
}

/* ---------------------------------------------------------------------------------- */
/* the run                                                                             */
/* ---------------------------------------------------------------------------------- */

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

#define PREV1(m) ((m)->state + R_HEAD)
#define PREV2(m) ((m)->state + R_HEAD + (m)->ne)
#define LAST_HELD(m) ((m)->state + R_HEAD + 2 * (m)->ne)
#define LAST_M(m) ((m)->state + R_HEAD + 3 * (m)->ne)
#define REPEATS(m) ((m)->state + R_HEAD + 3 * (m)->ne + (m)->nm)
#define INNOV0(m) ((m)->state + R_HEAD + 3 * (m)->ne + 2 * (m)->nm)
#define MOVED(m) ((m)->state + R_HEAD + 3 * (m)->ne + 3 * (m)->nm)
#define XHAT(m) ((m)->state + R_HEAD + 3 * (m)->ne + 4 * (m)->nm)
#define WSUM(m) ((m)->state + R_HEAD + 3 * (m)->ne + 4 * (m)->nm + (m)->nx)
#define SNAP(m) (WSUM(m) + (m)->nm)                 /* the prior x^- of the first suspect step (nx) */
#define SUSBUF(m) (SNAP(m) + (m)->nx)               /* the suspect steps' y - offset (- D dV) and dV (nm + ne each) */
#define TPREV(m) (SUSBUF(m) + PERSIST_STEPS * ((m)->nm + (m)->ne))   /* the last step's w-test t_j (nm) */
#define PSUM(m) (TPREV(m) + (m)->nm)                /* the window's sums of the pair test's t_ij (NPAIRS) */
#define GROW(m) (PSUM(m) + NPAIRS((m)->nm))         /* the growth test: the half-window's NIS sum, its steps, the
                                                       ratios running, the last GROWTH_RUN + 1 means, the
                                                       half-window's sums of w_j^2 / (S^-1)_jj (nm) */
#define STATE_SIZE(m) (R_HEAD + 3 * (m)->ne + 6 * (m)->nm + 2 * (m)->nx + PERSIST_STEPS * ((m)->nm + (m)->ne) + \
                       NPAIRS((m)->nm) + 3 + GROWTH_RUN + 1 + (m)->nm)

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
    values[m->vr_health] = 0.0;
    values[m->vr_dropped] = 0.0;
    memset(m->state, 0, STATE_SIZE(m) * sizeof(double));
    m->state[R_FIRST] = 1.0;                     /* the first step takes its prior from J */
    m->state[R_TIMING] = strcmp(m->timing0, "jacobi") == 0 ? JAC : GS;
    for (j = 0; j < m->ne; j++) PREV1(m)[j] = PREV2(m)[j] = values[m->vr_V[j]];
    for (j = 0; j < m->ne; j++) LAST_HELD(m)[j] = NAN;
    for (j = 0; j < m->nm; j++) LAST_M(m)[j] = NAN;
    if (m->nx > 0) values[m->vr_est] = m->P_design[0], values[m->vr_nis] = 0.0;
}

void smw_model_outputs(smw_model *m, double *values, int phase)
{
    /* the outputs are discrete: they change in fmi2DoStep only; before the first step V
       is the trim of the command */
    if (phase == SMW_PHASE_INIT) smw_model_start(m, values);
}

/* append one line "K:text" (K: W warning, I info) to the step's notes in err (smw_do_step logs
   each line); a note that does not fit is cut */
static void add_note(char *err, size_t len, char kind, const char *text)
{
    const size_t used = strlen(err);
    if (used + 4 < len) snprintf(err + used, len - used, "%s%c:%s", used ? "\n" : "", kind, text);
}

/* a health finding: health raised to level, warned once per kind (bit in R_WARNED) and on every
   change of health (a host that shows warnings sees each change); the note goes out with the step */
static void note(smw_model *m, double *values, int level, unsigned bit, char *err, size_t len, const char *msg)
{
    unsigned warned = (unsigned)m->state[R_WARNED];
    char line[SMW_MSG_LEN], tail[SMW_MSG_LEN];
    size_t room, keep, tail_len;
    const int changed = level > values[m->vr_health];
    if (changed) values[m->vr_health] = level;
    m->state[R_BLAME] = -1.0;                    /* the window's verdict re-sets it (window_verdict) */
    if ((warned & bit) && !changed) return;
    m->state[R_WARNED] = (double)(warned | bit);
    /* the finding is cut, never its causes and the health it set: a host that reads only the
       end of a long line still sees "(health = N)" */
    snprintf(tail, sizeof tail, "; likely causes: the sensor or voltage connections are wired wrong, the master "
             "ordering is not a fixed-step one this controller knows, the plant is not the truth plant this controller "
             "was built with, or a sensor has failed (health = %d)", (int)values[m->vr_health]);
    /* assembled by hand: snprintf's "%.*s%s" into line is the same cut, but gcc -O3
       -Wformat-truncation (an error with -Werror) flags a truncation that is the intent */
    tail_len = strlen(tail);                     /* < sizeof line: snprintf cut it so */
    room = sizeof line - 1 - tail_len;
    keep = strlen(msg) < room ? strlen(msg) : room;
    memcpy(line, msg, keep);
    memcpy(line + keep, tail, tail_len + 1);
    add_note(err, len, 'W', line);
}

static int estimate(smw_model *m, const double *values, int compensate);

static unsigned dropped_mask(const smw_model *m) { return (unsigned)m->state[R_DROP]; }

static int is_dropped(const smw_model *m, size_t j) { return j < 32 && (dropped_mask(m) >> j) & 1u; }

/* a sensor the frozen-sensor check watches: one with noise, of a Kalman filter (whose sample noise
   the model data has), not dropped */
static int frozen_check_live(const smw_model *m, size_t j)
{
    return m->kalman && m->nx > 0 && m->noise[j] > 0.0 && !is_dropped(m, j);
}

static size_t n_active(const smw_model *m)
{
    size_t j, n = 0;
    for (j = 0; j < m->nm; j++) n += !is_dropped(m, j);
    return n;
}

/* The names of the dropped sensors into buf ("a, b"). */
static void dropped_names(const smw_model *m, char *buf, size_t len)
{
    size_t j, used = 0;
    buf[0] = '\0';
    for (j = 0; j < m->nm; j++)
        if (is_dropped(m, j) && used + 2 < len)
            used += (size_t)snprintf(buf + used, len - used, "%s%s", used ? ", " : "", m->sensor_name[j]);
}

/* The innovation window's verdict (health raised to level by the window's mean NIS), best explained
   by sensor input best (the largest w-test of the window, nm: none): noted, and R_BLAME kept on that
   sensor where every verdict so far was its (else -1: revoke() never lowers such health). */
static void window_verdict(smw_model *m, double *values, int level, unsigned bit, size_t best, char *err, size_t len,
                           const char *msg)
{
    const double before = m->state[R_BLAME];
    note(m, values, level, bit, err, len, msg);
    m->state[R_BLAME] = best < m->nm && (before == 0.0 || before == (double)best + 1.0) ? (double)best + 1.0 : -1.0;
}

/* The active sensor of the largest score (nm entries), skip excepted (nm: none); the first of equals. */
static size_t largest_active(const smw_model *m, const double *score, size_t skip)
{
    size_t j, best = m->nm;
    for (j = 0; j < m->nm; j++)
        if (!is_dropped(m, j) && j != skip && (best == m->nm || score[j] > score[best])) best = j;
    return best;
}

/* The active sensor with the largest w-test over the window (WSUM), skip excepted (nm: none). */
static size_t window_best(const smw_model *m, size_t skip) { return largest_active(m, WSUM(m), skip); }

/* Health 2 -> 1 once the sensor that the window's verdicts blamed (R_BLAME) is dropped and the loop
   on the other sensors is consistent (evidence: the windows that show it).  The rule: health 2 says
   the loop has failed; a window's verdict is a mean over every sensor's innovations, so one failed
   sensor alone raises it, and once that sensor is out of the estimator the verdict no longer holds
   for the loop that flies, which is a loop with a dropped sensor: health 1 naming it, as any other
   isolated fault.  Only where every raise of health was such a verdict, each best explained by that
   sensor (R_BLAME = its index + 1; any other finding, a verdict best explained by another sensor, a
   second fault, a jump no one sensor explains, a refused step, sets -1), and only on a window of the
   other sensors' NIS within nis_limits[0] after the verdicts, the same limit a sound loop's health
   0 is judged by: a second fault, or a plant the model does not fit, raises the others' NIS and
   keeps health 2.  Once per run (R_BLAME -1 after). */
static void revoke(smw_model *m, double *values, double t, double h, char *err, size_t len, const char *evidence)
{
    char msg[SMW_MSG_LEN];
    const size_t j = (size_t)m->state[R_BLAME] - 1;
    m->state[R_BLAME] = -1.0;
    if (values[m->vr_health] <= 1.0) return;
    values[m->vr_health] = 1.0;
    snprintf(msg, sizeof msg, "t = %g s: health 2 -> 1: the innovation window's verdict was sensor %s's (its w-test "
             "the largest of the window), which is dropped, and %s: the loop flies on the other sensors (health = 1)",
             t + h, m->sensor_name[j], evidence);
    add_note(err, len, 'W', msg);
}

/* Fault isolation found sensor j faulty (why: the finding): drop it from the estimator and
   re-design the filter on the others (health = 1), or, where that is not allowed (a second
   fault, or a sensor without which a design mode is unobservable), health 2 naming it.
   Returns 1 if it dropped the sensor. */
static int isolate(smw_model *m, double *values, size_t j, double t, double h, char *err, size_t len, const char *why,
                   size_t replay)
{
    char msg[SMW_MSG_LEN], names[SMW_MSG_LEN / 2];
    unsigned drop;
    size_t n;
    if (j >= 32 || is_dropped(m, j)) return 0;
    drop = dropped_mask(m) | (1u << j);
    dropped_names(m, names, sizeof names);
    if (n_active(m) + MAX_DROPPED <= m->nm) {
        snprintf(msg, sizeof msg, "t = %g s: a second sensor fault: sensor %s (%s), after sensor %s was dropped; it is "
                 "not dropped (the controller tolerates one sensor fault): the loop has failed", t + h,
                 m->sensor_name[j], why, names);
        note(m, values, 2, 256u, err, len, msg);
        return 0;
    }
    if (m->drop_blind[j] != 0.0) {
        snprintf(msg, sizeof msg, "t = %g s: sensor %s is isolated as faulty (%s), but without it a design mode is "
                 "unobservable (the build's drop test, docs/faults.md): it is not dropped; the loop has failed", t + h,
                 m->sensor_name[j], why);
        note(m, values, 2, 512u, err, len, msg);
        return 0;
    }
    if (kalman_design(m, h, drop)) {
        snprintf(msg, sizeof msg, "t = %g s: sensor %s is isolated as faulty (%s), but the filter without it has no "
                 "steady design (the Riccati equation did not converge): it is not dropped; the loop has failed",
                 t + h, m->sensor_name[j], why);
        kalman_design(m, h, dropped_mask(m));
        note(m, values, 2, 512u, err, len, msg);
        return 0;
    }
    m->state[R_DROP] = m->designed_drop = (double)drop;
    values[m->vr_dropped] = (double)drop;
    if (replay) {
        /* the estimate of the filter without the sensor over the suspect steps: from the first one's
           prior, the steps' samples again through the re-designed filter */
        double *x = XHAT(m);
        size_t k, i, q;
        for (k = 0; k < replay; k++) {
            const double *ys = SUSBUF(m) + k * (m->nm + m->ne), *dv = ys + m->nm;
            if (k == 0) {
                memcpy(m->xp, SNAP(m), m->nx * sizeof(double));
            } else {
                for (i = 0; i < m->nx; i++) m->xp[i] = 0.0;
                smw_gemv(m->nx, m->nx, m->Phi, x, m->xp, 1);
                smw_gemv(m->nx, m->ne, m->Gamma, dv, m->xp, 1);
            }
            memcpy(m->sv, ys, m->nm * sizeof(double));
            smw_gemv(m->nm, m->nx, m->C, m->xp, m->sv, -1);
            memcpy(x, m->xp, m->nx * sizeof(double));
            smw_gemv(m->nx, m->nm, m->L, m->sv, x, 1);
        }
        for (q = 0; q < m->nx; q++)
            if (!isfinite(x[q])) memcpy(x, m->xi, m->nx * sizeof(double));
        values[m->vr_est] = x[0] + m->P_design[0];
    }
    m->state[R_SUS] = m->state[R_SUSC] = 0.0;
    if (values[m->vr_health] < 1.0) values[m->vr_health] = 1.0;     /* a drop never lowers health */
    m->state[R_WARNED] = (double)((unsigned)m->state[R_WARNED] | 128u);
    m->state[R_NIS] = m->state[R_NWIN] = m->state[R_NSAT] = 0.0;   /* the window restarts without it */
    m->state[R_CAND] = m->state[R_CANDN] = 0.0;
    for (n = 0; n < m->nm; n++) WSUM(m)[n] = 0.0;
    for (n = 0; n < NPAIRS(m->nm); n++) PSUM(m)[n] = 0.0;
    m->state[R_PCAND] = m->state[R_PCANDN] = 0.0;
    GROW(m)[0] = GROW(m)[1] = GROW(m)[2] = 0.0;                   /* the growth test restarts too */
    for (n = 0; n < m->nm; n++) GROW(m)[4 + GROWTH_RUN + n] = 0.0;
    m->restarted = 1;
    n = n_active(m);
    snprintf(msg, sizeof msg, "t = %g s: sensor %s isolated as faulty (%s): dropped from the estimator, the filter "
             "re-designed on the other %lu sensors; the loop flies on them (health = %d)", t + h, m->sensor_name[j],
             why, (unsigned long)n, (int)values[m->vr_health]);
    add_note(err, len, 'W', msg);
    return 1;
}

static int step(smw_model *m, double *values, double t, double h, char *err, size_t len);

/* The pair test's statistic of this step (docs/model.md "Health", "A wiring misfit"): for each pair
   i < j of active sensors, Baarda's w-test along d = e_i - e_j, (d' S^-1 nu)^2 / (d' S^-1 d) =
   (w_i - w_j)^2 / ((S^-1)_ii + (S^-1)_jj - 2 (S^-1)_ij), added to the window's PSUM */
static void pair_step(smw_model *m)
{
    const size_t nm = m->nm;
    size_t i, j, p = 0;
    for (i = 0; i < nm; i++)
        for (j = i + 1; j < nm; j++, p++) {
            const double den = m->S_inv[i * nm + i] + m->S_inv[j * nm + j] - 2.0 * m->S_inv[i * nm + j];
            if (!is_dropped(m, i) && !is_dropped(m, j) && den > 0.0)
                PSUM(m)[p] += (m->w[i] - m->w[j]) * (m->w[i] - m->w[j]) / den;
        }
}

/* The window's pair test (docs/model.md "Health", "A wiring misfit"): two sensors whose connections
   are swapped read each other's signal, so their innovations are opposite, nu_i = y_j - y^_i = -nu_j
   (to the noise; the estimate splits the difference): a fault along e_i - e_j, which Baarda's w-test
   along that direction measures as the single-sensor tests measure e_j.  The pair with the largest
   window sum is the candidate when its mean is above nis_limits[0], it explains the window better
   than any one sensor (its sum above the largest single-sensor one: a one-sensor fault's own
   direction explains it best, a pair's antisymmetric misfit is not one sensor's) and the others'
   NIS once it is taken out, (sum NIS - its sum) per step and remaining sensor, is within
   nis_limits[0]; the same pair ISOLATE_WINDOWS windows running is health 1 naming both.  Nothing is
   dropped: which of the two carries the other's signal is not known from the innovations, and a
   pair of swapped sensors is two faults (the controller tolerates one).  Returns 1 if it flagged. */
static int pair_window(smw_model *m, double *values, double nwin, double na, double t, double h, char *err,
                       size_t len)
{
    const size_t nm = m->nm;
    size_t i, j, p = 0, bi = 0, bj = 0, bp = NPAIRS(nm);
    double single = 0.0, own, rest;
    char msg[SMW_MSG_LEN];
    for (i = 0; i < nm; i++)
        if (!is_dropped(m, i) && WSUM(m)[i] > single) single = WSUM(m)[i];
    for (i = 0; i < nm; i++)
        for (j = i + 1; j < nm; j++, p++)
            if (!is_dropped(m, i) && !is_dropped(m, j) && (bp == NPAIRS(nm) || PSUM(m)[p] > PSUM(m)[bp]))
                bp = p, bi = i, bj = j;
    if (bp == NPAIRS(nm) || na < 3.0) {
        m->state[R_PCAND] = m->state[R_PCANDN] = 0.0;
        return 0;
    }
    own = PSUM(m)[bp] / nwin;
    rest = (m->state[R_NIS] - PSUM(m)[bp]) / (nwin * (na - 1.0));
    if (!(own > m->nis_lim[0] && rest <= m->nis_lim[0] && PSUM(m)[bp] > single)) {
        m->state[R_PCAND] = m->state[R_PCANDN] = 0.0;
        return 0;
    }
    if (m->state[R_PCAND] == (double)bp + 1.0) {
        m->state[R_PCANDN] += 1.0;
    } else {
        m->state[R_PCAND] = (double)bp + 1.0;
        m->state[R_PCANDN] = 1.0;
    }
    if (m->state[R_PCANDN] < ISOLATE_WINDOWS) return 0;
    /* short: the note's suffix (likely causes, health) must fit the log line (SMW_MSG_LEN) */
    snprintf(msg, sizeof msg, "t = %g s: sensors %s and %s: opposite innovations, %.3g times their variance along "
             "their difference over %g steps (one sensor's at most %.3g, the others' %.3g, limit %g): connections "
             "swapped?", t + h, m->sensor_name[bi], m->sensor_name[bj], own, nwin, single / nwin, rest, m->nis_lim[0]);
    note(m, values, 1, 2048u, err, len, msg);
    return 1;
}

/* The per-step test (docs/faults.md, "Fault tolerance"): Baarda's w-test on this step's
   innovation, t_j = w_j^2 / (S^-1)_jj, w = S^-1 nu (the single-sensor fault that best explains
   nu): the largest t_j jumping from within nis_limits[0] at the last step to above nis_limits[1]
   (a 5-sigma w) at a step where the others' NIS, nu' S^-1 nu - t_j, is within nis_limits[0] per
   sensor (an abrupt fault of one sensor: a loop that drifts away from its model, a plant fault,
   raises a sensor's t_j gradually), and the same sensor's largest and above nis_limits[1]
   PERSIST_STEPS steps running, is isolated, and the estimate of those steps replayed without it (x^ from before them).  Not in
   the first window (the filter's settling) nor on the first sample. */
static void gross_error(smw_model *m, double *values, double nis, int comp, double t, double h, char *err, size_t len)
{
    const size_t nm = m->nm, ne = m->ne;
    const double na = (double)n_active(m);
    size_t j, best = 0, k;
    double tb = -1.0, before, *slot;
    char msg[SMW_MSG_LEN];
    for (j = 0; j < nm; j++) {
        const double tj = m->w[j] * m->w[j] * m->Sdiag[j];
        if (!is_dropped(m, j) && tj > tb) tb = tj, best = j;
    }
    before = TPREV(m)[best];
    for (j = 0; j < nm; j++) TPREV(m)[j] = m->w[j] * m->w[j] * m->Sdiag[j];
    if (m->state[R_STEPS] + 1.0 < fmax(1.0, floor(m->health_window[0] / h + 0.5)) || na < 2.0) return;
    if (m->state[R_SUSC] != (double)best + 1.0 && tb > m->nis_lim[1] && before <= m->nis_lim[0] &&
        nis - tb > m->nis_lim[0] * (na - 1.0)) {
        /* an abrupt jump that no one sensor explains (the others' NIS without the worst is out too):
           more than one sensor fault at once, or a cause common to them (a voltage, the plant) */
        snprintf(msg, sizeof msg, "t = %g s: the innovations jumped at one step, sensor %s's to %.3g times its "
                 "predicted variance and the other sensors' to %.3g (limit %g): more than one sensor has failed, or a "
                 "cause common to them (a voltage, the plant); no sensor is isolated: the loop has failed", t + h,
                 m->sensor_name[best], tb, (nis - tb) / (na - 1.0), m->nis_lim[0]);
        note(m, values, 2, 1024u, err, len, msg);
        m->state[R_SUS] = m->state[R_SUSC] = 0.0;
        return;
    }
    /* a run starts where the sensor's w-test jumps and the others' innovations are consistent (the
       estimate not yet corrupted by the suspect sensor), and goes on while the same sensor's w-test
       stays above the limit (its fault, taken into the estimate at the run's first step, then spreads
       to the others' innovations) */
    if (m->state[R_SUSC] == (double)best + 1.0 && tb > m->nis_lim[1]) {
    } else if (tb > m->nis_lim[1] && before <= m->nis_lim[0] && nis - tb <= m->nis_lim[0] * (na - 1.0)) {
        m->state[R_SUS] = 0.0, m->state[R_SUSC] = (double)best + 1.0;   /* a new run: this step's prior */
        memcpy(SNAP(m), m->xp, m->nx * sizeof(double));
    } else {
        m->state[R_SUS] = m->state[R_SUSC] = 0.0;
        return;
    }
    k = (size_t)m->state[R_SUS];
    slot = SUSBUF(m) + k * (nm + ne);
    for (j = 0; j < nm; j++) slot[j] = values[m->vr_m[j]] - m->offset[j];
    if (comp) smw_gemv(nm, ne, m->D, m->du, slot, -1);
    memcpy(slot + nm, m->du, ne * sizeof(double));
    m->state[R_SUS] += 1.0;
    if (m->state[R_SUS] >= PERSIST_STEPS) {
        snprintf(msg, sizeof msg, "its innovation above %g times its predicted variance in %d steps running (w-test; "
                 "%.3g at the last), the other sensors' within %g at the first", m->nis_lim[1], PERSIST_STEPS, tb,
                 m->nis_lim[0]);
        isolate(m, values, best, t, h, err, len, msg, PERSIST_STEPS);
        m->state[R_SUS] = m->state[R_SUSC] = 0.0;
    }
}

/* A doStep refused for the host's timing (docs/model.md, "Health"): a currentCommunicationPoint that
   is not this instance's time (smw_do_step) or a communicationStepSize that is not the run's.  The
   refusal is the host's signal, but a host that logs fmi2Error and carries on would read the health
   of a sound loop while the voltages are no longer computed, so health is raised too (the one change
   a refused step makes, as the physical-range check's), to what the loop is left with: ahead < 0, a
   call behind the instance's time (a step it has served: a repeat), health 1, the voltages of that
   step are out and the next step in time is served; else (a call ahead of it, a skipped step, or a
   step of another size, after which the host's clock is ahead of the controller's and every later
   doStep is refused: the loop is open) health 2.  why: the words appended to the refusal's message. */
void smw_model_host_fault(smw_model *m, double *values, int ahead, char *why, size_t len)
{
    const int level = ahead < 0 ? 1 : 2;
    if (values[m->vr_health] < level) values[m->vr_health] = level;
    m->state[R_BLAME] = -1.0;
    snprintf(why, len, "; %s (health = %d)", ahead < 0 ? "the host repeated a step this controller has served: its "
             "voltages are out and the next step in time is served" : "the host's clock is ahead of this controller's "
             "and every later doStep is refused: the voltages are no longer computed, the loop is open",
             (int)values[m->vr_health]);
}

int smw_model_step(smw_model *m, double *values, double t, double h, char *err, size_t len)
{
    const int rc = step(m, values, t, h, err, len);
    if (rc == 0) m->state[R_STEPS] += 1.0;          /* doSteps committed: what sample_index is matched to */
    return rc;
}

/* The growth test of this step (GROWTH_RUN): the step's NIS and w-tests added to the half-window's
   sums; at the half-window's end the others' NIS a sensor and step, the sensor of the largest w-test
   left out (a misfit one sensor explains is a sensor fault, the isolation tests' to name: what grows
   here is a loop's divergence, which shows in every sensor that sees the mode), judged against the
   last half-windows'.  Not in the first window (the filter's settling), nor on a step that restarted
   the window (a drop).  Needs 2 active sensors. */
static void growth(smw_model *m, double *values, double nis, double t, double h, char *err, size_t len)
{
    double *g = GROW(m), *x = g + 3, *hs = g + 4 + GROWTH_RUN, mean, each;
    const double n_win = fmax(1.0, floor(m->health_window[0] / h + 0.5)), n_half = fmax(1.0, floor(0.5 * n_win));
    const double na = (double)n_active(m);
    char msg[SMW_MSG_LEN];
    size_t j, best;
    int i;
    if (m->restarted || na < 2.0) return;
    g[0] += nis;
    g[1] += 1.0;
    for (j = 0; j < m->nm; j++) hs[j] += m->w[j] * m->w[j] * m->Sdiag[j];
    if (g[1] < n_half) return;
    best = largest_active(m, hs, m->nm);
    mean = (g[0] - (best < m->nm ? hs[best] : 0.0)) / (g[1] * (na - 1.0));
    g[0] = g[1] = 0.0;
    for (j = 0; j < m->nm; j++) hs[j] = 0.0;
    for (i = 0; i < GROWTH_RUN; i++) x[i] = x[i + 1];
    x[GROWTH_RUN] = mean;
    each = exp(2.0 * GROWTH_SIGMA * n_half * h);
    if (m->state[R_STEPS] + 1.0 <= n_win ||
        !(x[GROWTH_RUN - 1] >= GROWTH_FLOOR && mean >= each * x[GROWTH_RUN - 1])) {
        g[2] = 0.0;
        return;
    }
    g[2] += 1.0;
    if (g[2] >= GROWTH_RUN && mean >= GROWTH_TOTAL * x[0]) {
        snprintf(msg, sizeof msg, "t = %g s: the innovations grew in each of the last %d half-windows of %g s, each "
                 "at least %.3g times the one before, %.3g times in all (limit %g; NIS %.3g -> %.3g a sensor and "
                 "step, sensor %s's left out): the loop diverges", t + h, GROWTH_RUN, n_half * h, each, mean / x[0],
                 GROWTH_TOTAL, x[0], mean, m->sensor_name[best]);
        note(m, values, 1, 4096u, err, len, msg);
    }
}

static int step(smw_model *m, double *values, double t, double h, char *err, size_t len)
{
    const size_t ne = m->ne, nm = m->nm, nx = m->nx;
    const int comp = values[m->vr_comp] != 0.0;
    const double cmd = values[m->vr_cmd];
    char msg[SMW_MSG_LEN];
    double tol = 1.0, nis = 0.0, saved[R_HEAD], saved_health;
    size_t i, j;
    int sat = 0, match1 = 1, match2 = 1, timing;
    const Law *L;
    if (m->state[R_H] == 0.0) {
        if (!(h >= m->h_min * (1 - 1e-9) && h <= m->h_max * (1 + 1e-9))) {
            snprintf(err, len, "communicationStepSize = %.17g s is outside the steps this controller serves, "
                     "[%g, %g] s (%s law)", h, m->h_min, m->h_max, m->law_name);
            return 1;
        }
        if (m->designed_h != h && design(m, h, err, len)) return 1;
    } else if (h < ROUNDOFF_STEP * m->state[R_H]) {
        /* a host's remainder step to land on its stop time (OMSimulator: 3.3e-13 s after
           4000 steps of 1 ms): no sample, the voltages stay */
        snprintf(err, len, "I:a step of %.3g s (round-off of the host's time grid): the voltages are held", h);
        return 0;
    } else if (fabs(h - m->state[R_H]) > 1e-9 * m->state[R_H]) {
        char why[SMW_MSG_LEN];
        smw_model_host_fault(m, values, 1, why, sizeof why);
        snprintf(err, len, "communicationStepSize = %.17g s, but this run started with %.17g s: the controller serves "
                 "any fixed step in [%g, %g] s, not a step that changes%s", h, m->state[R_H], m->h_min, m->h_max, why);
        return 1;
    } else if (fabs(m->designed_h - h) > 1e-9 * h && design(m, h, err, len)) {  /* after fmi2SetFMUstate */
        return 1;
    }
    if (m->kalman && nx > 0 && m->designed_drop != m->state[R_DROP]) {      /* a state saved with another drop */
        if (kalman_design(m, h, dropped_mask(m))) {
            snprintf(err, len, "no steady Kalman filter without the dropped sensors for h = %.17g s", h);
            return 1;
        }
        m->designed_drop = m->state[R_DROP];
    }
    /* a host that feeds zeros before it has propagated the plant: not a sample */
    if (m->state[R_FIRST] != 0.0) {
        int all_zero = 1, prev_nonzero = 0;
        for (j = 0; j < nm; j++) all_zero &= values[m->vr_m[j]] == 0.0;
        for (j = 0; j < ne; j++) all_zero &= values[m->vr_held[j]] == 0.0, prev_nonzero |= PREV1(m)[j] != 0.0;
        if (all_zero && prev_nonzero) {
            m->state[R_H] = h;
            memcpy(PREV2(m), PREV1(m), ne * sizeof(double));
            snprintf(err, len, "I:every input is 0 (the plant's outputs not yet propagated): the trim voltages stay "
                     "and the estimator waits for a sample");
            return 0;
        }
    }
    /* a refused step changes nothing (health excepted, when the estimate leaves its range):
       the run's header is restored on every failure below */
    memcpy(saved, m->state, sizeof saved);
    saved_health = values[m->vr_health];
    m->restarted = 0;
    /* the timing class from V_held: the output of one step ago (held from t_k) or of two */
    for (j = 0; j < ne; j++) tol = fmax(tol, fabs(values[m->vr_held[j]]));
    tol *= 1e-9;
    for (j = 0; j < ne; j++) {
        match1 &= fabs(values[m->vr_held[j]] - PREV1(m)[j]) <= tol;
        match2 &= fabs(values[m->vr_held[j]] - PREV2(m)[j]) <= tol;
    }
    err[0] = '\0';
    if (match1 != match2) {
        const int found = match1 ? GS : JAC;
        m->state[R_VOTE0 + found] += 1.0;
        m->state[R_VOTE0 + 1 - found] = 0.0;
        if (m->state[R_VOTE0 + found] >= VOTES && (m->state[R_FOUND] == 0.0 || (int)m->state[R_TIMING] != found)) {
            if (m->state[R_FOUND] != 0.0) {
                snprintf(msg, sizeof msg, "the timing class changed during the run to %s", TIMING[found]);
                m->state[R_TIMING] = found;
                note(m, values, 1, 1u, err, len, msg);
            } else {
                m->state[R_TIMING] = found;
                m->state[R_FOUND] = 1.0;
                snprintf(msg, sizeof msg, "timing class found: %s; using the %s design for h = %g s (health "
                         "unchanged)",
                         found == GS ? "voltages held from the sample's instant t_k (a Gauss-Seidel master, controller "
                                       "first or plant first)"
                                     : "voltages held from t_k+1, one step after their samples (a Jacobi master such "
                                       "as libcosim or fmpy's SSP runner, or OMSimulator's)",
                         TIMING[found], h);
                add_note(err, len, 'W', msg);
            }
        }
    } else if (!match1) {
        /* V_held is none of the outputs: a model between the FMUs (an actuator, a filter) whose
           voltages the plant reports, which the filter uses as they are (the innovations judge
           them), or V_held not connected: it stays while the outputs move */
        int still = 1, moved = 0;
        for (j = 0; j < ne; j++) {
            still &= values[m->vr_held[j]] == LAST_HELD(m)[j];
            moved |= fabs(PREV1(m)[j] - PREV2(m)[j]) > tol;
        }
        m->state[R_UNMATCHED] += 1.0;
        m->state[R_STILL] += still && moved ? 1.0 : 0.0;
        if (m->state[R_STILL] * h >= UNMATCHED_S) {
            snprintf(msg, sizeof msg, "V_held has stayed at its value in %g steps while this controller's voltages "
                     "changed (V_held not connected, or connected to a signal that is not the voltages the plant "
                     "holds)", m->state[R_STILL]);
            note(m, values, 1, 2u, err, len, msg);
        } else if (m->state[R_UNMATCHED] * h >= UNMATCHED_S && !((unsigned)m->state[R_WARNED] & 64u)) {
            m->state[R_WARNED] = (double)((unsigned)m->state[R_WARNED] | 64u);
            snprintf(msg, sizeof msg, "V_held has matched none of the voltages this controller output for %g steps "
                     "but follows them (a model between the FMUs, such as an actuator lag): the timing class is not "
                     "known, the %s design for h = %g s is assumed and the voltages' path is not in it; the filter "
                     "takes V_held as the voltages the plant held, and health judges the loop by its innovations "
                     "(health unchanged)", m->state[R_UNMATCHED], TIMING[(int)m->state[R_TIMING]], h);
            add_note(err, len, 'W', msg);
        }
    }
    for (j = 0; j < ne; j++) LAST_HELD(m)[j] = values[m->vr_held[j]];
    timing = (int)m->state[R_TIMING];
    L = &m->timed[timing].law[comp ? 0 : 1];
    if (nx > 0) {
        if (estimate(m, values, comp)) {
            memcpy(m->state, saved, sizeof saved);
            values[m->vr_health] = saved_health;
            snprintf(err, len, "the estimate is not finite (a sensor signal or V_held is not finite)");
            return 1;
        }
        for (i = 0; i < nx; i++)
            if (fabs(m->xi[i]) > m->bound[i]) {
                memcpy(m->state, saved, sizeof saved);
                values[m->vr_health] = 2.0;          /* the one change: a host that goes on sees it */
                m->state[R_BLAME] = -1.0;
                snprintf(err, len, "the estimate has left the physical range: |x^[%lu]| = %.4g > %.4g (%s); the loop "
                         "has failed (health = 2); likely causes: sensor or voltage connections wired wrong, a master "
                         "ordering this controller does not know, a plant that is not its truth plant, a failed "
                         "sensor", (unsigned long)i, fabs(m->xi[i]), m->bound[i],
                         i == 0 ? "roll rate - P_d [rad/s]" : "modal state");
                return 1;
            }
    }
    for (i = 0; i < ne; i++) {
        double s = L->T[i] * cmd;
        for (j = 0; j < nm; j++) s -= L->K1[i * nm + j] * values[m->vr_m[j]];
        for (j = 0; j < ne; j++) s += L->K2[i * ne + j] * values[m->vr_held[j]] + L->K3[i * ne + j] * PREV1(m)[j];
        if (nx > 0) {
            s += m->timed[timing].v0[i];
            for (j = 0; j < nx; j++) s -= m->timed[timing].K_est[i * nx + j] * m->xi[j];
        }
        if (!isfinite(s)) {
            memcpy(m->state, saved, sizeof saved);
            values[m->vr_health] = saved_health;
            snprintf(err, len, "the voltage V[%lu] is not finite", (unsigned long)i + 1);
            return 1;
        }
        sat |= clip(&s, m->V_limit);
        m->V_new[i] = s;
    }
    /* commit */
    m->state[R_H] = h;
    memcpy(PREV2(m), PREV1(m), ne * sizeof(double));
    memcpy(PREV1(m), m->V_new, ne * sizeof(double));
    for (i = 0; i < ne; i++) values[m->vr_V[i]] = m->V_new[i];
    values[m->vr_sat] = sat ? 1.0 : 0.0;
    values[m->vr_nsat] += sat ? 1.0 : 0.0;
    if (nx > 0) {
        m->state[R_FIRST] = 0.0;
        memcpy(XHAT(m), m->xi, nx * sizeof(double));
        values[m->vr_est] = m->xi[0] + m->P_design[0];
        if (m->kalman) {                                     /* w = S^-1 nu, nu' w, the isolation test's w_j^2 / (S^-1)_jj */
            for (i = 0; i < nm; i++) m->w[i] = 0.0;
            smw_gemv(nm, nm, m->S_inv, m->innov, m->w, 1);
            for (i = 0; i < nm; i++) {
                nis += m->innov[i] * m->w[i];
                WSUM(m)[i] += m->w[i] * m->w[i] * m->Sdiag[i];
            }
            pair_step(m);
            gross_error(m, values, nis, comp, t, h, err, len);
        }
    }
    /* health: frozen sensors, then the window's innovations and saturation */
    /* a sensor with noise that repeats its value exactly, either while the filter's prediction of
       it (y - innovation) moved by more than its noise std at a sample (a live sensor would have
       moved), or while at least half of the other live sensors (one at least) moved at this step
       by more than FROZEN_OTHERS of their noise std at a sample: the plant's noise is there, and
       a live sensor with noise does not repeat a value (the steady roll, where the prediction
       is still).  A converged, noise-free loop repeats every value with the prediction still,
       and its last changes are round-off, far below the noise: neither holds.  A noise-free
       plant that moves while one sensor reads exactly the same value (a sensor that sees none
       of the motion) would be flagged; docs/model.md "Health". */
    {
        size_t n_live = 0, n_moving = 0;
        for (j = 0; j < nm; j++) {
            if (!frozen_check_live(m, j)) continue;
            n_live++;
            if (fabs(values[m->vr_m[j]] - LAST_M(m)[j]) > FROZEN_OTHERS * m->sd_sample[j]) n_moving++;
        }
        for (j = 0; j < nm; j++) {
            const double y = values[m->vr_m[j]];
            const int live = frozen_check_live(m, j);
            if (live && y == LAST_M(m)[j]) {
                REPEATS(m)[j] += 1.0;
                MOVED(m)[j] = fmax(MOVED(m)[j], fabs(m->innov[j] - INNOV0(m)[j]));
            } else {
                REPEATS(m)[j] = MOVED(m)[j] = 0.0;
                INNOV0(m)[j] = live ? m->innov[j] : 0.0;
            }
            LAST_M(m)[j] = y;
            if (live && REPEATS(m)[j] >= FROZEN_STEPS && REPEATS(m)[j] * h >= FROZEN_S) {
                const double sd = m->sd_sample[j];
                const size_t others = n_live - 1, moving = n_moving;   /* j repeats: not among the moving */
                int frozen = 0;
                if (MOVED(m)[j] > sd) {
                    snprintf(msg, sizeof msg, "it has repeated the same value for %g steps while the filter's "
                             "prediction of it moved by %.3g, its noise std at a sample %.3g: frozen", REPEATS(m)[j],
                             MOVED(m)[j], sd);
                    frozen = 1;
                } else if (moving >= 1 && 2 * moving >= others) {
                    snprintf(msg, sizeof msg, "it has repeated the same value for %g steps while %zu of the %zu other "
                             "live sensors moved by more than %g of their noise std at this step (its own noise std "
                             "at a sample %.3g): frozen", REPEATS(m)[j], moving, others, FROZEN_OTHERS, sd);
                    frozen = 1;
                }
                if (frozen && !isolate(m, values, j, t, h, err, len, msg, 0)) {
                    char line[2 * SMW_MSG_LEN];
                    snprintf(line, sizeof line, "sensor %s: %s", m->sensor_name[j], msg);
                    note(m, values, 1, 4u, err, len, line);
                }
            }
        }
    }
    if (m->kalman && nx > 0) growth(m, values, nis, t, h, err, len);
    if (!m->restarted) {                     /* a window restarted by a drop at this step starts after it */
        m->state[R_NIS] += nis;
        m->state[R_NWIN] += 1.0;
        m->state[R_NSAT] += sat ? 1.0 : 0.0;
    }
    if (m->state[R_NWIN] >= fmax(1.0, floor(m->health_window[0] / h + 0.5))) {
        const double na = (double)n_active(m), nwin = m->state[R_NWIN];
        const double mean = m->state[R_NIS] / (nwin * na);
        /* the first window is the filter's settling from its first prior (an unknown start of the
           wing gives innovations far above the steady prediction): it is reported, not judged */
        const int settling = m->state[R_STEPS] + 1.0 <= m->state[R_NWIN];
        int isolated = 0;
        if (nx > 0) values[m->vr_nis] = mean;
        /* the window's test (docs/faults.md, "Fault tolerance"): the sensor j that best explains the
           window as one sensor's fault, the largest own w-test over the window, sum w_j^2 / (S^-1)_jj
           per step (equivalently the least NIS of the others, sum (nu' S^-1 nu - w_j^2 / (S^-1)_jj),
           exactly the NIS of the others once j's misfit is taken out: Baarda's data snooping, as the
           per-step test), is the candidate when its own w-test is above nis_limits[0] and the others'
           NIS per step and sensor within it; the same candidate ISOLATE_WINDOWS windows running is
           isolated.  A neighbour of a faulty sensor, whose innovations the fault's S^-1 coupling
           raises too (by the squared correlation of their w, below the faulty sensor's own), may
           pass the limits as well: the largest is the fault, not an ambiguity */
        if (!settling && m->kalman && nx > 0 && na >= 2.0) {
            size_t count = 0, cand = 0;
            const size_t best = window_best(m, nm);
            double rest = 0.0, own = 0.0;
            if (best < nm) {
                const double e = (m->state[R_NIS] - WSUM(m)[best]) / (nwin * (na - 1.0)), o = WSUM(m)[best] / nwin;
                if (o > m->nis_lim[0] && e <= m->nis_lim[0]) count = 1, cand = best, rest = e, own = o;
            }
            if (count == 1 && m->state[R_CAND] == (double)cand + 1.0) {
                m->state[R_CANDN] += 1.0;
            } else {
                m->state[R_CAND] = count == 1 ? (double)cand + 1.0 : 0.0;
                m->state[R_CANDN] = count == 1 ? 1.0 : 0.0;
            }
            if (count == 1 && m->state[R_CANDN] >= ISOLATE_WINDOWS) {
                snprintf(msg, sizeof msg, "its innovations %.3g times their predicted variance over the last %g "
                         "steps (w-test), those of the other sensors %.3g (limit %g)", own, nwin, rest, m->nis_lim[0]);
                isolated = isolate(m, values, cand, t, h, err, len, msg, 0);
                if (isolated && m->state[R_BLAME] == (double)cand + 1.0) {
                    snprintf(msg, sizeof msg, "the other sensors' NIS within %g in each of the %g windows that "
                             "isolated it (%.3g in the last)", m->nis_lim[0], ISOLATE_WINDOWS, rest);
                    revoke(m, values, t, h, err, len, msg);
                }
            }
        } else if (!settling) {
            m->state[R_CAND] = m->state[R_CANDN] = 0.0;
        }
        if (!settling && !isolated && m->kalman && nx > 0) pair_window(m, values, nwin, na, t, h, err, len);
        /* a sensor on trial in the per-step test (a run of suspect steps under way) is left out of the
           window's judgement: the others' NIS judges it, the sensor its run */
        const size_t trial = m->state[R_SUS] > 0.0 && na >= 2.0 ? (size_t)m->state[R_SUSC] - 1 : nm;
        const double judged = trial < nm ? (m->state[R_NIS] - WSUM(m)[trial]) / (nwin * (na - 1.0)) : mean;
        if (settling || isolated) {
        } else if (m->kalman && judged > m->nis_lim[1]) {
            snprintf(msg, sizeof msg, "t = %g s: the innovations are %.3g times their predicted variance over the last "
                     "%g steps (limit %g): the loop has failed", t + h, judged, m->state[R_NWIN], m->nis_lim[1]);
            window_verdict(m, values, 2, 8u, window_best(m, trial), err, len, msg);
        } else if (m->kalman && judged > m->nis_lim[0]) {
            snprintf(msg, sizeof msg, "t = %g s: the innovations are %.3g times their predicted variance over the last "
                     "%g steps (limit %g)", t + h, judged, m->state[R_NWIN], m->nis_lim[0]);
            window_verdict(m, values, 1, 16u, window_best(m, trial), err, len, msg);
        }
        if (m->state[R_NSAT] > SATURATED_SHARE * m->state[R_NWIN]) {
            snprintf(msg, sizeof msg, "t = %g s: the voltage was clipped in %g of the last %g steps", t + h,
                     m->state[R_NSAT], m->state[R_NWIN]);
            note(m, values, 1, 32u, err, len, msg);
        }
        /* the blamed sensor dropped by another test (the per-step test, the frozen-sensor check): the
           first window judged after the drop, on the other sensors, is the evidence (revoke()) */
        if (!settling && !isolated && m->state[R_BLAME] > 0.0) {
            const size_t b = (size_t)m->state[R_BLAME] - 1;
            if (is_dropped(m, b) && m->kalman && judged <= m->nis_lim[0]) {
                snprintf(msg, sizeof msg, "the other sensors' NIS %.3g over the %g steps since (limit %g)", judged,
                         nwin, m->nis_lim[0]);
                revoke(m, values, t, h, err, len, msg);
            } else if (is_dropped(m, b)) {
                m->state[R_BLAME] = -1.0;
            }
        }
        m->state[R_NIS] = m->state[R_NWIN] = m->state[R_NSAT] = 0.0;
        for (j = 0; j < nm; j++) WSUM(m)[j] = 0.0;
        for (j = 0; j < NPAIRS(nm); j++) PSUM(m)[j] = 0.0;
    }
    return 0;
}

/* The filter's new estimate into m->xi and its innovation into m->innov from the sensors
 * and V_held in values (nothing committed); nonzero if it is not finite. */
static int estimate(smw_model *m, const double *values, int compensate)
{
    const size_t nx = m->nx, nm = m->nm, ne = m->ne;
    const double *xi = XHAT(m);
    /* a first sample taken after the plant's first step (a master that steps the plant first,
       or one whose first exchange gave this controller nothing, such as fmpy's SSP runner, which
       held 0 V over that step): the prior of a wing at rest one step before, with V_held held
       since */
    const int ahead = m->state[R_FIRST] != 0.0 && values[m->vr_index] == 1.0;
    size_t i, j;
    for (j = 0; j < ne; j++) m->du[j] = values[m->vr_held[j]] - m->V_trim[j];
    for (i = 0; i < nx; i++) {
        double s = 0.0;
        if (ahead)
            for (j = 0; j < ne; j++) s += m->Gamma[i * ne + j] * m->du[j];
        m->xi[i] = s;                                   /* the prior mean (scratch until the update) */
    }
    for (j = 0; j < nm; j++) {
        double s = values[m->vr_m[j]] - m->offset[j];
        if (m->state[R_FIRST] != 0.0 && compensate)          /* the first prior fits y - D dV */
            for (i = 0; i < ne; i++) s -= m->D[j * ne + i] * m->du[i];
        if (ahead)
            for (i = 0; i < nx; i++) s -= m->C[j * nx + i] * m->xi[i];
        m->innov[j] = s;
    }
    if (m->state[R_FIRST] != 0.0) {                     /* x^- = prior + J (first sample's misfit) */
        memcpy(m->xp, m->xi, nx * sizeof(double));
        smw_gemv(nx, nm, ahead ? m->J1 : m->J, m->innov, m->xp, 1);
    } else {                                            /* x^- = Phi x^ + Gamma dV */
        for (i = 0; i < nx; i++) m->xp[i] = 0.0;
        smw_gemv(nx, nx, m->Phi, xi, m->xp, 1);
        smw_gemv(nx, ne, m->Gamma, m->du, m->xp, 1);
    }
    for (j = 0; j < nm; j++) m->sv[j] = values[m->vr_m[j]] - m->offset[j];
    memcpy(m->innov, m->sv, nm * sizeof(double));      /* innovation y - C x^- (- D dV) */
    smw_gemv(nm, nx, m->C, m->xp, m->innov, -1);
    if (compensate) smw_gemv(nm, ne, m->D, m->du, m->innov, -1);
    memcpy(m->xi, m->xp, nx * sizeof(double));         /* x^ = x^- + L innovation */
    smw_gemv(nx, nm, m->L, m->innov, m->xi, 1);
    for (i = 0; i < nx; i++)
        if (!isfinite(m->xi[i])) return 1;
    return 0;
}

size_t smw_model_state_size(const smw_model *m) { return STATE_SIZE(m); }

double *smw_model_state(smw_model *m) { return m->state; }
