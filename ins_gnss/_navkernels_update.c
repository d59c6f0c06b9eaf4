/* The update's kernels: its epilogue, the gate's statistic, the noise scales' lesson, the
 * polar step (_navkernels extension: the module and its conventions are in _navkernels.c). */
#include "_navkernels_common.h"

/* ------------------------------------------------------------------ the update's epilogue */
/* all_finite(a, b, ...): whether every value of every float64 buffer is finite (what
   all(np.isfinite(x).all() for x in arrays) says, in one call: the check after every update). */
PyObject *all_finite(PyObject *self, PyObject *args)
{
    (void)self;
    Py_ssize_t count = PyTuple_GET_SIZE(args);
    int finite = 1;
    for (Py_ssize_t k = 0; k < count && finite; k++) {
        Buf b;
        memset(&b, 0, sizeof b);
        const Spec spec = {"all_finite", -1, 0};
        Py_ssize_t size = get_buffer(PyTuple_GET_ITEM(args, k), &b, 0, &spec);
        if (size < 0) {
            release(&b, 1);
            return NULL;
        }
        const double *x = D(b);
        for (Py_ssize_t i = 0; i < size; i++)
            if (!isfinite(x[i])) {
                finite = 0;
                break;
            }
        release(&b, 1);
    }
    return PyBool_FromLong(finite);
}

/* symmetrize(n, P): P <- (P + P^T) / 2 in place, P (n, n); each pair's sum once (IEEE addition
   commutes: what P += P.T.copy(); P *= 0.5 gives). */
PyObject *symmetrize(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o[1];
    Buf b[1];
    Py_ssize_t n;
    if (!PyArg_ParseTuple(args, "nO", &n, &o[0]))
        return NULL;
    if (n < 0 || n > 4096) {
        PyErr_SetString(PyExc_ValueError, "symmetrize: n must be in [0, 4096]");
        return NULL;
    }
    const Spec specs[1] = {{"P", n * n, 0}};
    if (get_buffers(o, b, 1, 0x1u, specs) < 0)
        return NULL;
    double *P = D(b[0]);
    for (Py_ssize_t i = 0; i < n; i++)
        for (Py_ssize_t j = i; j < n; j++) {
            double s = (P[i * n + j] + P[j * n + i]) * 0.5;
            P[i * n + j] = s;
            P[j * n + i] = s;
        }
    release(b, 1);
    Py_RETURN_NONE;
}

/* correction(dx, v, r, b_a, b_g, C_b_t, C_out, out): the closed-loop correction's rotation
   and sums (strapdown.NavState.corrected): R = exp([dpsi x]) by frames.rotation_matrix's
   Rodrigues (a = sin|dpsi| / |dpsi|, b = (1 - cos|dpsi|) / |dpsi|^2; a = 1, b = 1/2 below
   |dpsi|^2 = 1e-16), dpsi = dx[0:3]; C_out = R C_b_t (Eq. 25) by scipy's BLAS dgemm
   (ndarray.dot's bits with the pip wheels: _navkernels_common.h);
   out = (v + dx[3:6], r + dx[6:9], b_a + dx[9:12], b_g + dx[12:15]). dx has at least 15
   values. */
PyObject *correction(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o[8];
    Buf b[8];
    if (!PyArg_ParseTuple(args, "OOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                          &o[7]))
        return NULL;
    if (load_linear_algebra() < 0)
        return NULL;
    const Spec specs[8] = {{"dx", -1, 0}, {"v", 3, 0}, {"r", 3, 0}, {"b_a", 3, 0},
                           {"b_g", 3, 0}, {"C_b_t", 9, 0}, {"C_out", 9, 0}, {"out", 12, 0}};
    if (get_buffers(o, b, 8, 0xC0u, specs) < 0)
        return NULL;
    if (b[0].view.len / (Py_ssize_t)sizeof(double) < 15) {
        PyErr_SetString(PyExc_ValueError, "correction: dx must have at least 15 values");
        release(b, 8);
        return NULL;
    }
    const double *dx = D(b[0]);
    double *C = D(b[5]), *C_out = D(b[6]), *out = D(b[7]);
    double R[9];
    double x = dx[0], y = dx[1], z = dx[2];
    double angle2 = x * x + y * y + z * z, a, c;
    if (angle2 < 1e-16) {
        a = 1.0;
        c = 0.5;
    } else {
        double angle = sqrt(angle2);
        a = sin(angle) / angle;
        c = (1.0 - cos(angle)) / angle2;
    }
    rodrigues_terms(dx, angle2, a, c, R);
    {                                   /* row-major R C as column-major (R C)^T = C^T R^T */
        char N = 'N';
        int three = 3;
        double one = 1.0, zero = 0.0;
        double product[9];              /* (C_out may be C_b_t itself) */
        blas_dgemm(&N, &N, &three, &three, &three, &one, C, &three, R, &three, &zero, product,
                   &three);
        memcpy(C_out, product, sizeof product);
    }
    for (int k = 0; k < 4; k++) {
        const double *base = D(b[1 + k]);
        for (int i = 0; i < 3; i++)
            out[3 * k + i] = base[i] + dx[3 + 3 * k + i];
    }
    release(b, 8);
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ the gate's statistic */
#define MAX_GATE_ROWS 64
#define MAX_SEQUENTIAL_DOT 16   /* = update_step.MAX_SEQUENTIAL_DOT */

/* x^T A^-1 x by dgesv on copies (A row-major (m, m), taken column-major as the Python twin's
   f2py call takes it), the dot product summed in order; 0 or dgesv's info > 0 (singular). */
static int quadratic_form(const double *A, const double *x, int m, double *out)
{
    double a[MAX_GATE_ROWS * MAX_GATE_ROWS], y[MAX_GATE_ROWS];
    int ipiv[MAX_GATE_ROWS], nrhs = 1, lda = m, info = 0;
    for (int i = 0; i < m; i++) {
        y[i] = x[i];
        for (int j = 0; j < m; j++)
            a[i + j * m] = A[i * m + j];
    }
    lapack_dgesv(&m, &nrhs, a, &lda, ipiv, y, &lda, &info);
    if (info > 0)
        return info;
    double q = 0.0;
    for (int i = 0; i < m; i++)
        q += x[i] * y[i];
    *out = q;
    return 0;
}

/* gate_statistics(P, H, nis, dz_1, R_1, scale_1, S_1, dz_2, ...): the innovation gate's
   statistics of the k measurements of one epoch (update_step), stacked in H (m, n) with
   m = the sum of their sizes: HPH^T = H P H^T, and per measurement j of size d_j (its rows of
   H), S_j = HPH^T[j, j] + R_j and NIS_file = dz_j^T S_j^-1 dz_j; with scale_j != 1 then
   S_j <- S_j + (scale_j - 1) R_j and NIS = dz_j^T S_j^-1 dz_j (else NIS = NIS_file). Written:
   S_j (d_j, d_j) and nis (2 k) = (NIS_file, NIS) per measurement; a dz_j with a value that is
   not finite gives NaN for both and S_j unscaled. Returns 0, or j (1-based) when S_j is
   singular (the twin's LinAlgError). */
PyObject *gate_statistics(PyObject *self, PyObject *args)
{
    (void)self;
    Py_ssize_t nargs = PyTuple_GET_SIZE(args);
    if (nargs < 7 || (nargs - 3) % 4 != 0) {
        PyErr_SetString(PyExc_TypeError, "gate_statistics(P, H, nis, dz_1, R_1, scale_1, S_1, "
                        "...): one (dz, R, scale, S) per measurement");
        return NULL;
    }
    if (load_linear_algebra() < 0)
        return NULL;
    int k = (int)((nargs - 3) / 4);
    Buf head[3];
    PyObject *o[3] = {PyTuple_GET_ITEM(args, 0), PyTuple_GET_ITEM(args, 1),
                      PyTuple_GET_ITEM(args, 2)};
    const Spec specs[3] = {{"P", -1, 0}, {"H", -1, 0}, {"nis", 2 * (Py_ssize_t)k, 0}};
    if (get_buffers(o, head, 3, 0x4u, specs) < 0)
        return NULL;
    Py_ssize_t p_size = head[0].view.len / (Py_ssize_t)sizeof(double);
    Py_ssize_t h_size = head[1].view.len / (Py_ssize_t)sizeof(double);
    int n = (int)sqrt((double)p_size);
    if (n <= 0 || (Py_ssize_t)n * n != p_size || n > 4096 || h_size % n != 0
        || h_size / n > MAX_GATE_ROWS) {
        PyErr_Format(PyExc_ValueError, "gate_statistics: P must be (n, n) and H (m <= %d, n), "
                     "got %zd and %zd values", MAX_GATE_ROWS, p_size, h_size);
        release(head, 3);
        return NULL;
    }
    int m = (int)(h_size / n);
    if (m < 2) {
        /* numpy takes a one-row H to dgemv and ddot, whose sums differ from dgemm's */
        PyErr_SetString(PyExc_ValueError, "gate_statistics: H must have 2 rows or more (the "
                        "Python twin takes one row)");
        release(head, 3);
        return NULL;
    }
    const double *P = D(head[0]), *H = D(head[1]);
    double *nis = D(head[2]);
    double *HP = PyMem_Malloc((size_t)m * (size_t)n * sizeof(double));
    double HPHt[MAX_GATE_ROWS * MAX_GATE_ROWS];
    if (HP == NULL) {
        release(head, 3);
        return PyErr_NoMemory();
    }
    /* HP = H P and HPH^T = HP H^T, row-major, as numpy's row-major calls reach dgemm: the
       column-major (H P)^T = P^T H^T, and (HP H^T)^T = H HP^T */
    {
        char N = 'N', T = 'T';
        double one = 1.0, zero = 0.0;
        blas_dgemm(&N, &N, &n, &m, &n, &one, (double *)P, &n, (double *)H, &n, &zero, HP, &n);
        blas_dgemm(&T, &N, &m, &m, &n, &one, (double *)H, &n, HP, &n, &zero, HPHt, &m);
    }
    PyMem_Free(HP);
    int row = 0, status = 0;
    for (int j = 0; j < k && status == 0; j++) {
        PyObject *scale_obj = PyTuple_GET_ITEM(args, 3 + 4 * j + 2);
        double scale = PyFloat_AsDouble(scale_obj);
        if (scale == -1.0 && PyErr_Occurred()) {
            status = -1;
            break;
        }
        Buf b[3];
        PyObject *ob[3] = {PyTuple_GET_ITEM(args, 3 + 4 * j), PyTuple_GET_ITEM(args, 3 + 4 * j + 1),
                           PyTuple_GET_ITEM(args, 3 + 4 * j + 3)};
        const Spec bs[3] = {{"dz", -1, 0}, {"R", -1, 0}, {"S", -1, 0}};
        if (get_buffers(ob, b, 3, 0x4u, bs) < 0) {
            status = -1;
            break;
        }
        int d = (int)(b[0].view.len / (Py_ssize_t)sizeof(double));
        /* d < MAX_SEQUENTIAL_DOT: numpy's ddot sums a shorter vector term by term, as here */
        if (d <= 0 || d >= MAX_SEQUENTIAL_DOT || row + d > m
            || b[1].view.len != (Py_ssize_t)(d * d * sizeof(double))
            || b[2].view.len != (Py_ssize_t)(d * d * sizeof(double))) {
            PyErr_Format(PyExc_ValueError, "gate_statistics: measurement %d: dz (d < %d,), R "
                         "and S (d, d) within H's %d rows", j + 1, MAX_SEQUENTIAL_DOT, m);
            release(b, 3);
            status = -1;
            break;
        }
        const double *dz = D(b[0]), *R = D(b[1]);
        double *S = D(b[2]);
        for (int r = 0; r < d; r++)
            for (int c = 0; c < d; c++)
                S[r * d + c] = HPHt[(row + r) * m + row + c] + R[r * d + c];
        int finite = 1;
        for (int r = 0; r < d; r++)
            finite &= isfinite(dz[r]) != 0;
        if (!finite) {
            nis[2 * j] = nis[2 * j + 1] = NAN;
        } else if (quadratic_form(S, dz, d, &nis[2 * j]) != 0) {
            status = j + 1;
        } else if (scale != 1.0) {
            for (int i = 0; i < d * d; i++)
                S[i] = S[i] + (scale - 1.0) * R[i];
            if (quadratic_form(S, dz, d, &nis[2 * j + 1]) != 0)
                status = j + 1;
        } else {
            nis[2 * j + 1] = nis[2 * j];
        }
        release(b, 3);
        row += d;
    }
    release(head, 3);
    if (status < 0)
        return NULL;
    return PyLong_FromLong(status);
}



/* ------------------------------------------------------------------ the noise scales */
/* adaptive.py's constants (the module's LEARN_CONSTANTS, which a test holds to adaptive's) */
#define LS_CLIP 3.0
#define LS_LEVEL_CLIP 1.5
#define LS_RATE 0.1
#define LS_RHO_RATE 0.02
#define LS_MIN_PAIRS 20
#define LS_SHIFT_GAIN 0.3
#define LS_DEADBAND 0.5
#define LS_GAIN 0.05
#define LS_RHO 0.15
#define LS_W_CLIP 3.0
#define LS_SCALE_MIN 1e-2
#define LS_SCALE_MAX 1e4
#define LS_MAX_PAIR_GAP 5.0
#define LS_MAX_DOF 64

static inline double ls_clip(double x, double limit)      /* min(limit, max(-limit, x)) */
{
    return x >= limit ? limit : (x < -limit ? -limit : x);
}

static inline double ls_bounded(double x)           /* min(SCALE_MAX, max(SCALE_MIN, x)) */
{
    double y = x > LS_SCALE_MIN ? x : LS_SCALE_MIN;
    return y < LS_SCALE_MAX ? y : LS_SCALE_MAX;
}

/* KindScale's attribute names, interned once (PyObject_GetAttrString makes a string a call) */
enum {LS_LEVEL, LS_RHO_NAME, LS_LAST_TIME, LS_BETA, LS_COUNT, LS_PAIRS, LS_REJECTED, LS_LAST_W,
      LS_NAMES};
static PyObject *ls_names[LS_NAMES];

static int intern_names(void)
{
    static const char *names[LS_NAMES] = {"level", "rho", "last_time", "beta", "count",
                                          "pairs", "rejected", "last_w"};
    for (int i = 0; i < LS_NAMES; i++)
        if (ls_names[i] == NULL && (ls_names[i] = PyUnicode_InternFromString(names[i])) == NULL)
            return -1;
    return 0;
}

static int get_double_attr(PyObject *o, int name, double *out)
{
    PyObject *v = PyObject_GetAttr(o, ls_names[name]);
    if (v == NULL)
        return -1;
    *out = PyFloat_AsDouble(v);
    Py_DECREF(v);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

static int get_long_attr(PyObject *o, int name, long *out)
{
    PyObject *v = PyObject_GetAttr(o, ls_names[name]);
    if (v == NULL)
        return -1;
    *out = PyLong_AsLong(v);
    Py_DECREF(v);
    return (*out == -1 && PyErr_Occurred()) ? -1 : 0;
}

static int set_double_attr(PyObject *o, int name, double value)
{
    PyObject *v = PyFloat_FromDouble(value);
    if (v == NULL)
        return -1;
    int status = PyObject_SetAttr(o, ls_names[name], v);
    Py_DECREF(v);
    return status;
}

static int set_long_attr(PyObject *o, int name, long value)
{
    PyObject *v = PyLong_FromLong(value);
    if (v == NULL)
        return -1;
    int status = PyObject_SetAttr(o, ls_names[name], v);
    Py_DECREF(v);
    return status;
}

/* learn_scale(s, dz, S, nis, accepted, time, informs_process_noise, expected, alpha): one
   measurement's lesson for the online noise scales (adaptive.NoiseScales.learn, whose Python
   twin adaptive._learn_scale is this statement for statement): s is the kind's KindScale
   (beta, level, rho, last_w, last_time, count, pairs, rejected read and written), dz (d,) the
   innovation, S (d, d) its covariance, nis its NIS (finite), expected E[log chi2(d)], alpha
   Q's scale; returns the new alpha. */
PyObject *learn_scale(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *s, *o[2];
    Buf b[2];
    double nis, time, expected, alpha;
    int accepted, informs;
    if (!PyArg_ParseTuple(args, "OOOdpdpdd", &s, &o[0], &o[1], &nis, &accepted, &time,
                          &informs, &expected, &alpha))
        return NULL;
    const Spec specs[2] = {{"dz", -1, 0}, {"S", -1, 0}};
    if (get_buffers(o, b, 2, 0x0u, specs) < 0)
        return NULL;
    Py_ssize_t dof = b[0].view.len / (Py_ssize_t)sizeof(double);
    if (dof < 1 || dof > LS_MAX_DOF || b[1].view.len != (Py_ssize_t)(dof * dof * sizeof(double))) {
        PyErr_Format(PyExc_ValueError, "learn_scale: dz must have 1 to %d values and S be "
                     "(d, d)", LS_MAX_DOF);
        release(b, 2);
        return NULL;
    }
    double w[LS_MAX_DOF];
    const double *dz = D(b[0]), *S = D(b[1]);
    for (Py_ssize_t i = 0; i < dof; i++) {
        double v = S[i * dof + i];
        w[i] = v > 0.0 ? ls_clip(dz[i] / sqrt(v), LS_W_CLIP) : 0.0;
    }
    release(b, 2);
    double level, rho, last_time, beta;
    long count, pairs, rejected;
    if (get_double_attr(s, LS_LEVEL, &level) < 0 || get_double_attr(s, LS_RHO_NAME, &rho) < 0
        || get_double_attr(s, LS_LAST_TIME, &last_time) < 0
        || get_double_attr(s, LS_BETA, &beta) < 0 || get_long_attr(s, LS_COUNT, &count) < 0
        || get_long_attr(s, LS_PAIRS, &pairs) < 0 || get_long_attr(s, LS_REJECTED, &rejected) < 0)
        return NULL;
    double ell = log(nis >= 1e-12 ? nis : 1e-12) - expected;
    ell = ls_clip(ell, LS_CLIP);
    level += LS_RATE * (ls_clip(ell, LS_LEVEL_CLIP) - level);
    count += 1;
    PyObject *new_last = Py_None;           /* the new last_w (a new list when accepted) */
    Py_INCREF(Py_None);
    if (accepted) {
        PyObject *last = PyObject_GetAttr(s, ls_names[LS_LAST_W]);
        if (last == NULL) {
            Py_DECREF(new_last);
            return NULL;
        }
        if (last != Py_None && PyList_Check(last) && PyList_GET_SIZE(last) == dof
            && time - last_time <= LS_MAX_PAIR_GAP) {
            double lag = 0.0;
            for (Py_ssize_t i = 0; i < dof; i++) {
                PyObject *item = PyList_GET_ITEM(last, i);
                Py_INCREF(item);                /* (its __float__ may run code) */
                double a = PyFloat_AsDouble(item);
                Py_DECREF(item);
                if (a == -1.0 && PyErr_Occurred()) {
                    Py_DECREF(last);
                    Py_DECREF(new_last);
                    return NULL;
                }
                lag += w[i] * a;
            }
            rho += LS_RHO_RATE * (lag / (double)dof - rho);
            pairs += 1;
        }
        Py_DECREF(last);
        Py_DECREF(new_last);
        new_last = PyList_New(dof);
        if (new_last == NULL)
            return NULL;
        for (Py_ssize_t i = 0; i < dof; i++) {
            PyObject *v = PyFloat_FromDouble(w[i]);
            if (v == NULL) {
                Py_DECREF(new_last);
                return NULL;
            }
            PyList_SET_ITEM(new_last, i, v);
        }
        last_time = time;
    } else {
        rejected += 1;
    }
    int white_known = pairs >= LS_MIN_PAIRS;
    if (fabs(level) > LS_DEADBAND) {
        double step = LS_GAIN * ell;
        int gain_wrong = informs && white_known && (level > 0.0 ? rho > LS_RHO : rho < -LS_RHO);
        if (gain_wrong)
            alpha = ls_bounded(alpha * exp(step));
        else
            beta = ls_bounded(beta * exp(step));
    } else if (informs && white_known && fabs(rho) > LS_RHO) {
        double shift = exp(LS_SHIFT_GAIN * (rho - copysign(LS_RHO, rho)));
        alpha = ls_bounded(alpha * shift);
        beta = ls_bounded(beta / shift);
    }
    /* every attribute written here, after everything that can fail but these writes (a
       KindScale that refuses one is a programming error: RuntimeError, not the twin's cue) */
    int status = PyObject_SetAttr(s, ls_names[LS_LAST_W], new_last);
    Py_DECREF(new_last);
    if (status < 0 || set_double_attr(s, LS_LAST_TIME, last_time) < 0
        || set_double_attr(s, LS_LEVEL, level) < 0 || set_double_attr(s, LS_RHO_NAME, rho) < 0
        || set_double_attr(s, LS_BETA, beta) < 0 || set_long_attr(s, LS_COUNT, count) < 0
        || set_long_attr(s, LS_PAIRS, pairs) < 0 || set_long_attr(s, LS_REJECTED, rejected) < 0) {
        PyObject *type, *value, *traceback;
        PyErr_Fetch(&type, &value, &traceback);
        PyErr_Format(PyExc_RuntimeError, "learn_scale: the KindScale refused a new value "
                     "(its other attributes may be updated)");
        Py_XDECREF(type);
        Py_XDECREF(value);
        Py_XDECREF(traceback);
        return NULL;
    }
    return PyFloat_FromDouble(alpha);
}


/* orthonormalize(C, out): out = C (3/2 I - 1/2 C^T C), the nearest rotation to a 3 x 3 C by
   one polar step (frames.orthonormalize), both products by scipy's BLAS dgemm (C^T C, which
   numpy takes to dsyrk, has the same bits for 3 x 3 with the pip wheels: the test holds the
   kernel to the numpy statement). */
PyObject *orthonormalize(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o[2];
    Buf b[2];
    if (!PyArg_ParseTuple(args, "OO", &o[0], &o[1]))
        return NULL;
    if (load_linear_algebra() < 0)
        return NULL;
    const Spec specs[2] = {{"C", 9, 0}, {"out", 9, 0}};
    if (get_buffers(o, b, 2, 0x2u, specs) < 0)
        return NULL;
    double C[9], CtC[9], M[9], product[9];
    memcpy(C, D(b[0]), sizeof C);       /* (out may be C itself) */
    char N = 'N', T = 'T';
    int three = 3;
    double one = 1.0, zero = 0.0;
    /* row-major C^T C as column-major (C^T C)^T = C^T C: op(A) = C^T stored as C's memory
       read column-major is C^T, so (C^T)(C^T)^T... = dgemm('N', 'T') on C's memory */
    blas_dgemm(&N, &T, &three, &three, &three, &one, C, &three, C, &three, &zero, CtC, &three);
    for (int i = 0; i < 9; i++)
        M[i] = (i % 4 == 0 ? 1.5 : 0.0) - 0.5 * CtC[i];
    /* row-major C M as column-major (C M)^T = M^T C^T */
    blas_dgemm(&N, &N, &three, &three, &three, &one, M, &three, C, &three, &zero, product, &three);
    memcpy(D(b[1]), product, sizeof product);
    release(b, 2);
    Py_RETURN_NONE;
}

/* The module's LEARN_CONSTANTS (learn_scale's constants, which a test holds to adaptive.py's)
   and the interned attribute names learn_scale uses; 0, or -1 with the exception set. */
int add_learn_constants(PyObject *m)
{
    if (intern_names() < 0)
        return -1;
    PyObject *constants = Py_BuildValue(
        "{s:d,s:d,s:d,s:d,s:i,s:d,s:d,s:d,s:d,s:d,s:d,s:d,s:d}", "CLIP", LS_CLIP,
        "LEVEL_CLIP", LS_LEVEL_CLIP, "RATE", LS_RATE, "RHO_RATE", LS_RHO_RATE,
        "MIN_PAIRS", LS_MIN_PAIRS, "SHIFT_GAIN", LS_SHIFT_GAIN, "DEADBAND", LS_DEADBAND,
        "GAIN", LS_GAIN, "RHO", LS_RHO, "W_CLIP", LS_W_CLIP, "SCALE_MIN", LS_SCALE_MIN,
        "SCALE_MAX", LS_SCALE_MAX, "MAX_PAIR_GAP", LS_MAX_PAIR_GAP);
    if (constants == NULL || PyModule_AddObject(m, "LEARN_CONSTANTS", constants) < 0) {
        Py_XDECREF(constants);
        return -1;
    }
    return 0;
}
