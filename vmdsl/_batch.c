/*
 * vmdsl._batch: the closed loop of `vmdsl simulate` (vmdsl/simulate.py, vmdsl/sim/plant.py) in C,
 * the compiled controller (vmdsl/kernel/vm.c) stepped inside the MuJoCo physics loop with no
 * Python per tick and the GIL released, so that many runs share one process across threads
 * (vmdsl/batch.py drives it and says what it covers).
 *
 * MuJoCo is reached without its structs (their layout changes between versions, 3.16 and 4.1
 * here): bind(path) looks up mj_step, mj_kinematics and mj_applyFT in the libmujoco the mujoco
 * package loaded; the model and data are opaque addresses (MjModel._address); every array the
 * loop reads or writes (qpos, sensordata, xmat, ...) is a float64 buffer Python passes, a view into
 * MuJoCo's own data that stays where it is while the data lives.
 *
 * One tick k, as Plant.step and the simulate loop do it:
 *   kinematics of q on a scratch MjData (mj_kinematics: joint axes and anchors give pinocchio's
 *   world Jacobian, body frames the host placements) -> vm_step -> log row k (optional) ->
 *   clip and rate-limit the command -> mj_step x substeps, the wrist sensor's window sum ->
 *   sensor sample every sample_every ticks (mean, tare, site rotation, noise) -> joint range
 *   and velocity check -> the reflex while the blade touches -> the applied torque in row k.
 * Anything out of the ordinary returns to Python at that point (a switch, a fault, the noise
 * block used up), which handles it with the plant's and the mechanism's own code and resumes.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <dlfcn.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "kernel/vm.h"

typedef void (*mj_stage_fn)(const void *m, void *d);
typedef void (*mj_apply_fn)(const void *m, void *d, const double *force, const double *torque,
                            const double *point, int body, double *qfrc);
typedef void (*mj_state_fn)(const void *m, const void *d, double *state, int sig);
typedef void (*mj_jac_fn)(const void *m, const void *d, double *jacp, double *jacr, int id);

static mj_stage_fn mj_step_p, mj_kinematics_p, mj_comPos_p;
static mj_jac_fn mj_jacSite_p;
static mj_apply_fn mj_applyFT_p;
static mj_state_fn mj_getState_p;

/* bind(path): the MuJoCo functions of the library at path (the one the mujoco package loaded) */
static PyObject *batch_bind(PyObject *mod, PyObject *args) {
    const char *path;
    if (!PyArg_ParseTuple(args, "s", &path)) return NULL;
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { PyErr_Format(PyExc_OSError, "cannot open %s: %s", path, dlerror()); return NULL; }
    mj_stage_fn step = (mj_stage_fn)dlsym(lib, "mj_step");
    mj_stage_fn kin = (mj_stage_fn)dlsym(lib, "mj_kinematics");
    mj_apply_fn apply = (mj_apply_fn)dlsym(lib, "mj_applyFT");
    mj_state_fn get = (mj_state_fn)dlsym(lib, "mj_getState");
    mj_stage_fn com = (mj_stage_fn)dlsym(lib, "mj_comPos");
    mj_jac_fn jac = (mj_jac_fn)dlsym(lib, "mj_jacSite");
    if (!step || !kin || !apply || !get || !com || !jac) {
        PyErr_Format(PyExc_OSError, "%s lacks mj_step, mj_kinematics, mj_applyFT, mj_getState, mj_comPos or "
                     "mj_jacSite", path);
        return NULL;
    }
    mj_comPos_p = com;
    mj_jacSite_p = jac;
    mj_step_p = step;
    mj_kinematics_p = kin;
    mj_applyFT_p = apply;
    mj_getState_p = get;
    Py_RETURN_NONE;
}

/* The buffers a Loop is made with, in this order (vmdsl/batch.py: _BUFFERS). */
enum {
    B_CTX, B_QPOS, B_QVEL, B_CTRL, B_FT, B_CONTACT, B_WRIST_XMAT, B_WINDOW, B_WRENCH, B_BIAS,
    B_TAU_MAX, B_STEP_MAX, B_Q_LOW, B_Q_HIGH, B_DQ_CAP,
    B_KQPOS, B_KXAXIS, B_KXANCHOR, B_KXPOS, B_KXMAT,
    B_XPOS, B_XMAT, B_SITE_XPOS, B_QFRC, B_COUNT
};
/* The integer settings, in this order; then nq joint ids, nq joint kinds (1 slide, 0 hinge),
 * nhost host bodies (-1: the world). */
enum {
    I_NQ, I_SUBSTEPS, I_SAMPLE_EVERY, I_MEAN, I_TARE_RESET, I_CHECK, I_REFLEX, I_TORQUE_ON, I_FORCE_ON,
    I_KNIFE_BODY, I_KFRAME_SITE, I_HAS_LOAD, I_NHOST, I_COUNT
};
/* The real settings: control period [s], reflex thresholds [N*m, N], the unknown load's weight
 * [N] (world) and its centre of mass in the knife body's frame [m]. */
enum { R_DT, R_TORQUE, R_FORCE, R_WEIGHT, R_COM = R_WEIGHT + 3, R_COUNT = R_COM + 3 };

/* What run() returns at (vmdsl/batch.py: the same names). */
enum {
    RUN_DONE,         /* every tick asked for is done */
    RUN_CONTROLLER,   /* vm_step returned a status other than VM_OK (a switch, a refusal): row k not logged */
    RUN_BAD_COMMAND,  /* a torque command is not finite (the plant step was not taken) */
    RUN_NOISE,        /* the sensor's noise block is used up: a new one, then resume */
    RUN_RANGE,        /* a joint left its range or velocity limit, or the state is not finite */
    RUN_REFLEX,       /* the external load tripped the reflex */
    RUN_CROSSED,      /* the watched value passed its level upwards in the tick just done */
};
/* Where a tick is when run() returns (resume there). */
enum { AT_CONTROLLER, AT_PLANT, AT_SENSOR, AT_CHECKS, AT_REFLEX, AT_LOGGED };

/* The whole state at the start of one tick (what Rollout.save keeps, less what Python knows:
 * the switch log, the noise generator's state for block `gen`). */
typedef struct {
    double *ctx, *mj, *ctrl;
    double wrench[6], window[6];
    long k, tick, window_steps, noise_next, gen;
    int fresh;
} Slot;

typedef struct {
    PyObject_HEAD
    vm_program prog;
    int loaded, ready;
    const void *m;
    void *d, *kd;
    double *b[B_COUNT];
    Py_ssize_t blen[B_COUNT];
    int ints[I_COUNT];
    int *jnt, *slide, *host;
    double reals[R_COUNT];
    double *J, *hostR;            /* the kinematics handed to the kernel */
    const double **host_R, **host_t;
    double world_t[3];
    double *noise;                /* rows of 6 */
    Py_ssize_t noise_rows;
    PyObject *noise_keep;
    double *table;                /* the log (rows x width), or NULL */
    Py_ssize_t rows, width;
    long row0;                    /* the tick whose row is the table's first (set_table) */
    PyObject *table_keep;
    int *plan, nplan, *applied, napplied;
    PyObject *keep;
    /* the loop's state between calls */
    long k, tick, window_steps, noise_next, gen;
    int at, fresh, status;
    /* keep_history: the states at the start of this tick and the one before */
    int sig, nstate, cur, kept;
    Slot slot[2];
    /* watch: buffer, offset, level, the first tick end that counts, the value at the last end */
    int watch_buf, watch_off;
    double watch_level, watch_prev;
    long watch_from;
} Loop;

static void Loop_dealloc(Loop *self) {
    if (self->loaded) vm_free(&self->prog);
    PyMem_Free(self->jnt);
    PyMem_Free(self->J); PyMem_Free(self->hostR);
    PyMem_Free(self->host_R); PyMem_Free(self->host_t);
    PyMem_Free(self->plan); PyMem_Free(self->applied);
    for (int i = 0; i < 2; i++) {
        PyMem_Free(self->slot[i].ctx); PyMem_Free(self->slot[i].mj); PyMem_Free(self->slot[i].ctrl);
    }
    Py_XDECREF(self->noise_keep);
    Py_XDECREF(self->table_keep);
    Py_XDECREF(self->keep);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* a writable float64 buffer's address and length; the object keeps it alive */
static double *buffer_of(PyObject *o, Py_ssize_t *len) {
    Py_buffer view;
    if (PyObject_GetBuffer(o, &view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) return NULL;
    double *p = view.buf;
    *len = view.len / (Py_ssize_t)sizeof(double);
    PyBuffer_Release(&view);
    return p;
}

static int *int_copy(PyObject *o, Py_ssize_t *count) {
    Py_buffer view;
    if (PyObject_GetBuffer(o, &view, PyBUF_C_CONTIGUOUS) < 0) return NULL;
    if (view.itemsize != 4) { PyBuffer_Release(&view); PyErr_SetString(PyExc_TypeError, "int32 expected"); return NULL; }
    *count = view.len / 4;
    int *out = PyMem_Malloc(view.len > 0 ? view.len : 4);
    if (out && view.len > 0) memcpy(out, view.buf, view.len);
    PyBuffer_Release(&view);
    if (!out) PyErr_NoMemory();
    return out;
}

/* a copy plan of rows (buffer, offset, column, count), buffer -1 the time; checked against the
 * buffers and the table's width */
static int *plan_copy(Loop *L, PyObject *o, int *n) {
    Py_ssize_t count;
    int *plan = int_copy(o, &count);
    if (!plan) return NULL;
    *n = (int)(count / 4);
    for (int r = 0; r < *n; r++) {
        const int *p = plan + 4 * r;
        if (count % 4 || p[0] < -1 || p[0] >= B_COUNT || p[2] < 0 || p[3] < 0 || p[2] + p[3] > L->width ||
            (p[0] >= 0 && (p[1] < 0 || p[1] + p[3] > L->blen[p[0]]))) {
            PyMem_Free(plan);
            PyErr_Format(PyExc_ValueError, "log plan row %d is out of range", r);
            return NULL;
        }
    }
    return plan;
}

/* Loop(image, (model, data, kin_data), buffers, ints, reals, table, plan, applied_plan) */
static int Loop_init(Loop *self, PyObject *args, PyObject *kwds) {
    PyObject *image, *buffers, *ints, *reals, *table, *plan, *applied;
    unsigned long long am, ad, akd;
    if (!PyArg_ParseTuple(args, "O(KKK)OOOOOO", &image, &am, &ad, &akd, &buffers, &ints, &reals, &table, &plan,
                          &applied))
        return -1;
    if (!mj_step_p) { PyErr_SetString(PyExc_RuntimeError, "bind() MuJoCo first"); return -1; }
    if (self->loaded) { PyErr_SetString(PyExc_RuntimeError, "a Loop is made once"); return -1; }
    Py_buffer view;
    if (PyObject_GetBuffer(image, &view, PyBUF_C_CONTIGUOUS) < 0) return -1;
    char err[256];
    const int bad = vm_load(&self->prog, view.buf, (size_t)view.len, err, sizeof(err));
    PyBuffer_Release(&view);
    if (bad) { PyErr_SetString(PyExc_ValueError, err); return -1; }
    self->loaded = 1;
    self->m = (const void *)(uintptr_t)am;
    self->d = (void *)(uintptr_t)ad;
    self->kd = (void *)(uintptr_t)akd;
    if (!PyTuple_Check(buffers) || PyTuple_GET_SIZE(buffers) != B_COUNT) {
        PyErr_Format(PyExc_ValueError, "Loop needs %d buffers", B_COUNT);
        return -1;
    }
    for (int i = 0; i < B_COUNT; i++)
        if (!(self->b[i] = buffer_of(PyTuple_GET_ITEM(buffers, i), &self->blen[i]))) return -1;
    Py_ssize_t ni;
    int *iv = int_copy(ints, &ni);
    if (!iv) return -1;
    if (ni < I_COUNT) { PyMem_Free(iv); PyErr_SetString(PyExc_ValueError, "too few settings"); return -1; }
    memcpy(self->ints, iv, sizeof(int) * I_COUNT);
    const int nq = self->ints[I_NQ], nhost = self->ints[I_NHOST];
    const vm_layout *lay = self->prog.L;
    if (nq != lay->nq || nhost != lay->nhost || ni != I_COUNT + 2 * nq + nhost || nq < 1 ||
        self->blen[B_CTX] < (Py_ssize_t)vm_context_size(&self->prog) || self->blen[B_QPOS] < nq ||
        self->blen[B_QVEL] < nq || self->blen[B_CTRL] < nq || self->blen[B_FT] < 6 || self->blen[B_CONTACT] < 7 ||
        self->blen[B_WRIST_XMAT] < 9 || self->blen[B_WINDOW] < 6 || self->blen[B_WRENCH] < 6 ||
        self->blen[B_BIAS] < 6 || self->blen[B_KQPOS] < nq) {
        PyMem_Free(iv);
        PyErr_SetString(PyExc_ValueError, "the Loop's settings do not match its program and buffers");
        return -1;
    }
    self->jnt = iv;  /* (the settings stay at the front) */
    memmove(self->jnt, iv + I_COUNT, sizeof(int) * (2 * nq + nhost));
    self->slide = self->jnt + nq;
    self->host = self->slide + nq;
    for (int j = 0; j < nq; j++)
        if (self->jnt[j] < 0 || 3 * (self->jnt[j] + 1) > self->blen[B_KXAXIS]) {
            PyErr_SetString(PyExc_ValueError, "joint id out of range");
            return -1;
        }
    for (int h = 0; h < nhost; h++)
        if (self->host[h] < -1 || 9 * (self->host[h] + 1) > self->blen[B_KXMAT]) {
            PyErr_SetString(PyExc_ValueError, "host body out of range");
            return -1;
        }
    Py_ssize_t nr;
    double *rv = buffer_of(reals, &nr);
    if (!rv || nr < R_COUNT) { if (rv) PyErr_SetString(PyExc_ValueError, "too few real settings"); return -1; }
    memcpy(self->reals, rv, sizeof(self->reals));
    self->J = PyMem_Malloc(sizeof(double) * 6 * nq);
    self->hostR = PyMem_Malloc(sizeof(double) * 9 * (nhost + 1));
    self->host_R = PyMem_Malloc(sizeof(double *) * (nhost + 1));
    self->host_t = PyMem_Malloc(sizeof(double *) * (nhost + 1));
    if (!self->J || !self->hostR || !self->host_R || !self->host_t) { PyErr_NoMemory(); return -1; }
    memset(self->world_t, 0, sizeof(self->world_t));
    for (int h = 0; h < nhost; h++) {
        self->host_R[h] = self->hostR + 9 * h;
        self->host_t[h] = self->host[h] < 0 ? self->world_t : self->b[B_KXPOS] + 3 * self->host[h];
    }
    self->table = NULL;
    self->rows = self->width = 0;
    self->row0 = 0;
    if (table != Py_None) {
        if (PyObject_GetBuffer(table, &view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_ND) < 0) return -1;
        if (view.ndim != 2 || view.itemsize != 8) {
            PyBuffer_Release(&view);
            PyErr_SetString(PyExc_ValueError, "the log table is a 2-D float64 array");
            return -1;
        }
        self->table = view.buf;
        self->rows = view.shape[0];
        self->width = view.shape[1];
        PyBuffer_Release(&view);
    }
    if (!(self->plan = plan_copy(self, plan, &self->nplan))) return -1;
    if (!(self->applied = plan_copy(self, applied, &self->napplied))) return -1;
    self->watch_buf = -1;
    self->keep = Py_BuildValue("(OOO)", buffers, reals, table);
    self->ready = self->keep != NULL;
    return self->keep ? 0 : -1;
}

/* set_table(table, row0): log into another table of the same width (rows x width float64), tick
 * row0's row its first: a log held a row group at a time (vmdsl.runlog.RunLog.stream_to) */
static PyObject *Loop_set_table(Loop *self, PyObject *args) {
    PyObject *table;
    long row0;
    Py_buffer view;
    if (!PyArg_ParseTuple(args, "Ol", &table, &row0)) return NULL;
    if (!self->table) { PyErr_SetString(PyExc_ValueError, "the Loop was made without a log table"); return NULL; }
    if (PyObject_GetBuffer(table, &view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_ND) < 0) return NULL;
    if (view.ndim != 2 || view.itemsize != 8 || view.shape[1] != self->width) {
        PyBuffer_Release(&view);
        PyErr_SetString(PyExc_ValueError, "the log table is a 2-D float64 array as wide as the first");
        return NULL;
    }
    self->table = view.buf;
    self->rows = view.shape[0];
    self->row0 = row0;
    PyBuffer_Release(&view);
    Py_INCREF(table);
    Py_XDECREF(self->table_keep);
    self->table_keep = table;
    Py_RETURN_NONE;
}

/* set_noise(block, gen): the sensor's noise rows (n x 6 float64), block number gen (history) */
static PyObject *Loop_set_noise(Loop *self, PyObject *args) {
    PyObject *block;
    long gen;
    if (!PyArg_ParseTuple(args, "Ol", &block, &gen)) return NULL;
    Py_ssize_t len;
    double *p = buffer_of(block, &len);
    if (!p) return NULL;
    self->gen = gen;
    Py_INCREF(block);
    Py_XDECREF(self->noise_keep);
    self->noise_keep = block;
    self->noise = p;
    self->noise_rows = len / 6;
    Py_RETURN_NONE;
}

/* The kinematics of q (the plant's qpos) for the kernel: pinocchio's world Jacobian (column j:
 * the velocity of the point at the world origin and the angular velocity per unit joint rate,
 * i.e. anchor x axis and axis for a hinge, axis and 0 for a slide) and the host joints' frames
 * (column-major rotations). */
static void kinematics(Loop *L) {
    const int nq = L->ints[I_NQ];
    memcpy(L->b[B_KQPOS], L->b[B_QPOS], sizeof(double) * nq);
    mj_kinematics_p(L->m, L->kd);
    const double *ax = L->b[B_KXAXIS], *an = L->b[B_KXANCHOR], *xmat = L->b[B_KXMAT];
    for (int j = 0; j < nq; j++) {
        const double *a = ax + 3 * L->jnt[j], *p = an + 3 * L->jnt[j];
        double *c = L->J + 6 * j;
        if (L->slide[j]) {
            c[0] = a[0]; c[1] = a[1]; c[2] = a[2]; c[3] = c[4] = c[5] = 0.0;
        } else {
            c[0] = p[1] * a[2] - p[2] * a[1];
            c[1] = p[2] * a[0] - p[0] * a[2];
            c[2] = p[0] * a[1] - p[1] * a[0];
            c[3] = a[0]; c[4] = a[1]; c[5] = a[2];
        }
    }
    for (int h = 0; h < L->ints[I_NHOST]; h++) {
        double *R = L->hostR + 9 * h;
        if (L->host[h] < 0) {
            for (int i = 0; i < 9; i++) R[i] = (i % 4 == 0) ? 1.0 : 0.0;
            continue;
        }
        const double *x = xmat + 9 * L->host[h];  /* row-major */
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) R[i + 3 * j] = x[3 * i + j];
    }
}

static void fill(Loop *L, const int *plan, int n, long k, double t) {
    k -= L->row0;
    if (!L->table || k < 0 || k >= L->rows) return;
    double *row = L->table + (Py_ssize_t)k * L->width;
    for (int r = 0; r < n; r++) {
        const int *p = plan + 4 * r;
        if (p[0] < 0) row[p[2]] = t;
        else memcpy(row + p[2], L->b[p[0]] + p[1], sizeof(double) * p[3]);
    }
}

/* clip to +-tau_max, then rate-limit to +-step_max from the held command (Plant.step, in place);
 * 0, or -1 (nothing changed) for a command that is not finite */
static int limit_torque(Loop *L, const double *cmd) {
    const int nq = L->ints[I_NQ];
    double *out = L->b[B_CTRL];
    const double *tmax = L->b[B_TAU_MAX], *smax = L->b[B_STEP_MAX];
    for (int i = 0; i < nq; i++)
        if (!isfinite(cmd[i])) return -1;
    for (int i = 0; i < nq; i++) {
        double c = cmd[i];
        if (c > tmax[i]) c = tmax[i]; else if (c < -tmax[i]) c = -tmax[i];
        double d = c - out[i];
        if (d > smax[i]) d = smax[i]; else if (d < -smax[i]) d = -smax[i];
        out[i] += d;
    }
    return 0;
}

/* the wrist sensor's sample (WristSensor.sample, the same operations in the same order) */
static void sample(Loop *L) {
    double s[6];
    double *sum = L->b[B_WINDOW];
    for (int i = 0; i < 6; i++) s[i] = (L->ints[I_MEAN] && L->window_steps) ? sum[i] / (double)L->window_steps : L->b[B_FT][i];
    memset(sum, 0, sizeof(double) * 6);
    L->window_steps = 0;
    for (int i = 0; i < 6; i++) s[i] = L->ints[I_TARE_RESET] ? -s[i] - L->b[B_BIAS][i] : -s[i];
    const double *r = L->b[B_WRIST_XMAT], *n = L->noise + 6 * L->noise_next;
    double *w = L->b[B_WRENCH];
    for (int i = 0; i < 3; i++) {
        const double r0 = r[3 * i], r1 = r[3 * i + 1], r2 = r[3 * i + 2];
        w[i] = r0 * s[0] + r1 * s[1] + r2 * s[2] + n[i];
        w[3 + i] = r0 * s[3] + r1 * s[4] + r2 * s[5] + n[3 + i];
    }
    L->noise_next++;
    L->fresh = 1;
}

/* Reflex.external then Reflex.tripped: 1 when a threshold is exceeded */
static int reflex_tripped(Loop *L) {
    const int nv = (int)L->blen[B_QFRC], body = L->ints[I_KNIFE_BODY];
    double *tau = L->b[B_QFRC];
    memset(tau, 0, sizeof(double) * nv);
    const double *o = L->b[B_SITE_XPOS] + 3 * L->ints[I_KFRAME_SITE], *c = L->b[B_CONTACT];
    static const double zero3[3] = {0.0, 0.0, 0.0};
    double w[6] = {0.0}, points[2][3], forces[2][3];
    int n = 0;
    if (L->ints[I_HAS_LOAD]) {
        const double *r = L->b[B_XMAT] + 9 * body, *p = L->b[B_XPOS] + 3 * body, *com = L->reals + R_COM;
        for (int i = 0; i < 3; i++) {
            points[n][i] = p[i] + r[3 * i] * com[0] + r[3 * i + 1] * com[1] + r[3 * i + 2] * com[2];
            forces[n][i] = L->reals[R_WEIGHT + i];
        }
        n++;
    }
    if (c[0] > 0) {
        for (int i = 0; i < 3; i++) { points[n][i] = c[4 + i]; forces[n][i] = -c[1 + i]; }
        n++;
    }
    for (int l = 0; l < n; l++) {
        mj_applyFT_p(L->m, L->d, forces[l], zero3, points[l], body, tau);
        const double x = points[l][0] - o[0], y = points[l][1] - o[1], z = points[l][2] - o[2];
        const double *f = forces[l];
        w[0] += f[0]; w[1] += f[1]; w[2] += f[2];
        w[3] += y * f[2] - z * f[1];
        w[4] += z * f[0] - x * f[2];
        w[5] += x * f[1] - y * f[0];
    }
    if (L->ints[I_TORQUE_ON])
        for (int i = 0; i < nv; i++)
            if (fabs(tau[i]) > L->reals[R_TORQUE]) return 1;
    if (L->ints[I_FORCE_ON])
        for (int i = 0; i < 6; i++)
            if (fabs(w[i]) > L->reals[R_FORCE]) return 1;
    return 0;
}

static int out_of_range(Loop *L) {
    const double *q = L->b[B_QPOS], *dq = L->b[B_QVEL], *lo = L->b[B_Q_LOW], *hi = L->b[B_Q_HIGH], *vm = L->b[B_DQ_CAP];
    for (int i = 0; i < L->ints[I_NQ]; i++)
        if (!(lo[i] <= q[i] && q[i] <= hi[i] && -vm[i] <= dq[i] && dq[i] <= vm[i])) return 1;
    return 0;
}

static void save_slot(Loop *L) {
    L->cur ^= 1;
    Slot *S = &L->slot[L->cur];
    memcpy(S->ctx, L->b[B_CTX], sizeof(double) * vm_context_size(&L->prog));
    mj_getState_p(L->m, L->d, S->mj, L->sig);
    memcpy(S->ctrl, L->b[B_CTRL], sizeof(double) * L->ints[I_NQ]);
    memcpy(S->wrench, L->b[B_WRENCH], sizeof(S->wrench));
    memcpy(S->window, L->b[B_WINDOW], sizeof(S->window));
    S->k = L->k; S->tick = L->tick; S->window_steps = L->window_steps; S->noise_next = L->noise_next;
    S->gen = L->gen; S->fresh = L->fresh;
    L->kept++;
}

/* the ticks k < end from where the loop is, without the GIL; returns at the first RUN_* event */
static int advance(Loop *L, long end) {
    double *ctx = L->b[B_CTX];
    const double dt = L->reals[R_DT];
    const int substeps = L->ints[I_SUBSTEPS];
    vm_kinematics kin = {L->J, L->host_R, L->host_t, L->b[B_QPOS], L->b[B_WRENCH]};
    const double *tau = ctx + L->prog.L->tau;
    while (L->k < end) {
        const double t = (double)L->k * dt;
        switch (L->at) {
        case AT_CONTROLLER:
            if (L->nstate) save_slot(L);
            kinematics(L);
            L->status = vm_step(&L->prog, ctx, t, L->b[B_QVEL], &kin);
            L->at = AT_PLANT;
            if (L->status != VM_OK) return RUN_CONTROLLER;  /* (Python logs the row after handling it) */
            fill(L, L->plan, L->nplan, L->k, t);
            /* fall through */
        case AT_PLANT:
            if (limit_torque(L, tau) < 0) return RUN_BAD_COMMAND;
            for (int s = 0; s < substeps; s++) {
                mj_step_p(L->m, L->d);
                if (L->ints[I_MEAN])
                    for (int i = 0; i < 6; i++) L->b[B_WINDOW][i] += L->b[B_FT][i];
            }
            L->window_steps += substeps;
            L->tick++;
            L->at = AT_SENSOR;
            /* fall through */
        case AT_SENSOR:
            if (L->tick % L->ints[I_SAMPLE_EVERY] == 0) {
                if (L->noise_next >= L->noise_rows) return RUN_NOISE;
                sample(L);
            } else {
                L->fresh = 0;
            }
            L->at = AT_CHECKS;
            /* fall through */
        case AT_CHECKS:
            L->at = AT_REFLEX;
            if (L->ints[I_CHECK] && out_of_range(L)) return RUN_RANGE;
            /* fall through */
        case AT_REFLEX:
            L->at = AT_LOGGED;
            if (L->ints[I_CHECK] && L->ints[I_REFLEX] && L->b[B_CONTACT][0] > 0 && reflex_tripped(L)) return RUN_REFLEX;
            /* fall through */
        default:
            fill(L, L->applied, L->napplied, L->k, t);
            L->k++;
            L->at = AT_CONTROLLER;
            if (L->watch_buf >= 0) {
                const double now = L->b[L->watch_buf][L->watch_off], before = L->watch_prev;
                L->watch_prev = now;
                if (L->k >= L->watch_from && before < L->watch_level && L->watch_level <= now) return RUN_CROSSED;
            }
        }
    }
    return RUN_DONE;
}

/* run(end) -> a RUN_* code: tick until tick index end (exclusive) or an event, the GIL released */
static PyObject *Loop_run(Loop *self, PyObject *arg) {
    const long end = PyLong_AsLong(arg);
    if (end == -1 && PyErr_Occurred()) return NULL;
    if (!self->ready) { PyErr_SetString(PyExc_RuntimeError, "the Loop was not made"); return NULL; }
    if (!self->noise) { PyErr_SetString(PyExc_RuntimeError, "set_noise() first"); return NULL; }
    int code;
    Py_BEGIN_ALLOW_THREADS
    code = advance(self, end);
    Py_END_ALLOW_THREADS
    return PyLong_FromLong(code);
}

/* state() -> (k, at, tick, window_steps, noise_next, fresh, status) */
static PyObject *Loop_state(Loop *self, PyObject *unused) {
    return Py_BuildValue("(liiliii)", self->k, self->at, (int)self->tick, self->window_steps, (int)self->noise_next,
                         self->fresh, self->status);
}

/* set_state(k, at, tick, window_steps, noise_next, fresh) */
static PyObject *Loop_set_state(Loop *self, PyObject *args) {
    long k, tick, steps, next;
    int at, fresh;
    if (!PyArg_ParseTuple(args, "lilllp", &k, &at, &tick, &steps, &next, &fresh)) return NULL;
    if (at < AT_CONTROLLER || at > AT_LOGGED || steps < 0 || next < 0) {
        PyErr_SetString(PyExc_ValueError, "set_state: bad loop state");
        return NULL;
    }
    self->k = k; self->at = at; self->tick = tick; self->window_steps = steps; self->noise_next = next;
    self->fresh = fresh;
    Py_RETURN_NONE;
}

/* keep_history(sig, nstate): from now on, keep the state at the start of each tick and of the one
 * before (MuJoCo's state of signature sig, nstate values) */
static PyObject *Loop_keep_history(Loop *self, PyObject *args) {
    int sig, nstate;
    if (!PyArg_ParseTuple(args, "ii", &sig, &nstate)) return NULL;
    if (nstate < 1 || self->nstate) { PyErr_SetString(PyExc_ValueError, "keep_history once, with a state size"); return NULL; }
    for (int i = 0; i < 2; i++) {
        Slot *S = &self->slot[i];
        S->ctx = PyMem_Malloc(sizeof(double) * vm_context_size(&self->prog));
        S->mj = PyMem_Malloc(sizeof(double) * nstate);
        S->ctrl = PyMem_Malloc(sizeof(double) * self->ints[I_NQ]);
        if (!S->ctx || !S->mj || !S->ctrl) return PyErr_NoMemory();
    }
    self->sig = sig;
    self->nstate = nstate;
    self->kept = 0;
    Py_RETURN_NONE;
}

/* watch(buffer, offset, level, from_k): return RUN_CROSSED after a tick whose end has the value
 * b[buffer][offset] at or above level where the end before was below it, once k >= from_k;
 * watch(-1, 0, 0, 0): no more */
static PyObject *Loop_watch(Loop *self, PyObject *args) {
    int buf, off;
    double level;
    long from;
    if (!PyArg_ParseTuple(args, "iidl", &buf, &off, &level, &from)) return NULL;
    if (buf >= B_COUNT || (buf >= 0 && (off < 0 || off >= self->blen[buf]))) {
        PyErr_SetString(PyExc_ValueError, "watch: no such value");
        return NULL;
    }
    self->watch_buf = buf < 0 ? -1 : buf;
    self->watch_off = off;
    self->watch_level = level;
    self->watch_from = from;
    if (buf >= 0) self->watch_prev = self->b[buf][off];
    Py_RETURN_NONE;
}

/* forget(): the kept states no longer lead to the state now (it was moved) */
static PyObject *Loop_forget(Loop *self, PyObject *unused) {
    self->kept = 0;
    Py_RETURN_NONE;
}

/* history(back, ctx, mj_state, ctrl, wrench, window) -> (k, tick, window_steps, noise_next, fresh, gen)
 * or None: the state at the start of the tick `back` ticks before the last one started, copied into
 * the arrays */
static PyObject *Loop_history(Loop *self, PyObject *args) {
    int back;
    PyObject *o[5];
    if (!PyArg_ParseTuple(args, "iOOOOO", &back, &o[0], &o[1], &o[2], &o[3], &o[4])) return NULL;
    if (!self->nstate || back < 0 || back > 1 || self->kept <= back) Py_RETURN_NONE;
    const Slot *S = &self->slot[back ? self->cur ^ 1 : self->cur];
    const double *src[5] = {S->ctx, S->mj, S->ctrl, S->wrench, S->window};
    const Py_ssize_t want[5] = {(Py_ssize_t)vm_context_size(&self->prog), self->nstate, self->ints[I_NQ], 6, 6};
    for (int i = 0; i < 5; i++) {
        Py_ssize_t len;
        double *dst = buffer_of(o[i], &len);
        if (!dst) return NULL;
        if (len != want[i]) { PyErr_Format(PyExc_ValueError, "history: array %d has %zd values, not %zd", i, len, want[i]); return NULL; }
        memcpy(dst, src[i], sizeof(double) * want[i]);
    }
    return Py_BuildValue("(llllil)", S->k, S->tick, S->window_steps, S->noise_next, S->fresh, S->gen);
}

static PyMethodDef Loop_methods[] = {
    {"run", (PyCFunction)Loop_run, METH_O, "run(end) -> the RUN_* code it stopped at"},
    {"state", (PyCFunction)Loop_state, METH_NOARGS, "state() -> (k, at, tick, window_steps, noise_next, fresh, status)"},
    {"set_state", (PyCFunction)Loop_set_state, METH_VARARGS, "set_state(k, at, tick, window_steps, noise_next, fresh)"},
    {"set_noise", (PyCFunction)Loop_set_noise, METH_VARARGS, "set_noise(block, gen): the sensor's noise rows (n x 6)"},
    {"set_table", (PyCFunction)Loop_set_table, METH_VARARGS, "set_table(table, row0): log into table, tick row0 its first row"},
    {"keep_history", (PyCFunction)Loop_keep_history, METH_VARARGS, "keep_history(sig, nstate): keep the last two tick starts"},
    {"forget", (PyCFunction)Loop_forget, METH_NOARGS, "forget(): drop the kept states"},
    {"watch", (PyCFunction)Loop_watch, METH_VARARGS, "watch(buffer, offset, level, from_k): stop at an upward crossing"},
    {"history", (PyCFunction)Loop_history, METH_VARARGS,
     "history(back, ctx, mj_state, ctrl, wrench, window) -> (k, tick, window_steps, noise_next, fresh, gen) or None"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject LoopType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "vmdsl._batch.Loop",
    .tp_basicsize = sizeof(Loop),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "A compiled mechanism in closed loop with a MuJoCo plant, ticked in C.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Loop_init,
    .tp_dealloc = (destructor)Loop_dealloc,
    .tp_methods = Loop_methods,
};

/* kinematics_rows(model, data, qpos, q, sources, pieces, out, site, jacp, jacr): for each row i of
 * q (n x nq): qpos = q[i], mj_kinematics and mj_comPos on data, the site's Jacobian into jacp[i]
 * and jacr[i] (3 x nv each), and the pieces (source, offset, column, count: sources[source][offset
 * ..] -> out[i, column ..]) copied from MuJoCo's arrays into row i of out (n x width); the GIL is
 * released. What vmdsl.sim.backend.fill_kinematics reads of every logged pose. */
static PyObject *batch_kinematics_rows(PyObject *mod, PyObject *args) {
    unsigned long long am, ad;
    PyObject *qpos_o, *q_o, *sources, *pieces_o, *out_o, *jp_o, *jr_o;
    int site;
    if (!PyArg_ParseTuple(args, "KKOOOOOiOO", &am, &ad, &qpos_o, &q_o, &sources, &pieces_o, &out_o, &site, &jp_o,
                          &jr_o))
        return NULL;
    if (!mj_kinematics_p || !mj_comPos_p || !mj_jacSite_p) {
        PyErr_SetString(PyExc_RuntimeError, "bind() first");
        return NULL;
    }
    if (!PyTuple_Check(sources)) { PyErr_SetString(PyExc_TypeError, "sources: a tuple of arrays"); return NULL; }
    Py_ssize_t nqpos, nout, njp, njr, npieces, nsrc = PyTuple_GET_SIZE(sources);
    double *qpos = buffer_of(qpos_o, &nqpos), *q, *out, *jp, *jr;
    if (!qpos) return NULL;
    Py_buffer qv, ov;
    if (PyObject_GetBuffer(q_o, &qv, PyBUF_C_CONTIGUOUS | PyBUF_ND) < 0) return NULL;
    if (qv.ndim != 2 || qv.itemsize != 8 || qv.shape[1] > nqpos) {
        PyBuffer_Release(&qv);
        PyErr_SetString(PyExc_ValueError, "q: a 2-D float64 array, at most as wide as qpos");
        return NULL;
    }
    const Py_ssize_t n = qv.shape[0], nq = qv.shape[1];
    q = qv.buf;
    if (PyObject_GetBuffer(out_o, &ov, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_ND) < 0) {
        PyBuffer_Release(&qv);
        return NULL;
    }
    const Py_ssize_t width = ov.ndim == 2 ? ov.shape[1] : 0;
    const int out_ok = ov.ndim == 2 && ov.itemsize == 8 && ov.shape[0] == n;
    out = ov.buf;
    nout = ov.len / 8;
    PyBuffer_Release(&ov);
    if (!out_ok) {
        PyBuffer_Release(&qv);
        PyErr_SetString(PyExc_ValueError, "out: a 2-D float64 array with a row per row of q");
        return NULL;
    }
    jp = buffer_of(jp_o, &njp);
    jr = jp ? buffer_of(jr_o, &njr) : NULL;
    if (!jr) { PyBuffer_Release(&qv); return NULL; }
    const Py_ssize_t nv = n ? njp / (3 * n) : 0;
    if (njp != 3 * nv * n || njr != njp) {
        PyBuffer_Release(&qv);
        PyErr_SetString(PyExc_ValueError, "jacp and jacr: n x 3 x nv float64 arrays");
        return NULL;
    }
    double **src = PyMem_Calloc(nsrc > 0 ? nsrc : 1, sizeof(double *));
    Py_ssize_t *srclen = PyMem_Calloc(nsrc > 0 ? nsrc : 1, sizeof(Py_ssize_t));
    int *pieces = NULL;
    if (!src || !srclen) { PyErr_NoMemory(); goto fail; }
    for (Py_ssize_t i = 0; i < nsrc; i++)
        if (!(src[i] = buffer_of(PyTuple_GET_ITEM(sources, i), &srclen[i]))) goto fail;
    if (!(pieces = int_copy(pieces_o, &npieces))) goto fail;
    npieces /= 4;
    for (Py_ssize_t r = 0; r < npieces; r++) {
        const int *p = pieces + 4 * r;
        if (p[0] < 0 || p[0] >= nsrc || p[1] < 0 || p[3] < 0 || p[1] + p[3] > srclen[p[0]] || p[2] < 0 ||
            p[2] + p[3] > width) {
            PyErr_Format(PyExc_ValueError, "piece %zd is out of its source's or the output's bounds", r);
            goto fail;
        }
    }
    (void)nout;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++) {
        memcpy(qpos, q + i * nq, sizeof(double) * nq);
        mj_kinematics_p((const void *)(uintptr_t)am, (void *)(uintptr_t)ad);
        mj_comPos_p((const void *)(uintptr_t)am, (void *)(uintptr_t)ad);
        mj_jacSite_p((const void *)(uintptr_t)am, (const void *)(uintptr_t)ad, jp + i * 3 * nv, jr + i * 3 * nv, site);
        double *row = out + i * width;
        for (Py_ssize_t r = 0; r < npieces; r++) {
            const int *p = pieces + 4 * r;
            memcpy(row + p[2], src[p[0]] + p[1], sizeof(double) * p[3]);
        }
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&qv);
    PyMem_Free(src); PyMem_Free(srclen); PyMem_Free(pieces);
    Py_RETURN_NONE;
fail:
    PyBuffer_Release(&qv);
    PyMem_Free(src); PyMem_Free(srclen); PyMem_Free(pieces);
    return NULL;
}

static PyMethodDef module_methods[] = {
    {"bind", batch_bind, METH_VARARGS, "bind(path): MuJoCo's functions from the library at path"},
    {"kinematics_rows", batch_kinematics_rows, METH_VARARGS,
     "kinematics_rows(model, data, qpos, q, sources, pieces, out, site, jacp, jacr): MuJoCo's kinematics of each row of q"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef batch_module = {
    PyModuleDef_HEAD_INIT, "vmdsl._batch", "closed-loop rollouts in C", -1, module_methods,
};

PyMODINIT_FUNC PyInit__batch(void) {
    if (PyType_Ready(&LoopType) < 0) return NULL;
    PyObject *m = PyModule_Create(&batch_module);
    if (!m) return NULL;
    Py_INCREF(&LoopType);
    if (PyModule_AddObject(m, "Loop", (PyObject *)&LoopType) < 0) {
        Py_DECREF(&LoopType);
        Py_DECREF(m);
        return NULL;
    }
#define CODE(name) PyModule_AddIntConstant(m, #name, name)
    CODE(RUN_DONE); CODE(RUN_CONTROLLER); CODE(RUN_BAD_COMMAND); CODE(RUN_NOISE); CODE(RUN_RANGE); CODE(RUN_REFLEX);
    CODE(RUN_CROSSED);
    CODE(AT_CONTROLLER); CODE(AT_PLANT); CODE(AT_SENSOR); CODE(AT_CHECKS); CODE(AT_REFLEX); CODE(AT_LOGGED);
    CODE(B_COUNT); CODE(I_COUNT); CODE(R_COUNT);
#undef CODE
    return m;
}
