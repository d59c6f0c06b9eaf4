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
 *                     statistic), through scipy's BLAS and LAPACK (see _navkernels_common.h);
 *   learn_scale(...)  one measurement's lesson for the online noise scales (adaptive.py);
 *   orthonormalize(...)  the nearest rotation to a 3 x 3 matrix (frames.orthonormalize).
 *
 * The kernels are in _navkernels_strapdown.c (mechanize, user_frames, gnss_innovation),
 * _navkernels_covariance.c (discretize, interval) and _navkernels_update.c (the rest), on
 * the buffer checks and the BLAS / LAPACK loader of _navkernels_common.c (declared in
 * _navkernels_common.h); this file holds the module.
 *
 * Arrays arrive through the buffer protocol and the outputs are written into buffers the
 * caller allocated, so no numpy headers are needed. Every buffer must be C-contiguous float64
 * (format 'd') with the documented shape: anything else raises ValueError (or BufferError for
 * a non-contiguous or read-only one), and so do dimensions whose products (the sizes checked)
 * would overflow Py_ssize_t: they are checked before they are multiplied. Only the public
 * CPython API is used.
 */
#include "_navkernels_common.h"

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
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    if (add_learn_constants(m) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
