/* _csvparse: the CSV number reader of ins_gnss.io._parse_block, in C.

parse_block(data, ncols, out) -> int or None parses `data` (a bytes-like object) as rows of
`ncols` comma-separated numbers, each row ending in '\n', into `out`, a writable C-contiguous
float64 buffer the caller allocates with room for every value (ValueError if it is short). It
returns the number of rows, or None when the block is not well formed for the fast reader (the
caller then takes the precise, slow path). The grammar is that of the numpy code: every field
matches [+-]digits[.digits][(e|E)[+-]digits] with digits on at least one side of the point, is
1 to 48 bytes long, and holds no other byte (no spaces, CR, nan or inf).

Every value is float(field) bit for bit (correctly rounded, round half to even). The significant
digits are read into an integer M < 10^19 with a decimal exponent k (value = M 10^k), then:
  - M < 2^53 and |k| <= 22: M and 10^k are exact doubles, so one IEEE multiplication or
    division rounds M 10^k once, correctly (Clinger's fast path);
  - |k| <= 27 where long double has a 64-bit significand (x87 extended, or quad): M and 10^k
    are exact there, so r = M 10^k is rounded once to 64 bits; rounding r to a double gives
    the correctly rounded M 10^k unless r lies exactly halfway between two doubles (a double
    rounding could then go the wrong way), and those rare fields take the next path;
  - anything else (more than 19 significant digits, larger exponents, subnormals, overflow)
    goes through PyOS_string_to_double, the function float() itself calls: 1e400 gives inf and
    1e-400 gives 0.0, as float() does.
Zero mantissas give +-0.0 whatever the exponent. The fast paths need doubles evaluated in
double precision (FLT_EVAL_METHOD == 0) and the extended path a long double that really
rounds to 64 bits (checked once at import: x87 precision control may be set to 53 bits);
without them every field goes through PyOS_string_to_double, still exact, only slower.

The text is read in one pass, digits 8 at a time (as a little-endian uint64) where the compiler
allows it; no byte beyond a field's first 48 is looked at, nor any outside `data`.
*/
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <float.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define MAX_FIELD 48                  /* longer fields: the caller's np.loadtxt path */
#define MAX_DIGITS 19                 /* significant digits held exactly in a uint64 */
#define EXPONENT_CAP 100000           /* exponents saturate: beyond it they only go slow */
#define TWO53 9007199254740992ULL
#define FAST_PATH (FLT_EVAL_METHOD == 0)
/* x87 extended or IEEE quad: correctly rounded to >= 64 bits (not IBM double-double) */
#define EXTENDED_TYPE (LDBL_MANT_DIG == 64 || LDBL_MANT_DIG == 113)
/* 8 digits at a time in a little-endian uint64 (the first digit in the low byte) */
#if PY_LITTLE_ENDIAN && (defined(__GNUC__) || defined(__clang__))
#define SWAR 1
#else
#define SWAR 0
#endif

static const double POW10D[] = {    /* exact */
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
    1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

#if EXTENDED_TYPE
static const long double POW10L[] = {    /* exact in a 64-bit significand: 5^27 < 2^63 */
    1e0L, 1e1L, 1e2L, 1e3L, 1e4L, 1e5L, 1e6L, 1e7L, 1e8L, 1e9L, 1e10L, 1e11L, 1e12L, 1e13L,
    1e14L, 1e15L, 1e16L, 1e17L, 1e18L, 1e19L, 1e20L, 1e21L, 1e22L, 1e23L, 1e24L, 1e25L,
    1e26L, 1e27L};
#define MAX_EXTENDED_K 27
#endif

static int extended_ok;               /* set at import: long double rounds to >= 64 bits */

/* A field in the grammar, split into its value's parts. */
typedef struct {
    int negative;
    uint64_t mantissa;                /* the significant digits, exact when digits <= 19 */
    int digits;                       /* significant digits (from the first nonzero one) */
    long k;                           /* value = mantissa * 10^k */
} Number;

static inline int is_digit(unsigned char c)
{
    return (unsigned char)(c - '0') < 10;
}

#if SWAR
static const uint64_t POW10U[] = {1, 10, 100, 1000, 10000, 100000, 1000000, 10000000, 100000000};

/* How many of the 8 bytes of w (the first in the low byte) are digits before any other byte. */
static inline int digit_run(uint64_t w)
{
    /* a byte is a digit iff its high nibble is 3, and still is after adding 6 (a carry out of
       a byte only corrupts the bytes after it, which come after a non-digit) */
    uint64_t bad = ((w & 0xF0F0F0F0F0F0F0F0ULL) ^ 0x3030303030303030ULL)
                 | (((w + 0x0606060606060606ULL) & 0xF0F0F0F0F0F0F0F0ULL) ^ 0x3030303030303030ULL);
    return bad ? __builtin_ctzll(bad) / 8 : 8;
}

/* The integer spelt by the first `run` (1..8) bytes of w, all digits: the bytes after them are
   shifted out, zeros shifted in at the front, then pairs, quads and octets are combined. */
static inline uint64_t digits_value(uint64_t w, int run)
{
    uint64_t x = (w - 0x3030303030303030ULL) << (8 * (8 - run));
    x = ((x & 0x0F0F0F0F0F0F0F0FULL) * 2561) >> 8;
    x = ((x & 0x00FF00FF00FF00FFULL) * 6553601) >> 16;
    return ((x & 0x0000FFFF0000FFFFULL) * 42949672960001ULL) >> 32;
}
#endif

/* Read the digits at *p (before lim) into the number: leading zeros are not significant, the
   others go into the mantissa (which wraps beyond 19 digits: `digits` then sends the field to
   the slow path). Return how many digits there were. */
static inline long read_digits(const unsigned char **p, const unsigned char *lim, Number *n)
{
    const unsigned char *q = *p;
    if (n->digits == 0)
        while (q < lim && *q == '0')
            q++;
    const unsigned char *first = q;
    uint64_t m = n->mantissa;
#if SWAR
    while (lim - q >= 8) {
        uint64_t w;
        memcpy(&w, q, 8);
        int run = digit_run(w);
        if (run == 0)
            break;
        m = m * POW10U[run] + digits_value(w, run);
        q += run;
        if (run < 8)
            goto done;
    }
#endif
    while (q < lim && is_digit(*q))
        m = m * 10 + (unsigned)(*q++ - '0');
#if SWAR
done:
#endif
    n->mantissa = m;
    n->digits += (int)(q - first);
    long count = (long)(q - *p);
    *p = q;
    return count;
}

/* Scan the field starting at s: 1 and *end = the byte after it if a grammatical number starts
   there (the caller checks what follows), else 0. Reads at most MAX_FIELD bytes before lim. */
static inline int scan_number(const unsigned char *s, const unsigned char *lim,
                              const unsigned char **end, Number *n)
{
    const unsigned char *p = s;
    n->negative = 0;
    n->mantissa = 0;
    n->digits = 0;
    if (lim - s > MAX_FIELD)
        lim = s + MAX_FIELD;
    if (p < lim && (*p == '+' || *p == '-'))
        n->negative = *p++ == '-';
    long count = read_digits(&p, lim, n);
    long frac = 0;
    if (p < lim && *p == '.') {
        p++;
        frac = read_digits(&p, lim, n);
        count += frac;
    }
    if (count == 0)
        return 0;
    long exponent = 0;
    if (p < lim && (*p == 'e' || *p == 'E')) {
        p++;
        int negative_exp = 0;
        if (p < lim && (*p == '+' || *p == '-'))
            negative_exp = *p++ == '-';
        if (p == lim || !is_digit(*p))
            return 0;
        while (p < lim && is_digit(*p)) {
            if (exponent < EXPONENT_CAP)
                exponent = exponent * 10 + (*p - '0');
            p++;
        }
        if (negative_exp)
            exponent = -exponent;
    }
    n->k = exponent - frac;
    *end = p;
    return 1;
}

/* float() of the field [s, e): PyOS_string_to_double on a NUL-terminated copy. 0 or -1 with an
   exception set. */
static int slow_value(const unsigned char *s, const unsigned char *e, double *value)
{
    char text[MAX_FIELD + 1];
    size_t len = (size_t)(e - s);
    memcpy(text, s, len);
    text[len] = '\0';
    char *stop;
    double v = PyOS_string_to_double(text, &stop, NULL);
    if (v == -1.0 && PyErr_Occurred())
        return -1;
    if (stop != text + len) {
        PyErr_Format(PyExc_SystemError, "_csvparse: cannot convert %s", text);
        return -1;
    }
    *value = v;
    return 0;
}

#if EXTENDED_TYPE
/* M 10^k rounded once to a 64-bit significand, then to a double: 1 and the value when that is
   the correctly rounded M 10^k, 0 when r is a midpoint between two doubles. */
static int extended_value(uint64_t m, long k, double *value)
{
    long double r = k >= 0 ? (long double)m * POW10L[k] : (long double)m / POW10L[-k];
    double d = (double)r;
    if (r != d) {
        double toward = nextafter(d, r > d ? HUGE_VAL : -HUGE_VAL);
        if (r == ((long double)d + toward) / 2)
            return 0;
    }
    *value = d;
    return 1;
}
#endif

/* The value of the scanned number [s, e): 0, or -1 with an exception set. */
static int number_value(const Number *n, const unsigned char *s, const unsigned char *e,
                        double *value)
{
    double v;
    if (n->digits == 0) {
        *value = n->negative ? -0.0 : 0.0;
        return 0;
    }
    if (n->digits > MAX_DIGITS)
        return slow_value(s, e, value);
#if FAST_PATH
    if (n->mantissa < TWO53 && n->k >= -22 && n->k <= 22) {
        v = n->k >= 0 ? (double)n->mantissa * POW10D[n->k] : (double)n->mantissa / POW10D[-n->k];
        *value = n->negative ? -v : v;
        return 0;
    }
#endif
#if EXTENDED_TYPE
    if (extended_ok && n->k >= -MAX_EXTENDED_K && n->k <= MAX_EXTENDED_K
            && extended_value(n->mantissa, n->k, &v)) {
        *value = n->negative ? -v : v;
        return 0;
    }
#endif
    return slow_value(s, e, value);
}

typedef struct {
    const unsigned char *p, *end;     /* the text left to parse */
    unsigned char *out;               /* where the values go (maybe unaligned: memcpy) */
    Py_ssize_t capacity;              /* values `out` holds */
    Py_ssize_t ncols;
} Parser;

/* Parse the rows: the row count, 0 if the text is not well formed, -1 with an exception set. */
static Py_ssize_t parse_rows(Parser *ps)
{
    const unsigned char *p = ps->p, *end = ps->end;
    Py_ssize_t rows = 0, filled = 0;
    while (p < end) {
        for (Py_ssize_t c = 0; c < ps->ncols; c++) {
            Number n;
            const unsigned char *stop;
            if (!scan_number(p, end, &stop, &n) || stop == end)
                return 0;
            if (*stop != (c + 1 == ps->ncols ? '\n' : ','))
                return 0;
            if (filled == ps->capacity) {
                PyErr_SetString(PyExc_ValueError,
                                "parse_block: output buffer too small for the rows of the block");
                return -1;
            }
            double v;
            if (number_value(&n, p, stop, &v) < 0)
                return -1;
            memcpy(ps->out + sizeof v * (size_t)filled++, &v, sizeof v);
            p = stop + 1;
        }
        rows++;
    }
    return rows;
}

/* The buffer of `obj` as writable C-contiguous native float64 items, or -1 with an error. */
static int get_output(PyObject *obj, Py_buffer *view)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_WRITABLE | PyBUF_FORMAT | PyBUF_C_CONTIGUOUS) < 0)
        return -1;
    const char *f = view->format;
    int is_double = f != NULL && (strcmp(f, "d") == 0 || strcmp(f, "@d") == 0
                                  || strcmp(f, "=d") == 0);
    if (!is_double || view->itemsize != (Py_ssize_t)sizeof(double)) {
        PyBuffer_Release(view);
        PyErr_SetString(PyExc_TypeError, "parse_block: out must be a float64 buffer");
        return -1;
    }
    return 0;
}

PyDoc_STRVAR(parse_block_doc,
"parse_block(data, ncols, out) -> int or None\n\n"
"Parse `data`, rows of `ncols` comma-separated numbers each ending in '\\n', into the\n"
"C-contiguous float64 buffer `out` (room for rows * ncols items). Return the row count, or\n"
"None if the block is not well formed. Values are identical to float(field).");

static PyObject *parse_block(PyObject *Py_UNUSED(module), PyObject *args)
{
    Py_buffer data, out;
    Py_ssize_t ncols;
    PyObject *out_obj;
    if (!PyArg_ParseTuple(args, "y*nO:parse_block", &data, &ncols, &out_obj))
        return NULL;
    if (ncols < 1) {
        PyBuffer_Release(&data);
        PyErr_SetString(PyExc_ValueError, "parse_block: ncols must be at least 1");
        return NULL;
    }
    if (get_output(out_obj, &out) < 0) {
        PyBuffer_Release(&data);
        return NULL;
    }
    Parser ps = {(const unsigned char *)data.buf, (const unsigned char *)data.buf + data.len,
                 (unsigned char *)out.buf, out.len / (Py_ssize_t)sizeof(double), ncols};
    Py_ssize_t rows = parse_rows(&ps);
    PyBuffer_Release(&out);
    PyBuffer_Release(&data);
    if (rows < 0)
        return NULL;
    if (rows == 0)
        Py_RETURN_NONE;
    return PyLong_FromSsize_t(rows);
}

/* Whether long double arithmetic rounds to at least 64 bits here (not 53 bits, as under an x87
   precision control set to double). */
static int check_extended(void)
{
#if EXTENDED_TYPE
    volatile long double one = 1.0L, tiny = 1.0L / 9223372036854775808.0L;    /* 2^-63 */
    volatile long double sum = one + tiny;
    return sum != one;
#else
    return 0;
#endif
}

static PyMethodDef methods[] = {
    {"parse_block", parse_block, METH_VARARGS, parse_block_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_csvparse",
    "Exact parsing of numeric CSV blocks into float64 (see ins_gnss.io._parse_block).",
    0, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__csvparse(void)
{
    extended_ok = check_extended();
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddIntConstant(m, "EXTENDED_PRECISION", extended_ok) < 0
            || PyModule_AddIntConstant(m, "FAST_PATH", FAST_PATH) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
