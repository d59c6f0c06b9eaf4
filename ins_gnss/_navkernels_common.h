/* What the translation units of the _navkernels extension share (_navkernels.c: the module;
 * _navkernels_common.c: the buffer checks and the BLAS / LAPACK loader; _navkernels_strapdown.c,
 * _covariance.c and _update.c: the kernels). Every function declared here is hidden from other
 * libraries.
 */
#ifndef INS_GNSS_NAVKERNELS_COMMON_H
#define INS_GNSS_NAVKERNELS_COMMON_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#if defined(__GNUC__)
#define NK_HIDDEN __attribute__((visibility("hidden")))
#else
#define NK_HIDDEN
#endif

/* ------------------------------------------------------------------ buffers */
typedef struct {
    Py_buffer view;
    int held;
} Buf;

/* What a buffer must be: `count` float64 values in all; with lead > 0 and ndim >= 2, the first
   axis must have `lead` entries (count / lead values each). count < 0: any count (returned). */
typedef struct {
    const char *name;
    Py_ssize_t count;
    Py_ssize_t lead;
} Spec;

NK_HIDDEN Py_ssize_t get_buffer(PyObject *obj, Buf *b, int writable, const Spec *spec);
NK_HIDDEN void release(Buf *bufs, int count);
/* All `count` buffers of a call, buffer i writable when bit i of `writable` is set; on an
   error every buffer taken so far is released and -1 returned (with the exception set). */
NK_HIDDEN int get_buffers(PyObject **objs, Buf *bufs, int count, unsigned writable,
                          const Spec *specs);

#define D(b) ((double *)(b).view.buf)

/* ------------------------------------------------------------------ 3-vectors, 3x3 */
static inline void cross3(const double *a, const double *b, double *out)
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static inline void matmul3(const double *A, const double *B, double *out)
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            out[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
}

/* R = I + a K + b K^2 with K = [phi x] and K^2 = phi phi^T - t2 I (t2 = |phi|^2), written out:
   the rotation both Rodrigues forms (the strapdown's series and the correction's
   frames.rotation_matrix) end in, a and b their own */
static inline void rodrigues_terms(const double *phi, double t2, double a, double b, double *R)
{
    double x = phi[0], y = phi[1], z = phi[2];
    R[0] = 1.0 + b * (x * x - t2);
    R[1] = -a * z + b * x * y;
    R[2] = a * y + b * x * z;
    R[3] = a * z + b * x * y;
    R[4] = 1.0 + b * (y * y - t2);
    R[5] = -a * x + b * y * z;
    R[6] = -a * y + b * x * z;
    R[7] = a * x + b * y * z;
    R[8] = 1.0 + b * (z * z - t2);
}

static inline void matvec3(const double *A, const double *x, double *out)
{
    for (int i = 0; i < 3; i++)
        out[i] = A[3 * i] * x[0] + A[3 * i + 1] * x[1] + A[3 * i + 2] * x[2];
}


/* ------------------------------------------------------------------ BLAS and LAPACK */
/* BLAS dgemm and LAPACK dgesv as scipy exports them (scipy.linalg.cython_blas and
   cython_lapack): the LAPACK filter.solve calls, and an OpenBLAS that rounds the kernels'
   products as numpy's ndarray.dot does with the pip wheels (the tests check it), so that a
   kernel and its Python twin agree to the bit. Loaded at the first call (scipy is imported by
   filterpy already); a failure is an ImportError, the callers' cue for the twin. */
typedef void (*dgemm_fn)(char *, char *, int *, int *, int *, double *, double *, int *,
                         double *, int *, double *, double *, int *);
typedef void (*dgesv_fn)(int *, int *, double *, int *, int *, double *, int *, int *);
NK_HIDDEN extern dgemm_fn blas_dgemm;
NK_HIDDEN extern dgesv_fn lapack_dgesv;
/* Load blas_dgemm and lapack_dgesv once; 0, or -1 with the exception set. */
NK_HIDDEN int load_linear_algebra(void);

/* the kernels (their documentation is beside their definitions) */
NK_HIDDEN PyObject *mechanize(PyObject *self, PyObject *args);
NK_HIDDEN PyObject *discretize(PyObject *self, PyObject *args);
NK_HIDDEN PyObject *interval(PyObject *self, PyObject *args);
NK_HIDDEN PyObject *user_frames(PyObject *self, PyObject *args);
NK_HIDDEN PyObject *gnss_innovation(PyObject *self, PyObject *args);
NK_HIDDEN PyObject *all_finite(PyObject *self, PyObject *args);
NK_HIDDEN PyObject *symmetrize(PyObject *self, PyObject *args);
NK_HIDDEN PyObject *correction(PyObject *self, PyObject *args);
NK_HIDDEN PyObject *gate_statistics(PyObject *self, PyObject *args);
NK_HIDDEN PyObject *learn_scale(PyObject *self, PyObject *args);
NK_HIDDEN PyObject *orthonormalize(PyObject *self, PyObject *args);
NK_HIDDEN int add_learn_constants(PyObject *m);

#endif
