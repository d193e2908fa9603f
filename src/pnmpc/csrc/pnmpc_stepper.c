/*
 * pnmpc's CPython binding of the batched step (pnmpc_rti.c).
 *
 * Why it exists: through ctypes, a control step pays libffi's call overhead,
 * one numpy call per copy into the shared buffer and six more to copy the
 * plan out.  Right after a solve the interpreter runs on cold caches, so each
 * of those costs microseconds.  Here one METH_FASTCALL method takes the
 * state, the reference and the features, copies them into the buffer,
 * calls the step through a function pointer (no libffi) with the GIL
 * released, and returns the plan as new arrays.
 *
 * The module knows no solver: pnmpc.controller hands it the address of the
 * generated solver's custom_update function, the solver capsule and the
 * buffer, with its offsets.  Arguments that are not float64 C-contiguous
 * arrays of exactly the expected shape are not converted here: run()
 * returns None and the Python side converts (or raises its typed error)
 * and calls again, so every error message lives in one place.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <string.h>

#include "pnmpc_step_abi.h" /* generated from pnmpc._step_abi */

typedef int (*step_function)(void *capsule, double *data, int data_len);

/* Offsets into the shared buffer, in doubles (pnmpc._step_abi.SEGMENTS). */
typedef struct {
    Py_ssize_t header, x0, params, xs, us, stats, commands, length;
} BufferOffsets;

typedef struct {
    PyObject_HEAD
    step_function step;
    void *capsule;
    PyObject *buffer; /* the ndarray that owns `data` */
    double *data;
    int data_len;
    int nx, nu, horizon, n_params, ref_dim, feature_offset, feature_dim;
    int status_success, status_max_iter;
    BufferOffsets off;
} Stepper;

static void Stepper_dealloc(Stepper *self)
{
    Py_XDECREF(self->buffer);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int Stepper_init(Stepper *self, PyObject *args, PyObject *kwds)
{
    static char *names[] = {"step_address", "capsule_address", "buffer", "nx", "nu", "horizon",
                            "n_params", "ref_dim", "feature_offset", "feature_dim", "status_success",
                            "status_max_iter", NULL};
    unsigned long long step_address, capsule_address;
    PyObject *buffer;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "KKO!iiiiiiiii", names, &step_address, &capsule_address,
                                     &PyArray_Type, &buffer, &self->nx, &self->nu, &self->horizon,
                                     &self->n_params, &self->ref_dim, &self->feature_offset, &self->feature_dim,
                                     &self->status_success, &self->status_max_iter))
        return -1;
    PyArrayObject *arr = (PyArrayObject *)buffer;
    if (PyArray_TYPE(arr) != NPY_DOUBLE || !PyArray_IS_C_CONTIGUOUS(arr) || !PyArray_ISWRITEABLE(arr)) {
        PyErr_SetString(PyExc_TypeError, "buffer must be a writeable C-contiguous float64 array");
        return -1;
    }
    const Py_ssize_t nx = self->nx, nu = self->nu, np_ = self->n_params, N = self->horizon;
    self->off.header = PNMPC_OFF_HEADER(nx, nu, np_, N);
    self->off.x0 = PNMPC_OFF_X0(nx, nu, np_, N);
    self->off.params = PNMPC_OFF_PARAMS(nx, nu, np_, N);
    self->off.xs = PNMPC_OFF_XS(nx, nu, np_, N);
    self->off.us = PNMPC_OFF_US(nx, nu, np_, N);
    self->off.stats = PNMPC_OFF_STATS(nx, nu, np_, N);
    self->off.commands = PNMPC_OFF_GAMMA_DOT(nx, nu, np_, N); /* the four command segments, in order */
    self->off.length = PNMPC_BUFFER_LEN(nx, nu, np_, N);
    if (PyArray_SIZE(arr) < self->off.length ||
        self->feature_offset + self->feature_dim > self->n_params || self->ref_dim > self->n_params) {
        PyErr_SetString(PyExc_ValueError, "buffer layout does not match the sizes");
        return -1;
    }
    Py_INCREF(buffer);
    Py_XSETREF(self->buffer, buffer);
    self->data = (double *)PyArray_DATA(arr);
    self->data_len = (int)PyArray_SIZE(arr);
    self->step = (step_function)(uintptr_t)step_address;
    self->capsule = (void *)(uintptr_t)capsule_address;
    return 0;
}

/* Whether `obj` is a float64 C-contiguous ndarray of shape (d0[, d1[, d2]])
 * (ndim dimensions); its data pointer goes to *data (it may be NULL when empty). */
static int exact_array(PyObject *obj, int ndim, npy_intp d0, npy_intp d1, npy_intp d2, const double **data)
{
    if (!PyArray_CheckExact(obj)) return 0;
    PyArrayObject *a = (PyArrayObject *)obj;
    if (PyArray_NDIM(a) != ndim || PyArray_TYPE(a) != NPY_DOUBLE || !PyArray_IS_C_CONTIGUOUS(a)) return 0;
    if (!PyArray_ISNOTSWAPPED(a)) return 0;
    const npy_intp *s = PyArray_DIMS(a);
    npy_intp want[3] = {d0, d1, d2};
    for (int i = 0; i < ndim; i++)
        if (s[i] != want[i]) return 0;
    *data = (const double *)PyArray_DATA(a);
    return 1;
}

static PyObject *new_copy(const double *src, int ndim, npy_intp d0, npy_intp d1)
{
    npy_intp dims[2] = {d0, d1};
    PyObject *a = PyArray_SimpleNew(ndim, dims, NPY_DOUBLE);
    if (a) memcpy(PyArray_DATA((PyArrayObject *)a), src, (size_t)(d0 * (ndim > 1 ? d1 : 1)) * sizeof(double));
    return a;
}

/* run(x, reference, features, command, shift)
 *
 * reference and features may be None (feedback phase only).  Returns
 *   None   an argument is not an exact float64 array: convert and call again;
 *   int    the step's return code (nonzero: it did not touch the solver), or 0
 *          when the solver did not succeed or the command makes no plan
 *          (read the buffer's statistics);
 *   tuple  (status, qp_iterations (int), time_total_s, max_slack, time_feedback_s,
 *           torque_excess, u, gamma_next, rotor_speed, motor_torque, xs, us) on success. */
static PyObject *Stepper_run(Stepper *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "run(x, reference, features, command, shift) takes 5 arguments");
        return NULL;
    }
    const int N = self->horizon, nx = self->nx, nu = self->nu, np_ = self->n_params;
    const double *x = NULL, *ref = NULL, *feats = NULL;
    const int n_features = self->feature_dim / 6;
    if (!exact_array(args[0], 1, nx, 0, 0, &x)) Py_RETURN_NONE;
    if (args[1] != Py_None && !exact_array(args[1], 2, N + 1, self->ref_dim, 0, &ref)) Py_RETURN_NONE;
    if (args[2] != Py_None && !exact_array(args[2], 3, N + 1, n_features, 6, &feats)) Py_RETURN_NONE;
    if (n_features == 0) feats = NULL; /* shape (N+1, 0, 6): nothing to copy */
    long command = PyLong_AsLong(args[3]);
    double shift = PyFloat_AsDouble(args[4]);
    if (PyErr_Occurred()) return NULL;

    double *d = self->data;
    d[self->off.header + PNMPC_HDR_COMMAND] = (double)command;
    d[self->off.header + PNMPC_HDR_SHIFT] = shift;
    memmove(d + self->off.x0, x, (size_t)nx * sizeof(double)); /* x may be the buffer's own x0 */
    if (ref) {
        double *p = d + self->off.params;
        for (int k = 0; k <= N; k++) memcpy(p + k * np_, ref + k * self->ref_dim, (size_t)self->ref_dim * sizeof(double));
    }
    if (feats) {
        double *p = d + self->off.params + self->feature_offset;
        for (int k = 0; k <= N; k++)
            memcpy(p + k * np_, feats + k * self->feature_dim, (size_t)self->feature_dim * sizeof(double));
    }
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = self->step(self->capsule, d, self->data_len);
    Py_END_ALLOW_THREADS
    const double *stats = d + self->off.stats;
    int status = (int)stats[PNMPC_STAT_STATUS];
    if (rc != 0 || (status != self->status_success && status != self->status_max_iter)) return PyLong_FromLong(rc);
    if (!(command & (PNMPC_CMD_FEEDBACK | PNMPC_CMD_SOLVE))) return PyLong_FromLong(rc); /* no new plan */

    const double *cmd = d + self->off.commands;
    PyObject *items[6] = {
        new_copy(cmd, 1, nu, 0),
        new_copy(cmd + nu, 1, nu, 0),
        new_copy(cmd + 2 * nu, 1, nu, 0),
        new_copy(cmd + 3 * nu, 1, nu, 0),
        new_copy(d + self->off.xs, 2, N + 1, nx),
        new_copy(d + self->off.us, 2, N, nu),
    };
    for (int i = 0; i < 6; i++) {
        if (!items[i]) {
            for (int j = 0; j < 6; j++) Py_XDECREF(items[j]);
            return NULL;
        }
    }
    /* "N" steals the references to the arrays */
    return Py_BuildValue("(iiddddNNNNNN)", status, (int)stats[PNMPC_STAT_QP_ITER], stats[PNMPC_STAT_TIME_TOT],
                         stats[PNMPC_STAT_MAX_SLACK], stats[PNMPC_STAT_TIME_FEEDBACK], stats[PNMPC_STAT_TORQUE_EXCESS],
                         items[0], items[1], items[2], items[3], items[4], items[5]);
}

static PyMethodDef Stepper_methods[] = {
    {"run", (PyCFunction)(void (*)(void))Stepper_run, METH_FASTCALL,
     "run(x, reference, features, command, shift): one batched step (see the module source)."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject StepperType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "_pnmpc_stepper.Stepper",
    .tp_basicsize = sizeof(Stepper),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The batched step of one generated solver, called without ctypes.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Stepper_init,
    .tp_dealloc = (destructor)Stepper_dealloc,
    .tp_methods = Stepper_methods,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_pnmpc_stepper", "CPython binding of pnmpc's batched step.", -1, NULL,
};

PyMODINIT_FUNC PyInit__pnmpc_stepper(void)
{
    import_array();
    if (PyType_Ready(&StepperType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    Py_INCREF(&StepperType);
    if (PyModule_AddObject(m, "Stepper", (PyObject *)&StepperType) < 0) {
        Py_DECREF(&StepperType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
