/* The multirotor model behind the FMI layer: parameter assembly and validation, the fixed-step loop and the
 * seeded noise. All physics is in the CasADi-generated mr_model.c (from cosim/physics); nothing here computes
 * a force. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "instance.h"
#include "mr_model.h"
#include "prng.h"

typedef int (*casadi_fn)(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);
typedef int (*casadi_work_fn)(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);

/* mr_step specialised per rotor count (cosim/fmu/specialize.py): same results, inactive rotors' work dropped. */
typedef struct {
    int n_rotors;
    casadi_fn fn;
} StepVariant;
#define MR_VARIANT_ENTRY(n) {n, mr_step_r##n},
static const StepVariant STEP_VARIANTS[] = {MR_STEP_VARIANTS(MR_VARIANT_ENTRY)};
#define MR_VARIANT_WORK(n) mr_step_r##n##_work,

static const casadi_work_fn WORK_FNS[] = {mr_derive_work, mr_proximity_work, mr_step_work, mr_outputs_work,
                                          mr_measure_work, mr_init_work, MR_STEP_VARIANTS(MR_VARIANT_WORK)};

static casadi_fn step_function(int n_rotors) {
    size_t k;
    for (k = 0; k < sizeof STEP_VARIANTS / sizeof STEP_VARIANTS[0]; k++)
        if (STEP_VARIANTS[k].n_rotors == n_rotors) return STEP_VARIANTS[k].fn;
    return mr_step;
}

int model_allocate(Instance *inst) {
    casadi_int sz_arg = 0, sz_res = 0, sz_iw = 0, sz_w = 0;
    size_t k;
    for (k = 0; k < sizeof WORK_FNS / sizeof WORK_FNS[0]; k++) {
        casadi_int a, r, i, w;
        if (WORK_FNS[k](&a, &r, &i, &w)) return MR_ERROR;
        if (a > sz_arg) sz_arg = a;
        if (r > sz_res) sz_res = r;
        if (i > sz_iw) sz_iw = i;
        if (w > sz_w) sz_w = w;
    }
    inst->arg = (const double **)calloc((size_t)sz_arg + 1, sizeof(double *));
    inst->res = (double **)calloc((size_t)sz_res + 1, sizeof(double *));
    inst->iw = (long long *)calloc((size_t)sz_iw + 1, sizeof(long long));
    inst->w = (double *)calloc((size_t)sz_w + 1, sizeof(double));
    if (!inst->arg || !inst->res || !inst->iw || !inst->w) return MR_ERROR;
    return MR_OK;
}

void model_free(Instance *inst) {
    free((void *)inst->arg);
    free(inst->res);
    free(inst->iw);
    free(inst->w);
    inst->arg = NULL;
    inst->res = NULL;
    inst->iw = NULL;
    inst->w = NULL;
}

void model_set_defaults(Instance *inst) {
    memcpy(inst->real, mr_real_start, sizeof inst->real);
    memcpy(inst->integer, mr_int_start, sizeof inst->integer);
    memcpy(inst->boolean, mr_bool_start, sizeof inst->boolean);
    memset(inst->x, 0, sizeof inst->x);
    inst->params_dirty = 1;
}

static int call(Instance *inst, casadi_fn fn, const char *what) {
    if (fn(inst->arg, inst->res, (casadi_int *)inst->iw, inst->w, 0) != 0) {
        log_message(inst, MR_ERROR, "logStatusError", "%s failed", what);
        return 0;
    }
    return 1;
}

/* ---------------------------------------------------------------------------------------------------------- */
static int invalid(Instance *inst, const char *name, double value, const char *why) {
    log_message(inst, MR_ERROR, "logStatusError", "invalid parameter %s = %.17g: %s", name, value, why);
    return 0;
}

static int check_unit(Instance *inst, unsigned vr, const char *what) {
    const double *v = &inst->real[vr];
    double norm = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (fabs(norm - 1.0) > 1e-6) {
        log_message(inst, MR_ERROR, "logStatusError", "invalid parameter %s (%s): norm %.9g, must be a unit vector",
                    mr_real_names[vr], what, norm);
        return 0;
    }
    return 1;
}

/* Checks every parameter against its declared range and the structural rules (unit axes, SPD inertia). */
static int validate(Instance *inst) {
    int n_rotors = inst->integer[MR_VRI_N_ROTORS], n_walls = inst->integer[MR_VRI_N_WALLS];
    unsigned vr;
    int i;
    const double *J = inst->real;
    double jxx, jyy, jzz, jxy, jxz, jyz, m2, det;
    if (n_rotors < 1 || n_rotors > MR_MAX_ROTORS) {
        log_message(inst, MR_ERROR, "logStatusError", "invalid parameter n_rotors = %d: must be 1..%d", n_rotors,
                    MR_MAX_ROTORS);
        return 0;
    }
    if (n_walls < 0 || n_walls > MR_MAX_WALLS) {
        log_message(inst, MR_ERROR, "logStatusError", "invalid parameter n_walls = %d: must be 0..%d", n_walls,
                    MR_MAX_WALLS);
        return 0;
    }
    for (vr = 0; vr < MR_VR_INPUT0; vr++) {
        double v = inst->real[vr];
        if (mr_real_rotor[vr] > n_rotors || mr_real_wall[vr] > n_walls) continue;
        if (!isfinite(v)) return invalid(inst, mr_real_names[vr], v, "not finite");
        if (mr_real_has_min[vr] && (mr_real_min_excl[vr] ? v <= mr_real_min[vr] : v < mr_real_min[vr]))
            return invalid(inst, mr_real_names[vr], v, mr_real_min_excl[vr] ? "must be > minimum" : "below minimum");
        if (mr_real_has_max[vr] && v > mr_real_max[vr]) return invalid(inst, mr_real_names[vr], v, "above maximum");
    }
    for (i = 0; i < n_rotors; i++) {
        double spin = inst->real[mr_rotor_spin_vr[i]];
        if (!check_unit(inst, mr_rotor_axis_vr[i], "rotor thrust axis")) return 0;
        if (spin != 1.0 && spin != -1.0) return invalid(inst, mr_real_names[mr_rotor_spin_vr[i]], spin, "must be +1 or -1");
    }
    for (i = 0; i < n_walls; i++)
        if (!check_unit(inst, mr_wall_normal_vr[i], "wall normal")) return 0;
    jxx = J[MR_VR_INERTIA_XX];
    jyy = J[MR_VR_INERTIA_YY];
    jzz = J[MR_VR_INERTIA_ZZ];
    jxy = J[MR_VR_INERTIA_XY];
    jxz = J[MR_VR_INERTIA_XZ];
    jyz = J[MR_VR_INERTIA_YZ];
    m2 = jxx * jyy - jxy * jxy;
    det = jxx * (jyy * jzz - jyz * jyz) - jxy * (jxy * jzz - jyz * jxz) + jxz * (jxy * jyz - jyy * jxz);
    if (!(jxx > 0.0 && m2 > 0.0 && det > 0.0))
        return invalid(inst, "inertia", det, "inertia matrix is not positive definite (determinant shown)");
    if (!(inst->real[MR_VR_FORCE_MIN] < inst->real[MR_VR_FORCE_MAX]))
        return invalid(inst, "force_min", inst->real[MR_VR_FORCE_MIN], "must be below force_max");
    if (!(inst->real[MR_VR_STEP_MAX] > 0.0 && inst->real[MR_VR_STEP_MAX] <= 1e-3))
        return invalid(inst, "solver_step_max", inst->real[MR_VR_STEP_MAX], "must be in (0, 0.001] s");
    {
        const double *q = &inst->real[MR_VR_INITIAL_QW];
        double nq = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        if (!(nq > 1e-6)) return invalid(inst, "initial.qw", q[0], "initial quaternion has zero norm");
    }
    return 1;
}

static void assemble_params(Instance *inst) {
    int n_rotors = inst->integer[MR_VRI_N_ROTORS], n_walls = inst->integer[MR_VRI_N_WALLS];
    unsigned vr;
    int i;
    for (vr = 0; vr < MR_NREAL; vr++)
        if (mr_real_p[vr] >= 0) inst->P[mr_real_p[vr]] = inst->real[vr];
    for (vr = 0; vr < MR_NBOOL; vr++)
        if (mr_bool_p[vr] >= 0) inst->P[mr_bool_p[vr]] = inst->boolean[vr] ? 1.0 : 0.0;
    for (i = 0; i < MR_MAX_ROTORS; i++) inst->P[mr_rotor_active_p[i]] = i < n_rotors ? 1.0 : 0.0;
    for (i = 0; i < MR_MAX_WALLS; i++) inst->P[mr_wall_active_p[i]] = i < n_walls ? 1.0 : 0.0;
}

static int update_proximity(Instance *inst) {
    inst->arg[0] = inst->x;
    inst->arg[1] = inst->P;
    inst->arg[2] = inst->D;
    inst->res[0] = inst->prox;
    return call(inst, mr_proximity, "mr_proximity");
}

/* Validate and assemble parameters if any changed, then re-derive D and the held proximity terms. */
static int refresh_params(Instance *inst) {
    if (!inst->params_dirty) return 1;
    if (!validate(inst)) return 0;
    assemble_params(inst);
    inst->step_fn = (void (*)(void))step_function(inst->integer[MR_VRI_N_ROTORS]);
    inst->arg[0] = inst->P;
    inst->res[0] = inst->D;
    if (!call(inst, mr_derive, "mr_derive")) return 0;
    inst->params_dirty = 0;
    return inst->mode == MODE_STEP ? update_proximity(inst) : 1;
}

int model_after_parameter_change(Instance *inst) { return refresh_params(inst) ? MR_OK : MR_ERROR; }

/* Outputs and measured outputs at the current state; sensor noise drawn from its own stream. */
static int compute_outputs(Instance *inst) {
    int k;
    inst->arg[0] = inst->x;
    inst->arg[1] = &inst->real[MR_VR_INPUT0];
    inst->arg[2] = inst->prox;
    inst->arg[3] = inst->P;
    inst->arg[4] = inst->D;
    inst->res[0] = &inst->real[MR_VR_OUTPUT0];
    if (!call(inst, mr_outputs, "mr_outputs")) return 0;
    for (k = 0; k < MR_NNOISE; k++) inst->noise[k] = prng_normal(&inst->rng_sensor);
    inst->arg[0] = inst->x;
    inst->arg[1] = inst->noise;
    inst->arg[2] = inst->P;
    inst->res[0] = &inst->real[MR_VR_MEAS0];
    return call(inst, mr_measure, "mr_measure");
}

int model_initialize(Instance *inst) {
    inst->params_dirty = 1;
    if (!refresh_params(inst)) return MR_ERROR;
    inst->rng_turbulence = prng_stream_seed(inst->integer[MR_VRI_SEED], PRNG_STREAM_TURBULENCE);
    inst->rng_sensor = prng_stream_seed(inst->integer[MR_VRI_SEED], PRNG_STREAM_SENSOR);
    inst->arg[0] = inst->P;
    inst->arg[1] = &inst->real[MR_VR_INITIAL0];
    inst->res[0] = inst->x;
    if (!call(inst, mr_init, "mr_init")) return MR_ERROR;
    if (!update_proximity(inst)) return MR_ERROR;
    return compute_outputs(inst) ? MR_OK : MR_ERROR;
}

int model_do_step(Instance *inst, double step) {
    double h_max, h;
    long n, s;
    int k;
    if (!refresh_params(inst)) return MR_ERROR;
    h_max = inst->real[MR_VR_STEP_MAX];
    n = (long)ceil(step / h_max - 1e-9);
    if (n < 1) n = 1;
    h = step / (double)n;
    for (s = 0; s < n; s++) {
        for (k = 0; k < MR_NW; k++) inst->white[k] = prng_normal(&inst->rng_turbulence);
        inst->arg[0] = inst->x;
        inst->arg[1] = &inst->real[MR_VR_INPUT0];
        inst->arg[2] = inst->white;
        inst->arg[3] = inst->prox;
        inst->arg[4] = inst->P;
        inst->arg[5] = inst->D;
        inst->arg[6] = &h;
        inst->res[0] = inst->x_next;
        inst->res[1] = inst->prox_next;
        if (!call(inst, (casadi_fn)inst->step_fn, "mr_step")) return MR_ERROR;
        memcpy(inst->x, inst->x_next, sizeof inst->x);
        memcpy(inst->prox, inst->prox_next, sizeof inst->prox);
    }
    for (k = 0; k < MR_NX; k++) {
        if (!isfinite(inst->x[k])) {
            log_message(inst, MR_ERROR, "logStatusError",
                        "state became non-finite at t = %.6f s (state %d): the vehicle diverged", inst->time + step, k);
            return MR_ERROR;
        }
    }
    return compute_outputs(inst) ? MR_OK : MR_ERROR;
}
