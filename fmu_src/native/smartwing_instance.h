/*
 * The FMI-version-independent instance of a smartwing FMU: the state machine, every
 * argument check, logging, lazy outputs, stepping and the FMU state.  The FMI 2.0 layer
 * (smartwing_fmi2.c) and the FMI 3.0 layer (smartwing_fmi3.c) are thin: they convert
 * their types and status codes and call these functions, which return 0 on success and
 * nonzero after logging an error that names the call (and then change nothing).
 *
 * States (FMI 2.0 section 4.2.4; FMI 3.0 section 4.2, co-simulation without event mode):
 *     Instantiated -> Initialization Mode -> Step Complete / Step Mode -> Terminated
 * Reset returns to Instantiated from any of them.
 *
 * Values: one double per scalar of the variable table (Booleans as 0/1, Integers
 * exactly); scalar index = row of the table.  A variable is `span` consecutive rows
 * starting at its value reference: 1 for every row in FMI 2.0, the array length of an
 * FMI 3.0 array variable (the data file's var_span; 0 for the rows inside an array, which
 * are no value reference of their own).  With FMI 3.0, value reference nv (one past the
 * table) is the independent variable time: a Real that can be read, never set.
 */
#ifndef SMARTWING_INSTANCE_H
#define SMARTWING_INSTANCE_H

#include <stddef.h>
#include <stdint.h>

#include "smartwing_runtime.h"

typedef uint32_t smw_vr;                     /* fmi2ValueReference and fmi3ValueReference */
typedef void (*smw_fnptr)(void);             /* the layer's logger, cast back by the layer */

typedef enum { SMW_ST_INSTANTIATED = 0, SMW_ST_INIT, SMW_ST_RUNNING, SMW_ST_TERMINATED } smw_state;

typedef struct smw_instance smw_instance;
/* The layer's logging: one finished message (no format characters interpreted). */
typedef void (*smw_emit_fn)(const smw_instance *c, int is_error, const char *category, const char *message);

struct smw_instance {
    smw_emit_fn emit;
    smw_fnptr logger;
    void *env;
    const char *const *state_name;           /* the FMI version's names of the four states */
    smw_alloc alloc;
    char *name;
    int logging_on;
    smw_state state;
    double start_time, time;
    size_t nv;                               /* scalars */
    double *values, *start;
    unsigned char *type, *causality, *variability;
    size_t *span;
    int has_time;                            /* FMI 3.0: value reference nv is `time` */
    char *names;                             /* the variable names, NUL-separated */
    const char **name_of;                    /* name of each scalar */
    smw_data data;
    smw_model *model;
    int outputs_valid;
    unsigned long long guid_hash;
};

/* Everything smw_instance_new needs from the layer. */
typedef struct {
    const char *call;                        /* for messages: "fmi2Instantiate", ... */
    const char *instance_name, *token;       /* token: the GUID / instantiation token */
    const char *resource_dir;                /* local folder of the resources (no URI) */
    int arrays;                              /* 1: FMI 3.0 array variables (var_span) */
    smw_alloc alloc;
    smw_emit_fn emit;
    smw_fnptr logger;
    void *env;
    const char *const *state_name;
    int logging_on;
} smw_instance_args;

smw_instance *smw_instance_new(const smw_instance_args *args);
void smw_instance_free(smw_instance *c);

/* Logging: errors always, info only with logging on. */
void smw_log_error(const smw_instance *c, const char *fmt, ...);
void smw_log_info(const smw_instance *c, const char *fmt, ...);
void smw_log_warning(const smw_instance *c, const char *fmt, ...);     /* always emitted, like errors */
/* A message without an instance (before one exists). */
void smw_log_error_args(const smw_instance_args *args, const char *fmt, ...);
int smw_refuse_state(const smw_instance *c, const char *call);

int smw_set_debug_logging(smw_instance *c, const char *call, int on, size_t n, const char *const categories[]);
/* start time and stop time of the experiment (Instantiated only) */
int smw_setup_experiment(smw_instance *c, const char *call, double start, int stop_defined, double stop);
int smw_enter_init(smw_instance *c, const char *call);
int smw_exit_init(smw_instance *c, const char *call);
/* from_init: whether Terminate is allowed in Initialization Mode (FMI 2.0: yes, 3.0: no) */
int smw_terminate(smw_instance *c, const char *call, int from_init);
void smw_reset(smw_instance *c);

/* Get and set.  n_values: the number of values in value[] (FMI 2.0: nvr); it must equal
 * the sum of the spans of vr.  After a successful check the layer copies the values
 * itself (smw_refresh first for a get). */
int smw_check_get(smw_instance *c, const char *call, const smw_vr vr[], size_t nvr, const void *value,
                  size_t n_values, int type);
int smw_check_set(smw_instance *c, const char *call, const smw_vr vr[], size_t nvr, const void *value,
                  size_t n_values, int type);
void smw_refresh(smw_instance *c);
/* Reals: the whole call (check, refresh, copy; a non-finite value is refused). */
int smw_get_real(smw_instance *c, const char *call, const smw_vr vr[], size_t nvr, double value[], size_t n_values);
int smw_set_real(smw_instance *c, const char *call, const smw_vr vr[], size_t nvr, const double value[],
                 size_t n_values);
/* a call on a type this FMU has no variable of */
int smw_no_such_type(const smw_instance *c, const char *call, size_t nvr, const smw_vr vr[]);

/* One communication step [t, t + h]. */
int smw_do_step(smw_instance *c, const char *call, double t, double h);

/* FMU state: a block of header + values + the model's hidden state. */
int smw_get_state(smw_instance *c, const char *call, void **state);
int smw_set_state(smw_instance *c, const char *call, const void *state);
int smw_free_state(smw_instance *c, const char *call, void **state);
int smw_state_size(smw_instance *c, const char *call, const void *state, size_t *size);
int smw_serialize(smw_instance *c, const char *call, const void *state, unsigned char *out, size_t size);
int smw_deserialize(smw_instance *c, const char *call, const unsigned char *in, size_t size, void **state);

#endif
