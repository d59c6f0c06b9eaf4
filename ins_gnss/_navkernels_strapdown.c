/* The strapdown, the solution rows' user frames and the GNSS innovations
 * (_navkernels extension: the module and its conventions are in _navkernels.c). */
#include "_navkernels_common.h"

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
    rodrigues_terms(phi, t2, a, b, R);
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

PyObject *mechanize(PyObject *self, PyObject *args)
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

PyObject *user_frames(PyObject *self, PyObject *args)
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
PyObject *gnss_innovation(PyObject *self, PyObject *args)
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
