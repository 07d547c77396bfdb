/*
 * _kcall: a minimal-overhead caller for CasADi-generated C kernels.
 *
 * One type, Kernel.  A Kernel owns the arg/res/iw/w work arrays of one
 * generated function (sized once, from its *_work function), optionally keeps
 * one input bound to a float64 array (the parameter vector p), and is called
 * through vectorcall with the remaining inputs.  Inputs are checked for shape
 * and finiteness; outputs are freshly allocated (matrices Fortran-ordered, so
 * CasADi's column-major result needs no transpose; scalars become floats).
 *
 * Compiled when the package is built (setup.py), linked together with every
 * generated kernel into one extension module, dualarm._kernels; imported by
 * dualarm/kernels.py only after the file has been checked against the SHA-256
 * recorded at build time.  DUALARM_MANIFEST_SHA256 (a -D define) is the hash of
 * the manifest.json the kernels were compiled from.
 *
 * Reentrancy: every input is converted and every output allocated before the
 * shared work arrays are touched; from filling them to the end of eval no
 * Python code runs and the GIL is held, so the shared arrays are never used by
 * two calls at once.  k.rollout() (below) iterates a step kernel in C with the
 * GIL released, on work arrays of its own; see there.
 */
#define PY_SSIZE_T_CLEAN
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <Python.h>
#include <structmember.h>
#include <numpy/arrayobject.h>

#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

/* CasADi: casadi_int is long long int, casadi_real is double. */
typedef int (*kc_eval_t)(const double **arg, double **res, long long *iw, double *w, int mem);
typedef int (*kc_work_t)(long long *sz_arg, long long *sz_res, long long *sz_iw,
                         long long *sz_w);

/* Upper bound on inputs and outputs, so per-call scratch lives on the stack. */
#define KC_MAXIO 64

typedef struct {
    int ndim;          /* 0: scalar, 1: vector, 2: matrix (column-major) */
    npy_intp dims[2];  /* valid for the first ndim entries */
    npy_intp size;     /* number of elements */
} kc_shape;

typedef struct {
    PyObject_HEAD
    vectorcallfunc vectorcall;
    kc_eval_t eval;
    PyObject *name;       /* str: kernel name, used in messages */
    PyObject *in_names;   /* tuple[str]: every input, bound one included */
    PyObject *arg_names;  /* tuple[str]: the inputs taken by a call */
    PyObject *out_shapes; /* tuple[tuple[int, ...]] */
    PyObject *bound;      /* ndarray or NULL */
    PyObject *owner;      /* anything to keep alive (the shared library), or NULL */
    Py_ssize_t n_in, n_out, n_free;
    int bound_index;      /* -1: nothing bound */
    kc_shape in_shape[KC_MAXIO];
    kc_shape out_shape[KC_MAXIO];
    Py_ssize_t free_idx[KC_MAXIO]; /* call position -> input index */
    long long sz_arg, sz_res, sz_iw, sz_w;
    const double **arg;
    double **res;
    long long *iw;
    double *w;
} Kernel;

/* ------------------------------------------------------------------------ */
/* Helpers                                                                   */

/* Write "(a, b)" / "(a,)" / "()" into buf (len >= 64). */
static void
kc_format_dims(char *buf, size_t len, int ndim, const npy_intp *dims)
{
    size_t pos = 1;
    int i;
    buf[0] = '(';
    for (i = 0; i < ndim && pos + 40 < len; i++) {
        pos += (size_t)snprintf(buf + pos, len - pos, "%s%lld", i ? ", " : "", (long long)dims[i]);
    }
    if (i < ndim) pos += (size_t)snprintf(buf + pos, len - pos, ", ...");
    snprintf(buf + pos, len - pos, ndim == 1 ? ",)" : ")");
}

static void
kc_format_expected(char *buf, size_t len, const kc_shape *s)
{
    if (s->ndim == 0) {
        snprintf(buf, len, "() or (1,)");
    } else {
        kc_format_dims(buf, len, s->ndim, s->dims);
    }
}

static int
kc_shape_matches(const kc_shape *s, PyArrayObject *a)
{
    int nd = PyArray_NDIM(a);
    switch (s->ndim) {
    case 0:
        return nd <= 1 && PyArray_SIZE(a) == 1;
    case 1:
        return nd == 1 && PyArray_DIM(a, 0) == s->dims[0];
    default:
        return nd == 2 && PyArray_DIM(a, 0) == s->dims[0] && PyArray_DIM(a, 1) == s->dims[1];
    }
}

static void
kc_shape_error(PyObject *argname, const kc_shape *s, PyArrayObject *a)
{
    char want[96], got[256];
    kc_format_expected(want, sizeof want, s);
    kc_format_dims(got, sizeof got, PyArray_NDIM(a), PyArray_DIMS(a));
    PyErr_Format(PyExc_ValueError, "%U: expected shape %s, got %s", argname, want, got);
}

static const char *
kc_nonfinite_str(double v)
{
    if (isnan(v)) return "nan";
    return v > 0 ? "inf" : "-inf";
}

/* 0 if every element is finite, else set ValueError and return -1. */
static int
kc_check_finite(PyObject *argname, const kc_shape *s, const double *d, const char *what)
{
    npy_intp i, n = s->size;
    for (i = 0; i < n; i++) {
        if (!isfinite(d[i])) break;
    }
    if (i == n) return 0;
    if (s->ndim == 0) {
        PyErr_Format(PyExc_ValueError, "%U: value is %s%s", argname, kc_nonfinite_str(d[i]), what);
    } else if (s->ndim == 1) {
        PyErr_Format(PyExc_ValueError, "%U: element %zd is %s%s", argname, (Py_ssize_t)i,
                     kc_nonfinite_str(d[i]), what);
    } else {
        npy_intp r = s->dims[0];
        PyErr_Format(PyExc_ValueError, "%U: element (%zd, %zd) is %s%s", argname,
                     (Py_ssize_t)(i % r), (Py_ssize_t)(i / r), kc_nonfinite_str(d[i]), what);
    }
    return -1;
}

/* Re-raise the current exception with "name: " prefixed, chaining the original. */
static void
kc_prefix_error(PyObject *argname)
{
    PyObject *type, *value, *tb, *msg, *ntype, *nvalue, *ntb;
    PyErr_Fetch(&type, &value, &tb);
    PyErr_NormalizeException(&type, &value, &tb);
    if (value == NULL) {
        PyErr_Restore(type, value, tb);
        return;
    }
    if (tb != NULL) PyException_SetTraceback(value, tb);
    msg = PyUnicode_FromFormat("%U: cannot convert to a float64 array: %S", argname, value);
    if (msg == NULL) {
        Py_XDECREF(type);
        Py_DECREF(value);
        Py_XDECREF(tb);
        return;
    }
    PyErr_SetObject(type, msg);
    Py_DECREF(msg);
    PyErr_Fetch(&ntype, &nvalue, &ntb);
    PyErr_NormalizeException(&ntype, &nvalue, &ntb);
    if (nvalue != NULL) PyException_SetCause(nvalue, value); /* steals value */
    else Py_DECREF(value);
    Py_XDECREF(type);
    Py_XDECREF(tb);
    PyErr_Restore(ntype, nvalue, ntb);
}

/*
 * Convert call argument o for input index idx.  On success *data points to
 * the elements (column-major for matrices) and *ref holds a new reference
 * that keeps them alive, or NULL when o itself (borrowed) or *slot does.
 */
static int
kc_convert(Kernel *k, Py_ssize_t idx, PyObject *o, const double **data, PyObject **ref,
           double *slot)
{
    const kc_shape *s = &k->in_shape[idx];
    PyObject *argname = PyTuple_GET_ITEM(k->in_names, idx);
    PyArrayObject *a;
    int req;

    *ref = NULL;
    if (PyArray_CheckExact(o)) {
        a = (PyArrayObject *)o;
        if (PyArray_TYPE(a) == NPY_DOUBLE && PyArray_ISBEHAVED_RO(a) && kc_shape_matches(s, a) &&
            (s->ndim == 2 ? PyArray_IS_F_CONTIGUOUS(a) : PyArray_IS_C_CONTIGUOUS(a))) {
            *data = (const double *)PyArray_DATA(a);
            return kc_check_finite(argname, s, *data, "");
        }
    } else if (s->ndim == 0 && PyFloat_CheckExact(o)) {
        *slot = PyFloat_AS_DOUBLE(o);
        *data = slot;
        return kc_check_finite(argname, s, slot, "");
    }

    /* Slow path: any array-like, safely castable to float64. */
    req = s->ndim == 2 ? NPY_ARRAY_IN_FARRAY : NPY_ARRAY_IN_ARRAY;
    a = (PyArrayObject *)PyArray_FROMANY(o, NPY_DOUBLE, 0, 0, req);
    if (a == NULL) {
        kc_prefix_error(argname);
        return -1;
    }
    if (!kc_shape_matches(s, a)) {
        kc_shape_error(argname, s, a);
        Py_DECREF(a);
        return -1;
    }
    *data = (const double *)PyArray_DATA(a);
    if (kc_check_finite(argname, s, *data, "") < 0) {
        Py_DECREF(a);
        return -1;
    }
    *ref = (PyObject *)a;
    return 0;
}

/* ------------------------------------------------------------------------ */
/* Call                                                                      */

/* 0 if nothing is bound or the bound array is still usable and finite, else -1. */
static int
kc_check_bound(Kernel *k)
{
    PyArrayObject *b = (PyArrayObject *)k->bound;
    const kc_shape *s;
    if (k->bound_index < 0) return 0;
    if (b == NULL) {
        PyErr_Format(PyExc_RuntimeError, "kernel %U: bound array was cleared", k->name);
        return -1;
    }
    s = &k->in_shape[k->bound_index];
    /* The array is ours to read but its owner may reinterpret it in place. */
    if (PyArray_TYPE(b) != NPY_DOUBLE || PyArray_SIZE(b) != s->size ||
        !PyArray_IS_C_CONTIGUOUS(b) || !PyArray_ISBEHAVED_RO(b)) {
        PyErr_Format(PyExc_RuntimeError,
                     "%U: bound array %R is no longer a float64 C-contiguous array of %zd "
                     "elements", k->name, PyTuple_GET_ITEM(k->in_names, k->bound_index),
                     (Py_ssize_t)s->size);
        return -1;
    }
    return kc_check_finite(PyTuple_GET_ITEM(k->in_names, k->bound_index), s,
                           (const double *)PyArray_DATA(b), " (in the bound array)");
}

static PyObject *
Kernel_vectorcall(PyObject *self, PyObject *const *args, size_t nargsf, PyObject *kwnames)
{
    Kernel *k = (Kernel *)self;
    Py_ssize_t nargs = PyVectorcall_NARGS(nargsf);
    const double *in_data[KC_MAXIO];
    PyObject *in_ref[KC_MAXIO];
    double in_slot[KC_MAXIO];
    PyObject *out_obj[KC_MAXIO];
    double *out_data[KC_MAXIO];
    double out_slot[KC_MAXIO];
    PyObject *result = NULL;
    Py_ssize_t i, j, nconv = 0, nout = 0;
    int rc;

    if (kwnames != NULL && PyTuple_GET_SIZE(kwnames) != 0) {
        PyErr_Format(PyExc_TypeError, "%U() takes no keyword arguments; pass %R positionally",
                     k->name, k->arg_names);
        return NULL;
    }
    if (nargs != k->n_free) {
        PyErr_Format(PyExc_TypeError, "%U() takes %zd argument%s %R, got %zd", k->name,
                     k->n_free, k->n_free == 1 ? "" : "s", k->arg_names, nargs);
        return NULL;
    }

    /* 1. Inputs. */
    for (i = 0; i < nargs; i++) {
        if (kc_convert(k, k->free_idx[i], args[i], &in_data[i], &in_ref[i], &in_slot[i]) < 0)
            goto done;
        nconv++;
    }
    if (kc_check_bound(k) < 0) goto done;

    /* 2. Outputs. */
    for (j = 0; j < k->n_out; j++) {
        const kc_shape *s = &k->out_shape[j];
        if (s->ndim == 0) {
            out_obj[j] = NULL;
            out_slot[j] = 0.0;
            out_data[j] = &out_slot[j];
        } else {
            out_obj[j] = PyArray_ZEROS(s->ndim, (npy_intp *)s->dims, NPY_DOUBLE, s->ndim == 2);
            if (out_obj[j] == NULL) goto done;
            out_data[j] = (double *)PyArray_DATA((PyArrayObject *)out_obj[j]);
        }
        nout++;
    }

    /* 3. Evaluate: no Python code runs from here until eval returns. */
    for (i = 0; i < nargs; i++) k->arg[k->free_idx[i]] = in_data[i];
    if (k->bound_index >= 0)
        k->arg[k->bound_index] = (const double *)PyArray_DATA((PyArrayObject *)k->bound);
    for (j = 0; j < k->n_out; j++) k->res[j] = out_data[j];
    rc = k->eval(k->arg, k->res, k->iw, k->w, 0);
    if (rc != 0) {
        PyErr_Format(PyExc_RuntimeError, "kernel %U: evaluation failed (return code %d)",
                     k->name, rc);
        goto done;
    }

    /* 4. Package the outputs; on success they are handed over (nout = 0). */
    for (j = 0; j < k->n_out; j++) {
        if (out_obj[j] == NULL) {
            out_obj[j] = PyFloat_FromDouble(out_slot[j]);
            if (out_obj[j] == NULL) goto done; /* done: Py_XDECREF skips NULL slots */
        }
    }
    if (k->n_out == 1) {
        result = out_obj[0];
    } else {
        result = PyTuple_New(k->n_out);
        if (result == NULL) goto done;
        for (j = 0; j < k->n_out; j++) PyTuple_SET_ITEM(result, j, out_obj[j]);
    }
    nout = 0;

done:
    for (j = 0; j < nout; j++) Py_XDECREF(out_obj[j]);
    for (i = 0; i < nconv; i++) Py_XDECREF(in_ref[i]);
    return result;
}

/* ------------------------------------------------------------------------ */
/* Rollout                                                                   */

/*
 * k.rollout(x0, n, *inputs) -> (X, R_1, ..., R_m)
 *
 * Iterates a step kernel (first call argument: the state x; output 0: the
 * next state, of the same size) entirely in C.  X has shape (n + 1, nx), X[0]
 * is x0 and evaluation i reads X[i] and writes output 0 straight into X[i+1];
 * output j >= 1 goes straight into row i of R_j, shape (n + 1, size_j).  The
 * last evaluation (i == n) only produces records; its next state goes to a
 * sink, and with no records it is skipped.
 *
 * Each further input (a vector or scalar) is either held: its declared shape,
 * read by every evaluation; or given per step: a 2-D array of shape
 * (n + 1, size), row i read by evaluation i (the sample flag and the sensor
 * noise of a sampled controller, say).
 *
 * Threads and the GIL: a rollout never touches the kernel's shared work
 * arrays.  It allocates its own arg/res/iw/w, and copies the other inputs and
 * the bound array into the same block, so while the GIL is released the loop
 * reads and writes only memory private to this call and the fresh output
 * arrays, which no other code can see yet.  Normal calls and other rollouts
 * of the same kernel may therefore run at the same time from other threads;
 * no busy flag is needed.  (This relies on the generated function keeping no
 * state outside arg/res/iw/w, as CasADi's SX code evaluated with mem 0 does.)
 * The inputs and the bound array are read once, at the start: changing p in
 * place while a rollout runs does not affect it.  Every KC_ROLL_CHUNK steps
 * the GIL is taken back to check for signals (Ctrl-C), so a long rollout can
 * be interrupted; nothing partial is returned then either.
 */

#define KC_ROLL_CHUNK 8192

typedef struct {
    kc_eval_t eval;
    const double **arg;
    double **res;
    long long *iw;
    double *w;
    Py_ssize_t sidx;        /* input index of the state */
    Py_ssize_t nx, n, n_out;
    Py_ssize_t n_rows;      /* inputs given per step */
    Py_ssize_t row_idx[KC_MAXIO];   /* their input indices */
    Py_ssize_t row_size[KC_MAXIO];  /* their sizes */
    const double *row_base[KC_MAXIO]; /* (n + 1, size), row-major, private copies */
    double *X;              /* (n + 1, nx), row-major */
    double *R[KC_MAXIO];    /* R[j]: (n + 1, rsize[j]) for j >= 1 */
    Py_ssize_t rsize[KC_MAXIO];
    double *sink;           /* next state of the last evaluation */
    /* Set on failure. */
    int rc;
    Py_ssize_t bad_step, bad_elem;
    double bad_val;
} kc_roll;

/* Evaluate steps i0 .. i1-1.  0 on success, else -1 with rc or bad_* set.
   Runs without the GIL: no Python API here. */
static int
kc_roll_steps(kc_roll *r, Py_ssize_t i0, Py_ssize_t i1)
{
    const Py_ssize_t nx = r->nx;
    Py_ssize_t i, j, e;
    for (i = i0; i < i1; i++) {
        double *xn = i < r->n ? r->X + (i + 1) * nx : r->sink;
        r->arg[r->sidx] = r->X + i * nx;
        for (j = 0; j < r->n_rows; j++) r->arg[r->row_idx[j]] = r->row_base[j] + i * r->row_size[j];
        r->res[0] = xn;
        for (j = 1; j < r->n_out; j++) r->res[j] = r->R[j] + i * r->rsize[j];
        r->rc = r->eval(r->arg, r->res, r->iw, r->w, 0);
        if (r->rc != 0) {
            r->bad_step = i;
            return -1;
        }
        if (i < r->n) {
            for (e = 0; e < nx; e++) {
                if (!isfinite(xn[e])) {
                    r->bad_step = i;
                    r->bad_elem = e;
                    r->bad_val = xn[e];
                    return -1;
                }
            }
        }
    }
    return 0;
}

/* Parse the step count: an int (not a bool) >= 0. */
static int
kc_parse_steps(PyObject *o, Py_ssize_t *n)
{
    Py_ssize_t v;
    if (PyBool_Check(o) || !PyIndex_Check(o)) {
        PyErr_Format(PyExc_ValueError, "n: must be an int >= 0, got %R", o);
        return -1;
    }
    v = PyNumber_AsSsize_t(o, NULL); /* clamps on overflow */
    if (v == -1 && PyErr_Occurred()) return -1;
    if (v < 0) {
        PyErr_Format(PyExc_ValueError, "n: must be an int >= 0, got %R", o);
        return -1;
    }
    if (v >= PY_SSIZE_T_MAX / 2) {
        PyErr_Format(PyExc_ValueError, "n: %R steps is too many", o);
        return -1;
    }
    *n = v;
    return 0;
}

/* ValueError unless the kernel can be rolled out. */
static int
kc_check_step_kernel(Kernel *k)
{
    const kc_shape *xs, *xo;
    Py_ssize_t j;
    char a[256], b[256];
    if (k->n_free < 1 || k->n_out < 1) {
        PyErr_Format(PyExc_ValueError, "%U: not a step kernel: it takes no state input",
                     k->name);
        return -1;
    }
    xs = &k->in_shape[k->free_idx[0]];
    xo = &k->out_shape[0];
    if (xs->ndim > 1 || xo->ndim > 1 || xs->size != xo->size) {
        kc_format_dims(a, sizeof a, xo->ndim, xo->dims);
        kc_format_dims(b, sizeof b, xs->ndim, xs->dims);
        PyErr_Format(PyExc_ValueError,
                     "%U: not a step kernel: output 0 has shape %s, input %R has shape %s "
                     "(rollout needs a vector state and a next state of the same size)",
                     k->name, a, PyTuple_GET_ITEM(k->arg_names, 0), b);
        return -1;
    }
    for (j = 1; j < k->n_out; j++) {
        if (k->out_shape[j].ndim > 1) {
            kc_format_dims(a, sizeof a, k->out_shape[j].ndim, k->out_shape[j].dims);
            PyErr_Format(PyExc_ValueError,
                         "%U: cannot roll out: output %zd has shape %s, records must be "
                         "vectors or scalars", k->name, j, a);
            return -1;
        }
    }
    return 0;
}

/* 1 if o is to be read per step: a 2-D ndarray for an input declared as a
   scalar or a vector. */
static int
kc_is_per_step(Kernel *k, Py_ssize_t idx, PyObject *o)
{
    return k->in_shape[idx].ndim <= 1 && PyArray_Check(o) &&
           PyArray_NDIM((PyArrayObject *)o) == 2;
}

/* Convert a per-step input: a C-contiguous float64 (n + 1, size) array with
   finite elements.  *ref holds the converted array. */
static int
kc_convert_rows(Kernel *k, Py_ssize_t idx, PyObject *o, Py_ssize_t n, const double **data,
                PyObject **ref)
{
    const kc_shape *s = &k->in_shape[idx];
    PyObject *argname = PyTuple_GET_ITEM(k->in_names, idx);
    PyArrayObject *a;
    npy_intp i, total;
    a = (PyArrayObject *)PyArray_FROMANY(o, NPY_DOUBLE, 2, 2, NPY_ARRAY_IN_ARRAY);
    if (a == NULL) {
        kc_prefix_error(argname);
        return -1;
    }
    if (PyArray_DIM(a, 0) != (npy_intp)n + 1 || PyArray_DIM(a, 1) != s->size) {
        PyErr_Format(PyExc_ValueError,
                     "%U: an input given per step needs shape (n + 1, %zd) = (%zd, %zd), "
                     "got (%zd, %zd)", argname, (Py_ssize_t)s->size, n + 1,
                     (Py_ssize_t)s->size, (Py_ssize_t)PyArray_DIM(a, 0),
                     (Py_ssize_t)PyArray_DIM(a, 1));
        Py_DECREF(a);
        return -1;
    }
    *data = (const double *)PyArray_DATA(a);
    total = PyArray_SIZE(a);
    for (i = 0; i < total; i++) {
        if (!isfinite((*data)[i])) {
            PyErr_Format(PyExc_ValueError, "%U: element (%zd, %zd) is %s", argname,
                         (Py_ssize_t)(i / s->size), (Py_ssize_t)(i % s->size),
                         kc_nonfinite_str((*data)[i]));
            Py_DECREF(a);
            return -1;
        }
    }
    *ref = (PyObject *)a;
    return 0;
}

static PyObject *
Kernel_rollout(Kernel *k, PyObject *const *args, Py_ssize_t nargs)
{
    const double *in_data[KC_MAXIO]; /* by call position; [0] is x0 */
    int per_step[KC_MAXIO];          /* by call position: given per step */
    PyObject *in_ref[KC_MAXIO];
    double in_slot[KC_MAXIO];
    PyObject *out_obj[KC_MAXIO];     /* [0]: X, [j]: R_j */
    PyObject *result = NULL;
    Py_ssize_t i, j, n = 0, nconv = 0, nout = 0, nsteps, done_steps;
    size_t nfixed = 0, nd, nbytes;
    char *block = NULL;
    double *fixed;
    kc_roll r;
    int failed = 0;

    if (kc_check_step_kernel(k) < 0) return NULL;
    if (nargs != k->n_free + 1) {
        PyObject *rest = PyTuple_GetSlice(k->arg_names, 1, k->n_free);
        if (rest == NULL) return NULL;
        PyErr_Format(PyExc_TypeError,
                     "%U.rollout() takes %zd arguments (x0 for %R, n, then %R), got %zd",
                     k->name, k->n_free + 1, PyTuple_GET_ITEM(k->arg_names, 0), rest, nargs);
        Py_DECREF(rest);
        return NULL;
    }

    /* 1. Arguments, checked like a call's. */
    if (kc_convert(k, k->free_idx[0], args[0], &in_data[0], &in_ref[0], &in_slot[0]) < 0)
        return NULL;
    nconv = 1;
    if (kc_parse_steps(args[1], &n) < 0) goto done;
    for (i = 1; i < k->n_free; i++) {
        per_step[i] = kc_is_per_step(k, k->free_idx[i], args[i + 1]);
        if (per_step[i]) {
            if (kc_convert_rows(k, k->free_idx[i], args[i + 1], n, &in_data[i], &in_ref[i]) < 0)
                goto done;
        } else if (kc_convert(k, k->free_idx[i], args[i + 1], &in_data[i], &in_ref[i],
                              &in_slot[i]) < 0) {
            goto done;
        }
        nconv++;
    }
    if (kc_check_bound(k) < 0) goto done;

    memset(&r, 0, sizeof r);
    r.eval = k->eval;
    r.sidx = k->free_idx[0];
    r.nx = k->in_shape[r.sidx].size;
    r.n = n;
    r.n_out = k->n_out;

    /* 2. Outputs: X and one record array per further output. */
    for (j = 0; j < k->n_out; j++) {
        npy_intp dims[2];
        dims[0] = (npy_intp)n + 1;
        dims[1] = j == 0 ? (npy_intp)r.nx : k->out_shape[j].size;
        out_obj[j] = PyArray_ZEROS(2, dims, NPY_DOUBLE, 0);
        if (out_obj[j] == NULL) goto done;
        nout++;
        if (j == 0) {
            r.X = (double *)PyArray_DATA((PyArrayObject *)out_obj[0]);
        } else {
            r.R[j] = (double *)PyArray_DATA((PyArrayObject *)out_obj[j]);
            r.rsize[j] = (Py_ssize_t)dims[1];
        }
    }

    /* 3. Private work block: doubles (w, fixed inputs, sink), then iw, then
       the pointer arrays; every section starts 8-byte aligned. */
    for (i = 1; i < k->n_free; i++)
        nfixed += (size_t)k->in_shape[k->free_idx[i]].size * (per_step[i] ? (size_t)n + 1 : 1);
    if (k->bound_index >= 0) nfixed += (size_t)k->in_shape[k->bound_index].size;
    nd = (size_t)k->sz_w + nfixed + (size_t)r.nx;
    nbytes = nd * sizeof(double) + (size_t)k->sz_iw * sizeof(long long) +
             ((size_t)k->sz_arg + (size_t)k->sz_res) * sizeof(void *);
    block = (char *)PyMem_Calloc(nbytes ? nbytes : 1, 1);
    if (block == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    r.w = (double *)block;
    fixed = r.w + k->sz_w;
    r.sink = fixed + nfixed;
    r.iw = (long long *)(r.sink + r.nx);
    r.arg = (const double **)(r.iw + k->sz_iw);
    r.res = (double **)(r.arg + k->sz_arg);
    for (i = 1; i < k->n_free; i++) {
        Py_ssize_t idx = k->free_idx[i], sz = k->in_shape[idx].size;
        Py_ssize_t total = per_step[i] ? sz * (n + 1) : sz;
        memcpy(fixed, in_data[i], (size_t)total * sizeof(double));
        r.arg[idx] = fixed;
        if (per_step[i]) {
            r.row_idx[r.n_rows] = idx;
            r.row_size[r.n_rows] = sz;
            r.row_base[r.n_rows] = fixed;
            r.n_rows++;
        }
        fixed += total;
    }
    if (k->bound_index >= 0) {
        Py_ssize_t sz = k->in_shape[k->bound_index].size;
        memcpy(fixed, PyArray_DATA((PyArrayObject *)k->bound), (size_t)sz * sizeof(double));
        r.arg[k->bound_index] = fixed;
    }
    memcpy(r.X, in_data[0], (size_t)r.nx * sizeof(double));

    /* 4. The loop, without the GIL, in chunks with a signal check between. */
    nsteps = n + (k->n_out > 1);
    for (done_steps = 0; done_steps < nsteps && !failed;) {
        Py_ssize_t stop = nsteps - done_steps > KC_ROLL_CHUNK ? done_steps + KC_ROLL_CHUNK
                                                             : nsteps;
        Py_BEGIN_ALLOW_THREADS
        failed = kc_roll_steps(&r, done_steps, stop) < 0;
        Py_END_ALLOW_THREADS
        done_steps = stop;
        if (!failed && done_steps < nsteps && PyErr_CheckSignals() < 0) goto done;
    }
    if (failed) {
        if (r.rc != 0) {
            PyErr_Format(PyExc_RuntimeError,
                         "kernel %U: evaluation failed at step %zd (return code %d)", k->name,
                         r.bad_step, r.rc);
        } else {
            PyErr_Format(PyExc_FloatingPointError,
                         "%U: state not finite at step %zd (element %zd is %s)", k->name,
                         r.bad_step, r.bad_elem, kc_nonfinite_str(r.bad_val));
        }
        goto done;
    }

    /* 5. Hand the arrays over (nout = 0). */
    result = PyTuple_New(k->n_out);
    if (result == NULL) goto done;
    for (j = 0; j < k->n_out; j++) PyTuple_SET_ITEM(result, j, out_obj[j]);
    nout = 0;

done:
    PyMem_Free(block);
    for (j = 0; j < nout; j++) Py_DECREF(out_obj[j]);
    for (i = 0; i < nconv; i++) Py_XDECREF(in_ref[i]);
    return result;
}

PyDoc_STRVAR(
    Kernel_rollout_doc,
    "rollout($self, x0, n, /, *inputs)\n"
    "--\n\n"
    "Iterate a step kernel n times in C; return (X, R_1, ..., R_m).\n\n"
    "The first call argument is the state x and output 0 the next state (vectors of\n"
    "one size nx).  X, shape (n + 1, nx), holds x0 and the n states after it:\n"
    "X[i + 1] is output 0 at (X[i], *inputs).  R_j, shape (n + 1, size_j), holds\n"
    "output j (a vector or scalar) at X[i] in row i, for i = 0..n.  Each input is\n"
    "held (its declared shape) or given per step (a 2-D array of shape\n"
    "(n + 1, size): row i for evaluation i).  The inputs and the bound array are\n"
    "read once, at the start; all are checked like a call's.\n"
    "Raises FloatingPointError naming the step i whose new state X[i + 1] is not\n"
    "finite.  Releases the GIL while it runs.");

static PyMethodDef Kernel_methods[] = {
    {"rollout", (PyCFunction)(void (*)(void))Kernel_rollout, METH_FASTCALL, Kernel_rollout_doc},
    {NULL, NULL, 0, NULL}};

/* ------------------------------------------------------------------------ */
/* Construction                                                              */

/* Parse an int (vector of that length) or a tuple of 0..2 ints into *s. */
static int
kc_parse_shape(PyObject *o, kc_shape *s, int allow_int, const char *what, Py_ssize_t pos)
{
    Py_ssize_t nd, i;
    s->dims[0] = s->dims[1] = 1;
    if (allow_int && PyLong_Check(o)) {
        Py_ssize_t n = PyLong_AsSsize_t(o);
        if (n == -1 && PyErr_Occurred()) return -1;
        if (n < 0) goto bad;
        s->ndim = 1;
        s->dims[0] = n;
        s->size = n;
        return 0;
    }
    if (!PyTuple_Check(o)) goto bad;
    nd = PyTuple_GET_SIZE(o);
    if (nd > 2) goto bad;
    s->ndim = (int)nd;
    s->size = 1;
    for (i = 0; i < nd; i++) {
        Py_ssize_t n;
        PyObject *item = PyTuple_GET_ITEM(o, i);
        if (!PyLong_Check(item)) goto bad;
        n = PyLong_AsSsize_t(item);
        if (n == -1 && PyErr_Occurred()) return -1;
        if (n < 0) goto bad;
        s->dims[i] = n;
        if (n != 0 && s->size > PY_SSIZE_T_MAX / 8 / n) goto bad;
        s->size *= n;
    }
    return 0;
bad:
    PyErr_Format(PyExc_ValueError,
                 "Kernel: %s[%zd] must be %sa tuple of at most 2 non-negative ints, got %R", what,
                 pos, allow_int ? "an int or " : "", o);
    return -1;
}

static int
Kernel_traverse(Kernel *k, visitproc visit, void *arg)
{
    Py_VISIT(k->bound);
    Py_VISIT(k->owner);
    return 0;
}

static int
Kernel_clear(Kernel *k)
{
    Py_CLEAR(k->bound);
    Py_CLEAR(k->owner);
    return 0;
}

static void
Kernel_dealloc(Kernel *k)
{
    PyObject_GC_UnTrack(k);
    Kernel_clear(k);
    Py_CLEAR(k->name);
    Py_CLEAR(k->in_names);
    Py_CLEAR(k->arg_names);
    Py_CLEAR(k->out_shapes);
    PyMem_Free((void *)k->arg);
    PyMem_Free(k->res);
    PyMem_Free(k->iw);
    PyMem_Free(k->w);
    Py_TYPE(k)->tp_free((PyObject *)k);
}

static PyObject *
Kernel_new(PyTypeObject *type, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"name",       "eval_addr",   "work_addr",   "in_names",
                             "in_sizes",   "out_shapes",  "bound_index", "bound_array",
                             "owner",      NULL};
    PyObject *name, *eval_addr, *work_addr, *in_names, *in_sizes, *out_shapes, *bound_array;
    PyObject *owner = Py_None;
    int bound_index;
    Kernel *k;
    Py_ssize_t i, nfree = 0;
    void *eval_ptr, *work_ptr;
    kc_work_t work;
    long long sa = 0, sr = 0, si = 0, sw = 0;

    if (!PyArg_ParseTupleAndKeywords(args, kwds, "UOOO!O!O!iO|O:Kernel", kwlist, &name,
                                     &eval_addr, &work_addr, &PyTuple_Type, &in_names,
                                     &PyTuple_Type, &in_sizes, &PyTuple_Type, &out_shapes,
                                     &bound_index, &bound_array, &owner))
        return NULL;

    eval_ptr = PyLong_AsVoidPtr(eval_addr);
    if (eval_ptr == NULL && PyErr_Occurred()) return NULL;
    work_ptr = PyLong_AsVoidPtr(work_addr);
    if (work_ptr == NULL && PyErr_Occurred()) return NULL;
    if (eval_ptr == NULL || work_ptr == NULL) {
        PyErr_SetString(PyExc_ValueError, "Kernel: eval_addr and work_addr must be non-zero");
        return NULL;
    }

    k = (Kernel *)type->tp_alloc(type, 0);
    if (k == NULL) return NULL;
    /* tp_alloc zero-fills: every pointer below starts NULL, so dealloc is safe. */
    k->vectorcall = Kernel_vectorcall;
    k->eval = (kc_eval_t)eval_ptr;
    work = (kc_work_t)work_ptr;
    Py_INCREF(name);
    k->name = name;
    k->bound_index = -1;

    k->n_in = PyTuple_GET_SIZE(in_names);
    k->n_out = PyTuple_GET_SIZE(out_shapes);
    if (k->n_in > KC_MAXIO || k->n_out > KC_MAXIO) {
        PyErr_Format(PyExc_ValueError, "Kernel %U: at most %d inputs and outputs", name, KC_MAXIO);
        goto fail;
    }
    if (PyTuple_GET_SIZE(in_sizes) != k->n_in) {
        PyErr_Format(PyExc_ValueError, "Kernel %U: %zd input names but %zd input sizes", name,
                     k->n_in, PyTuple_GET_SIZE(in_sizes));
        goto fail;
    }
    for (i = 0; i < k->n_in; i++) {
        if (!PyUnicode_Check(PyTuple_GET_ITEM(in_names, i))) {
            PyErr_Format(PyExc_TypeError, "Kernel %U: in_names[%zd] must be a str", name, i);
            goto fail;
        }
        if (kc_parse_shape(PyTuple_GET_ITEM(in_sizes, i), &k->in_shape[i], 1, "in_sizes", i) < 0)
            goto fail;
    }
    for (i = 0; i < k->n_out; i++) {
        if (kc_parse_shape(PyTuple_GET_ITEM(out_shapes, i), &k->out_shape[i], 0, "out_shapes",
                           i) < 0)
            goto fail;
    }
    Py_INCREF(in_names);
    k->in_names = in_names;
    Py_INCREF(out_shapes);
    k->out_shapes = out_shapes;

    /* Bound input. */
    if (bound_index != -1) {
        PyArrayObject *b;
        if (bound_index < 0 || bound_index >= k->n_in) {
            PyErr_Format(PyExc_ValueError, "Kernel %U: bound_index %d out of range for %zd inputs",
                         name, bound_index, k->n_in);
            goto fail;
        }
        if (!PyArray_Check(bound_array)) {
            PyErr_Format(PyExc_TypeError, "Kernel %U: bound_array must be a numpy.ndarray", name);
            goto fail;
        }
        b = (PyArrayObject *)bound_array;
        if (PyArray_TYPE(b) != NPY_DOUBLE || !PyArray_IS_C_CONTIGUOUS(b) ||
            !PyArray_ISBEHAVED_RO(b)) {
            PyErr_Format(PyExc_TypeError,
                         "Kernel %U: bound_array must be an aligned, native-order, C-contiguous "
                         "float64 array", name);
            goto fail;
        }
        if (PyArray_SIZE(b) != k->in_shape[bound_index].size) {
            PyErr_Format(PyExc_ValueError, "Kernel %U: %U expects %zd elements, bound_array has %zd",
                         name, PyTuple_GET_ITEM(in_names, bound_index),
                         (Py_ssize_t)k->in_shape[bound_index].size, (Py_ssize_t)PyArray_SIZE(b));
            goto fail;
        }
        k->bound_index = bound_index;
        Py_INCREF(bound_array);
        k->bound = bound_array;
    }
    k->arg_names = PyTuple_New(k->n_in - (k->bound != NULL));
    if (k->arg_names == NULL) goto fail;
    for (i = 0; i < k->n_in; i++) {
        PyObject *s;
        if (i == k->bound_index) continue;
        k->free_idx[nfree] = i;
        s = PyTuple_GET_ITEM(in_names, i);
        Py_INCREF(s);
        PyTuple_SET_ITEM(k->arg_names, nfree, s);
        nfree++;
    }
    k->n_free = nfree;
    if (owner != Py_None) {
        Py_INCREF(owner);
        k->owner = owner;
    }

    /* Work arrays, allocated once. */
    if (work(&sa, &sr, &si, &sw) != 0) {
        PyErr_Format(PyExc_RuntimeError, "kernel %U: work-size query failed", name);
        goto fail;
    }
    if (sa < k->n_in || sr < k->n_out || si < 0 || sw < 0) {
        PyErr_Format(PyExc_RuntimeError,
                     "kernel %U: work sizes (arg=%lld, res=%lld, iw=%lld, w=%lld) do not fit "
                     "%zd inputs and %zd outputs", name, sa, sr, si, sw, k->n_in, k->n_out);
        goto fail;
    }
    k->sz_arg = sa;
    k->sz_res = sr;
    k->sz_iw = si;
    k->sz_w = sw;
    k->arg = (const double **)PyMem_Calloc((size_t)(sa ? sa : 1), sizeof(double *));
    k->res = (double **)PyMem_Calloc((size_t)(sr ? sr : 1), sizeof(double *));
    k->iw = (long long *)PyMem_Calloc((size_t)(si ? si : 1), sizeof(long long));
    k->w = (double *)PyMem_Calloc((size_t)(sw ? sw : 1), sizeof(double));
    if (!k->arg || !k->res || !k->iw || !k->w) {
        PyErr_NoMemory();
        goto fail;
    }
    return (PyObject *)k;

fail:
    Py_DECREF(k);
    return NULL;
}

/* ------------------------------------------------------------------------ */
/* Attributes                                                                */

static PyObject *
Kernel_get_bound(Kernel *k, void *closure)
{
    PyObject *r = k->bound ? k->bound : Py_None;
    Py_INCREF(r);
    return r;
}

static PyObject *
Kernel_get_work_sizes(Kernel *k, void *closure)
{
    return Py_BuildValue("(LLLL)", k->sz_arg, k->sz_res, k->sz_iw, k->sz_w);
}

static PyObject *
Kernel_repr(Kernel *k)
{
    return PyUnicode_FromFormat("<dualarm._kernels.Kernel %U%R -> %R>", k->name, k->arg_names,
                                k->out_shapes);
}

static PyMemberDef Kernel_members[] = {
    {"name", T_OBJECT_EX, offsetof(Kernel, name), READONLY, "Kernel name."},
    {"in_names", T_OBJECT_EX, offsetof(Kernel, in_names), READONLY,
     "Names of all inputs, the bound one included."},
    {"arg_names", T_OBJECT_EX, offsetof(Kernel, arg_names), READONLY,
     "Names of the inputs a call takes, in order."},
    {"out_shapes", T_OBJECT_EX, offsetof(Kernel, out_shapes), READONLY, "Output shapes."},
    {"bound_index", T_INT, offsetof(Kernel, bound_index), READONLY,
     "Index of the bound input, -1 if none."},
    {NULL}};

static PyGetSetDef Kernel_getset[] = {
    {"bound", (getter)Kernel_get_bound, NULL, "The bound array (read at every call), or None.",
     NULL},
    {"work_sizes", (getter)Kernel_get_work_sizes, NULL, "(sz_arg, sz_res, sz_iw, sz_w).", NULL},
    {NULL}};

PyDoc_STRVAR(Kernel_doc,
             "Kernel(name, eval_addr, work_addr, in_names, in_sizes, out_shapes, bound_index,\n"
             "       bound_array, owner=None)\n"
             "--\n\n"
             "Caller for one CasADi-generated C function (dense inputs and outputs).\n\n"
             "in_sizes[i] is an int n (a vector of n elements) or a shape tuple: () for a\n"
             "scalar, (n,) for a vector, (r, c) for a column-major matrix.  out_shapes uses\n"
             "the tuple form.  Input bound_index (-1: none) is read from bound_array, a\n"
             "float64 C-contiguous array, at every call.  owner is kept alive with the\n"
             "kernel (pass the shared library).  k(*args) takes the other inputs in order.");

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "dualarm._kernels.Kernel",
    .tp_basicsize = sizeof(Kernel),
    .tp_dealloc = (destructor)Kernel_dealloc,
    .tp_vectorcall_offset = offsetof(Kernel, vectorcall),
    .tp_repr = (reprfunc)Kernel_repr,
    .tp_call = PyVectorcall_Call,
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_doc = Kernel_doc,
    .tp_traverse = (traverseproc)Kernel_traverse,
    .tp_clear = (inquiry)Kernel_clear,
    .tp_members = Kernel_members,
    .tp_methods = Kernel_methods,
    .tp_getset = Kernel_getset,
    .tp_new = Kernel_new,
};

#ifndef DUALARM_MANIFEST_SHA256
#error "build with -DDUALARM_MANIFEST_SHA256=\"<hex>\" (setup.py does)"
#endif

static struct PyModuleDef kcall_module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "dualarm._kernels",
    .m_doc = "The generated kernels and a minimal-overhead caller for them.",
    .m_size = -1,
};

PyMODINIT_FUNC
PyInit__kernels(void)
{
    PyObject *m;
    import_array();
    if (PyType_Ready(&KernelType) < 0) return NULL;
    m = PyModule_Create(&kcall_module);
    if (m == NULL) return NULL;
    Py_INCREF(&KernelType);
    if (PyModule_AddObject(m, "Kernel", (PyObject *)&KernelType) < 0) {
        Py_DECREF(&KernelType);
        Py_DECREF(m);
        return NULL;
    }
    if (PyModule_AddStringConstant(m, "MANIFEST_SHA256", DUALARM_MANIFEST_SHA256) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
