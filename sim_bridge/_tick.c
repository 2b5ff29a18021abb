/* Compiled twins of the simulator's per-tick arithmetic (sim_bridge.pipeline, sim_bridge.readout).
 *
 * Each 1 ms tick of Fr3Sim spent about twice as long in numpy calls on 7-element arrays as in
 * mj_step itself. These two objects do the same arithmetic in C, in the same order, so that their
 * results are bit-identical to the Python reference implementations (test/test_sim_kernels.py
 * checks that). They hold no state of their own: every buffer they read or write belongs to the
 * Python side (MuJoCo's mjData views, the sensor's memory), is taken once at construction, and stays
 * valid for the object's life, so snapshot/restore and the Python code keep working on it.
 *
 * Build with -ffp-contract=off: a fused multiply-add would change the last bit of the filters.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define NJ 7

typedef struct {
    Py_buffer view;
    int held;
} Held;

/* Take a C-contiguous buffer of 8-byte items ('d' for float64, 'l'/'q' for int64) of at least n items. */
static int take(PyObject *obj, Held *h, const char *name, char kind, Py_ssize_t n)
{
    if (PyObject_GetBuffer(obj, &h->view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0)
        return -1;
    h->held = 1;
    const char *f = h->view.format ? h->view.format : "B";
    if (*f == '<' || *f == '=' || *f == '@') f++;
    int ok = h->view.itemsize == 8 && (kind == 'd' ? (*f == 'd') : (*f == 'l' || *f == 'q'));
    if (!ok || h->view.len / 8 < n) {
        PyErr_Format(PyExc_ValueError, "%s: need a contiguous %s array of at least %zd items", name,
                     kind == 'd' ? "float64" : "int64", n);
        return -1;
    }
    return 0;
}

static void release(Held *h)
{
    if (h->held) {
        PyBuffer_Release(&h->view);
        h->held = 0;
    }
}

#define F64(h) ((double *)(h).view.buf)
#define I64(h) ((int64_t *)(h).view.buf)

/* ------------------------------------------------------------------ PipelineKernel */

typedef struct {
    PyObject_HEAD
    Held last, tmp, ring, slot;
    Py_ssize_t delay;
    int lowpass, rate_limit;
    double gain, max_delta, threshold;
} Pipeline;

static void Pipeline_dealloc(Pipeline *self)
{
    release(&self->last);
    release(&self->tmp);
    release(&self->ring);
    release(&self->slot);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int Pipeline_init(Pipeline *self, PyObject *args, PyObject *kwds)
{
    PyObject *last, *tmp, *ring, *slot;
    if (!PyArg_ParseTuple(args, "OOOOdppdd", &last, &tmp, &ring, &slot, &self->gain, &self->lowpass,
                          &self->rate_limit, &self->max_delta, &self->threshold))
        return -1;
    if (take(last, &self->last, "last", 'd', NJ) || take(tmp, &self->tmp, "tmp", 'd', NJ) ||
        take(ring, &self->ring, "ring", 'd', 0) || take(slot, &self->slot, "slot", 'i', 1))
        return -1;
    self->delay = self->ring.view.len / 8 / NJ;
    return 0;
}

/* process(cmd) -> bool: TorquePipeline.process, see pipeline.py for the model. */
static PyObject *Pipeline_process(Pipeline *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 1) {
        PyErr_SetString(PyExc_TypeError, "process(cmd) takes one array");
        return NULL;
    }
    Held cmd_buf = {0};
    if (take(args[0], &cmd_buf, "cmd", 'd', NJ)) {
        release(&cmd_buf);
        return NULL;
    }
    const double *cmd = F64(cmd_buf);
    double *t = F64(self->tmp), *last = F64(self->last);
    int i;
    if (self->delay) {
        int64_t *slot = I64(self->slot);
        double *due = F64(self->ring) + NJ * (*slot);
        for (i = 0; i < NJ; i++) t[i] = due[i] - last[i];
        memcpy(due, cmd, NJ * sizeof(double));
        *slot = (*slot + 1) % self->delay;
    } else {
        for (i = 0; i < NJ; i++) t[i] = cmd[i] - last[i];
    }
    release(&cmd_buf);
    if (self->lowpass)
        for (i = 0; i < NJ; i++) t[i] *= self->gain;
    double high = t[0], low = t[0];
    for (i = 1; i < NJ; i++) {
        if (t[i] > high) high = t[i];
        if (t[i] < low) low = t[i];
    }
    int jump = 0;
    const double md = self->max_delta;
    if (self->rate_limit) {
        if (high > md || low < -md)
            for (i = 0; i < NJ; i++) t[i] = t[i] < -md ? -md : (t[i] > md ? md : t[i]);
    } else {
        jump = high > self->threshold || low < -self->threshold;
    }
    for (i = 0; i < NJ; i++) last[i] += t[i];
    return PyBool_FromLong(jump);
}

static PyMethodDef Pipeline_methods[] = {
    {"process", (PyCFunction)(void (*)(void))Pipeline_process, METH_FASTCALL,
     "process(cmd) -> bool: the held command through delay, low-pass and rate limiter, into last."},
    {NULL, NULL, 0, NULL}};

static PyTypeObject PipelineType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "sim_bridge._tick.PipelineKernel",
    .tp_basicsize = sizeof(Pipeline),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "PipelineKernel(last, tmp, ring, slot, gain, lowpass, rate_limit, max_delta, jump_threshold)",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Pipeline_init,
    .tp_dealloc = (destructor)Pipeline_dealloc,
    .tp_methods = Pipeline_methods,
};

/* ------------------------------------------------------------------ ReadoutKernel */

enum { R_QPOS, R_QVEL, R_QVEL_ALL, R_FORCE, R_GRAV, R_SPRING, R_DAMPER, R_CMD, R_SCALE, R_OFFSET, R_LIMITS,
       R_OUT, R_QPREV, R_FILT, R_BLOCK, R_ROW, R_ELASTIC, R_N };

typedef struct {
    PyObject_HEAD
    Held b[R_N];
    Py_ssize_t nv, n_elastic, block_rows;
    int noise_free, q_noise, dq_from_q, dq_noise;
    double q_gain, q_res, dq_gain, filter_gain, dt;
} Readout;

static void Readout_dealloc(Readout *self)
{
    for (int k = 0; k < R_N; k++) release(&self->b[k]);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int Readout_init(Readout *self, PyObject *args, PyObject *kwds)
{
    static const char *names[R_N] = {"qpos7", "qvel7", "qvel_all", "force7", "gravcomp7", "qfrc_spring",
                                     "qfrc_damper", "cmd", "limit_scale", "limit_offset", "limits", "out",
                                     "q_prev", "dq_filtered", "block", "row", "elastic"};
    static const Py_ssize_t sizes[R_N] = {NJ, NJ, NJ, NJ, NJ, NJ, NJ, NJ, 2 * NJ, 2 * NJ, 2 * NJ, 7 * NJ, NJ,
                                          NJ, NJ, 1, 0};
    PyObject *o[R_N];
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOOOOOOppppddddd", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                          &o[7], &o[8], &o[9], &o[10], &o[11], &o[12], &o[13], &o[14], &o[15], &o[16],
                          &self->noise_free,
                          &self->q_noise, &self->dq_from_q, &self->dq_noise, &self->q_gain, &self->q_res,
                          &self->dq_gain, &self->filter_gain, &self->dt))
        return -1;
    for (int k = 0; k < R_N; k++) {
        char kind = (k == R_ROW || k == R_ELASTIC) ? 'i' : 'd';
        if (take(o[k], &self->b[k], names[k], kind, sizes[k])) return -1;
    }
    self->nv = self->b[R_QVEL_ALL].view.len / 8;
    self->n_elastic = self->b[R_ELASTIC].view.len / 8;
    self->block_rows = self->b[R_BLOCK].view.len / 8 / NJ;
    for (Py_ssize_t k = 0; k < self->n_elastic; k++) {
        int64_t j = I64(self->b[R_ELASTIC])[k];
        if (j < 0 || j >= NJ) {
            PyErr_SetString(PyExc_ValueError, "elastic: joint indices must be 0..6");
            return -1;
        }
    }
    return 0;
}

/* The next noise row, times nothing (the block is drawn already scaled where it can be). */
static const double *next_row(Readout *self)
{
    int64_t *row = I64(self->b[R_ROW]);
    const double *r = F64(self->b[R_BLOCK]) + NJ * (*row);
    *row += 1;
    return r;
}

/* run(check_all, error_active) -> int: Readout.run in readout.py, the reference for every step. */
static PyObject *Readout_run(Readout *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "run(check_all, error_active)");
        return NULL;
    }
    int check_all = PyObject_IsTrue(args[0]), error_active = PyObject_IsTrue(args[1]);
    if (check_all < 0 || error_active < 0) return NULL;
    int draws = self->noise_free ? 0 : self->q_noise + (self->dq_noise && !self->dq_from_q);
    if (*I64(self->b[R_ROW]) + draws > self->block_rows) return PyLong_FromLong(-2);

    const double *qpos = F64(self->b[R_QPOS]), *qvel = F64(self->b[R_QVEL]);
    const double *scale = F64(self->b[R_SCALE]), *offset = F64(self->b[R_OFFSET]);
    double *lim = F64(self->b[R_LIMITS]);
    int i;
    for (i = 0; i < NJ; i++) lim[i] = qpos[i] * scale[i] - offset[i];
    for (i = 0; i < NJ; i++) lim[NJ + i] = qvel[i] * scale[NJ + i] - offset[NJ + i];
    double total = 0.0, high = lim[0], low = lim[0];
    for (i = 0; i < 2 * NJ; i++) {
        total += lim[i];
        if (lim[i] > high) high = lim[i];
        if (lim[i] < low) low = lim[i];
    }
    if (check_all) {
        const double *v = F64(self->b[R_QVEL_ALL]);
        double s = 0.0;
        for (Py_ssize_t k = 0; k < self->nv; k++) s += v[k];
        total += s;
    }
    if (!isfinite(total)) return PyLong_FromLong(-1);

    /* out: the true q and dq, the applied torque, the command, the reported q and dq, tau_J. */
    double *out = F64(self->b[R_OUT]), *q = out + 4 * NJ, *dq = out + 5 * NJ, *tau_j = out + 6 * NJ;
    double *q_prev = F64(self->b[R_QPREV]), *filt = F64(self->b[R_FILT]);
    const double *force = F64(self->b[R_FORCE]), *grav = F64(self->b[R_GRAV]);
    memcpy(out, qpos, NJ * sizeof(double));
    memcpy(out + NJ, qvel, NJ * sizeof(double));
    memcpy(out + 2 * NJ, force, NJ * sizeof(double));
    memcpy(out + 3 * NJ, F64(self->b[R_CMD]), NJ * sizeof(double));
    memcpy(q, qpos, NJ * sizeof(double));
    if (self->noise_free) {
        memcpy(dq, qvel, NJ * sizeof(double));
    } else {
        if (self->q_noise) {
            const double *n = next_row(self);
            for (i = 0; i < NJ; i++) q[i] += n[i] * self->q_gain;
        }
        if (self->q_res != 0.0)
            for (i = 0; i < NJ; i++) q[i] = rint(q[i] / self->q_res) * self->q_res;
        if (self->dq_from_q) {
            for (i = 0; i < NJ; i++) dq[i] = (q[i] - q_prev[i]) / self->dt;
        } else if (self->dq_noise) {
            const double *n = next_row(self);
            for (i = 0; i < NJ; i++) dq[i] = qvel[i] + n[i] * self->dq_gain;
        } else {
            memcpy(dq, qvel, NJ * sizeof(double));
        }
        memcpy(q_prev, q, NJ * sizeof(double));
    }
    if (self->filter_gain != 0.0) {
        for (i = 0; i < NJ; i++) {
            dq[i] = (dq[i] - filt[i]) * self->filter_gain + filt[i];
            filt[i] = dq[i];
        }
    }
    for (i = 0; i < NJ; i++) tau_j[i] = force[i] + grav[i];
    for (Py_ssize_t k = 0; k < self->n_elastic; k++) {
        int64_t j = I64(self->b[R_ELASTIC])[k];
        tau_j[j] = F64(self->b[R_SPRING])[j] + F64(self->b[R_DAMPER])[j] + grav[j];
    }
    return PyLong_FromLong(!error_active && (high > 1.0 || low < -1.0));
}

static PyMethodDef Readout_methods[] = {
    {"run", (PyCFunction)(void (*)(void))Readout_run, METH_FASTCALL,
     "run(check_all, error_active) -> int: the limit scan, the measurement and the joint torque."},
    {NULL, NULL, 0, NULL}};

static PyTypeObject ReadoutType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "sim_bridge._tick.ReadoutKernel",
    .tp_basicsize = sizeof(Readout),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "ReadoutKernel(buffers..., noise_free, q_noise, dq_from_q, dq_noise, q_gain, q_res, dq_gain, "
              "filter_gain, dt)",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Readout_init,
    .tp_dealloc = (destructor)Readout_dealloc,
    .tp_methods = Readout_methods,
};

static struct PyModuleDef tick_module = {PyModuleDef_HEAD_INIT, "sim_bridge._tick",
                                         "Compiled per-tick arithmetic of the simulated FR3.", -1, NULL};

PyMODINIT_FUNC PyInit__tick(void)
{
    if (PyType_Ready(&PipelineType) < 0 || PyType_Ready(&ReadoutType) < 0) return NULL;
    PyObject *m = PyModule_Create(&tick_module);
    if (!m) return NULL;
    Py_INCREF(&PipelineType);
    Py_INCREF(&ReadoutType);
    if (PyModule_AddObject(m, "PipelineKernel", (PyObject *)&PipelineType) < 0 ||
        PyModule_AddObject(m, "ReadoutKernel", (PyObject *)&ReadoutType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
