/*
 * vmdsl._food: the per-tick update of the cutting model (docs/food.md), the C twin of
 * vmdsl/food/reference.py (the tests compare the two to 1e-12).
 *
 * Cutter(...) keeps pointers to the food's grid arrays (owned by vmdsl.food.model.FoodState,
 * kept alive here) and updates them in place on every step (the fronts, stores and times; the
 * intervals, toughness and column extents are fixed: what it derives from them, at
 * construction, are each cell's intervals to look at and the box outside which no column is):
 *   step(points, velocities, normal, ref, dt, t) -> new severed columns
 *   set_edge(edge_local, points, velocities); step_rigid(rot, pos, twist, dt, t) -> new severed
 *   couple(model, data, ...); plant_steps(n): the plant's physics steps with the food, all in C
 * The wrench on the knife (force [N], torque about ref [N*m]) and the energy accumulators are
 * written to the `out` buffer given at construction.
 *
 * The plant coupling (vmdsl/sim/plant.py, docs/food.md "Coupling to the plant") reaches MuJoCo as
 * vmdsl/_batch.c does, without its structs: bind(path) looks up mj_step1, mj_step2 and
 * mj_objectVelocity in the libmujoco the mujoco package loaded, the model and data are opaque
 * addresses (MjModel._address), and the arrays a step reads or writes (the knife body's xmat and
 * xipos, its xfrc_applied, the wrist sensor's reading and window sum) are float64 views into
 * MuJoCo's data and the plant's, bound once.
 *
 * Grid: cell c = ix * ny + iy, x0 + ix * dx .. x0 + (ix + 1) * dx; each cell holds up to NI
 * material intervals [lo, hi] (sorted from the top down, empty ones have lo == hi) with a
 * toughness R each, the crack front zc, the initiation store S [J], the x where the front last
 * moved (xcut) and the time the column was severed (tsev, NaN until then).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <dlfcn.h>
#include <math.h>
#include <string.h>

#define NI 4
enum { OUT_F = 0, OUT_T = 3, OUT_FRACTURE = 6, OUT_FRICTION = 7, OUT_STORE = 8, OUT_REALIZED = 9,
       OUT_PREV_DT = 10, OUT_TIME = 11, OUT_SEV_LO = 14, OUT_SEV_HI = 15, OUT_SIZE = 16 };
enum { P_MU, P_PFLANK, P_V0, P_LINIT, P_DINIT, P_FILM, P_SIZE };

typedef struct {
    PyObject_HEAD
    int nx, ny, m;
    double x0, y0, dx, dy;
    double clear[5];  /* x below, x above, y below, y above, z above which no column is stepped [m] */
    double par[P_SIZE];
    double *lo, *hi, *R, *ztop, *zbot, *zc, *S, *xcut, *tsev, *out;
    unsigned char *nk;  /* intervals to look at in each cell: up to its last non-empty one */
    Py_buffer views[10], edge_views[3];
    int nviews, nedge_views;
    Py_ssize_t nedge;
    int new_severed;
    /* the plant coupling (couple): MuJoCo's model and data (kept alive here) and the views */
    PyObject *mj_model, *mj_data;
    const void *mjm;
    void *mjd;
    int body, objtype, mean;
    double dt;
    const double *xmat, *xipos, *user, *ft;
    double *xfrc, *window;
    Py_buffer plant_views[6];
    int nplant_views;
} Cutter;

typedef void (*mj_stage_fn)(const void *m, void *d);
typedef void (*mj_velocity_fn)(const void *m, const void *d, int objtype, int objid, double *res,
                               int flg_local);
static mj_stage_fn mj_step1_p, mj_step2_p;
static mj_velocity_fn mj_objectVelocity_p;

static double overlap(double lo, double hi, double a, double b) {
    const double top = hi < b ? hi : b;
    const double bot = lo > a ? lo : a;
    return top > bot ? top - bot : 0.0;
}

/* material length in [a, b] of cell c [m] */
static double material(const Cutter *g, int c, double a, double b) {
    double s = 0.0;
    for (int k = 0; k < g->nk[c]; k++) s += overlap(g->lo[c * NI + k], g->hi[c * NI + k], a, b);
    return s;
}

/* fracture energy per unit width to move the front from b down to a [J/m] */
static double fracture_energy(const Cutter *g, int c, double a, double b) {
    double s = 0.0;
    for (int k = 0; k < g->nk[c]; k++) s += g->R[c * NI + k] * overlap(g->lo[c * NI + k], g->hi[c * NI + k], a, b);
    return s;
}

/* the front after spending energy e per unit width [J/m] from z down through the intervals
   k0.. (all of them from k0 = 0; one when only_one); *left: what could not be spent [J/m] */
static double descend(const Cutter *g, int c, double z, double e, int k0, int only_one, double *left) {
    for (int k = k0; k < g->nk[c]; k++) {
        const double lo = g->lo[c * NI + k], hi = g->hi[c * NI + k], r = g->R[c * NI + k];
        const double top = hi < z ? hi : z;
        if (top <= lo) continue;
        const double cost = r * (top - lo);
        if (e < cost) { *left = 0.0; return top - e / r; }
        e -= cost;
        z = lo;
        if (only_one) break;
    }
    *left = e;
    return z;
}

static inline void add_force(Cutter *g, const double f[3], const double p[3], const double ref[3]) {
    double *out = g->out;
    const double rx = p[0] - ref[0], ry = p[1] - ref[1], rz = p[2] - ref[2];
    out[OUT_F + 0] += f[0];
    out[OUT_F + 1] += f[1];
    out[OUT_F + 2] += f[2];
    out[OUT_T + 0] += ry * f[2] - rz * f[1];
    out[OUT_T + 1] += rz * f[0] - rx * f[2];
    out[OUT_T + 2] += rx * f[1] - ry * f[0];
}

/* one column (ix, iy) under the edge point p moving at v; nrm: the edge's in-plane normal
   (away from the spine), b: the blade plane's normal, dl: edge length over the column [m] */
static void column(Cutter *g, int ix, int iy, const double p[3], const double v[3],
                   const double nrm[3], const double b[3], double dl, double dt, double t,
                   const double ref[3]) {
    const int ny = g->ny;
    int j0 = ix - g->m, j1 = ix + g->m;
    if (j0 < 0) j0 = 0;
    if (j1 > g->nx - 1) j1 = g->nx - 1;
    int c = -1;
    for (int j = j0; j <= j1; j++) {  /* the deepest crack within the capture window */
        const int q = j * ny + iy;
        if (g->zc[q] < g->ztop[q] && (c < 0 || g->zc[q] < g->zc[c])) c = q;
    }
    if (c < 0) {
        c = ix * ny + iy;
        if (!(g->ztop[c] > g->zbot[c])) return;
    }
    const double z = p[2];
    if (z >= g->ztop[c]) return;
    const double vb = v[0] * b[0] + v[1] * b[1] + v[2] * b[2];
    const double vip[3] = {v[0] - vb * b[0], v[1] - vb * b[1], v[2] - vb * b[2]};
    const double vp = sqrt(vip[0] * vip[0] + vip[1] * vip[1] + vip[2] * vip[2]);
    const double vn = vip[0] * nrm[0] + vip[1] * nrm[1] + vip[2] * nrm[2];
    const double dy = g->dy, v0 = g->par[P_V0];
    double *out = g->out;
    double slip = -1.0;  /* tanh(vp / v0), once needed */

    /* flank friction on the wetted blade above the edge (both sides) */
    const double wet = material(g, c, z, g->ztop[c]);
    if (wet > 0.0 && vp > 0.0) {
        slip = tanh(vp / v0);
        const double ff = g->par[P_MU] * g->par[P_PFLANK] * 2.0 * wet * dy * slip;
        const double s = -ff / vp;
        const double f[3] = {s * vip[0], s * vip[1], s * vip[2]};
        add_force(g, f, p, ref);
        out[OUT_FRICTION] += ff * vp * dt;
    }
    const double front = g->zc[c];
    if (!(z < front)) return;
    int inside = -1;
    for (int k = 0; k < g->nk[c]; k++)
        if (g->lo[c * NI + k] < front && front < g->hi[c * NI + k]) { inside = k; break; }
    if (inside >= 0) {  /* a running crack: the fracture force, slice/push scaled, smoothed */
        if (vn > 0.0 && vp > 0.0) {
            const double emax = fracture_energy(g, c, z, front) * dy;
            if (slip < 0.0) slip = tanh(vp / v0);
            double w = g->R[c * NI + inside] * dl * vn * slip * dt;
            if (w > emax) w = emax;
            if (w > 0.0) {
                double left;
                g->zc[c] = descend(g, c, front, w / dy, 0, 0, &left);
                g->xcut[c] = p[0];
                const double s = -w / (vp * dt) / vp;
                const double f[3] = {s * vip[0], s * vip[1], s * vip[2]};
                add_force(g, f, p, ref);
                out[OUT_FRACTURE] += w - left * dy;
                out[OUT_STORE] += left * dy;
                g->S[c] += left * dy;
            }
        }
    } else {  /* no crack in the material below the front yet: the initiation penalty */
        int ks = -1;
        for (int k = 0; k < g->nk[c]; k++) {
            const double lo = g->lo[c * NI + k], hi = g->hi[c * NI + k];
            if (hi > lo && hi <= front) { ks = k; break; }
        }
        if (ks < 0) return;
        const double surf = g->hi[c * NI + ks];
        if (!(z < surf)) return;
        const double pen = surf - z;
        /* the stiffness that stores R * l0 per unit width at the depth d (both at most half the
           layer: a 0.5 mm tube wall starts its crack before the blade reaches the board) */
        const double lseg = g->hi[c * NI + ks] - g->lo[c * NI + ks];
        const double l0 = g->par[P_LINIT] < 0.5 * lseg ? g->par[P_LINIT] : 0.5 * lseg;
        const double d = g->par[P_DINIT] < 0.5 * lseg ? g->par[P_DINIT] : 0.5 * lseg;
        /* it resists indentation only (a crushing, not a spring: it never pushes back), so its
           work is never negative, also when MuJoCo's next velocity differs from v */
        if (!(vn > 0.0)) return;
        /* at most what the store still needs to open the crack this step: a penalty far past its
           depth (a thin layer's stiffness grows as 1/l) must not kick the knife for one step */
        const double need = g->R[c * NI + ks] * dy * l0 - g->S[c];
        double push = 2.0 * g->R[c * NI + ks] * l0 / (d * d) * pen * dy * tanh(vn / v0);
        if (push * vn * dt > need) push = need > 0.0 ? need / (vn * dt) : 0.0;
        const double w = push * vn * dt;  /* work into the food this step [J] */
        const double f[3] = {-push * nrm[0], -push * nrm[1], -push * nrm[2]};
        add_force(g, f, p, ref);
        g->S[c] += w;
        out[OUT_STORE] += w;
        if (g->S[c] >= g->R[c * NI + ks] * dy * l0) {  /* initiation: the store opens the crack */
            double left;
            const double stored = g->S[c];
            g->zc[c] = descend(g, c, surf, stored / dy, ks, 1, &left);
            g->xcut[c] = p[0];
            g->S[c] = left * dy;
            out[OUT_FRACTURE] += stored - left * dy;
            out[OUT_STORE] -= stored - left * dy;
        }
    }
    if (isnan(g->tsev[c]) && g->zc[c] <= g->zbot[c] + g->par[P_FILM]) {
        g->tsev[c] = t;
        const double ixc = (double)(c / ny);  /* the x range of this step's severed columns */
        if (g->new_severed == 0 || ixc < g->out[OUT_SEV_LO]) g->out[OUT_SEV_LO] = ixc;
        if (g->new_severed == 0 || ixc > g->out[OUT_SEV_HI]) g->out[OUT_SEV_HI] = ixc;
        g->new_severed++;
    }
}

/* the edge polyline (n points, heel to tip) rasterized onto the grid's columns */
static void edge(Cutter *g, const double *P, const double *V, Py_ssize_t n, const double b[3],
                 const double ref[3], double dt, double t) {
    for (int i = 0; i < OUT_T + 3; i++) g->out[i] = 0.0;
    g->new_severed = 0;
    const double dy = g->dy, y0 = g->y0;
    for (Py_ssize_t i = 0; i + 1 < n; i++) {
        const double *pa = P + 3 * i, *pb = P + 3 * i + 3, *va = V + 3 * i, *vb = V + 3 * i + 3;
        const double sy = pb[1] - pa[1];
        if (sy == 0.0) continue;
        /* a segment clear of the grid (by a cell in x and y, or above every column) has no
           column to step: skipped before the divisions below (the same result, cheaper) */
        const double *clear = g->clear;
        if ((pa[0] < clear[0] && pb[0] < clear[0]) || (pa[0] > clear[1] && pb[0] > clear[1]) ||
            (pa[1] < clear[2] && pb[1] < clear[2]) || (pa[1] > clear[3] && pb[1] > clear[3]) ||
            (pa[2] > clear[4] && pb[2] > clear[4]))
            continue;
        const double ya = sy > 0 ? pa[1] : pb[1], yb = sy > 0 ? pb[1] : pa[1];
        int i0 = (int)ceil((ya - y0) / dy - 0.5), i1 = (int)ceil((yb - y0) / dy - 0.5) - 1;
        if (i0 < 0) i0 = 0;
        if (i1 > g->ny - 1) i1 = g->ny - 1;
        if (i0 > i1) continue;
        double s[3] = {pb[0] - pa[0], sy, pb[2] - pa[2]};
        const double sb = s[0] * b[0] + s[1] * b[1] + s[2] * b[2];
        double tip[3] = {s[0] - sb * b[0], s[1] - sb * b[1], s[2] - sb * b[2]};
        const double tl = sqrt(tip[0] * tip[0] + tip[1] * tip[1] + tip[2] * tip[2]);
        if (tl == 0.0) continue;
        tip[0] /= tl; tip[1] /= tl; tip[2] /= tl;
        double nrm[3] = {b[1] * tip[2] - b[2] * tip[1], b[2] * tip[0] - b[0] * tip[2],
                         b[0] * tip[1] - b[1] * tip[0]};
        if (nrm[2] > 0.0) { nrm[0] = -nrm[0]; nrm[1] = -nrm[1]; nrm[2] = -nrm[2]; }
        const double dl = dy * sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]) / fabs(sy);
        for (int iy = i0; iy <= i1; iy++) {
            const double yc = y0 + (iy + 0.5) * dy;
            const double u = (yc - pa[1]) / sy;
            const double p[3] = {pa[0] + u * s[0], yc, pa[2] + u * s[2]};
            const double ix_f = (p[0] - g->x0) / g->dx;  /* its floor is the column (no call) */
            if (!(ix_f >= 0.0 && ix_f < (double)g->nx)) continue;
            const double v[3] = {va[0] + u * (vb[0] - va[0]), va[1] + u * (vb[1] - va[1]),
                                 va[2] + u * (vb[2] - va[2])};
            column(g, (int)ix_f, iy, p, v, nrm, b, dl, dt, t, ref);
        }
    }
}

static int get_doubles(Cutter *self, PyObject *obj, Py_ssize_t want, double **ptr, const char *name) {
    Py_buffer *view = &self->views[self->nviews];
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0) return -1;
    self->nviews++;
    if (view->itemsize != 8 || view->format == NULL || strcmp(view->format, "d") != 0 ||
        view->len != want * 8) {
        PyErr_Format(PyExc_ValueError, "Cutter: %s must be %zd contiguous float64", name, want);
        return -1;
    }
    *ptr = (double *)view->buf;
    return 0;
}

static void Cutter_dealloc(Cutter *self) {
    for (int i = 0; i < self->nviews; i++) PyBuffer_Release(&self->views[i]);
    for (int i = 0; i < self->nedge_views; i++) PyBuffer_Release(&self->edge_views[i]);
    PyMem_Free(self->nk);
    for (int i = 0; i < self->nplant_views; i++) PyBuffer_Release(&self->plant_views[i]);
    Py_XDECREF(self->mj_model);
    Py_XDECREF(self->mj_data);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* Cutter(dims(nx, ny, m), geom(x0, y0, dx, dy), params(mu, p_flank, v0, l_init, d_init, film),
          lo, hi, R, ztop, zbot, zc, S, xcut, tsev, out) */
static int Cutter_init(Cutter *self, PyObject *args, PyObject *kwds) {
    PyObject *bufs[10];
    if (!PyArg_ParseTuple(args, "(iii)(dddd)(dddddd)OOOOOOOOOO", &self->nx, &self->ny, &self->m,
                          &self->x0, &self->y0, &self->dx, &self->dy, &self->par[0], &self->par[1],
                          &self->par[2], &self->par[3], &self->par[4], &self->par[5], &bufs[0],
                          &bufs[1], &bufs[2], &bufs[3], &bufs[4], &bufs[5], &bufs[6], &bufs[7],
                          &bufs[8], &bufs[9]))
        return -1;
    if (self->nviews) { PyErr_SetString(PyExc_RuntimeError, "Cutter already initialized"); return -1; }
    const Py_ssize_t cells = (Py_ssize_t)self->nx * self->ny;
    double **ptrs[10] = {&self->lo, &self->hi, &self->R, &self->ztop, &self->zbot, &self->zc,
                         &self->S, &self->xcut, &self->tsev, &self->out};
    const Py_ssize_t sizes[10] = {cells * NI, cells * NI, cells * NI, cells, cells, cells, cells,
                                  cells, cells, OUT_SIZE};
    const char *names[10] = {"lo", "hi", "R", "ztop", "zbot", "zc", "S", "xcut", "tsev", "out"};
    for (int i = 0; i < 10; i++)
        if (get_doubles(self, bufs[i], sizes[i], ptrs[i], names[i]) < 0) return -1;
    /* the intervals and the columns' tops are fixed (only the fronts move): an empty interval
       (lo == hi) adds nothing to any sum and stops no search, so those after a cell's last
       non-empty one are left out of its loops */
    self->nk = PyMem_Malloc(cells);
    if (!self->nk) { PyErr_NoMemory(); return -1; }
    for (Py_ssize_t c = 0; c < cells; c++) {
        self->nk[c] = 0;
        for (int k = 0; k < NI; k++)
            if (self->hi[c * NI + k] > self->lo[c * NI + k]) self->nk[c] = (unsigned char)(k + 1);
    }
    double top = -INFINITY;
    for (Py_ssize_t c = 0; c < cells; c++)
        if (self->ztop[c] > top) top = self->ztop[c];
    const double clear[5] = {self->x0 - self->dx, self->x0 + (self->nx + 1) * self->dx, self->y0 - self->dy,
                             self->y0 + (self->ny + 1) * self->dy, top + 1e-6};
    memcpy(self->clear, clear, sizeof clear);
    return 0;
}

static int read_vec(PyObject *obj, double *dst, Py_ssize_t want, const char *name) {
    Py_buffer view;
    if (PyObject_GetBuffer(obj, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    const int ok = view.itemsize == 8 && view.format && strcmp(view.format, "d") == 0 && view.len == want * 8;
    if (ok) memcpy(dst, view.buf, want * 8);
    PyBuffer_Release(&view);
    if (!ok) { PyErr_Format(PyExc_ValueError, "%s must be %zd float64", name, want); return -1; }
    return 0;
}

/* step(points (n, 3), velocities (n, 3), normal (3,), ref (3,), dt, t) -> int */
static PyObject *Cutter_step(Cutter *self, PyObject *args) {
    PyObject *po, *vo, *bo, *ro;
    double dt, t;
    if (!PyArg_ParseTuple(args, "OOOOdd", &po, &vo, &bo, &ro, &dt, &t)) return NULL;
    double b[3], ref[3];
    if (read_vec(bo, b, 3, "normal") < 0 || read_vec(ro, ref, 3, "ref") < 0) return NULL;
    Py_buffer pv, vv;
    if (PyObject_GetBuffer(po, &pv, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (PyObject_GetBuffer(vo, &vv, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) { PyBuffer_Release(&pv); return NULL; }
    PyObject *res = NULL;
    if (pv.itemsize != 8 || strcmp(pv.format, "d") != 0 || vv.itemsize != 8 || strcmp(vv.format, "d") != 0 ||
        pv.len != vv.len || pv.len % 24 != 0) {
        PyErr_SetString(PyExc_ValueError, "points and velocities must be (n, 3) float64 of one shape");
    } else {
        self->out[OUT_PREV_DT] = 0.0;  /* no realized-work tracking through the general entry */
        edge(self, (const double *)pv.buf, (const double *)vv.buf, pv.len / 24, b, ref, dt, t);
        res = PyLong_FromLong(self->new_severed);
    }
    PyBuffer_Release(&pv);
    PyBuffer_Release(&vv);
    return res;
}

/* set_edge(edge_local (n, 3), points (n, 3), velocities (n, 3)): the edge in the knife body's
   frame and the scratch arrays step_rigid writes the world edge into (kept alive here) */
static PyObject *Cutter_set_edge(Cutter *self, PyObject *args) {
    PyObject *eo, *Po, *Vo;
    if (!PyArg_ParseTuple(args, "OOO", &eo, &Po, &Vo)) return NULL;
    if (self->nedge_views) {
        for (int i = 0; i < 3; i++) PyBuffer_Release(&self->edge_views[i]);
        self->nedge_views = 0;
        self->nedge = 0;
    }
    PyObject *objs[3] = {eo, Po, Vo};
    for (int i = 0; i < 3; i++) {
        Py_buffer *v = &self->edge_views[i];
        if (PyObject_GetBuffer(objs[i], v, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0) return NULL;
        self->nedge_views++;
        if (v->itemsize != 8 || strcmp(v->format, "d") != 0 || v->len % 24 != 0 || v->len < 48 ||
            v->len != self->edge_views[0].len) {
            PyErr_SetString(PyExc_ValueError, "edge_local, points and velocities must be (n, 3) float64, n >= 2");
            return NULL;
        }
    }
    self->nedge = self->edge_views[0].len / 24;
    Py_RETURN_NONE;
}

/* the world edge of the rigid knife at pose (R, pos) moving with twist tw, stepped through the
   food; the realized work of the last wrench booked first */
static void rigid(Cutter *self, const double R[9], const double pos[3], const double tw[6], double dt,
                  double t) {
    const double *w = tw, *v = tw + 3;
    double *out = self->out;
    if (out[OUT_PREV_DT] > 0.0)  /* the last wrench (about the body origin, body-fixed during the
                                    step) against the twist the step integrated */
        out[OUT_REALIZED] -= (out[0] * v[0] + out[1] * v[1] + out[2] * v[2] + out[3] * w[0] +
                              out[4] * w[1] + out[5] * w[2]) * out[OUT_PREV_DT];
    const Py_ssize_t n = self->nedge;
    const double *e = (const double *)self->edge_views[0].buf;
    double *P = (double *)self->edge_views[1].buf, *V = (double *)self->edge_views[2].buf;
    for (Py_ssize_t i = 0; i < n; i++) {
        const double *ei = e + 3 * i;
        double r[3];
        for (int a = 0; a < 3; a++) r[a] = R[3 * a] * ei[0] + R[3 * a + 1] * ei[1] + R[3 * a + 2] * ei[2];
        for (int a = 0; a < 3; a++) P[3 * i + a] = pos[a] + r[a];
        V[3 * i + 0] = v[0] + (w[1] * r[2] - w[2] * r[1]);
        V[3 * i + 1] = v[1] + (w[2] * r[0] - w[0] * r[2]);
        V[3 * i + 2] = v[2] + (w[0] * r[1] - w[1] * r[0]);
    }
    const double b[3] = {R[0], R[3], R[6]};
    edge(self, P, V, n, b, pos, dt, t);
    out[OUT_PREV_DT] = dt;
}

/* step_rigid(rot (9,) row-major body->world, pos (3,), twist (6,) = angular [rad/s] then
   linear [m/s] velocity of the body origin, world axes (MuJoCo's mj_objectVelocity layout),
   dt, t) -> int; the blade normal is the body's x axis, the torque is about pos */
static PyObject *Cutter_step_rigid(Cutter *self, PyObject *args) {
    PyObject *Ro, *po, *to;
    double dt, t;
    if (!PyArg_ParseTuple(args, "OOOdd", &Ro, &po, &to, &dt, &t)) return NULL;
    if (!self->nedge) { PyErr_SetString(PyExc_RuntimeError, "step_rigid before set_edge"); return NULL; }
    double R[9], pos[3], tw[6];
    if (read_vec(Ro, R, 9, "rot") < 0 || read_vec(po, pos, 3, "pos") < 0 || read_vec(to, tw, 6, "twist") < 0)
        return NULL;
    rigid(self, R, pos, tw, dt, t);
    return PyLong_FromLong(self->new_severed);
}

/* bind(path): MuJoCo's functions for plant_steps, from the library at path (the one the mujoco
   package loaded) */
static PyObject *food_bind(PyObject *mod, PyObject *args) {
    const char *path;
    if (!PyArg_ParseTuple(args, "s", &path)) return NULL;
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { PyErr_Format(PyExc_OSError, "cannot open %s: %s", path, dlerror()); return NULL; }
    mj_stage_fn step1 = (mj_stage_fn)dlsym(lib, "mj_step1"), step2 = (mj_stage_fn)dlsym(lib, "mj_step2");
    mj_velocity_fn velocity = (mj_velocity_fn)dlsym(lib, "mj_objectVelocity");
    if (!step1 || !step2 || !velocity) {
        PyErr_Format(PyExc_OSError, "%s lacks mj_step1, mj_step2 or mj_objectVelocity", path);
        return NULL;
    }
    mj_step1_p = step1;
    mj_step2_p = step2;
    mj_objectVelocity_p = velocity;
    Py_RETURN_NONE;
}

static int plant_view(Cutter *self, PyObject *obj, int writable, Py_ssize_t want, double **ptr, const char *name) {
    Py_buffer *view = &self->plant_views[self->nplant_views];
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    self->nplant_views++;
    if (view->itemsize != 8 || view->format == NULL || strcmp(view->format, "d") != 0 || view->len != want * 8) {
        PyErr_Format(PyExc_ValueError, "couple: %s must be %zd contiguous float64", name, want);
        return -1;
    }
    *ptr = (double *)view->buf;
    return 0;
}

/* couple(model, data, body, objtype, dt, xmat (9,), xipos (3,), xfrc (6,), user (6,), window (6,),
          ft (6,), mean): the knife body (its mjtObj type for mj_objectVelocity, MuJoCo's
          physics step dt [s]) and the views plant_steps reads and writes: the body's pose,
          its xfrc_applied row, the user's wrench on it, the wrist sensor's window sum and reading
          (added to the sum after each step when mean) */
static PyObject *Cutter_couple(Cutter *self, PyObject *args) {
    PyObject *mo, *dobj, *bufs[6];
    int body, objtype, mean;
    double dt;
    if (!PyArg_ParseTuple(args, "OOiidOOOOOOp", &mo, &dobj, &body, &objtype, &dt, &bufs[0], &bufs[1],
                          &bufs[2], &bufs[3], &bufs[4], &bufs[5], &mean))
        return NULL;
    if (!mj_step1_p) { PyErr_SetString(PyExc_RuntimeError, "couple: bind() MuJoCo first"); return NULL; }
    if (!self->nedge) { PyErr_SetString(PyExc_RuntimeError, "couple before set_edge"); return NULL; }
    if (self->mj_model) { PyErr_SetString(PyExc_RuntimeError, "Cutter already coupled"); return NULL; }
    if (!(dt > 0.0 && dt <= 0.01)) { PyErr_SetString(PyExc_ValueError, "couple: dt must be in (0, 0.01] s"); return NULL; }
    PyObject *ma = PyObject_GetAttrString(mo, "_address"), *da = PyObject_GetAttrString(dobj, "_address");
    void *m = ma ? PyLong_AsVoidPtr(ma) : NULL, *d = da ? PyLong_AsVoidPtr(da) : NULL;
    Py_XDECREF(ma);
    Py_XDECREF(da);
    if (PyErr_Occurred()) return NULL;
    if (!m || !d) { PyErr_SetString(PyExc_ValueError, "couple: null MuJoCo model or data"); return NULL; }
    double *xmat, *xipos, *user, *ft;
    if (plant_view(self, bufs[0], 0, 9, &xmat, "xmat") < 0 || plant_view(self, bufs[1], 0, 3, &xipos, "xipos") < 0 ||
        plant_view(self, bufs[2], 1, 6, &self->xfrc, "xfrc") < 0 || plant_view(self, bufs[3], 0, 6, &user, "user") < 0 ||
        plant_view(self, bufs[4], 1, 6, &self->window, "window") < 0 || plant_view(self, bufs[5], 0, 6, &ft, "ft") < 0) {
        for (int i = 0; i < self->nplant_views; i++) PyBuffer_Release(&self->plant_views[i]);
        self->nplant_views = 0;
        return NULL;
    }
    self->xmat = xmat;
    self->xipos = xipos;
    self->user = user;
    self->ft = ft;
    Py_INCREF(mo);
    Py_INCREF(dobj);
    self->mj_model = mo;
    self->mj_data = dobj;
    self->mjm = m;
    self->mjd = d;
    self->body = body;
    self->objtype = objtype;
    self->dt = dt;
    self->mean = mean;
    Py_RETURN_NONE;
}

/* plant_steps(n) -> 0 when the n physics steps are done with no column severed, else the number
   of steps done, the last of which severed columns (the caller looks at them and goes on). One
   step, as vmdsl/sim/plant.py's Python path does it: mj_step1 (position and velocity stages),
   the knife body's twist at its centre of mass, the food's step at t += dt, xfrc_applied = the
   user's wrench + the food's, mj_step2 (the wrist sensor feels it), the sensor's window sum. */
static PyObject *Cutter_plant_steps(Cutter *self, PyObject *arg) {
    const long n = PyLong_AsLong(arg);
    if (n == -1 && PyErr_Occurred()) return NULL;
    if (!self->mj_model) { PyErr_SetString(PyExc_RuntimeError, "plant_steps before couple"); return NULL; }
    double *out = self->out;
    for (long i = 1; i <= n; i++) {
        mj_step1_p(self->mjm, self->mjd);
        double tw[6];
        mj_objectVelocity_p(self->mjm, self->mjd, self->objtype, self->body, tw, 0);
        out[OUT_TIME] += self->dt;
        rigid(self, self->xmat, self->xipos, tw, self->dt, out[OUT_TIME]);
        for (int k = 0; k < 6; k++) self->xfrc[k] = self->user[k] + out[k];
        mj_step2_p(self->mjm, self->mjd);
        if (self->mean)
            for (int k = 0; k < 6; k++) self->window[k] += self->ft[k];
        if (self->new_severed) return PyLong_FromLong(i);
    }
    return PyLong_FromLong(0);
}

static PyMethodDef Cutter_methods[] = {
    {"step", (PyCFunction)Cutter_step, METH_VARARGS, "step(points, velocities, normal, ref, dt, t) -> new severed columns"},
    {"set_edge", (PyCFunction)Cutter_set_edge, METH_VARARGS, "set_edge(edge_local, points, velocities)"},
    {"step_rigid", (PyCFunction)Cutter_step_rigid, METH_VARARGS,
     "step_rigid(rot, pos, twist, dt, t) -> new severed columns"},
    {"couple", (PyCFunction)Cutter_couple, METH_VARARGS,
     "couple(model, data, body, objtype, dt, xmat, xipos, xfrc, user, window, ft, mean)"},
    {"plant_steps", (PyCFunction)Cutter_plant_steps, METH_O,
     "plant_steps(n) -> 0 (all done, nothing severed) or the steps done up to one that severed columns"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject CutterType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "vmdsl._food.Cutter",
    .tp_basicsize = sizeof(Cutter),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The cutting model's per-tick update on a food grid (see vmdsl/food/model.py).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Cutter_init,
    .tp_dealloc = (destructor)Cutter_dealloc,
    .tp_methods = Cutter_methods,
};

static PyMethodDef food_methods[] = {
    {"bind", food_bind, METH_VARARGS, "bind(path): mj_step1, mj_step2 and mj_objectVelocity of the libmujoco at path"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef food_module = {PyModuleDef_HEAD_INIT, "_food", "Cutting model kernel.", -1, food_methods};

PyMODINIT_FUNC PyInit__food(void) {
    if (PyType_Ready(&CutterType) < 0) return NULL;
    PyObject *mod = PyModule_Create(&food_module);
    if (!mod) return NULL;
    Py_INCREF(&CutterType);
    if (PyModule_AddObject(mod, "Cutter", (PyObject *)&CutterType) < 0) {
        Py_DECREF(&CutterType);
        Py_DECREF(mod);
        return NULL;
    }
    PyModule_AddIntConstant(mod, "NI", NI);
    return mod;
}
