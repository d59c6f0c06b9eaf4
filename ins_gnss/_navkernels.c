/* Compiled kernels of the navigation engine: the per-sample loops that numpy can only
 * vectorize with overhead. ins_gnss/kernels.py holds the same algorithms in Python, statement
 * for statement (the fallback where this extension is not built, and its test oracle:
 * tests/test_navkernels.py compares the two):
 *
 *   mechanize(...)    one chunk of IMU increments through the tangential-frame mechanization
 *                     (seed Eq. 1, 4, 8) with two-sample coning and sculling, sample by sample;
 *   discretize(...)   Phi and Q_d of m covariance epochs (7th-order Taylor series with step
 *                     doubling) composed from the first epoch, Phi_0k = Phi_k ... Phi_1,
 *                     Q_0k = Phi_k Q_0(k-1) Phi_k^T + Q_k, for any state count;
 *   interval(...)     Phi and Q_d of one covariance interval of the bias-only model with a
 *                     diagonal G Q G^T (every GNSS fix's), F built from the interval's sums;
 *   user_frames(...)  NED velocity, Euler angles and the rotated sigmas of each solution row;
 *   gnss_innovation(...)  a GNSS position or velocity fix's innovation and H (every fix's);
 *   all_finite(...), symmetrize(...), correction(...)  the update's epilogue: the finite check,
 *                     P's symmetrization and the closed-loop correction's rotation and sums;
 *   gate_statistics(...)  an epoch's S = H P H^T + R and NIS per measurement (the gate's
 *                     statistic), through the BLAS and LAPACK routines numpy and scipy call;
 *   learn_scale(...)  one measurement's lesson for the online noise scales (adaptive.py);
 *   orthonormalize(...)  the nearest rotation to a 3 x 3 matrix (frames.orthonormalize).
 *
 * Arrays arrive through the buffer protocol and the outputs are written into buffers the
 * caller allocated, so no numpy headers are needed. Every buffer must be C-contiguous float64
 * (format 'd') with the documented shape: anything else raises ValueError (or BufferError for
 * a non-contiguous or read-only one), and so do dimensions whose products (the sizes checked)
 * would overflow Py_ssize_t: they are checked before they are multiplied. Only the public
 * CPython API is used.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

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

static int is_double_format(const char *format)
{
    if (format == NULL)                 /* no format given: unsigned bytes, not doubles */
        return 0;
    if (format[0] == '@' || format[0] == '=' ||
        (format[0] == '<' && PY_LITTLE_ENDIAN) || (format[0] == '>' && !PY_LITTLE_ENDIAN))
        format++;
    return format[0] == 'd' && format[1] == '\0';
}

static Py_ssize_t get_buffer(PyObject *obj, Buf *b, int writable, const Spec *spec)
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

static void release(Buf *bufs, int count)
{
    for (int i = 0; i < count; i++)
        if (bufs[i].held)
            PyBuffer_Release(&bufs[i].view);
}

/* All `count` buffers of a call, buffer i writable when bit i of `writable` is set; on an
   error every buffer taken so far is released and -1 returned (with the exception set). */
static int get_buffers(PyObject **objs, Buf *bufs, int count, unsigned writable,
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

static inline void matvec3(const double *A, const double *x, double *out)
{
    for (int i = 0; i < 3; i++)
        out[i] = A[3 * i] * x[0] + A[3 * i + 1] * x[1] + A[3 * i + 2] * x[2];
}

/* exp([phi x]) = I + a K + b K^2, a = sin(t)/t, b = (1 - cos t)/t^2 = 2 sin^2(t/2)/t^2 */
static void rodrigues(const double *phi, double *R)
{
    double t2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2];
    double a, b;
    if (t2 < 1e-12) {
        a = 1.0 - t2 / 6.0;
        b = 0.5 - t2 / 24.0;
    } else {
        double t = sqrt(t2), s = sin(0.5 * t);
        a = sin(t) / t;
        b = 2.0 * s * s / t2;
    }
    double x = phi[0], y = phi[1], z = phi[2];
    /* K^2 = phi phi^T - t2 I */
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

/* exp(-[w x] tau) for the Earth rate w: I - sin(|w| tau) K + 2 sin^2(|w| tau / 2) K^2, K = [u x] */
static void earth_rotation(const double *w, double tau, double *E)
{
    double norm = sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    memset(E, 0, 9 * sizeof(double));
    E[0] = E[4] = E[8] = 1.0;
    if (norm == 0.0)
        return;
    double u[3] = {w[0] / norm, w[1] / norm, w[2] / norm};
    double s = sin(norm * tau), h = sin(0.5 * norm * tau), c = 2.0 * h * h;
    double K[9] = {0, -u[2], u[1], u[2], 0, -u[0], -u[1], u[0], 0};
    double K2[9];
    matmul3(K, K, K2);
    for (int i = 0; i < 9; i++)
        E[i] += -s * K[i] + c * K2[i];
}

/* ------------------------------------------------------------------ mechanize */
/* state:   [t0, C_b_t (9), v (3), r (3), b_a (3), b_g (3), s_a (3), s_g (3)]      (28 values)
 * history: [has_history, dtheta_prev (3), dv_prev (3)], read and then updated  (7 values)
 * gravity: [omega_ie_t (3), r_ref (3), g_ref (3), Gamma (9)]                    (18 values)
 * outputs: C_b_t (n, 9), v_tb_t, r_tb_t, dv_t, omega_ib_b, f_ib_b (n, 3 each)            */
enum { STATE_LEN = 28, HISTORY_LEN = 7, GRAVITY_LEN = 18, N_MECH_BUFS = 12 };
#define FIXED_POINT_PASSES 3

static PyObject *mechanize(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o[N_MECH_BUFS];
    Buf b[N_MECH_BUFS];
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &o[6], &o[7], &o[8], &o[9], &o[10], &o[11]))
        return NULL;
    /* the sample count comes from the time buffer */
    Buf tb = {0};
    const Spec any_time = {"time", -1, 0};
    Py_ssize_t n = get_buffer(o[0], &tb, 0, &any_time);
    release(&tb, 1);
    if (n < 0)
        return NULL;
    if (n < 1) {
        PyErr_SetString(PyExc_ValueError, "mechanize: no samples");
        return NULL;
    }
    const Spec specs[N_MECH_BUFS] = {
        {"time", n, n}, {"dtheta_b", 3 * n, n}, {"dv_b", 3 * n, n}, {"state", STATE_LEN, 0},
        {"history", HISTORY_LEN, 0}, {"gravity", GRAVITY_LEN, 0}, {"C_b_t", 9 * n, n},
        {"v_tb_t", 3 * n, n}, {"r_tb_t", 3 * n, n}, {"dv_t", 3 * n, n},
        {"omega_ib_b", 3 * n, n}, {"f_ib_b", 3 * n, n}};
    if (get_buffers(o, b, N_MECH_BUFS, 0xFD0u, specs) < 0)   /* history and outputs */
        return NULL;
    const double *time = D(b[0]), *dtheta_in = D(b[1]), *dv_in = D(b[2]);
    const double *st = D(b[3]), *grav = D(b[5]);
    double *hist = D(b[4]);
    double *C_out = D(b[6]), *v_out = D(b[7]), *r_out = D(b[8]);
    double *dvt_out = D(b[9]), *w_out = D(b[10]), *f_out = D(b[11]);

    const double *b_a = st + 16, *b_g = st + 19, *s_a = st + 22, *s_g = st + 25;
    const double *omega = grav, *r_ref = grav + 3, *g_ref = grav + 6, *Gamma = grav + 9;
    double C[9], v[3], r[3], t_prev = st[0];
    memcpy(C, st + 1, sizeof C);
    memcpy(v, st + 10, sizeof v);
    memcpy(r, st + 13, sizeof r);
    double prev_th[3], prev_dv[3];
    int has_history = hist[0] != 0.0;
    memcpy(prev_th, hist + 1, sizeof prev_th);
    memcpy(prev_dv, hist + 4, sizeof prev_dv);

    double E[9], E_half[9], dt_cached = NAN;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = 0; k < n; k++) {
        double dt = time[k] - t_prev;
        t_prev = time[k];
        if (dt != dt_cached) {          /* a steady IMU rate: computed once */
            earth_rotation(omega, dt, E);
            earth_rotation(omega, 0.5 * dt, E_half);
            dt_cached = dt;
        }
        double th[3], dv[3];
        for (int i = 0; i < 3; i++) {   /* Eq. 26-27 in increment form, then scale factors */
            th[i] = (dtheta_in[3 * k + i] - dt * b_g[i]) / (1.0 + s_g[i]);
            dv[i] = (dv_in[3 * k + i] - dt * b_a[i]) / (1.0 + s_a[i]);
        }
        if (!has_history) {             /* no previous sample: no coning or sculling */
            memcpy(prev_th, th, sizeof th);
            memcpy(prev_dv, dv, sizeof dv);
            has_history = 1;
        }
        double c1[3], c2[3], c3[3], phi[3], dv_b[3];
        cross3(prev_th, th, c1);
        for (int i = 0; i < 3; i++)
            phi[i] = th[i] + c1[i] / 12.0;
        cross3(th, dv, c1);
        cross3(prev_th, dv, c2);
        cross3(prev_dv, th, c3);
        for (int i = 0; i < 3; i++)
            dv_b[i] = dv[i] + 0.5 * c1[i] + (c2[i] + c3[i]) / 12.0;

        /* specific-force increment in t with the attitude at the interval's start */
        double EC[9], dv_t[3];
        matmul3(E_half, C, EC);
        matvec3(EC, dv_b, dv_t);
        /* attitude: C_k = exp(-[w x] dt) C_(k-1) exp([phi x]) */
        double R[9], CR[9];
        rodrigues(phi, R);
        matmul3(C, R, CR);
        matmul3(E, CR, C);

        /* velocity and position: trapezoidal, accel = g_ref + Gamma (r_mid - r_ref) - 2 w x v_mid,
           solved by fixed-point passes (each gains a factor ~ |w| dt) */
        double v_new[3], r_new[3], acc[3], r_mid[3], v_sum[3], cor[3], gam[3];
        for (int i = 0; i < 3; i++) {
            v_new[i] = v[i] + dv_t[i] + g_ref[i] * dt;
            r_new[i] = r[i] + (v[i] + v_new[i]) * 0.5 * dt;
        }
        for (int pass = 0; pass < FIXED_POINT_PASSES; pass++) {
            for (int i = 0; i < 3; i++) {
                r_mid[i] = 0.5 * (r[i] + r_new[i]) - r_ref[i];
                v_sum[i] = v[i] + v_new[i];
            }
            matvec3(Gamma, r_mid, gam);
            cross3(omega, v_sum, cor);          /* 2 w x v_mid = w x v_sum */
            for (int i = 0; i < 3; i++) {
                acc[i] = g_ref[i] + gam[i] - cor[i];
                v_new[i] = v[i] + dv_t[i] + acc[i] * dt;
                r_new[i] = r[i] + (v[i] + v_new[i]) * 0.5 * dt;
            }
        }
        memcpy(v, v_new, sizeof v);
        memcpy(r, r_new, sizeof r);
        memcpy(C_out + 9 * k, C, sizeof C);
        for (int i = 0; i < 3; i++) {
            v_out[3 * k + i] = v[i];
            r_out[3 * k + i] = r[i];
            dvt_out[3 * k + i] = dv_t[i];
            w_out[3 * k + i] = th[i] / dt;
            f_out[3 * k + i] = dv[i] / dt;
        }
        memcpy(prev_th, th, sizeof th);
        memcpy(prev_dv, dv, sizeof dv);
    }
    Py_END_ALLOW_THREADS
    hist[0] = 1.0;
    memcpy(hist + 1, prev_th, sizeof prev_th);
    memcpy(hist + 4, prev_dv, sizeof prev_dv);
    release(b, N_MECH_BUFS);
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ discretize */
/* The nonzeros of a square matrix A (n x n), row by row (compressed sparse rows): row i's
   column indices are cols[start[i]] .. cols[start[i + 1] - 1], ascending. Found without a
   branch per element, whose pattern the processor cannot predict. cols holds n * n ints. */
typedef struct {
    int *start;                 /* n + 1 */
    int *cols;                  /* up to n * n */
} Rows;

static inline void nonzeros(const double *A, int n, Rows rows)
{
    int count = 0;
    for (int i = 0; i < n; i++) {
        rows.start[i] = count;
        const double *arow = A + i * n;
        for (int k = 0; k < n; k++) {
            rows.cols[count] = k;
            count += arow[k] != 0.0;
        }
    }
    rows.start[n] = count;
}

/* out = A @ B for n x n matrices over A's nonzeros (`rows`, from nonzeros(A)): F and its
   products are sparse. Each output element sums over k in ascending order, as the dense
   product does (a zero term adds nothing), so the two agree to the bit. */
static inline void matmul_rows(const double *A, Rows rows, const double *B, double *out, int n)
{
    memset(out, 0, (size_t)n * n * sizeof(double));
    for (int i = 0; i < n; i++) {
        double *row = out + i * n;
        const double *arow = A + i * n;
        for (int c = rows.start[i]; c < rows.start[i + 1]; c++) {
            const int k = rows.cols[c];
            const double a = arow[k];
            const double *brow = B + k * n;
            for (int j = 0; j < n; j++)
                row[j] += a * brow[j];
        }
    }
}

static inline void transpose(const double *A, double *out, int n)
{
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++)
            out[j * n + i] = A[i * n + j];
}

/* out = A X A^T (work: two n x n scratch matrices; rows: A's nonzeros) */
static inline void congruence(const double *A, Rows rows, const double *X, double *out,
                              double *w1, double *w2, int n)
{
    matmul_rows(A, rows, X, w1, n);         /* A X */
    transpose(w1, w2, n);                   /* X^T A^T */
    matmul_rows(A, rows, w2, w1, n);        /* A X^T A^T = (A X A^T)^T */
    transpose(w1, out, n);
}

/* The index memory of one Rows for n states (n + 1 + n * n ints), or NULL (MemoryError set) */
static int *rows_memory(int n)
{
    int *memory = PyMem_Malloc(((size_t)n * n + (size_t)n + 1) * sizeof(int));
    if (memory == NULL)
        PyErr_NoMemory();
    return memory;
}

static inline Rows rows_in(int *memory, int n)
{
    Rows rows = {memory, memory + n + 1};
    return rows;
}

#define TAYLOR_STEP 0.125   /* s: error_model.TAYLOR_STEP */
#define TAYLOR_ORDER 7       /* error_model.TAYLOR_ORDER */
#define DECAY_STEP 0.1       /* longest step times the fastest decay |F_ii| (error_model) */
#define MAX_STATES 1024      /* a bound on the work memory (12 n^2 doubles), not a design limit */

/* Phi, Q_d over T (error_model.discretize): series of order TAYLOR_ORDER at h = T / 2^d,
     Phi = sum_k (F h)^k / k!,   Q_d = sum_{k>=1} S_k,   S_1 = G Q G^T h,
     S_(k+1) = (F h S_k + (F h S_k)^T) / (k + 1)   (the Taylor terms of int e^Fs GQG^T e^F^Ts ds),
   then Phi(2h) = Phi(h)^2, Q_d(2h) = Phi(h) Q_d(h) Phi(h)^T + Q_d(h); Q_d symmetrized at the end.
   Every product has F h (sparse) on the left. */
#if defined(__GNUC__)
#define ALWAYS_INLINE __attribute__((always_inline)) inline
#else
#define ALWAYS_INLINE inline
#endif

static ALWAYS_INLINE void discretize_one(const double *F, const double *G, const double *q, double T,
                           int n, int p, double *Phi, double *Qd, double *work, Rows rows)
{
    const int nn = n * n;
    double *Fh = work, *term = work + nn, *S = work + 2 * nn, *B = work + 3 * nn, *t1 = work + 4 * nn;
    double step = TAYLOR_STEP;
    for (int i = 0; i < n; i++) {           /* fast decays (short correlation times) shorten it */
        double decay = fabs(F[i * n + i]);
        if (decay * step > DECAY_STEP)
            step = DECAY_STEP / decay;
    }
    int doublings = T > step ? (int)ceil(log2(T / step)) : 0;
    double h = T / ldexp(1.0, doublings);

    double *Gt = t1;                        /* G diag(q) G^T = (G diag(q)) @ G^T, sparse */
    for (int i = 0; i < n; i++)
        for (int k = 0; k < p; k++)
            Gt[k * n + i] = G[i * p + k];
    memset(S, 0, (size_t)nn * sizeof(double));
    for (int i = 0; i < n; i++)
        for (int k = 0; k < p; k++) {
            double g = G[i * p + k] * q[k];
            if (g == 0.0)
                continue;
            for (int j = 0; j < n; j++)
                S[i * n + j] += g * Gt[k * n + j];
        }
    for (int i = 0; i < nn; i++) {
        Fh[i] = F[i] * h;
        term[i] = Fh[i];
        Phi[i] = Fh[i];
        S[i] *= h;                          /* S_1 */
        Qd[i] = S[i];
    }
    for (int i = 0; i < n; i++)
        Phi[i * n + i] += 1.0;
    nonzeros(Fh, n, rows);                  /* the left factor of the series' products */
    for (int k = 2; k <= TAYLOR_ORDER; k++) {
        matmul_rows(Fh, rows, term, B, n);      /* (F h)^k / k! */
        for (int i = 0; i < nn; i++) {
            term[i] = B[i] / k;
            Phi[i] += term[i];
        }
    }
    for (int k = 1; k < TAYLOR_ORDER; k++) {
        matmul_rows(Fh, rows, S, B, n);         /* S_(k+1) */
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++)
                S[i * n + j] = (B[i * n + j] + B[j * n + i]) / (k + 1);
        for (int i = 0; i < nn; i++)
            Qd[i] += S[i];
    }
    for (int d = 0; d < doublings; d++) {
        nonzeros(Phi, n, rows);
        congruence(Phi, rows, Qd, t1, term, B, n);
        for (int i = 0; i < nn; i++)
            Qd[i] += t1[i];
        matmul_rows(Phi, rows, Phi, t1, n);
        memcpy(Phi, t1, (size_t)nn * sizeof(double));
    }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < i; j++) {
            double s = 0.5 * (Qd[i * n + j] + Qd[j * n + i]);
            Qd[i * n + j] = Qd[j * n + i] = s;
        }
}

/* Epoch k: its (Phi, Q_d), composed onto epoch k - 1's (Phi_0, Q_0) stored just before
   P_out and Q_out. work: 12 n x n matrices. */
static ALWAYS_INLINE void discretize_step(const double *F, const double *G, const double *q,
                                          double T, int n, int p, Py_ssize_t k, double *P_out,
                                          double *Q_out, double *work, Rows rows)
{
    const int nn = n * n;
    double *Phi = work + 10 * nn, *Qd = work + 11 * nn;
    discretize_one(F, G, q, T, n, p, Phi, Qd, work, rows);
    if (k == 0) {
        memcpy(P_out, Phi, (size_t)nn * sizeof(double));
        memcpy(Q_out, Qd, (size_t)nn * sizeof(double));
        return;
    }
    nonzeros(Phi, n, rows);
    matmul_rows(Phi, rows, P_out - nn, P_out, n);
    congruence(Phi, rows, Q_out - nn, Q_out, work, work + nn, n);
    for (int i = 0; i < nn; i++)
        Q_out[i] += Qd[i];
}

/* discretize(F (m,n,n), G (m,n,p), q (p,), T (m,), Phi_0 out (m,n,n), Q_0 out (m,n,n)) */
static PyObject *discretize(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o[6];
    Buf b[6];
    int n, p;
    Py_ssize_t m;
    if (!PyArg_ParseTuple(args, "niiOOOOOO", &m, &n, &p, &o[0], &o[1], &o[2], &o[3], &o[4], &o[5]))
        return NULL;
    if (m < 1 || n < 1 || n > MAX_STATES || p < 1 || p > MAX_STATES) {
        PyErr_SetString(PyExc_ValueError, "discretize: bad dimensions");
        return NULL;
    }
    const Py_ssize_t nn = (Py_ssize_t)n * n;     /* <= MAX_STATES^2: no overflow */
    if (m > PY_SSIZE_T_MAX / nn || m > PY_SSIZE_T_MAX / ((Py_ssize_t)n * p)) {
        PyErr_Format(PyExc_ValueError, "discretize: m x n x n or m x n x p overflows "
                     "(m = %zd, n = %d, p = %d)", m, n, p);
        return NULL;
    }
    const Spec specs[6] = {{"F", m * nn, m}, {"G", m * n * p, m}, {"q_diag", p, 0},
                           {"T", m, m}, {"Phi_0", m * nn, m}, {"Q_0", m * nn, m}};
    if (get_buffers(o, b, 6, 0x30u, specs) < 0)
        return NULL;
    const double *F = D(b[0]), *G = D(b[1]), *q = D(b[2]), *T = D(b[3]);
    double *Phi0 = D(b[4]), *Q0 = D(b[5]);
    double *work = PyMem_Malloc((size_t)(12 * nn) * sizeof(double));
    int *index = rows_memory(n);
    if (work == NULL || index == NULL) {
        PyMem_Free(work);
        PyMem_Free(index);
        release(b, 6);
        return work == NULL ? PyErr_NoMemory() : NULL;
    }
    const Rows rows = rows_in(index, n);
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = 0; k < m; k++) {
        if (n == 15 && p == 12)         /* the 15-state filter: sizes known to the compiler */
            discretize_step(F + k * nn, G + k * n * p, q, T[k], 15, 12, k, Phi0 + k * nn,
                            Q0 + k * nn, work, rows);
        else if (n == 15 && p == 15)    /* the same with G Q G^T diagonal (G = I, Navigator) */
            discretize_step(F + k * nn, G + k * n * p, q, T[k], 15, 15, k, Phi0 + k * nn,
                            Q0 + k * nn, work, rows);
        else if (n == 18 && p == 18)    /* with the correlated GNSS error states (the default) */
            discretize_step(F + k * nn, G + k * n * p, q, T[k], 18, 18, k, Phi0 + k * nn,
                            Q0 + k * nn, work, rows);
        else
            discretize_step(F + k * nn, G + k * n * p, q, T[k], n, p, k, Phi0 + k * nn,
                            Q0 + k * nn, work, rows);
    }
    Py_END_ALLOW_THREADS
    PyMem_Free(work);
    PyMem_Free(index);
    release(b, 6);
    Py_RETURN_NONE;
}

/* interval(n, F0 (n,n), dv_t (3,), C_dt (3,3), T, q_diag (n,), Phi out (n,n), Q out (n,n)):
   Phi and Q_d of one covariance interval of length T (s) whose F is F0 (the constant part)
   with the motion blocks of error_model.system_matrices written from the interval's sums
   (Navigator._OpenInterval): the mean specific force f = dv_t / T and the mean attitude
   C = orthonormalize(C_dt / T) = C (3/2 I - 1/2 C^T C),
       F[v, psi] = -[f x],   F[psi, b_g] = F[v, b_a] = -C,
   and G Q G^T = diag(q_diag) (G = I: the model without scale factors or misalignment, whose
   noise is the same on every axis of a sensor). n >= 15, the 15 core states first. */
static PyObject *interval(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o[6];
    Buf b[6];
    int n;
    double T;
    if (!PyArg_ParseTuple(args, "iOOOdOOO", &n, &o[0], &o[1], &o[2], &T, &o[3], &o[4], &o[5]))
        return NULL;
    if (n < 15 || n > MAX_STATES || !(T > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "interval: needs 15 <= n and T > 0");
        return NULL;
    }
    const Py_ssize_t nn = (Py_ssize_t)n * n;
    const Spec specs[6] = {{"F0", nn, n}, {"dv_t", 3, 0}, {"C_dt", 9, 0}, {"q_diag", n, 0},
                           {"Phi", nn, n}, {"Q", nn, n}};
    if (get_buffers(o, b, 6, 0x30u, specs) < 0)
        return NULL;
    const double *F0 = D(b[0]), *dv_t = D(b[1]), *C_dt = D(b[2]), *q = D(b[3]);
    double *Phi = D(b[4]), *Q = D(b[5]);
    double *work = PyMem_Malloc((size_t)(14 * nn) * sizeof(double));
    int *index = rows_memory(n);
    if (work == NULL || index == NULL) {
        PyMem_Free(work);
        PyMem_Free(index);
        release(b, 6);
        return work == NULL ? PyErr_NoMemory() : NULL;
    }
    const Rows rows = rows_in(index, n);
    double *F = work + 12 * nn, *G = work + 13 * nn;
    Py_BEGIN_ALLOW_THREADS
    const double inv_T = 1.0 / T;
    double f[3], C[9], CtC[9], A[9], Cm[9];
    for (int i = 0; i < 3; i++)
        f[i] = dv_t[i] * inv_T;
    for (int i = 0; i < 9; i++)
        C[i] = C_dt[i] * inv_T;
    for (int i = 0; i < 3; i++)             /* C^T C */
        for (int j = 0; j < 3; j++)
            CtC[3 * i + j] = C[i] * C[j] + C[3 + i] * C[3 + j] + C[6 + i] * C[6 + j];
    for (int i = 0; i < 9; i++)
        A[i] = (i % 4 == 0 ? 1.5 : 0.0) - 0.5 * CtC[i];
    matmul3(C, A, Cm);
    memcpy(F, F0, (size_t)nn * sizeof(double));
    const double skew[9] = {0.0, -f[2], f[1], f[2], 0.0, -f[0], -f[1], f[0], 0.0};
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            F[(3 + i) * n + j] = -skew[3 * i + j];          /* v, psi */
            F[i * n + 12 + j] = -Cm[3 * i + j];             /* psi, b_g */
            F[(3 + i) * n + 9 + j] = -Cm[3 * i + j];        /* v, b_a */
        }
    memset(G, 0, (size_t)nn * sizeof(double));
    for (int i = 0; i < n; i++)
        G[i * n + i] = 1.0;
    if (n == 15)
        discretize_step(F, G, q, T, 15, 15, 0, Phi, Q, work, rows);
    else if (n == 18)
        discretize_step(F, G, q, T, 18, 18, 0, Phi, Q, work, rows);
    else
        discretize_step(F, G, q, T, n, n, 0, Phi, Q, work, rows);
    Py_END_ALLOW_THREADS
    PyMem_Free(work);
    PyMem_Free(index);
    release(b, 6);
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ user frames */
/* Per solution row (solution.to_user_frames): C_t^n = C_e^n(lat, lon) C_t^e, then
 *   v_n = C_t^n v_tb_t;  roll, pitch, yaw (deg, yaw in [0, 360)) of C_b^n = C_t^n C_b_t;
 *   pos/vel sigma = sqrt(diag(C_t^n P C_n^t));  Euler sigma (deg) = sqrt(diag(E^-1 C_t^n P_psi
 *   C_n^t E^-T)), E^-1 the inverse Euler-error Jacobian (cos pitch kept >= 1e-6 in size).
 * P_compact rows: P_psi (9), P_v (9), P_r (9), then anything (row stride given).
 * out rows: vel_n, vel_e, vel_d, roll, pitch, yaw, pos_std (3), vel_std (3), att_std (3). */
enum { USER_COLUMNS = 15 };

static void congruence_diag3(const double *C, const double *P, double *out)
{
    for (int i = 0; i < 3; i++) {
        double s = 0.0;
        for (int j = 0; j < 3; j++) {
            double cp = 0.0;
            for (int k = 0; k < 3; k++)
                cp += P[3 * j + k] * C[3 * i + k];
            s += C[3 * i + j] * cp;
        }
        out[i] = s;
    }
}

static PyObject *user_frames(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o[7];
    Buf b[7];
    Py_ssize_t n, stride;
    if (!PyArg_ParseTuple(args, "nnOOOOOOO", &n, &stride, &o[0], &o[1], &o[2], &o[3], &o[4],
                          &o[5], &o[6]))
        return NULL;
    if (n < 0 || stride < 27) {
        PyErr_SetString(PyExc_ValueError, "user_frames: bad dimensions");
        return NULL;
    }
    if (n > 0 && (stride > PY_SSIZE_T_MAX / n || n > PY_SSIZE_T_MAX / USER_COLUMNS)) {
        PyErr_Format(PyExc_ValueError, "user_frames: n x stride or %d n overflows "
                     "(n = %zd, stride = %zd)", (int)USER_COLUMNS, n, stride);
        return NULL;
    }
    const Spec specs[7] = {{"lat", n, n}, {"lon", n, n}, {"C_t_e", 9, 0}, {"C_b_t", 9 * n, n},
                           {"v_tb_t", 3 * n, n}, {"P_compact", stride * n, n},
                           {"out", USER_COLUMNS * n, n}};
    if (get_buffers(o, b, 7, 0x40u, specs) < 0)
        return NULL;
    const double *lat = D(b[0]), *lon = D(b[1]), *C_t_e = D(b[2]), *C_b_t = D(b[3]);
    const double *v_t = D(b[4]), *Pc = D(b[5]);
    double *out = D(b[6]);
    const double deg = 180.0 / M_PI;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = 0; k < n; k++) {
        double sl = sin(lat[k]), cl = cos(lat[k]), so = sin(lon[k]), co = cos(lon[k]);
        double C_e_n[9] = {-sl * co, -sl * so, cl, -so, co, 0.0, -cl * co, -cl * so, -sl};
        double C[9], Cbn[9];
        matmul3(C_e_n, C_t_e, C);                       /* C_t^n */
        matmul3(C, C_b_t + 9 * k, Cbn);
        double *row = out + USER_COLUMNS * k;
        matvec3(C, v_t + 3 * k, row);
        double c20 = Cbn[6] < -1.0 ? -1.0 : (Cbn[6] > 1.0 ? 1.0 : Cbn[6]);
        double roll = atan2(Cbn[7], Cbn[8]), pitch = -asin(c20), yaw = atan2(Cbn[3], Cbn[0]);
        double yaw_deg = fmod(yaw * deg, 360.0);
        if (yaw_deg < 0.0)
            yaw_deg += 360.0;
        row[3] = roll * deg;
        row[4] = pitch * deg;
        row[5] = yaw_deg >= 360.0 ? 0.0 : yaw_deg;
        const double *P = Pc + stride * k;
        double d[3];
        congruence_diag3(C, P + 18, d);
        for (int i = 0; i < 3; i++)
            row[6 + i] = sqrt(d[i]);
        congruence_diag3(C, P + 9, d);
        for (int i = 0; i < 3; i++)
            row[9 + i] = sqrt(d[i]);
        /* P_psi in n, then the Euler-angle variances diag(E^-1 P E^-T) */
        double Pn[9], CP[9], Ct[9];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                Ct[3 * i + j] = C[3 * j + i];
        matmul3(C, P, CP);
        matmul3(CP, Ct, Pn);
        double cp = cos(pitch), sp = sin(pitch), cy = cos(yaw), sy = sin(yaw);
        if (fabs(cp) < 1e-6)
            cp = 1e-6;
        double Ei[9] = {cy / cp, sy / cp, 0.0, -sy, cy, 0.0, sp * cy / cp, sp * sy / cp, 1.0};
        congruence_diag3(Ei, Pn, d);
        for (int i = 0; i < 3; i++)
            row[12 + i] = sqrt(d[i] > 0.0 ? d[i] : 0.0) * deg;
    }
    Py_END_ALLOW_THREADS
    release(b, 7);
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ GNSS innovations */
/* gnss_innovation(kind, C_b_t (3,3), x_tb_t (3,), meas (3,), lever_b (3,), omega_ib_b (3,),
   omega_ie_t (3,), dz out (3,), H out (3, ncols)): the loosely coupled GNSS fix's innovation
   and H (measurements/gnss.py, Eq. 38-42), H zeroed first, then
     kind 0, position (x = r_tb_t, ncols >= 9):  a = C l_b, dz = meas - (r + a),
       H[:, psi] = -[a x], H[:, r] = I;
     kind 1, velocity (x = v_tb_t, ncols >= 15): omega_tb_b = omega_ib_b - C^T omega_ie_t,
       a = C (omega_tb_b x l_b), b = C l_b, dz = meas - (v + a),
       H[:, psi] = -[a x] + [b x][omega_ie_t x] = -[a x] + omega_ie_t b^T - (b . omega_ie_t) I,
       H[:, v] = I, H[:, b_g] = C [l_b x] (the bias-only model's; the caller overwrites it for
       the motion-coupled models).
   Every sum in the order of the Python twin (kernels._gnss_innovation_python), so the two
   agree to the bit. */
static PyObject *gnss_innovation(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *o[8];
    Buf b[8];
    int kind;
    if (!PyArg_ParseTuple(args, "iOOOOOOOO", &kind, &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &o[6], &o[7]))
        return NULL;
    if (kind != 0 && kind != 1) {
        PyErr_SetString(PyExc_ValueError, "gnss_innovation: kind must be 0 (position) or 1 "
                        "(velocity)");
        return NULL;
    }
    const Spec specs[8] = {{"C_b_t", 9, 0}, {"x_tb_t", 3, 0}, {"meas", 3, 0},
                           {"lever_b", 3, 0}, {"omega_ib_b", 3, 0}, {"omega_ie_t", 3, 0},
                           {"dz", 3, 0}, {"H", -1, 3}};
    if (get_buffers(o, b, 8, 0xC0u, specs) < 0)
        return NULL;
    Py_ssize_t size = b[7].view.len / (Py_ssize_t)sizeof(double);
    Py_ssize_t ncols = size / 3;
    if (size % 3 != 0 || ncols < (kind == 0 ? 9 : 15)) {
        PyErr_Format(PyExc_ValueError, "gnss_innovation: H must be (3, >= %d), got %zd values",
                     kind == 0 ? 9 : 15, size);
        release(b, 8);
        return NULL;
    }
    const double *C = D(b[0]), *x = D(b[1]), *m = D(b[2]), *l = D(b[3]);
    const double *w = D(b[4]), *wie = D(b[5]);
    double *dz = D(b[6]), *H = D(b[7]);
    memset(H, 0, (size_t)size * sizeof(double));
    if (kind == 0) {
        double a[3];
        matvec3(C, l, a);
        for (int i = 0; i < 3; i++)
            dz[i] = m[i] - (x[i] + a[i]);
        H[1] = a[2];                      /* -[a x] */
        H[2] = -a[1];
        H[ncols] = -a[2];
        H[ncols + 2] = a[0];
        H[2 * ncols] = a[1];
        H[2 * ncols + 1] = -a[0];
        for (int i = 0; i < 3; i++)
            H[i * ncols + 6 + i] = 1.0;
    } else {
        double Ct_wie[3], omega_tb_b[3], cr[3], a[3], bl[3];
        for (int i = 0; i < 3; i++)
            Ct_wie[i] = C[i] * wie[0] + C[3 + i] * wie[1] + C[6 + i] * wie[2];
        for (int i = 0; i < 3; i++)
            omega_tb_b[i] = w[i] - Ct_wie[i];
        cross3(omega_tb_b, l, cr);
        matvec3(C, cr, a);
        for (int i = 0; i < 3; i++)
            dz[i] = m[i] - (x[i] + a[i]);
        matvec3(C, l, bl);
        double bw = bl[0] * wie[0] + bl[1] * wie[1] + bl[2] * wie[2];
        double Hp[9];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                Hp[3 * i + j] = wie[i] * bl[j] - (i == j ? bw : 0.0);
        Hp[1] += a[2];
        Hp[2] -= a[1];
        Hp[3] -= a[2];
        Hp[5] += a[0];
        Hp[6] += a[1];
        Hp[7] -= a[0];
        for (int i = 0; i < 3; i++) {
            double *row = H + i * ncols;
            const double *Ci = C + 3 * i;
            row[0] = Hp[3 * i];
            row[1] = Hp[3 * i + 1];
            row[2] = Hp[3 * i + 2];
            row[3 + i] = 1.0;
            row[12] = Ci[1] * l[2] - Ci[2] * l[1];      /* C [l_b x], by columns */
            row[13] = Ci[2] * l[0] - Ci[0] * l[2];
            row[14] = Ci[0] * l[1] - Ci[1] * l[0];
        }
    }
    release(b, 8);
    Py_RETURN_NONE;
}

/* ------------------------------------------------------------------ BLAS and LAPACK */
/* BLAS dgemm and LAPACK dgesv as scipy exports them (scipy.linalg.cython_blas and
   cython_lapack, the libraries numpy's products and scipy.linalg.lapack.dgesv reach): the
   routines the Python twin's H.dot(P).dot(H.T) and filter.solve call, so that the two agree
   to the bit. Loaded at the first call (scipy is imported by filterpy already). */
typedef void (*dgemm_fn)(char *, char *, int *, int *, int *, double *, double *, int *,
                         double *, int *, double *, double *, int *);
typedef void (*dgesv_fn)(int *, int *, double *, int *, int *, double *, int *, int *);
static dgemm_fn blas_dgemm = NULL;
static dgesv_fn lapack_dgesv = NULL;

static void *scipy_routine(const char *module_name, const char *routine)
{
    void *pointer = NULL;
    PyObject *module = PyImport_ImportModule(module_name);
    if (module == NULL)
        return NULL;
    PyObject *capi = PyObject_GetAttrString(module, "__pyx_capi__");
    Py_DECREF(module);
    if (capi == NULL)
        return NULL;
    PyObject *capsule = PyDict_GetItemString(capi, routine);     /* borrowed */
    if (capsule == NULL)
        PyErr_Format(PyExc_ImportError, "%s has no %s", module_name, routine);
    else
        pointer = PyCapsule_GetPointer(capsule, PyCapsule_GetName(capsule));
    Py_DECREF(capi);
    return pointer;
}

static int load_linear_algebra(void)
{
    if (blas_dgemm != NULL && lapack_dgesv != NULL)
        return 0;
    blas_dgemm = (dgemm_fn)scipy_routine("scipy.linalg.cython_blas", "dgemm");
    if (blas_dgemm == NULL)
        return -1;
    lapack_dgesv = (dgesv_fn)scipy_routine("scipy.linalg.cython_lapack", "dgesv");
    return lapack_dgesv == NULL ? -1 : 0;
}

/* ------------------------------------------------------------------ the update's epilogue */
/* all_finite(a, b, ...): whether every value of every float64 buffer is finite (what
   all(np.isfinite(x).all() for x in arrays) says, in one call: the check after every update). */
static PyObject *all_finite(PyObject *self, PyObject *args)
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
static PyObject *symmetrize(PyObject *self, PyObject *args)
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
   |dpsi|^2 = 1e-16), dpsi = dx[0:3]; C_out = R C_b_t (Eq. 25) by BLAS dgemm, the product
   ndarray.dot computes; out = (v + dx[3:6], r + dx[6:9], b_a + dx[9:12], b_g + dx[12:15]).
   dx has at least 15 values. */
static PyObject *correction(PyObject *self, PyObject *args)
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
    R[0] = 1.0 + c * (x * x - angle2);
    R[1] = -a * z + c * x * y;
    R[2] = a * y + c * x * z;
    R[3] = a * z + c * x * y;
    R[4] = 1.0 + c * (y * y - angle2);
    R[5] = -a * x + c * y * z;
    R[6] = -a * y + c * x * z;
    R[7] = a * x + c * y * z;
    R[8] = 1.0 + c * (z * z - angle2);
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
static PyObject *gate_statistics(PyObject *self, PyObject *args)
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
        if (d <= 0 || row + d > m || b[1].view.len != (Py_ssize_t)(d * d * sizeof(double))
            || b[2].view.len != (Py_ssize_t)(d * d * sizeof(double))) {
            PyErr_Format(PyExc_ValueError, "gate_statistics: measurement %d: dz (d,), R and S "
                         "(d, d) within H's %d rows", j + 1, m);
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
static PyObject *learn_scale(PyObject *self, PyObject *args)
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
    if (accepted) {
        PyObject *last = PyObject_GetAttr(s, ls_names[LS_LAST_W]);
        if (last == NULL)
            return NULL;
        if (last != Py_None && PyList_Check(last) && PyList_GET_SIZE(last) == dof
            && time - last_time <= LS_MAX_PAIR_GAP) {
            double lag = 0.0;
            for (Py_ssize_t i = 0; i < dof; i++) {
                double a = PyFloat_AsDouble(PyList_GET_ITEM(last, i));
                if (a == -1.0 && PyErr_Occurred()) {
                    Py_DECREF(last);
                    return NULL;
                }
                lag += w[i] * a;
            }
            rho += LS_RHO_RATE * (lag / (double)dof - rho);
            pairs += 1;
        }
        Py_DECREF(last);
        PyObject *list = PyList_New(dof);
        if (list == NULL)
            return NULL;
        for (Py_ssize_t i = 0; i < dof; i++) {
            PyObject *v = PyFloat_FromDouble(w[i]);
            if (v == NULL) {
                Py_DECREF(list);
                return NULL;
            }
            PyList_SET_ITEM(list, i, v);
        }
        int status = PyObject_SetAttr(s, ls_names[LS_LAST_W], list);
        Py_DECREF(list);
        if (status < 0 || set_double_attr(s, LS_LAST_TIME, time) < 0)
            return NULL;
    } else {
        if (PyObject_SetAttr(s, ls_names[LS_LAST_W], Py_None) < 0)
            return NULL;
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
    if (set_double_attr(s, LS_LEVEL, level) < 0 || set_double_attr(s, LS_RHO_NAME, rho) < 0
        || set_double_attr(s, LS_BETA, beta) < 0 || set_long_attr(s, LS_COUNT, count) < 0
        || set_long_attr(s, LS_PAIRS, pairs) < 0 || set_long_attr(s, LS_REJECTED, rejected) < 0)
        return NULL;
    return PyFloat_FromDouble(alpha);
}


/* orthonormalize(C, out): out = C (3/2 I - 1/2 C^T C), the nearest rotation to a 3 x 3 C by
   one polar step (frames.orthonormalize), both products by BLAS dgemm as ndarray.dot computes
   them (C^T C, which numpy takes to dsyrk, has the same bits for 3 x 3: the test holds the
   kernel to the numpy statement). */
static PyObject *orthonormalize(PyObject *self, PyObject *args)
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

/* ------------------------------------------------------------------ module */
static PyMethodDef methods[] = {
    {"mechanize", mechanize, METH_VARARGS,
     "mechanize(time, dtheta_b, dv_b, state, history, gravity, C_b_t, v_tb_t, r_tb_t, dv_t, "
     "omega_ib_b, f_ib_b): one chunk of the tangential-frame strapdown (outputs written in place)"},
    {"discretize", discretize, METH_VARARGS,
     "discretize(m, n, p, F, G, q_diag, T, Phi_0, Q_0): composed Phi and Q_d of m epochs"},
    {"interval", interval, METH_VARARGS,
     "interval(n, F0, dv_t, C_dt, T, q_diag, Phi, Q): Phi and Q_d of one covariance interval "
     "of the bias-only model from its sums (G Q G^T diagonal)"},
    {"user_frames", user_frames, METH_VARARGS,
     "user_frames(n, stride, lat, lon, C_t_e, C_b_t, v_tb_t, P_compact, out): velocity, "
     "attitude and sigmas of n solution rows in local NED (out: n x 15)"},
    {"gnss_innovation", gnss_innovation, METH_VARARGS,
     "gnss_innovation(kind, C_b_t, x_tb_t, meas, lever_b, omega_ib_b, omega_ie_t, dz, H): a "
     "GNSS position (kind 0) or velocity (kind 1) fix's innovation and H (written in place)"},
    {"all_finite", all_finite, METH_VARARGS,
     "all_finite(a, b, ...): whether every value of every float64 buffer is finite"},
    {"symmetrize", symmetrize, METH_VARARGS,
     "symmetrize(n, P): P <- (P + P^T) / 2 in place, P (n, n)"},
    {"correction", correction, METH_VARARGS,
     "correction(dx, v, r, b_a, b_g, C_b_t, C_out, out): the closed-loop correction "
     "exp([dx[0:3] x]) C_b_t into C_out and the corrected v, r, b_a, b_g into out (12)"},
    {"gate_statistics", gate_statistics, METH_VARARGS,
     "gate_statistics(P, H, nis, dz_1, R_1, scale_1, S_1, ...): S and the NIS (with the "
     "measurement's R and with the scaled one) of each measurement of an epoch; 0 or the "
     "1-based index of a singular S"},
    {"learn_scale", learn_scale, METH_VARARGS,
     "learn_scale(s, dz, S, nis, accepted, time, informs_process_noise, expected, alpha): one "
     "measurement's lesson for the noise scales (s: the kind's KindScale, updated); the new "
     "alpha"},
    {"orthonormalize", orthonormalize, METH_VARARGS,
     "orthonormalize(C, out): out = C (3/2 I - 1/2 C^T C) for a 3 x 3 C (frames.orthonormalize)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_navkernels",
    "Compiled kernels of ins_gnss (see ins_gnss/compiled.py).", -1, methods,
    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__navkernels(void)
{
    if (intern_names() < 0)
        return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    PyObject *constants = Py_BuildValue(
        "{s:d,s:d,s:d,s:d,s:i,s:d,s:d,s:d,s:d,s:d,s:d,s:d,s:d}", "CLIP", LS_CLIP,
        "LEVEL_CLIP", LS_LEVEL_CLIP, "RATE", LS_RATE, "RHO_RATE", LS_RHO_RATE,
        "MIN_PAIRS", LS_MIN_PAIRS, "SHIFT_GAIN", LS_SHIFT_GAIN, "DEADBAND", LS_DEADBAND,
        "GAIN", LS_GAIN, "RHO", LS_RHO, "W_CLIP", LS_W_CLIP, "SCALE_MIN", LS_SCALE_MIN,
        "SCALE_MAX", LS_SCALE_MAX, "MAX_PAIR_GAP", LS_MAX_PAIR_GAP);
    if (constants == NULL || PyModule_AddObject(m, "LEARN_CONSTANTS", constants) < 0) {
        Py_XDECREF(constants);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
