/*
 * vmdsl evaluation kernel: executes a lowered mechanism (vmdsl/lower.py) once per control tick.
 *
 * The program is data: node, law, mass and switch tables (int32) built by the lowering, and one
 * float64 context buffer per controller context holding every mutable value (virtual DoFs, mode,
 * timers, counters, parameter slots, outputs, node values and Jacobians). Robot kinematics come
 * from pinocchio: the kernel reads data.J and the placements of the host joints in place.
 *
 * Conventions (docs/semantics.md): generalised coordinates u = [q; x_virtual] (N = nq + nv);
 * a component on coordinate z with law force F (the force resisting extension) applies
 * -J_z^T F to u; tau is the robot part. Virtual DoFs are integrated with linearly implicit
 * Euler over one control period h, refused (status -3) beyond omega h = 2.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

enum {
    OP_CONST = 1, OP_ROBOT_POINT, OP_ROBOT_AXIS, OP_VPOINT, OP_SELECT,
    OP_ADD, OP_SUB, OP_NEG, OP_SCALE, OP_MUL, OP_DIV, OP_VDIV, OP_COMP,
    OP_NORM, OP_DOT, OP_ABS, OP_MIN, OP_MAX, OP_SQRT, OP_SIN, OP_COS, OP_TAN,
    OP_EXP, OP_LOG, OP_TANH, OP_ATAN2, OP_POW, OP_PROJ_AXIS, OP_PROJ_PLANE, OP_RATE,
    OP_LT, OP_LE, OP_GT, OP_GE, OP_EQ, OP_NE, OP_AND, OP_OR, OP_NOT,
    OP_TIME, OP_MODE_TIME, OP_COUNTER, OP_LAST
};
enum { LAW_LINEAR_SPRING = 1, LAW_TANH_SPRING, LAW_LINEAR_DAMPER };

/* node record: op, dim, a, b, c, val, jac, flags, r0, r1, v0, v1: the Jacobian is zero outside the
 * robot columns [r0, r1) and the virtual columns [v0, v1) (absolute column indices) */
#define NW 12
/* loop k over the node's nonzero Jacobian columns */
#define COLS(k) for (int seg_ = 0, k; seg_ < 2; seg_++) for (k = seg_ ? lo1 : lo0; k < (seg_ ? hi1 : hi0); k++)
/* law record: type, component, coord node, dim, kdim, p0, p1, p2 */
#define LW 8
/* mass record: dof, ndof, ax0, ax1, ax2, mass slot, origin slot, R slot, fixed slot */
#define MW 9
/* switch record: source mode, target mode, guard node, dwell slot (-1: none) */
#define SW 4
/* component record: enabled index, output offset, first law, law count */
#define CW 4
#define OUTW 8   /* extension, rate, force, power, energy, force_vec[3] */

/* layout indices */
enum {
    L_NQ, L_NV, L_NNODE, L_NLAW, L_NMASS, L_NSW, L_NCOMP, L_NHOST, L_NMODE,
    L_T, L_TLAST, L_MODE, L_MODE_T0, L_STARTED,
    L_X, L_V, L_ENABLED, L_COUNTERS, L_ENERGY, L_PARAMS, L_TAU, L_OUT, L_VAL, L_JAC, L_A, L_B,
    L_SIZE, L_COUNT
};
/* energy block: stored, virtual kinetic, dissipated (cumulative), injected (cumulative), dissipation power */
#define E_STORED 0
#define E_VKIN 1
#define E_DISS 2
#define E_INJ 3
#define E_PDISS 4

typedef struct {
    PyObject_HEAD
    int *nodes, *laws, *masses, *sw, *comps, *select, *support;
    int layout[L_COUNT];
    double h;          /* control period [s] */
    double *J;         /* pinocchio data.J, 6 x nq, column-major */
    double **host_R;   /* per host: rotation, 3x3 column-major */
    double **host_t;   /* per host: translation */
    double *g, *d;     /* scratch per virtual DoF i: sum_j |K_ij| and sum_j |D_ij| (report_unstable) */
    PyObject *keep;    /* the numpy views above, kept alive */
} Kernel;

static int *copy_ints(PyObject *obj, Py_ssize_t *count) {
    Py_buffer view;
    if (PyObject_GetBuffer(obj, &view, PyBUF_C_CONTIGUOUS) < 0) return NULL;
    if (view.itemsize != 4) {
        PyBuffer_Release(&view);
        PyErr_SetString(PyExc_TypeError, "kernel tables must be int32");
        return NULL;
    }
    *count = view.len / 4;
    int *out = (int *)PyMem_Malloc(view.len > 0 ? view.len : 4);
    if (!out) { PyBuffer_Release(&view); PyErr_NoMemory(); return NULL; }
    if (view.len > 0) memcpy(out, view.buf, view.len);
    PyBuffer_Release(&view);
    return out;
}

static double *double_ptr(PyObject *obj, Py_ssize_t want) {
    /* a float64 buffer that stays valid while obj lives (pinocchio's views do) */
    Py_buffer view;
    if (PyObject_GetBuffer(obj, &view, PyBUF_ANY_CONTIGUOUS) < 0) return NULL;
    double *ptr = (double *)view.buf;
    Py_ssize_t len = view.len;
    PyBuffer_Release(&view);
    if (len < want * (Py_ssize_t)sizeof(double)) {
        PyErr_SetString(PyExc_ValueError, "kinematics buffer too small");
        return NULL;
    }
    return ptr;
}

static void Kernel_dealloc(Kernel *self) {
    PyMem_Free(self->nodes); PyMem_Free(self->laws); PyMem_Free(self->masses);
    PyMem_Free(self->sw); PyMem_Free(self->comps); PyMem_Free(self->select); PyMem_Free(self->support);
    PyMem_Free(self->host_R); PyMem_Free(self->host_t);
    PyMem_Free(self->g); PyMem_Free(self->d);
    Py_XDECREF(self->keep);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* Kernel(layout, nodes, laws, masses, switches, comps, select, support, h, J, host_R, host_t) */
static int Kernel_init(Kernel *self, PyObject *args, PyObject *kwds) {
    PyObject *layout, *nodes, *laws, *masses, *sw, *comps, *select, *support, *J, *hR, *ht;
    double h;
    if (!PyArg_ParseTuple(args, "OOOOOOOOdOOO", &layout, &nodes, &laws, &masses, &sw, &comps,
                          &select, &support, &h, &J, &hR, &ht))
        return -1;
    Py_ssize_t n;
    int *lay = copy_ints(layout, &n);
    if (!lay) return -1;
    if (n != L_COUNT) { PyMem_Free(lay); PyErr_SetString(PyExc_ValueError, "bad layout"); return -1; }
    memcpy(self->layout, lay, sizeof(self->layout));
    PyMem_Free(lay);
    Py_ssize_t cn, cl, cm, cs, cc, csel, csup;
    if (!(self->nodes = copy_ints(nodes, &cn)) || !(self->laws = copy_ints(laws, &cl)) ||
        !(self->masses = copy_ints(masses, &cm)) || !(self->sw = copy_ints(sw, &cs)) ||
        !(self->comps = copy_ints(comps, &cc)) || !(self->select = copy_ints(select, &csel)) ||
        !(self->support = copy_ints(support, &csup)))
        return -1;
    int *L = self->layout;
    if (cn != L[L_NNODE] * NW || cl != L[L_NLAW] * LW || cm != L[L_NMASS] * MW || cs != L[L_NSW] * SW ||
        cc != L[L_NCOMP] * CW || csup != L[L_NHOST] * L[L_NQ]) {
        PyErr_SetString(PyExc_ValueError, "kernel table sizes do not match the layout");
        return -1;
    }
    /* every operand refers to an earlier node (topological order); every slot is in the buffer */
    const int size = L[L_SIZE], nparams = L[L_OUT] - L[L_PARAMS];
    for (int i = 0; i < L[L_NNODE]; i++) {
        int *nd = self->nodes + i * NW, op = nd[0], dim = nd[1];
        int ok = op > 0 && op < OP_LAST && (dim == 1 || dim == 3) && nd[5] >= 0 && L[L_VAL] + nd[5] + dim <= size &&
                 (nd[6] < 0 || L[L_JAC] + nd[6] + dim * (L[L_NQ] + L[L_NV]) <= size);
        const int NQ = L[L_NQ], NN = L[L_NQ] + L[L_NV];
        ok = ok && 0 <= nd[8] && nd[8] <= nd[9] && nd[9] <= NQ && NQ <= nd[10] && nd[10] <= nd[11] && nd[11] <= NN;
        if (op == OP_CONST) ok = ok && nd[2] >= 0 && nd[2] + dim <= nparams;
        else if (op == OP_ROBOT_POINT || op == OP_ROBOT_AXIS)
            ok = ok && nd[2] >= 0 && nd[2] < L[L_NHOST] && nd[3] >= 0 && nd[3] + 3 <= nparams;
        else if (op == OP_VPOINT) ok = ok && nd[2] >= 0 && nd[2] < L[L_NMASS];
        else if (op == OP_SELECT) ok = ok && nd[2] >= 0 && nd[2] + L[L_NMODE] <= csel;
        else if (op < OP_TIME) {
            ok = ok && nd[2] >= 0 && nd[2] < i;
            if (op == OP_ADD || op == OP_SUB || op == OP_SCALE || op == OP_MUL || op == OP_DIV || op == OP_VDIV ||
                op == OP_DOT || op == OP_MIN || op == OP_MAX || op == OP_ATAN2 || op == OP_PROJ_AXIS ||
                op == OP_PROJ_PLANE || (op >= OP_LT && op <= OP_OR))
                ok = ok && nd[3] >= 0 && nd[3] < i;
        }
        if (!ok) { PyErr_Format(PyExc_ValueError, "node %d (op %d) is malformed", i, op); return -1; }
    }
    for (int k = 0; k < csel; k++)
        if (self->select[k] < 0 || self->select[k] >= L[L_NNODE]) {
            PyErr_SetString(PyExc_ValueError, "ref table names a missing node");
            return -1;
        }
    for (int l = 0; l < L[L_NLAW]; l++) {
        const int *lw = self->laws + l * LW;
        if (lw[1] < 0 || lw[1] >= L[L_NCOMP] || lw[2] < 0 || lw[2] >= L[L_NNODE]) {
            PyErr_Format(PyExc_ValueError, "law %d is malformed", l);
            return -1;
        }
    }
    self->h = h;
    int nhost = L[L_NHOST];
    self->host_R = PyMem_Malloc(sizeof(double *) * (nhost > 0 ? nhost : 1));
    self->host_t = PyMem_Malloc(sizeof(double *) * (nhost > 0 ? nhost : 1));
    self->J = NULL;
    if (L[L_NQ] > 0) {
        if (!(self->J = double_ptr(J, 6 * L[L_NQ]))) return -1;
    }
    if (!PySequence_Check(hR) || !PySequence_Check(ht) || PySequence_Length(hR) != nhost ||
        PySequence_Length(ht) != nhost) {
        PyErr_SetString(PyExc_ValueError, "host placements do not match the layout");
        return -1;
    }
    for (int k = 0; k < nhost; k++) {
        PyObject *r = PySequence_GetItem(hR, k), *t = PySequence_GetItem(ht, k);
        self->host_R[k] = r ? double_ptr(r, 9) : NULL;
        self->host_t[k] = t ? double_ptr(t, 3) : NULL;
        Py_XDECREF(r); Py_XDECREF(t);
        if (!self->host_R[k] || !self->host_t[k]) return -1;
    }
    const int nv = L[L_NV] > 0 ? L[L_NV] : 1;
    self->g = PyMem_Malloc(sizeof(double) * nv);
    self->d = PyMem_Malloc(sizeof(double) * nv);
    if (!self->g || !self->d) { PyErr_NoMemory(); return -1; }
    self->keep = Py_BuildValue("(OOO)", J, hR, ht);
    return self->keep ? 0 : -1;
}

/* ------------------------------------------------------------------ node evaluation */

static inline void cross(const double *a, const double *b, double *out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static void eval_nodes(Kernel *K, double *buf, const double *dq) {
    const int *L = K->layout;
    const int nq = L[L_NQ], nv = L[L_NV], N = nq + nv, nn = L[L_NNODE];
    double *V = buf + L[L_VAL], *JB = buf + L[L_JAC], *P = buf + L[L_PARAMS];
    const double *x = buf + L[L_X], *vv = buf + L[L_V];
    const int mode = (int)buf[L[L_MODE]];
    for (int i = 0; i < nn; i++) {
        const int *nd = K->nodes + i * NW;
        const int op = nd[0], dim = nd[1], a = nd[2], b = nd[3];
        const int lo0 = nd[8], hi0 = nd[9], lo1 = nd[10], hi1 = nd[11];
        double *val = V + nd[5];
        double *jac = nd[6] >= 0 ? JB + nd[6] : NULL;
        const int *A = K->nodes + a * NW, *B = K->nodes + b * NW;
        const double *va = (op != OP_CONST && op != OP_ROBOT_POINT && op != OP_ROBOT_AXIS && op != OP_VPOINT &&
                            op != OP_SELECT && op < OP_TIME) ? V + A[5] : NULL;
        const double *ja = (va && A[6] >= 0) ? JB + A[6] : NULL;
        const int binary = (op == OP_ADD || op == OP_SUB || op == OP_SCALE || op == OP_MUL || op == OP_DIV ||
                            op == OP_VDIV || op == OP_DOT || op == OP_MIN || op == OP_MAX || op == OP_ATAN2 ||
                            op == OP_PROJ_AXIS || op == OP_PROJ_PLANE || (op >= OP_LT && op <= OP_OR));
        const double *vb = binary ? V + B[5] : NULL;
        const double *jb = (binary && B[6] >= 0) ? JB + B[6] : NULL;
#define JA(r, k) (ja ? ja[(r) * N + (k)] : 0.0)
#define JB_(r, k) (jb ? jb[(r) * N + (k)] : 0.0)
        switch (op) {
        case OP_CONST:
            for (int r = 0; r < dim; r++) val[r] = P[a + r];
            if (jac) memset(jac, 0, sizeof(double) * dim * N);
            break;
        case OP_ROBOT_POINT: case OP_ROBOT_AXIS: {
            const double *R = K->host_R[a], *t = K->host_t[a], *o = P + b;
            const int point = op == OP_ROBOT_POINT;
            for (int r = 0; r < 3; r++)
                val[r] = R[r] * o[0] + R[r + 3] * o[1] + R[r + 6] * o[2] + (point ? t[r] : 0.0);
            if (jac) {
                const int *sup = K->support + a * nq;
                for (int col = lo0; col < hi0; col++) {
                    double w[3] = {0, 0, 0};
                    if (sup[col]) {
                        const double *Jc = K->J + 6 * col;  /* linear (0..2), angular (3..5) */
                        cross(Jc + 3, val, w);
                        if (point) { w[0] += Jc[0]; w[1] += Jc[1]; w[2] += Jc[2]; }
                    }
                    for (int r = 0; r < 3; r++) jac[r * N + col] = w[r];
                }
            }
            break;
        }
        case OP_VPOINT: {
            const int *m = K->masses + a * MW;
            const double *o = P + m[6], *R = P + m[7], *f = P + m[8]; /* R row-major */
            double local[3] = {f[0], f[1], f[2]};
            for (int k = 0; k < m[1]; k++) local[m[2 + k]] += x[m[0] + k];
            for (int r = 0; r < 3; r++)
                val[r] = o[r] + R[3 * r] * local[0] + R[3 * r + 1] * local[1] + R[3 * r + 2] * local[2];
            if (jac)
                for (int k = 0; k < m[1]; k++)
                    for (int r = 0; r < 3; r++) jac[r * N + nq + m[0] + k] = R[3 * r + m[2 + k]];
            break;
        }
        case OP_SELECT: {
            const int *S = K->nodes + K->select[a + mode] * NW;
            const double *js = S[6] >= 0 ? JB + S[6] : NULL;
            for (int r = 0; r < dim; r++) val[r] = V[S[5] + r];
            if (jac)
                for (int r = 0; r < dim; r++) COLS(k) jac[r * N + k] = js ? js[r * N + k] : 0.0;
            break;
        }
        case OP_ADD: case OP_SUB: {
            const double s = op == OP_ADD ? 1.0 : -1.0;
            for (int r = 0; r < dim; r++) val[r] = va[r] + s * vb[r];
            if (jac) for (int r = 0; r < dim; r++) COLS(k) jac[r * N + k] = JA(r, k) + s * JB_(r, k);
            break;
        }
        case OP_NEG:
            for (int r = 0; r < dim; r++) val[r] = -va[r];
            if (jac) for (int r = 0; r < dim; r++) COLS(k) jac[r * N + k] = -JA(r, k);
            break;
        case OP_SCALE: { /* a scalar, b vector */
            const double s = va[0];
            for (int r = 0; r < 3; r++) val[r] = s * vb[r];
            if (jac) for (int r = 0; r < 3; r++) COLS(k) jac[r * N + k] = vb[r] * JA(0, k) + s * JB_(r, k);
            break;
        }
        case OP_MUL:
            val[0] = va[0] * vb[0];
            if (jac) COLS(k) jac[k] = vb[0] * JA(0, k) + va[0] * JB_(0, k);
            break;
        case OP_DIV: {
            const double d = vb[0];
            val[0] = d != 0.0 ? va[0] / d : NAN;
            if (jac) COLS(k) jac[k] = (JA(0, k) - val[0] * JB_(0, k)) / d;
            break;
        }
        case OP_VDIV: { /* a vector, b scalar */
            const double d = vb[0];
            for (int r = 0; r < 3; r++) val[r] = d != 0.0 ? va[r] / d : NAN;
            if (jac) for (int r = 0; r < 3; r++) COLS(k) jac[r * N + k] = (JA(r, k) - val[r] * JB_(0, k)) / d;
            break;
        }
        case OP_COMP:
            val[0] = va[b];
            if (jac) COLS(k) jac[k] = JA(b, k);
            break;
        case OP_NORM: {
            const double nrm = sqrt(va[0] * va[0] + va[1] * va[1] + va[2] * va[2]);
            val[0] = nrm;
            if (jac) {
                const double inv = nrm > 1e-12 ? 1.0 / nrm : 0.0;
                COLS(k) jac[k] = inv * (va[0] * JA(0, k) + va[1] * JA(1, k) + va[2] * JA(2, k));
            }
            break;
        }
        case OP_DOT:
            val[0] = va[0] * vb[0] + va[1] * vb[1] + va[2] * vb[2];
            if (jac)
                COLS(k) jac[k] = vb[0] * JA(0, k) + vb[1] * JA(1, k) + vb[2] * JA(2, k) +
                                 va[0] * JB_(0, k) + va[1] * JB_(1, k) + va[2] * JB_(2, k);
            break;
        case OP_ABS: {
            const double s = va[0] > 0 ? 1.0 : (va[0] < 0 ? -1.0 : 0.0);
            val[0] = fabs(va[0]);
            if (jac) COLS(k) jac[k] = s * JA(0, k);
            break;
        }
        case OP_MIN: case OP_MAX: {
            const int first = op == OP_MIN ? va[0] <= vb[0] : va[0] >= vb[0];
            val[0] = first ? va[0] : vb[0];
            if (jac) COLS(k) jac[k] = first ? JA(0, k) : JB_(0, k);
            break;
        }
        case OP_SQRT: case OP_SIN: case OP_COS: case OP_TAN: case OP_EXP: case OP_LOG: case OP_TANH:
        case OP_POW: {
            const double u = va[0];
            double f, df;
            switch (op) {
            case OP_SQRT: f = u > 0 ? sqrt(u) : 0.0; df = u > 0 ? 0.5 / f : 0.0; break;
            case OP_SIN: f = sin(u); df = cos(u); break;
            case OP_COS: f = cos(u); df = -sin(u); break;
            case OP_TAN: f = tan(u); df = 1.0 + f * f; break;
            case OP_EXP: f = exp(u); df = f; break;
            case OP_LOG: f = u > 0 ? log(u) : NAN; df = 1.0 / u; break;
            case OP_TANH: f = tanh(u); df = 1.0 - f * f; break;
            default: { const double e = P[b]; f = pow(u, e); df = e * pow(u, e - 1.0); }
            }
            val[0] = f;
            if (jac) COLS(k) jac[k] = df * JA(0, k);
            break;
        }
        case OP_ATAN2: { /* atan2(a, b) */
            const double y = va[0], xx = vb[0], d = y * y + xx * xx;
            val[0] = atan2(y, xx);
            if (jac) COLS(k) jac[k] = d > 0 ? (xx * JA(0, k) - y * JB_(0, k)) / d : 0.0;
            break;
        }
        case OP_PROJ_AXIS: case OP_PROJ_PLANE: { /* a vector, b unit axis or normal */
            const double s = va[0] * vb[0] + va[1] * vb[1] + va[2] * vb[2];
            const int plane = op == OP_PROJ_PLANE;
            for (int r = 0; r < 3; r++) val[r] = plane ? va[r] - s * vb[r] : s * vb[r];
            if (jac) {
                COLS(k) {
                    double ds = 0.0;
                    for (int r = 0; r < 3; r++) ds += vb[r] * JA(r, k) + va[r] * JB_(r, k);
                    for (int r = 0; r < 3; r++) {
                        const double d = ds * vb[r] + s * JB_(r, k);
                        jac[r * N + k] = plane ? JA(r, k) - d : d;
                    }
                }
            }
            break;
        }
        case OP_RATE:
            for (int r = 0; r < dim; r++) {
                double s = 0.0;
                if (ja) {
                    const int l0 = A[8], h0 = A[9], l1 = A[10], h1 = A[11];
                    for (int k = l0; k < h0; k++) s += ja[r * N + k] * dq[k];
                    for (int k = l1; k < h1; k++) s += ja[r * N + k] * vv[k - nq];
                }
                val[r] = s;
            }
            break;
        case OP_LT: val[0] = va[0] < vb[0]; break;
        case OP_LE: val[0] = va[0] <= vb[0]; break;
        case OP_GT: val[0] = va[0] > vb[0]; break;
        case OP_GE: val[0] = va[0] >= vb[0]; break;
        case OP_EQ: val[0] = va[0] == vb[0]; break;
        case OP_NE: val[0] = va[0] != vb[0]; break;
        case OP_AND: val[0] = (va[0] != 0.0) && (vb[0] != 0.0); break;
        case OP_OR: val[0] = (va[0] != 0.0) || (vb[0] != 0.0); break;
        case OP_NOT: val[0] = va[0] == 0.0; break;
        case OP_TIME: val[0] = buf[L[L_T]]; break;
        case OP_MODE_TIME: val[0] = buf[L[L_T]] - buf[L[L_MODE_T0]]; break;
        case OP_COUNTER: val[0] = buf[L[L_COUNTERS] + a]; break;
        }
#undef JA
#undef JB_
    }
    (void)nv;
}

static int fired_switch(Kernel *K, double *buf) {
    const int *L = K->layout;
    const int mode = (int)buf[L[L_MODE]];
    const double in_mode = buf[L[L_T]] - buf[L[L_MODE_T0]];
    const double *V = buf + L[L_VAL], *P = buf + L[L_PARAMS];
    for (int s = 0; s < L[L_NSW]; s++) {
        const int *w = K->sw + s * SW;
        if (w[0] != mode) continue;
        if (w[3] >= 0 && in_mode < P[w[3]]) continue;
        if (V[K->nodes[w[2] * NW + 5]] != 0.0) return s;
    }
    return -1;
}

/* ------------------------------------------------------------------ laws */

/* The law force F (resisting extension) on z, its Jacobians dF/dz, dF/dzdot (row-major dim x dim),
 * the stored energy and the power; returns the energy. */
static double law_eval(const int *lw, const double *P, const double *z, const double *zd, int dim,
                       double *F, double *dFz, double *dFv, int *has_z, int *has_v) {
    const int type = lw[0], kdim = lw[4];
    memset(F, 0, sizeof(double) * dim);
    memset(dFz, 0, sizeof(double) * dim * dim);
    memset(dFv, 0, sizeof(double) * dim * dim);
    *has_z = *has_v = 0;
    if (type == LAW_LINEAR_DAMPER) {
        const double *c = P + lw[5];
        for (int r = 0; r < dim; r++) {
            const double cr = kdim == 3 ? c[r] : c[0];
            F[r] = cr * zd[r];
            dFv[r * dim + r] = cr;
        }
        *has_v = 1;
        return 0.0;
    }
    *has_z = 1;
    if (type == LAW_LINEAR_SPRING) {
        const double *k = P + lw[5], rest = P[lw[6]], band = P[lw[7]];
        if (dim == 1) {
            double e = z[0] - rest;
            const int active = fabs(e) > band;
            e = active ? (e > 0 ? e - band : e + band) : 0.0;
            F[0] = k[0] * e;
            dFz[0] = active ? k[0] : 0.0;
            return 0.5 * k[0] * e * e;
        }
        if (rest == 0.0 && band == 0.0) {
            double V = 0.0;
            for (int r = 0; r < 3; r++) {
                const double kr = kdim == 3 ? k[r] : k[0];
                F[r] = kr * z[r];
                dFz[r * 3 + r] = kr;
                V += 0.5 * kr * z[r] * z[r];
            }
            return V;
        }
        const double rr = sqrt(z[0] * z[0] + z[1] * z[1] + z[2] * z[2]);
        double e = rr - rest;
        const int active = fabs(e) > band;
        e = active ? (e > 0 ? e - band : e + band) : 0.0;
        if (rr < 1e-12) return 0.5 * k[0] * e * e;
        const double u[3] = {z[0] / rr, z[1] / rr, z[2] / rr};
        for (int r = 0; r < 3; r++) {
            F[r] = k[0] * e * u[r];
            for (int s = 0; s < 3; s++)
                dFz[r * 3 + s] = (active ? k[0] : 0.0) * u[r] * u[s] + k[0] * e / rr * ((r == s) - u[r] * u[s]);
        }
        return 0.5 * k[0] * e * e;
    }
    /* LAW_TANH_SPRING: sigma tanh(k|z|/sigma) z/|z| */
    const double k = P[lw[5]], sigma = P[lw[6]];
    if (dim == 1) {
        const double xx = k * z[0] / sigma, th = tanh(xx), ax = fabs(xx);
        F[0] = sigma * th;
        dFz[0] = k * (1.0 - th * th);
        return sigma * sigma / k * (ax + log1p(exp(-2.0 * ax)) - M_LN2);
    }
    const double rr = sqrt(z[0] * z[0] + z[1] * z[1] + z[2] * z[2]);
    if (rr < 1e-12) {
        for (int r = 0; r < 3; r++) dFz[r * 3 + r] = k;
        return 0.0;
    }
    const double xx = k * rr / sigma, th = tanh(xx), mag = sigma * th;
    const double u[3] = {z[0] / rr, z[1] / rr, z[2] / rr};
    for (int r = 0; r < 3; r++) {
        F[r] = mag * u[r];
        for (int s = 0; s < 3; s++)
            dFz[r * 3 + s] = k * (1.0 - th * th) * u[r] * u[s] + mag / rr * ((r == s) - u[r] * u[s]);
    }
    return sigma * sigma / k * (xx + log1p(exp(-2.0 * xx)) - M_LN2);
}

/* stored energy of the enabled springs at the current node values */
static double stored_energy(Kernel *K, double *buf) {
    const int *L = K->layout;
    const double *V = buf + L[L_VAL], *P = buf + L[L_PARAMS], *en = buf + L[L_ENABLED];
    double F[3], dFz[9], dFv[9], total = 0.0, zd[3] = {0, 0, 0};
    int hz, hv;
    for (int l = 0; l < L[L_NLAW]; l++) {
        const int *lw = K->laws + l * LW;
        if (lw[0] == LAW_LINEAR_DAMPER || en[K->comps[lw[1] * CW]] == 0.0) continue;
        const int *nd = K->nodes + lw[2] * NW;
        total += law_eval(lw, P, V + nd[5], zd, lw[3], F, dFz, dFv, &hz, &hv);
    }
    return total;
}

/* Cholesky solve of the SPD system A x = b (n x n, row-major, overwritten); 0 on failure */
static int chol_solve(double *A, double *b, int n) {
    for (int j = 0; j < n; j++) {
        double d = A[j * n + j];
        for (int k = 0; k < j; k++) d -= A[j * n + k] * A[j * n + k];
        if (!(d > 0.0)) return 0;
        d = sqrt(d);
        A[j * n + j] = d;
        for (int i = j + 1; i < n; i++) {
            double s = A[i * n + j];
            for (int k = 0; k < j; k++) s -= A[i * n + k] * A[j * n + k];
            A[i * n + j] = s / d;
        }
    }
    for (int i = 0; i < n; i++) {
        double s = b[i];
        for (int k = 0; k < i; k++) s -= A[i * n + k] * b[k];
        b[i] = s / A[i * n + i];
    }
    for (int i = n - 1; i >= 0; i--) {
        double s = b[i];
        for (int k = i + 1; k < n; k++) s -= A[k * n + i] * b[k];
        b[i] = s / A[i * n + i];
    }
    return 1;
}

/* Apply the summed law force F (and its stiffness Kz, damping Dz) on one coordinate: tau and the
 * virtual generalised force get -Jz^T F, the virtual block of the implicit matrix
 * h Jv^T Dz Jv + h^2 Jv^T Kz Jv (and the matching -h K v on the right-hand side); the absolute
 * values of both go into the row sums K->g and K->d for the stability test. */
static void apply_coordinate(const Kernel *K, const int *nd, const double *Jz, const double *F, const double *Kz,
                             const double *Dz, double *tau, double *rhs, double *A, const double *v) {
    const int *L = K->layout;
    const int nq = L[L_NQ], nv = L[L_NV], N = nq + nv;
    const int dim = nd[1], r0 = nd[8], r1 = nd[9], v0 = nd[10], v1 = nd[11];
    for (int k = r0; k < r1; k++) {
        double s = 0.0;
        for (int r = 0; r < dim; r++) s += Jz[r * N + k] * F[r];
        tau[k] -= s;
    }
    if (v1 <= v0) return;
    const double h = K->h;
    for (int k = v0; k < v1; k++) {
        double s = 0.0;
        for (int r = 0; r < dim; r++) s += Jz[r * N + k] * F[r];
        rhs[k - nq] -= s;
    }
    for (int ci = v0; ci < v1; ci++) {
        double ti[3] = {0, 0, 0}, si[3] = {0, 0, 0};
        int any = 0;
        for (int r = 0; r < dim; r++) {
            const double ji = Jz[r * N + ci];
            if (ji == 0.0) continue;
            any = 1;
            for (int s = 0; s < dim; s++) {
                ti[s] += ji * Kz[r * dim + s];
                si[s] += ji * Dz[r * dim + s];
            }
        }
        if (!any) continue;
        const int i = ci - nq;
        for (int cj = v0; cj < v1; cj++) {
            double kij = 0.0, dij = 0.0;
            for (int s = 0; s < dim; s++) {
                kij += ti[s] * Jz[s * N + cj];
                dij += si[s] * Jz[s * N + cj];
            }
            if (kij == 0.0 && dij == 0.0) continue;
            A[i * nv + cj - nq] += h * dij + h * h * kij;
            K->g[i] += fabs(kij);
            K->d[i] += fabs(dij);
            rhs[i] -= h * kij * v[cj - nq];  /* the -h K v term */
        }
    }
}

/* Stability bounds of the virtual step (docs/semantics.md, "Stability"): with the mass m_i of
 * virtual DoF i, g_i = sum_j |K_ij| / m_i bounds the squared angular frequencies of the virtual
 * block and d_i = sum_j |D_ij| / m_i its damping rates (Gershgorin on M^-1 K and M^-1 D; the
 * sums are of the absolute contributions, a bound of the sums' absolute values). After a
 * refused step they go into the context: rhs <- g_i, the first row of A <- d_i. Returns 1. */
static int report_unstable(const Kernel *K, const double *P, double *A, double *rhs) {
    for (int m = 0; m < K->layout[L_NMASS]; m++) {
        const int *mr = K->masses + m * MW;
        for (int k = 0; k < mr[1]; k++) {
            const int i = mr[0] + k;
            rhs[i] = K->g[i] / P[mr[5]];
            A[i] = K->d[i] / P[mr[5]];
        }
    }
    return 1;
}

/* Forces, torques, outputs and the virtual step of one tick; 0, or 1 when the virtual step is
 * beyond what the control period can integrate (the masses are then not advanced, and the rhs
 * block holds the per-DoF bound g_i of unstable_virtual) */
static int finish(Kernel *K, double *buf, const double *dq) {
    const int *L = K->layout;
    const int nq = L[L_NQ], nv = L[L_NV], N = nq + nv;
    const double *V = buf + L[L_VAL], *JB = buf + L[L_JAC], *P = buf + L[L_PARAMS], *en = buf + L[L_ENABLED];
    double *tau = buf + L[L_TAU], *out = buf + L[L_OUT], *E = buf + L[L_ENERGY];
    double *x = buf + L[L_X], *v = buf + L[L_V], *A = buf + L[L_A], *rhs = buf + L[L_B];
    double stored = 0.0, pdiss = 0.0;
    memset(tau, 0, sizeof(double) * nq);
    memset(A, 0, sizeof(double) * nv * nv);
    memset(rhs, 0, sizeof(double) * nv);  /* generalised force on the virtual DoFs */
    memset(K->g, 0, sizeof(double) * nv);
    memset(K->d, 0, sizeof(double) * nv);
    double F[3], dFz[9], dFv[9], Ft[3], zd[3], Kz[9], Dz[9];
    /* components on the same coordinate (a spring and its damper) are adjacent: their rate is
       computed once and their summed force is applied through one Jacobian product */
    const int *group = NULL;
    const double *gJ = NULL;
    double Gt[3], GK[9], GD[9];
    int gactive = 0;
    for (int c = 0; c < L[L_NCOMP]; c++) {
        const int *cm = K->comps + c * CW;
        double *o = out + cm[1];
        memset(o, 0, sizeof(double) * OUTW);
        if (cm[3] == 0) continue;
        const int *nd = K->nodes + K->laws[cm[2] * LW + 2] * NW;
        const int dim = nd[1];
        const double *z = V + nd[5], *Jz = nd[6] >= 0 ? JB + nd[6] : NULL;
        if (nd != group) {
            if (gactive) apply_coordinate(K, group, gJ, Gt, GK, GD, tau, rhs, A, v);
            group = nd, gJ = Jz, gactive = 0;
            memset(Gt, 0, sizeof(Gt)); memset(GK, 0, sizeof(GK)); memset(GD, 0, sizeof(GD));
            const int r0 = nd[8], r1 = nd[9], v0 = nd[10], v1 = nd[11];
            for (int r = 0; r < dim; r++) {
                double s = 0.0;
                if (Jz) {
                    for (int k = r0; k < r1; k++) s += Jz[r * N + k] * dq[k];
                    for (int k = v0; k < v1; k++) s += Jz[r * N + k] * v[k - nq];
                }
                zd[r] = s;
            }
        }
        if (dim == 1) { o[0] = z[0]; o[1] = zd[0]; }
        else {
            const double rr = sqrt(z[0] * z[0] + z[1] * z[1] + z[2] * z[2]);
            o[0] = rr;
            o[1] = rr > 1e-12 ? (z[0] * zd[0] + z[1] * zd[1] + z[2] * zd[2]) / rr : 0.0;
        }
        if (en[cm[0]] == 0.0 || !Jz) continue;
        memset(Ft, 0, sizeof(Ft));
        memset(Kz, 0, sizeof(Kz));
        memset(Dz, 0, sizeof(Dz));
        double energy = 0.0, power = 0.0;
        for (int l = cm[2]; l < cm[2] + cm[3]; l++) {
            const int *lw = K->laws + l * LW;
            int hz, hv;
            const double e = law_eval(lw, P, z, zd, dim, F, dFz, dFv, &hz, &hv);
            double p = 0.0;
            for (int r = 0; r < dim; r++) { Ft[r] += F[r]; p += F[r] * zd[r]; }
            for (int k = 0; k < dim * dim; k++) { Kz[k] += dFz[k]; Dz[k] += dFv[k]; }
            if (lw[0] == LAW_LINEAR_DAMPER) pdiss += p;
            energy += e;
            power += p;
        }
        stored += energy;
        double fmag = 0.0;
        for (int r = 0; r < dim; r++) fmag += Ft[r] * Ft[r];
        o[2] = dim == 1 ? Ft[0] : sqrt(fmag);
        o[3] = power;
        o[4] = energy;
        if (dim == 3) { o[5] = Ft[0]; o[6] = Ft[1]; o[7] = Ft[2]; }
        for (int r = 0; r < dim; r++) Gt[r] += Ft[r];
        for (int k = 0; k < dim * dim; k++) { GK[k] += Kz[k]; GD[k] += Dz[k]; }
        gactive = 1;
    }
    if (gactive) apply_coordinate(K, group, gJ, Gt, GK, GD, tau, rhs, A, v);
    /* kinetic energy of the virtual masses at this tick (before they advance) */
    double vkin = 0.0;
    for (int m = 0; m < L[L_NMASS]; m++) {
        const int *mr = K->masses + m * MW;
        for (int k = 0; k < mr[1]; k++) vkin += 0.5 * P[mr[5]] * v[mr[0] + k] * v[mr[0] + k];
    }
    E[E_STORED] = stored;
    E[E_VKIN] = vkin;
    E[E_PDISS] = pdiss;
    E[E_DISS] += pdiss * K->h;
    /* virtual DoFs: (M + h D + h^2 K) dv = h (Q - h K v) */
    if (nv > 0) {
        const double h = K->h;
        int beyond = 0;  /* the tick resolves the virtual motion when omega h <= 2 (h^2 g_i <= 4) */
        for (int m = 0; m < L[L_NMASS]; m++) {
            const int *mr = K->masses + m * MW;
            const double mass = P[mr[5]], limit = 4.0 / (h * h) * mass;  /* g_i m_i <= 4 m_i / h^2 */
            for (int k = 0; k < mr[1]; k++) {
                const int i = mr[0] + k;
                A[i * nv + i] += mass;
                beyond |= !(K->g[i] <= limit);
            }
        }
        if (beyond) return report_unstable(K, P, A, rhs);
        for (int i = 0; i < nv; i++) rhs[i] *= h;
        if (!chol_solve(A, rhs, nv)) {
            /* not positive definite (a negative tangent stiffness): explicit (symplectic) Euler on
               the masses, stable only when h d_i <= 2 as well */
            for (int m = 0; m < L[L_NMASS]; m++) {
                const int *mr = K->masses + m * MW;
                for (int k = 0; k < mr[1]; k++) beyond |= !(h * K->d[mr[0] + k] <= 2.0 * P[mr[5]]);
            }
            if (beyond) return report_unstable(K, P, A, rhs);
            for (int m = 0; m < L[L_NMASS]; m++) {
                const int *mr = K->masses + m * MW;
                for (int k = 0; k < mr[1]; k++) rhs[mr[0] + k] /= (P[mr[5]] > 0 ? P[mr[5]] : 1.0);
            }
        }
        for (int i = 0; i < nv; i++) {  /* never a non-finite state: the step is refused instead */
            const double vn = v[i] + rhs[i];
            if (!isfinite(vn) || !isfinite(x[i] + h * vn)) {
                report_unstable(K, P, A, rhs);
                rhs[i] = INFINITY;
                return 1;
            }
        }
        for (int i = 0; i < nv; i++) { v[i] += rhs[i]; x[i] += h * v[i]; }
    }
    return 0;
}

/* ------------------------------------------------------------------ Python methods */

typedef struct { Py_buffer buf, dq; } Views;

static int get_views(Kernel *K, PyObject *b, PyObject *d, Views *vw) {
    if (PyObject_GetBuffer(b, &vw->buf, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) return -1;
    if (vw->buf.len < (Py_ssize_t)(K->layout[L_SIZE] * sizeof(double))) {
        PyBuffer_Release(&vw->buf);
        PyErr_SetString(PyExc_ValueError, "context buffer too small");
        return -1;
    }
    if (PyObject_GetBuffer(d, &vw->dq, PyBUF_C_CONTIGUOUS) < 0) { PyBuffer_Release(&vw->buf); return -1; }
    if (vw->dq.len < (Py_ssize_t)(K->layout[L_NQ] * sizeof(double))) {
        PyBuffer_Release(&vw->buf); PyBuffer_Release(&vw->dq);
        PyErr_SetString(PyExc_ValueError, "dq has too few values");
        return -1;
    }
    return 0;
}

static void release(Views *vw) { PyBuffer_Release(&vw->buf); PyBuffer_Release(&vw->dq); }

/* A velocity argument the kernel can use as it is: a C-contiguous 1-D float64 buffer of exactly
 * n finite values. 0 and the view (to release) when it is; -1 otherwise, with no view held and no
 * Python error set (the caller says why, or converts). */
static int state_view(PyObject *o, Py_ssize_t n, Py_buffer *view) {
    if (PyObject_GetBuffer(o, view, PyBUF_FORMAT | PyBUF_C_CONTIGUOUS) < 0) { PyErr_Clear(); return -1; }
    const char *f = view->format;
    if (f && (f[0] == '<' || f[0] == '=' || f[0] == '@')) f++;  /* native little-endian doubles only */
    int ok = view->ndim == 1 && view->itemsize == (Py_ssize_t)sizeof(double) && f && f[0] == 'd' && f[1] == 0
             && view->shape[0] == n;
    const double *x = (const double *)view->buf;
    for (Py_ssize_t i = 0; ok && i < n; i++) ok = isfinite(x[i]);
    if (!ok) { PyBuffer_Release(view); return -1; }
    return 0;
}

/* 1 when the robot kinematics pinocchio wrote for this tick are finite (a NaN or inf in q shows
 * up in the Jacobian and the placements); they are read in place, so this costs no copy */
static int kinematics_finite(const Kernel *K) {
    const int nq = K->layout[L_NQ], nhost = K->layout[L_NHOST];
    int ok = 1;
    for (int i = 0; i < 6 * nq; i++) ok &= isfinite(K->J[i]);
    for (int k = 0; k < nhost; k++) {
        for (int i = 0; i < 9; i++) ok &= isfinite(K->host_R[k][i]);
        for (int i = 0; i < 3; i++) ok &= isfinite(K->host_t[k][i]);
    }
    return ok;
}

/* step(buf, t, dq) -> fired switch index, -1 after computing torques, -2 when t, dq or the
 * robot kinematics (from q) cannot be used as they are (not finite, dq not nq float64 values):
 * then the context is untouched, or -3 when the virtual step is beyond what the control period
 * can integrate (the masses are not advanced; see finish) */
static PyObject *Kernel_step(Kernel *K, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3) { PyErr_SetString(PyExc_TypeError, "step(buf, t, dq)"); return NULL; }
    const double t = PyFloat_AsDouble(args[1]);
    if (t == -1.0 && PyErr_Occurred()) { PyErr_Clear(); return PyLong_FromLong(-2); }
    if (!isfinite(t)) return PyLong_FromLong(-2);
    const Py_ssize_t nq = K->layout[L_NQ];
    Py_buffer dv, bv;
    if (nq > 0) {
        if (state_view(args[2], nq, &dv) < 0) return PyLong_FromLong(-2);
        if (!kinematics_finite(K)) { PyBuffer_Release(&dv); return PyLong_FromLong(-2); }
    } else if (PyObject_GetBuffer(args[2], &dv, PyBUF_C_CONTIGUOUS) < 0) {
        return NULL;
    }
    if (PyObject_GetBuffer(args[0], &bv, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) { PyBuffer_Release(&dv); return NULL; }
    if (bv.len < (Py_ssize_t)(K->layout[L_SIZE] * sizeof(double))) {
        PyBuffer_Release(&bv); PyBuffer_Release(&dv);
        PyErr_SetString(PyExc_ValueError, "context buffer too small");
        return NULL;
    }
    double *buf = (double *)bv.buf;
    const double *dq = (const double *)dv.buf;
    buf[K->layout[L_T]] = t;
    eval_nodes(K, buf, dq);
    int s = fired_switch(K, buf);
    if (s < 0) {
        if (finish(K, buf, dq)) s = -3;  /* beyond the integrable: the caller raises */
        else buf[K->layout[L_TLAST]] = t;
    }
    PyBuffer_Release(&bv); PyBuffer_Release(&dv);
    return PyLong_FromLong(s);
}

/* evaluate(buf, dq): node values only (after actions, at context creation) */
static PyObject *Kernel_evaluate(Kernel *K, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) { PyErr_SetString(PyExc_TypeError, "evaluate(buf, dq)"); return NULL; }
    Views vw;
    if (get_views(K, args[0], args[1], &vw) < 0) return NULL;
    eval_nodes(K, (double *)vw.buf.buf, (const double *)vw.dq.buf);
    release(&vw);
    Py_RETURN_NONE;
}

/* finish(buf, dq) -> 0, or 1 when the virtual step is beyond the integrable (not taken): forces,
 * torques, outputs and the virtual DoF update for this tick */
static PyObject *Kernel_finish(Kernel *K, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) { PyErr_SetString(PyExc_TypeError, "finish(buf, dq)"); return NULL; }
    Views vw;
    if (get_views(K, args[0], args[1], &vw) < 0) return NULL;
    double *buf = (double *)vw.buf.buf;
    const int bad = finish(K, buf, (const double *)vw.dq.buf);
    if (!bad) buf[K->layout[L_TLAST]] = buf[K->layout[L_T]];
    release(&vw);
    return PyLong_FromLong(bad);
}

/* stored_energy(buf) at the current node values */
static PyObject *Kernel_stored_energy(Kernel *K, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 1) { PyErr_SetString(PyExc_TypeError, "stored_energy(buf)"); return NULL; }
    Py_buffer view;
    if (PyObject_GetBuffer(args[0], &view, PyBUF_C_CONTIGUOUS) < 0) return NULL;
    if (view.len < (Py_ssize_t)(K->layout[L_SIZE] * sizeof(double))) {
        PyBuffer_Release(&view);
        PyErr_SetString(PyExc_ValueError, "context buffer too small");
        return NULL;
    }
    const double e = stored_energy(K, (double *)view.buf);
    PyBuffer_Release(&view);
    return PyFloat_FromDouble(e);
}

/* law(type, kdim, z, zdot, p0, p1, p2) -> (F, dF/dz, dF/dzdot, energy): the C laws, for tests */
static PyObject *kernel_law(PyObject *mod, PyObject *args) {
    int type, kdim;
    PyObject *zo, *zdo, *po;
    if (!PyArg_ParseTuple(args, "iiOOO", &type, &kdim, &zo, &zdo, &po)) return NULL;
    double z[3] = {0}, zd[3] = {0}, P[8] = {0};
    Py_ssize_t dim = PySequence_Length(zo), np_ = PySequence_Length(po);
    if (dim != 1 && dim != 3) { PyErr_SetString(PyExc_ValueError, "z has 1 or 3 values"); return NULL; }
    if (np_ > 8) { PyErr_SetString(PyExc_ValueError, "too many law parameters"); return NULL; }
    for (Py_ssize_t i = 0; i < dim; i++) {
        PyObject *a = PySequence_GetItem(zo, i), *b = PySequence_GetItem(zdo, i);
        z[i] = PyFloat_AsDouble(a); zd[i] = PyFloat_AsDouble(b);
        Py_XDECREF(a); Py_XDECREF(b);
    }
    for (Py_ssize_t i = 0; i < np_; i++) {
        PyObject *a = PySequence_GetItem(po, i);
        P[i] = PyFloat_AsDouble(a);
        Py_XDECREF(a);
    }
    if (PyErr_Occurred()) return NULL;
    /* parameters at slots: k (kdim values) at 0, then the rest */
    int lw[LW] = {type, 0, 0, (int)dim, kdim, 0, kdim, kdim + 1};
    if (type == LAW_TANH_SPRING) { lw[5] = 0; lw[6] = 1; }
    double F[3], dFz[9], dFv[9];
    int hz, hv;
    const double e = law_eval(lw, P, z, zd, (int)dim, F, dFz, dFv, &hz, &hv);
    PyObject *Fl = PyList_New(dim), *Kl = PyList_New(dim * dim), *Dl = PyList_New(dim * dim);
    for (Py_ssize_t i = 0; i < dim; i++) PyList_SET_ITEM(Fl, i, PyFloat_FromDouble(F[i]));
    for (Py_ssize_t i = 0; i < dim * dim; i++) {
        PyList_SET_ITEM(Kl, i, PyFloat_FromDouble(dFz[i]));
        PyList_SET_ITEM(Dl, i, PyFloat_FromDouble(dFv[i]));
    }
    return Py_BuildValue("(NNNd)", Fl, Kl, Dl, e);
}

static PyMethodDef Kernel_methods[] = {
    {"step", (PyCFunction)(void (*)(void))Kernel_step, METH_FASTCALL,
     "step(buf, t, dq) -> switch index, -1, or -2 for an input it cannot use"},
    {"evaluate", (PyCFunction)(void (*)(void))Kernel_evaluate, METH_FASTCALL, "evaluate(buf, dq)"},
    {"finish", (PyCFunction)(void (*)(void))Kernel_finish, METH_FASTCALL, "finish(buf, dq) -> 0, or 1 if unstable"},
    {"stored_energy", (PyCFunction)(void (*)(void))Kernel_stored_energy, METH_FASTCALL, "stored_energy(buf)"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "vmdsl._kernel.Kernel",
    .tp_basicsize = sizeof(Kernel),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "A lowered mechanism, evaluated once per control tick.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Kernel_init,
    .tp_dealloc = (destructor)Kernel_dealloc,
    .tp_methods = Kernel_methods,
};

/* ------------------------------------------------------------------ Gather: one log row per call */

/* Gather(sources, plan): sources is a sequence of float64 buffers that stay allocated (MuJoCo and
 * pinocchio views, a context buffer); plan is int32 rows (source, source offset, row offset, count),
 * source -1 meaning the time argument. run(row, t) copies every piece into the row. */
typedef struct {
    PyObject_HEAD
    int nsrc, nplan;
    double **src;
    Py_ssize_t *len;
    int *plan;
    PyObject *keep;
} Gather;

static void Gather_dealloc(Gather *self) {
    PyMem_Free(self->src); PyMem_Free(self->len); PyMem_Free(self->plan);
    Py_XDECREF(self->keep);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int Gather_init(Gather *self, PyObject *args, PyObject *kwds) {
    PyObject *sources, *plan;
    if (!PyArg_ParseTuple(args, "OO", &sources, &plan)) return -1;
    if (!PySequence_Check(sources)) { PyErr_SetString(PyExc_TypeError, "sources must be a sequence"); return -1; }
    self->nsrc = (int)PySequence_Length(sources);
    self->src = PyMem_Malloc(sizeof(double *) * (self->nsrc + 1));
    self->len = PyMem_Malloc(sizeof(Py_ssize_t) * (self->nsrc + 1));
    for (int i = 0; i < self->nsrc; i++) {
        PyObject *o = PySequence_GetItem(sources, i);
        Py_buffer view;
        if (!o || PyObject_GetBuffer(o, &view, PyBUF_C_CONTIGUOUS) < 0) { Py_XDECREF(o); return -1; }
        self->src[i] = (double *)view.buf;
        self->len[i] = view.len / (Py_ssize_t)sizeof(double);
        PyBuffer_Release(&view);
        Py_DECREF(o);
    }
    Py_ssize_t count;
    if (!(self->plan = copy_ints(plan, &count))) return -1;
    if (count % 4) { PyErr_SetString(PyExc_ValueError, "plan rows have 4 values"); return -1; }
    self->nplan = (int)(count / 4);
    for (int k = 0; k < self->nplan; k++) {
        const int *p = self->plan + 4 * k;
        if (p[0] < -1 || p[0] >= self->nsrc || p[2] < 0 || p[3] < 0 ||
            (p[0] >= 0 && (p[1] < 0 || p[1] + p[3] > self->len[p[0]]))) {
            PyErr_Format(PyExc_ValueError, "plan row %d is out of range", k);
            return -1;
        }
    }
    self->keep = Py_BuildValue("(O)", sources);
    return self->keep ? 0 : -1;
}

/* run(table, index, t): fill row `index` of a C-contiguous float64 table (rows x width), or,
 * with index -1, the buffer itself as one row */
static PyObject *Gather_run(Gather *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 3) { PyErr_SetString(PyExc_TypeError, "run(table, index, t)"); return NULL; }
    const long index = PyLong_AsLong(args[1]);
    if (index == -1 && PyErr_Occurred()) return NULL;
    const double t = PyFloat_AsDouble(args[2]);
    if (t == -1.0 && PyErr_Occurred()) return NULL;
    Py_buffer view;
    if (PyObject_GetBuffer(args[0], &view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_ND) < 0) return NULL;
    double *row = (double *)view.buf;
    Py_ssize_t n = view.len / (Py_ssize_t)sizeof(double);
    if (index >= 0) {
        if (view.ndim != 2 || index >= view.shape[0]) {
            PyBuffer_Release(&view);
            PyErr_SetString(PyExc_IndexError, "Gather.run: row index outside the table");
            return NULL;
        }
        n = view.shape[1];
        row += (Py_ssize_t)index * n;
    }
    for (int k = 0; k < self->nplan; k++) {
        const int *p = self->plan + 4 * k;
        if (p[2] + p[3] > n) { PyBuffer_Release(&view); PyErr_SetString(PyExc_ValueError, "row too short"); return NULL; }
        if (p[0] < 0) row[p[2]] = t;
        else memcpy(row + p[2], self->src[p[0]] + p[1], sizeof(double) * p[3]);
    }
    PyBuffer_Release(&view);
    Py_RETURN_NONE;
}

static PyMethodDef Gather_methods[] = {
    {"run", (PyCFunction)(void (*)(void))Gather_run, METH_FASTCALL, "run(table, index, t): fill one row"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject GatherType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "vmdsl._kernel.Gather",
    .tp_basicsize = sizeof(Gather),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Copies pieces of fixed buffers into a log row, in one call.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Gather_init,
    .tp_dealloc = (destructor)Gather_dealloc,
    .tp_methods = Gather_methods,
};

/* limit_torque(cmd, applied, tau_max, step_max) -> -1, or the index of a non-finite command.
 * applied <- applied + clip(clip(cmd, +-tau_max) - applied, +-step_max), in place: what a robot's
 * torque interface does to a command (magnitude limit, then rate limit per tick). */
static PyObject *kernel_limit_torque(PyObject *mod, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 4) { PyErr_SetString(PyExc_TypeError, "limit_torque(cmd, applied, tau_max, step_max)"); return NULL; }
    Py_buffer b[4];
    int got = 0;
    for (; got < 4; got++)
        if (PyObject_GetBuffer(args[got], &b[got], got == 1 ? PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE : PyBUF_C_CONTIGUOUS) < 0)
            break;
    PyObject *result = NULL;
    if (got == 4) {
        const Py_ssize_t n = b[1].len / (Py_ssize_t)sizeof(double);
        if (b[0].len / 8 < n || b[2].len / 8 < n || b[3].len / 8 < n) {
            PyErr_SetString(PyExc_ValueError, "limit_torque: arrays of different lengths");
        } else {
            const double *cmd = b[0].buf, *tmax = b[2].buf, *smax = b[3].buf;
            double *out = b[1].buf;
            long bad = -1;
            for (Py_ssize_t i = 0; i < n && bad < 0; i++)
                if (!isfinite(cmd[i])) bad = (long)i;
            for (Py_ssize_t i = 0; i < n && bad < 0; i++) {  /* all or nothing */
                double c = cmd[i];
                if (c > tmax[i]) c = tmax[i]; else if (c < -tmax[i]) c = -tmax[i];
                double d = c - out[i];
                if (d > smax[i]) d = smax[i]; else if (d < -smax[i]) d = -smax[i];
                out[i] += d;
            }
            result = PyLong_FromLong(bad);
        }
    }
    for (int i = 0; i < got; i++) PyBuffer_Release(&b[i]);
    return result;
}

/* out_of_range(q, dq, q_lower, q_upper, dq_max) -> -1, or the first joint outside (NaN counts) */
static PyObject *kernel_out_of_range(PyObject *mod, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 5) { PyErr_SetString(PyExc_TypeError, "out_of_range(q, dq, q_lower, q_upper, dq_max)"); return NULL; }
    Py_buffer b[5];
    int got = 0;
    for (; got < 5; got++)
        if (PyObject_GetBuffer(args[got], &b[got], PyBUF_C_CONTIGUOUS) < 0) break;
    PyObject *result = NULL;
    if (got == 5) {
        const Py_ssize_t n = b[0].len / (Py_ssize_t)sizeof(double);
        const double *q = b[0].buf, *dq = b[1].buf, *lo = b[2].buf, *hi = b[3].buf, *vm = b[4].buf;
        long bad = -1;
        for (Py_ssize_t i = 0; i < n && bad < 0; i++)
            if (!(lo[i] <= q[i] && q[i] <= hi[i] && -vm[i] <= dq[i] && dq[i] <= vm[i])) bad = (long)i;
        result = PyLong_FromLong(bad);
    }
    for (int i = 0; i < got; i++) PyBuffer_Release(&b[i]);
    return result;
}

/* accumulate(total, x): total += x elementwise (float64), cheaper than a numpy ufunc call */
static PyObject *kernel_accumulate(PyObject *mod, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) { PyErr_SetString(PyExc_TypeError, "accumulate(total, x)"); return NULL; }
    Py_buffer a, b;
    if (PyObject_GetBuffer(args[0], &a, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) return NULL;
    if (PyObject_GetBuffer(args[1], &b, PyBUF_C_CONTIGUOUS) < 0) { PyBuffer_Release(&a); return NULL; }
    if (b.len < a.len) {
        PyBuffer_Release(&a); PyBuffer_Release(&b);
        PyErr_SetString(PyExc_ValueError, "accumulate: x is shorter than total");
        return NULL;
    }
    double *t = a.buf;
    const double *x = b.buf;
    for (Py_ssize_t i = 0; i < a.len / (Py_ssize_t)sizeof(double); i++) t[i] += x[i];
    PyBuffer_Release(&a); PyBuffer_Release(&b);
    Py_RETURN_NONE;
}

static PyMethodDef module_methods[] = {
    {"accumulate", (PyCFunction)(void (*)(void))kernel_accumulate, METH_FASTCALL, "accumulate(total, x): total += x"},
    {"law", kernel_law, METH_VARARGS, "law(type, kdim, z, zdot, params) -> (F, dF/dz, dF/dzdot, energy)"},
    {"limit_torque", (PyCFunction)(void (*)(void))kernel_limit_torque, METH_FASTCALL,
     "limit_torque(cmd, applied, tau_max, step_max) -> -1 or the index of a non-finite command"},
    {"out_of_range", (PyCFunction)(void (*)(void))kernel_out_of_range, METH_FASTCALL,
     "out_of_range(q, dq, q_lower, q_upper, dq_max) -> -1 or the first joint out of range"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef kernel_module = {
    PyModuleDef_HEAD_INIT, "vmdsl._kernel", "vmdsl evaluation kernel", -1, module_methods,
};

PyMODINIT_FUNC PyInit__kernel(void) {
    if (PyType_Ready(&KernelType) < 0 || PyType_Ready(&GatherType) < 0) return NULL;
    PyObject *m = PyModule_Create(&kernel_module);
    if (!m) return NULL;
    Py_INCREF(&KernelType);
    if (PyModule_AddObject(m, "Kernel", (PyObject *)&KernelType) < 0) {
        Py_DECREF(&KernelType);
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&GatherType);
    if (PyModule_AddObject(m, "Gather", (PyObject *)&GatherType) < 0) {
        Py_DECREF(&GatherType);
        Py_DECREF(m);
        return NULL;
    }
    PyModule_AddIntConstant(m, "OP_LAST", OP_LAST);
    PyModule_AddIntConstant(m, "LAYOUT_COUNT", L_COUNT);
    return m;
}
