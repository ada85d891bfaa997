/*
 * smartwing-fmu native runtime: what the FMI layers and the models (smartwing_plant.c,
 * smartwing_controller.c) share.  C99, libc and libm only.
 *
 * Layout (after the Modelica Reference FMUs): the state machine, the argument checks,
 * logging and the FMU state live in smartwing_instance.c (no FMI types) and know no
 * physics; smartwing_fmi2.c and smartwing_fmi3.c are thin layers over it for FMI 2.0
 * and 3.0; each model is one small file of equations behind the smw_model_* functions
 * below; one FMU ships the instance, one layer and exactly one model file.
 *
 * Model data: resources/smartwing_data.bin, written by the builder
 * (builder/fmi/interface.py, write_model_data, which also documents the format).  It
 * holds the variable table (names, types, causalities, variabilities, start values; value
 * reference = row), the GUID, the model kind and the model's named float64 matrices.
 */
#ifndef SMARTWING_RUNTIME_H
#define SMARTWING_RUNTIME_H

#include <stddef.h>

#define SMW_MSG_LEN 512          /* longest log message (truncated beyond) */
#define SMW_NOTES_LEN (4 * SMW_MSG_LEN) /* a step's notes: log lines separated by newlines */

/* --- allocation through the importer's callbacks ---------------------------------- */
typedef struct {
    void *(*calloc_fn)(size_t nobj, size_t size);
    void (*free_fn)(void *obj);
} smw_alloc;

/* --- the data file ------------------------------------------------------------------ */
typedef struct {
    char name[32];
    int is_text;                 /* 0: float64 matrix, 1: UTF-8 text (rows = bytes) */
    size_t rows, cols;
    double *values;              /* row-major, rows * cols (matrices) */
    char *text;                  /* NUL-terminated (text) */
} smw_entry;

typedef struct {
    size_t n;
    smw_entry *entries;
} smw_data;

/* Read and check the whole file; on failure returns nonzero with a message in err. */
int smw_data_read(const char *path, const smw_alloc *a, smw_data *d, char *err, size_t errlen);
void smw_data_free(smw_data *d, const smw_alloc *a);
/* The matrix `name` with exactly rows x cols (0 = any; then *rows and *cols receive it). */
const double *smw_data_matrix(const smw_data *d, const char *name, size_t *rows, size_t *cols, char *err,
                              size_t errlen);
const char *smw_data_text(const smw_data *d, const char *name);
/* The n value references of the column `name` (each an integer in 0..nv-1) into out. */
int smw_data_vrs(const smw_data *d, const char *name, size_t n, size_t nv, size_t *out, char *err, size_t errlen);

/* file URI (RFC 8089 forms that importers pass) -> local path; nonzero on failure. */
int smw_uri_to_path(const char *uri, char *out, size_t outlen);

/* --- the variable table -------------------------------------------------------------- */
enum { SMW_REAL = 0, SMW_BOOLEAN = 1, SMW_INTEGER = 2 };
enum { SMW_PARAMETER = 0, SMW_INPUT = 1, SMW_OUTPUT = 2 };
enum { SMW_FIXED = 1, SMW_TUNABLE = 2, SMW_DISCRETE = 3, SMW_CONTINUOUS = 4 };

/* Phases the model sees (a subset of the FMI states). */
enum { SMW_PHASE_INIT = 0, SMW_PHASE_RUNNING = 1 };

/* --- what a model implements ----------------------------------------------------------- */
typedef struct smw_model smw_model;

extern const char SMW_MODEL_KIND[];   /* "plant" or "controller": must match the data file */

/* Build the model from the data (nv = number of variables); nonzero on failure (err). */
int smw_model_new(smw_model **m, const smw_data *d, size_t nv, const smw_alloc *a, char *err, size_t errlen);
void smw_model_free(smw_model *m, const smw_alloc *a);
/* The initial hidden state (and the first value of discrete outputs) from the parameters
 * and inputs in values. */
void smw_model_start(smw_model *m, double *values);
/* Write the outputs into values from the hidden state and the inputs. */
void smw_model_outputs(smw_model *m, double *values, int phase);
/* One communication step [t, t + h] on the inputs in values: the new hidden state (and
 * the discrete outputs of a sampled law) go to scratch copies first; 0 on success and
 * then the step is committed, nonzero (message in err) leaves everything unchanged.  On
 * success err may carry a note of the step to log: "W:..." a warning, "I:..." info. */
int smw_model_step(smw_model *m, double *values, double t, double h, char *err, size_t errlen);
/* A doStep the runtime refuses for the host's timing (currentCommunicationPoint not the instance's
 * time; ahead: -1 a time behind it, 1 ahead of it): the model may raise its health outputs in values
 * (the one change a refused step makes) and append its words to the refusal's message (why, "" for
 * none). */
void smw_model_host_fault(smw_model *m, double *values, int ahead, char *why, size_t len);
/* The hidden state (saved with the FMU state). */
size_t smw_model_state_size(const smw_model *m);
double *smw_model_state(smw_model *m);

/* --- small dense linear algebra (smartwing_linalg.c) ------------------------------- */
/* C = A B, A (n x k), B (k x m), all row-major; C must not alias A or B. */
void smw_matmul(size_t n, size_t k, size_t m, const double *restrict A, const double *restrict B,
                double *restrict C);
/* Solve A X = B in place (A n x n destroyed, B n x m overwritten by X); nonzero if singular. */
/* y += A x (sign > 0) or y -= A x (sign < 0), A (n x k), summed in ascending j per row */
void smw_gemv(size_t n, size_t k, const double *restrict A, const double *restrict x, double *restrict y,
              int sign);
int smw_solve(size_t n, size_t m, double *A, double *B, size_t *piv);
/* E = e^A (n x n) by balancing (radix 2) and the Pade approximant of Higham's Alg. 2.3
 * (degree 3-9 unscaled, or 13 with scaling and squaring); work: 6 n^2 + n doubles, piv: n.
 * E may be A itself (A is read once, into work, before E is written).  Nonzero if a solve is
 * singular or the result is not finite. */
int smw_expm(size_t n, const double *A, double *E, double *work, size_t *piv);
/* The columns c0.. of e^A as smw_expm gives them (to the last bit); the others are zero when
 * the scaling needs no squaring, else e^A's (the Van Loan integrals use the right-hand blocks). */
int smw_expm_right(size_t n, size_t c0, const double *A, double *E, double *work, size_t *piv);
/* C = A^T B (A k x n, B k x m) and C = A B^T (A n x k, B m x k); C must not alias. */
void smw_matmul_tn(size_t n, size_t k, size_t m, const double *restrict A, const double *restrict B,
                   double *restrict C);
void smw_matmul_nt(size_t n, size_t k, size_t m, const double *restrict A, const double *restrict B,
                   double *restrict C);
/* X (n x n) of the discrete Riccati equation with cross term S (n x m, or NULL) by the
 * doubling algorithm; scratch in ws (smw_dare_workspace(n, m) doubles, not aliasing the
 * arguments) or, ws NULL, from a; nonzero if it fails. */
size_t smw_dare_workspace(size_t n, size_t m);
int smw_dare(size_t n, size_t m, const double *A, const double *B, const double *Q, const double *R,
             const double *S, double *X, const smw_alloc *a, double *ws);

#endif
