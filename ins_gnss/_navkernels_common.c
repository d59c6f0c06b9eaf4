/* What the kernels of the _navkernels extension share: the buffer checks and the BLAS / LAPACK
 * loader (declared in _navkernels_common.h; the module and its conventions: _navkernels.c). */
#include "_navkernels_common.h"

/* ------------------------------------------------------------------ buffers */
static int is_double_format(const char *format)
{
    if (format == NULL)                 /* no format given: unsigned bytes, not doubles */
        return 0;
    if (format[0] == '@' || format[0] == '=' ||
        (format[0] == '<' && PY_LITTLE_ENDIAN) || (format[0] == '>' && !PY_LITTLE_ENDIAN))
        format++;
    return format[0] == 'd' && format[1] == '\0';
}

Py_ssize_t get_buffer(PyObject *obj, Buf *b, int writable, const Spec *spec)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0)
        return -1;
    b->held = 1;
    if (!is_double_format(b->view.format) || b->view.itemsize != (Py_ssize_t)sizeof(double)) {
        PyErr_Format(PyExc_ValueError, "%s: expected float64 values, got format '%s'",
                     spec->name, b->view.format ? b->view.format : "B");
        return -1;
    }
    Py_ssize_t count = b->view.len / (Py_ssize_t)sizeof(double);
    if (spec->count >= 0 && count != spec->count) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd float64 values, got %zd",
                     spec->name, spec->count, count);
        return -1;
    }
    if (spec->lead > 0 && b->view.ndim >= 1 && b->view.shape != NULL &&
        (b->view.ndim >= 2 || spec->count != spec->lead) && b->view.shape[0] != spec->lead) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd rows, got shape[0] = %zd",
                     spec->name, spec->lead, b->view.shape[0]);
        return -1;
    }
    return count;
}

void release(Buf *bufs, int count)
{
    for (int i = 0; i < count; i++)
        if (bufs[i].held)
            PyBuffer_Release(&bufs[i].view);
}

/* All `count` buffers of a call, buffer i writable when bit i of `writable` is set; on an
   error every buffer taken so far is released and -1 returned (with the exception set). */
int get_buffers(PyObject **objs, Buf *bufs, int count, unsigned writable,
                       const Spec *specs)
{
    memset(bufs, 0, (size_t)count * sizeof(Buf));
    for (int i = 0; i < count; i++)
        if (get_buffer(objs[i], &bufs[i], (writable >> i) & 1u, &specs[i]) < 0) {
            release(bufs, count);
            return -1;
        }
    return 0;
}


dgemm_fn blas_dgemm = NULL;
dgesv_fn lapack_dgesv = NULL;

static void *scipy_routine(const char *module_name, const char *routine)
{
    void *pointer = NULL;
    PyObject *module = PyImport_ImportModule(module_name);
    if (module == NULL)
        return NULL;
    PyObject *capi = PyObject_GetAttrString(module, "__pyx_capi__");
    Py_DECREF(module);
    if (capi == NULL) {                 /* (an ImportError, the callers' cue for the twin) */
        PyErr_Clear();
        PyErr_Format(PyExc_ImportError, "%s exports no C routines", module_name);
        return NULL;
    }
    PyObject *capsule = PyDict_GetItemString(capi, routine);     /* borrowed */
    if (capsule == NULL)
        PyErr_Format(PyExc_ImportError, "%s has no %s", module_name, routine);
    else if ((pointer = PyCapsule_GetPointer(capsule, PyCapsule_GetName(capsule))) == NULL) {
        PyErr_Clear();
        PyErr_Format(PyExc_ImportError, "%s: %s is not a C routine", module_name, routine);
    }
    Py_DECREF(capi);
    return pointer;
}

int load_linear_algebra(void)
{
    if (blas_dgemm != NULL && lapack_dgesv != NULL)
        return 0;
    blas_dgemm = (dgemm_fn)scipy_routine("scipy.linalg.cython_blas", "dgemm");
    if (blas_dgemm == NULL)
        return -1;
    lapack_dgesv = (dgesv_fn)scipy_routine("scipy.linalg.cython_lapack", "dgesv");
    return lapack_dgesv == NULL ? -1 : 0;
}
