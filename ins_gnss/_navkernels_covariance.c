/* The covariance kernels: Phi and Q_d by the Taylor series
 * (_navkernels extension: the module and its conventions are in _navkernels.c). */
#include "_navkernels_common.h"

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

/* One block for a call's work: `doubles` float64 values, then the index memory of one Rows
   for n states (n + 1 + n * n ints, set in *rows); NULL with MemoryError set. One PyMem_Free. */
static double *work_memory(size_t doubles, int n, Rows *rows)
{
    double *work = PyMem_Malloc(doubles * sizeof(double)
                                + ((size_t)n * n + (size_t)n + 1) * sizeof(int));
    if (work == NULL) {
        PyErr_NoMemory();
        return NULL;
    }
    rows->start = (int *)(work + doubles);
    rows->cols = rows->start + n + 1;
    return work;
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
PyObject *discretize(PyObject *self, PyObject *args)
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
    Rows rows;
    double *work = work_memory((size_t)(12 * nn), n, &rows);
    if (work == NULL) {
        release(b, 6);
        return NULL;
    }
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
PyObject *interval(PyObject *self, PyObject *args)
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
    Rows rows;
    double *work = work_memory((size_t)(14 * nn), n, &rows);
    if (work == NULL) {
        release(b, 6);
        return NULL;
    }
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
    release(b, 6);
    Py_RETURN_NONE;
}
