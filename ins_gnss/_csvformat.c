/* _csvformat: the solution CSV formatter of ins_gnss.io.format_rows, in C.

format_rows(columns, spec) -> bytes writes the rows of m float64 columns (1-d buffers of equal
length, any stride: numpy arrays and their views) as CSV text: fields separated by ',', each
row ending in '\n', column j formatted as '%.Nf' or '%.Ne' as spec[2j] (b'f' or b'e') and
spec[2j + 1] (N <= 17 for 'f', N <= 14 for 'e') say. The bytes are those of Python's
`fmt % value` (what np.savetxt writes): the decimal digits of the exact binary value, rounded
to nearest with ties to even; a sign for every negative value, -0.0 and values that round to
zero included; 'nan' (never '-nan'), 'inf', '-inf'; exponents of at least two digits.

How it stays exact: the integer R that is printed, round(|x| 10^k) ('%.Nf': k = N; '%.Ne':
k = N - E, E the decimal exponent), comes from one IEEE operation with an exact power of ten
(|k| <= 22): the product |x| 10^k, or for k < 0 the quotient |x| / 10^-k. That result p is
below 2^52, where every midpoint j + 1/2 is a double: rounding p to an integer (ties to even)
is then exactly rounding the true value, except when p is itself a midpoint; there the sign
of the exact error of the operation (Dekker's two-product with Veltkamp's split) decides. R's
digits are written with integer arithmetic (a table of 4-digit texts). Everything else
(|x| 10^N >= 2^52 for 'f'; E outside N-22..N+22 or subnormal |x| for 'e'; nan, inf) goes
through PyOS_double_to_string, the function Python's % calls, or its spelling of nan/inf.

The error-free transformations need each operation rounded separately: setup.py compiles with
-ffp-contract=off (no fused multiply-add), and where doubles are evaluated in extended
precision (FLT_EVAL_METHOD != 0) every value goes through PyOS_double_to_string.
*/
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <float.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#ifdef __clang__
#pragma STDC FP_CONTRACT OFF
#endif

#define FAST_PATHS (FLT_EVAL_METHOD == 0)
#define MAX_FIXED_DIGITS 17
#define MAX_SCIENTIFIC_DIGITS 14
#define TWO52 4503599627370496.0           /* 2^52: x + 2^52 - 2^52 rounds x to an integer */
#define SPLIT 134217729.0                   /* 2^27 + 1, Veltkamp's splitting constant */
#define SPILL 16                            /* bytes to spare after the text (see store_le) */

static const uint64_t POW10U[] = {
    1ULL, 10ULL, 100ULL, 1000ULL, 10000ULL, 100000ULL, 1000000ULL, 10000000ULL,
    100000000ULL, 1000000000ULL, 10000000000ULL, 100000000000ULL, 1000000000000ULL,
    10000000000000ULL, 100000000000000ULL, 1000000000000000ULL, 10000000000000000ULL,
    100000000000000000ULL, 1000000000000000000ULL};

static const double POW10D[] = {    /* exact */
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
    1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

/* fl(10^j) for j = -22..37, only to guess the decimal exponent (the digits decide) */
#define GUESS_LO (-22)
#define GUESS_HI 37
static const double GUESS10[] = {
    1e-22, 1e-21, 1e-20, 1e-19, 1e-18, 1e-17, 1e-16, 1e-15, 1e-14, 1e-13, 1e-12, 1e-11,
    1e-10, 1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1e0, 1e1, 1e2, 1e3, 1e4,
    1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19,
    1e20, 1e21, 1e22, 1e23, 1e24, 1e25, 1e26, 1e27, 1e28, 1e29, 1e30, 1e31, 1e32, 1e33,
    1e34, 1e35, 1e36, 1e37};

/* ------------------------------------------------------------------ exact rounding */
/* v = |x| 10^k or |x| / 10^k is computed as p = fl(v) < 2^52. Rounding p to an integer with
   ties to even gives round-half-even(v) unless p is a midpoint j + 1/2 and v is not: below
   2^52 every midpoint is a double, so none lies strictly between v and p, the double nearest
   to v. At a midpoint the sign of the exact v - p decides. */

/* The exact a*b - p where p = fl(a*b) (Dekker; no overflow or underflow in our ranges). */
static inline double product_error(double a, double b, double p)
{
    double c = SPLIT * a;
    double a_hi = c - (c - a), a_lo = a - a_hi;
    c = SPLIT * b;
    double b_hi = c - (c - b), b_lo = b - b_hi;
    return ((a_hi * b_hi - p) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo;
}

/* p (0 <= p < 2^52) rounded to an integer, ties to even. */
static inline double round_to_integer(double p)
{
    return (p + TWO52) - TWO52;
}

/* The integer nearest v when p = fl(v) is a midpoint, r = round_to_integer(p) and d has the
   sign of v - p (d = 0: v is the midpoint, r is the even neighbour). */
static inline double round_midpoint(double p, double r, double d)
{
    return d > 0 ? p + 0.5 : d < 0 ? p - 0.5 : r;
}

/* round-half-even(a b) of the exact product, given p = fl(a b) < 2^52 (a, b >= 0). */
static inline double round_product(double a, double b, double p)
{
    double r = round_to_integer(p);
    return fabs(p - r) != 0.5 ? r : round_midpoint(p, r, product_error(a, b, p));
}

/* round-half-even(a / s) of the exact quotient, given q = fl(a / s) < 2^52 (a >= 0, s > 0). */
static inline double round_quotient(double a, double s, double q)
{
    double r = round_to_integer(q);
    if (fabs(q - r) != 0.5)
        return r;
    /* a / s - q has the sign of a - q s = (a - h) - (q s - h), with a - h exact (Sterbenz) */
    double h = q * s;
    return round_midpoint(q, r, (a - h) - product_error(q, s, h));
}

/* ------------------------------------------------------------------ writing digits */
/* Digits are written 8 at a time by 8-byte stores, which may write up to 7 bytes of garbage
   past the end of a field; the fields after it overwrite them (the buffer keeps SPILL bytes
   to spare at its end). */

/* Tables of 4-byte texts, the first character in the lowest byte (filled at import):
   DIGITS4[i] the 4 digits of i < 10^4, EXPONENTS[E - EXPONENT_LO] 'e-05', 'e+12', ... */
#define EXPONENT_LO (-22)                   /* the exponents of the exact path: n-22 .. n+22 */
#define EXPONENT_HI 36
static uint32_t DIGITS4[10000];
static uint32_t EXPONENTS[EXPONENT_HI - EXPONENT_LO + 1];

static uint32_t text4(char a, char b, char c, char d)
{
    return (uint32_t)(unsigned char)a | (uint32_t)(unsigned char)b << 8 |
           (uint32_t)(unsigned char)c << 16 | (uint32_t)(unsigned char)d << 24;
}

static void fill_tables(void)
{
    for (int i = 0; i < 10000; i++)
        DIGITS4[i] = text4((char)('0' + i / 1000), (char)('0' + i / 100 % 10),
                           (char)('0' + i / 10 % 10), (char)('0' + i % 10));
    for (int e = EXPONENT_LO; e <= EXPONENT_HI; e++) {
        int a = e < 0 ? -e : e;
        EXPONENTS[e - EXPONENT_LO] = text4('e', e < 0 ? '-' : '+', (char)('0' + a / 10),
                                           (char)('0' + a % 10));
    }
}

/* The 8 decimal digits of v < 10^8 as ASCII bytes, the most significant in the lowest byte. */
static inline uint64_t ascii8(uint32_t v)
{
    uint32_t hi = v / 10000;
    return DIGITS4[hi] | (uint64_t)DIGITS4[v - 10000 * hi] << 32;
}

/* The count (1..8) digits of v < 10^count as ASCII bytes, the first in the lowest byte. */
static inline uint64_t ascii(uint32_t v, int count)
{
    if (count <= 4)
        return DIGITS4[v] >> (8 * (4 - count));
    return ascii8(v) >> (8 * (8 - count));          /* the leading zeros shifted out */
}

/* Store the lowest `bytes` (4 or 8) bytes of x at s, the lowest byte first. */
static inline void store_le(char *s, uint64_t x, int bytes)
{
#if PY_LITTLE_ENDIAN
    memcpy(s, &x, (size_t)bytes);
#else
    for (int i = 0; i < bytes; i++)
        s[i] = (char)(x >> (8 * i));
#endif
}

/* v < 10^count as exactly count (1..8) digits at s; the end. */
static inline char *put_small(char *s, uint32_t v, int count)
{
    store_le(s, ascii(v, count), 8);
    return s + count;
}

/* v < 10^16 as exactly count (1..17) digits at s, with leading zeros; the end. */
static inline char *put_digits(char *s, uint64_t v, int count)
{
    if (count > 16) {                               /* '%.17f' fractions: v < 2^52 */
        *s++ = '0';
        count--;
    }
    if (count <= 8)
        return put_small(s, (uint32_t)v, count);
    uint64_t q = v / 100000000;
    s = put_small(s, (uint32_t)q, count - 8);
    store_le(s, ascii8((uint32_t)(v - q * 100000000)), 8);
    return s + 8;
}

/* The n + 1 digits of R < 10^(n+1) with a point after the first (none if n = 0): the
   mantissa of '%.{n}e'; the end. */
static inline char *put_mantissa(char *s, uint64_t R, int n)
{
    if (n == 0) {
        *s = (char)('0' + R);
        return s + 1;
    }
    uint64_t head = R;                              /* the digits before the last 8, if n >= 8 */
    int count = n + 1;
    if (n >= 8) {
        head = R / 100000000;
        count = n - 7;
    }
    uint64_t text = ascii((uint32_t)head, count);
    s[0] = (char)text;
    s[1] = '.';
    store_le(s + 2, text >> 8, 8);
    s += 1 + count;
    if (n >= 8) {
        store_le(s, ascii8((uint32_t)(R - head * 100000000)), 8);
        s += 8;
    }
    return s;
}

/* The number of decimal digits of v (1 for 0). */
static inline int decimal_digits(uint64_t v)
{
#if defined(__GNUC__) || defined(__clang__)
    int t = ((64 - __builtin_clzll(v | 1)) * 1233) >> 12;     /* the count or one less */
    return t + ((v | 1) >= POW10U[t]);
#else
    int count = 1;
    while (count < 19 && v >= POW10U[count])
        count++;
    return count;
#endif
}

/* '-' at s if x has its sign bit set (-0.0 included); the end. Branch-free, as signs are
   random: the '-' is overwritten when x is positive. */
static inline char *put_sign(char *s, double x)
{
    *s = '-';
    return s + (signbit(x) != 0);
}

/* 'nan', 'inf' or '-inf' at s; the end. */
static char *put_special(char *s, double x)
{
    if (isnan(x)) {
        memcpy(s, "nan", 3);
        return s + 3;
    }
    if (x < 0)
        *s++ = '-';
    memcpy(s, "inf", 3);
    return s + 3;
}

/* ------------------------------------------------------------------ the two formats */

/* '%.{n}f' of x at s: the end, or NULL (nothing written) when |x| 10^n >= 2^52 or x is not
   finite. */
static char *put_fixed(char *s, double x, int n)
{
    double ax = fabs(x), p = ax * POW10D[n];
    if (!(p < TWO52))
        return NULL;
    /* R = round(ax 10^n) lies in [w 10^n, (w + 1) 10^n] for w = floor(ax): its integer part
       is w, or w + 1 when the fraction carried */
    uint64_t R = (uint64_t)(int64_t)round_product(ax, POW10D[n], p);
    uint64_t whole = (uint64_t)(int64_t)ax, fraction = R - whole * POW10U[n];
    uint64_t carry = fraction >= POW10U[n];
    whole += carry;
    fraction -= carry * POW10U[n];
    s = put_sign(s, x);
    int whole_digits = decimal_digits(whole);
    if (n && whole_digits + n <= 8) {               /* all of R's digits in one conversion */
        uint64_t text = ascii((uint32_t)R, whole_digits + n);
        store_le(s, text, 8);
        s[whole_digits] = '.';
        store_le(s + whole_digits + 1, text >> (8 * whole_digits), 8);
        return s + whole_digits + 1 + n;
    }
    s = put_digits(s, whole, whole_digits);
    if (n) {
        *s++ = '.';
        s = put_digits(s, fraction, n);
    }
    return s;
}

/* The digits r (an integer in [10^n, 10^(n+1))) and decimal exponent E of '%.{n}e' of ax > 0;
   0 when the exact path does not reach ax (E outside n-22 .. n+22, subnormal, not finite). */
static inline int scientific_digits(double ax, int n, double *r, int *E)
{
    uint64_t bits;
    memcpy(&bits, &ax, sizeof bits);
    int e2 = (int)(bits >> 52) - 1023;              /* 2^e2 <= ax < 2^(e2+1) if normal */
    /* floor(e2 log10(2)) = floor(e2 78913 / 2^18), shifted by 400 to divide a positive */
    int e = ((e2 * 78913 + (400 << 18)) >> 18) - 400;
    if (e < GUESS_LO - 1 || e >= GUESS_HI)
        return 0;
    e += ax >= GUESS10[e + 1 - GUESS_LO];           /* wrong only within an ulp of 10^(e+1) */
    for (int tries = 0; tries < 3; tries++) {       /* a wrong guess, then a carry */
        int k = n - e;
        if (k < -22 || k > 22)
            return 0;
        double scaled = k >= 0 ? ax * POW10D[k] : ax / POW10D[-k];
        if (!(scaled < TWO52))
            return 0;
        *r = k >= 0 ? round_product(ax, POW10D[k], scaled)
                    : round_quotient(ax, POW10D[-k], scaled);
        if (*r >= POW10D[n] && *r < POW10D[n + 1]) {
            *E = e;
            return 1;
        }
        e += *r >= POW10D[n + 1] ? 1 : -1;
    }
    return 0;
}

/* '%.{n}e' of x at s: the end, or NULL (nothing written) when the exact path does not reach
   x (see scientific_digits). */
static char *put_scientific(char *s, double x, int n)
{
    double ax = fabs(x), r = 0;
    int E = 0;
    if (ax != 0 && !scientific_digits(ax, n, &r, &E))
        return NULL;
    s = put_sign(s, x);
    s = put_mantissa(s, (uint64_t)(int64_t)r, n);
    store_le(s, EXPONENTS[E - EXPONENT_LO], 4);
    return s + 4;
}

/* ------------------------------------------------------------------ the output buffer */

typedef struct {
    PyObject *bytes;
    Py_ssize_t cap;
} Output;

/* Make room for `need` bytes; 0, or -1 with an exception set. */
static int reserve(Output *out, Py_ssize_t need)
{
    if (need <= out->cap)
        return 0;
    Py_ssize_t cap = out->cap > PY_SSIZE_T_MAX / 2 ? need : Py_MAX(need, 2 * out->cap);
    if (_PyBytes_Resize(&out->bytes, cap) < 0)
        return -1;
    out->cap = cap;
    return 0;
}

/* PyOS_double_to_string's text of x at offset pos, with `room` bytes to spare after it: the
   new offset, or -1 with an exception set. */
static Py_ssize_t put_printf(Output *out, Py_ssize_t pos, double x, char kind, int n,
                             Py_ssize_t room)
{
    char *text = PyOS_double_to_string(x, kind, n, 0, NULL);
    if (text == NULL)
        return -1;
    Py_ssize_t len = (Py_ssize_t)strlen(text);
    if (reserve(out, pos + len + room) < 0) {
        PyMem_Free(text);
        return -1;
    }
    memcpy(PyBytes_AS_STRING(out->bytes) + pos, text, (size_t)len);
    PyMem_Free(text);
    return pos + len;
}

/* ------------------------------------------------------------------ arguments */

typedef struct {
    const char *values;     /* the first value */
    Py_ssize_t stride;      /* bytes from one value to the next */
    char kind;              /* 'f' or 'e' */
    int digits;             /* N */
    Py_buffer view;         /* a 1-d float64 buffer; held while formatting */
} Column;

typedef struct {
    Py_ssize_t rows, cols, held;   /* held: columns whose buffer is to be released */
    Column *col;
    Py_ssize_t row_bound;   /* bytes of a row when every value takes the exact path */
} Table;

static int is_native_double(const char *format)
{
    if (format == NULL)
        return 0;
    if (*format == '@' || *format == '=' || *format == (PY_LITTLE_ENDIAN ? '<' : '>'))
        format++;
    return strcmp(format, "d") == 0;
}

/* Column j's format from its two spec bytes; 0, or -1 with ValueError set. */
static int read_format(Column *c, const char *spec, Py_ssize_t j)
{
    c->kind = spec[2 * j];
    c->digits = (unsigned char)spec[2 * j + 1];
    if ((c->kind == 'f' && c->digits <= MAX_FIXED_DIGITS) ||
        (c->kind == 'e' && c->digits <= MAX_SCIENTIFIC_DIGITS))
        return 0;
    PyErr_Format(PyExc_ValueError, "format_rows: column %zd: the spec must be b'f' and 0..%d "
                 "digits or b'e' and 0..%d digits", j, MAX_FIXED_DIGITS, MAX_SCIENTIFIC_DIGITS);
    return -1;
}

/* Column j's buffer: 1-d float64 with as many values as column 0; 0, or -1 with an
   exception set (TypeError for the wrong kind of buffer, ValueError for a wrong length). */
static int read_buffer(Table *t, Column *c, PyObject *obj, Py_ssize_t j)
{
    if (PyObject_GetBuffer(obj, &c->view, PyBUF_STRIDES | PyBUF_FORMAT) < 0)
        return -1;
    t->held++;
    const Py_buffer *v = &c->view;
    if (v->ndim != 1 || v->shape == NULL || v->itemsize != sizeof(double) ||
        !is_native_double(v->format)) {
        PyErr_Format(PyExc_TypeError, "format_rows: column %zd is not a 1-d float64 array", j);
        return -1;
    }
    c->values = v->buf;
    c->stride = v->strides != NULL ? v->strides[0] : (Py_ssize_t)sizeof(double);
    if (j == 0)
        t->rows = v->shape[0];
    else if (v->shape[0] != t->rows) {
        PyErr_Format(PyExc_ValueError, "format_rows: column %zd has %zd values, column 0 %zd",
                     j, v->shape[0], t->rows);
        return -1;
    }
    return 0;
}

/* Check the columns and the spec and fill `table`; 0, or -1 with an exception set. The
   caller releases the table (release_table) in both cases. */
static int read_arguments(Table *t, PyObject *columns, const char *spec, Py_ssize_t spec_len)
{
    PyObject *seq = PySequence_Fast(columns, "format_rows: columns must be a sequence");
    if (seq == NULL)
        return -1;
    int status = -1;
    t->cols = PySequence_Fast_GET_SIZE(seq);
    if (t->cols < 1)
        PyErr_SetString(PyExc_ValueError, "format_rows: no columns");
    else if (spec_len != 2 * t->cols)
        PyErr_Format(PyExc_ValueError, "format_rows: spec has %zd bytes, expected 2 per "
                     "column (%zd columns)", spec_len, t->cols);
    else if ((t->col = PyMem_Calloc((size_t)t->cols, sizeof(Column))) == NULL)
        PyErr_NoMemory();
    else {
        status = 0;
        for (Py_ssize_t j = 0; j < t->cols && status == 0; j++) {
            Column *c = &t->col[j];
            status = read_format(c, spec, j);
            if (status == 0)
                status = read_buffer(t, c, PySequence_Fast_GET_ITEM(seq, j), j);
            /* sign, 16 integer digits, point, n | sign, digit, point, n, 'e', sign, 3 digits;
               then ',' or '\n' */
            t->row_bound += (c->kind == 'f' ? 18 : 8) + c->digits + 1;
        }
    }
    Py_DECREF(seq);
    return status;
}

static void release_table(Table *t)
{
    for (Py_ssize_t j = 0; j < t->held; j++)
        PyBuffer_Release(&t->col[j].view);
    PyMem_Free(t->col);
}

/* ------------------------------------------------------------------ the loop */

/* The exact path's text of x at s, or NULL (not finite, or out of its range). */
static inline char *put_value(char *s, double x, char kind, int n)
{
    if (!FAST_PATHS)
        return NULL;
    return kind == 'f' ? put_fixed(s, x, n) : put_scientific(s, x, n);
}

static inline double value_at(const Column *c, Py_ssize_t i)
{
    double x;
    memcpy(&x, c->values + i * c->stride, sizeof x);
    return x;
}

static PyObject *format_table(const Table *t)
{
    Py_ssize_t room = t->row_bound + SPILL;        /* what a row may need past its start */
    if (t->rows > (PY_SSIZE_T_MAX - SPILL) / t->row_bound)
        return PyErr_NoMemory();
    Output out = {NULL, t->rows * t->row_bound + SPILL};
    out.bytes = PyBytes_FromStringAndSize(NULL, out.cap);
    if (out.bytes == NULL)
        return NULL;
    Py_ssize_t pos = 0;
    for (Py_ssize_t i = 0; i < t->rows; i++) {
        if (reserve(&out, pos + room) < 0)
            goto fail;
        char *base = PyBytes_AS_STRING(out.bytes), *s = base + pos;
        for (Py_ssize_t j = 0; j < t->cols; j++) {
            const Column *c = &t->col[j];
            double x = value_at(c, i);
            char *end = put_value(s, x, c->kind, c->digits);
            if (end == NULL && !isfinite(x))
                end = put_special(s, x);
            if (end == NULL) {
                pos = put_printf(&out, s - base, x, c->kind, c->digits, room);
                if (pos < 0)
                    goto fail;
                base = PyBytes_AS_STRING(out.bytes);
                end = base + pos;
            }
            *end = ',';
            s = end + 1;
        }
        s[-1] = '\n';                                   /* over the last ',' */
        pos = s - base;
    }
    if (_PyBytes_Resize(&out.bytes, pos) < 0)
        return NULL;
    return out.bytes;
fail:
    Py_XDECREF(out.bytes);
    return NULL;
}

static PyObject *format_rows(PyObject *Py_UNUSED(module), PyObject *args)
{
    PyObject *columns;
    const char *spec;
    Py_ssize_t spec_len;
    if (!PyArg_ParseTuple(args, "Oy#:format_rows", &columns, &spec, &spec_len))
        return NULL;
    Table table = {0, 0, 0, NULL, 0};
    PyObject *result = NULL;
    if (read_arguments(&table, columns, spec, spec_len) == 0)
        result = format_table(&table);
    release_table(&table);
    return result;
}

PyDoc_STRVAR(format_rows_doc,
"format_rows(columns, spec) -> bytes\n\n"
"CSV text of the rows of `columns`, a sequence of m 1-d float64 buffers of equal length\n"
"(numpy arrays, strided views included): ',' between fields, '\\n' after each row. spec has\n"
"two bytes per column, the kind (b'f' or b'e') and the number of digits N (at most 17 for\n"
"'f', 14 for 'e'); every value is written exactly as Python's '%.Nf' % value or\n"
"'%.Ne' % value writes it.");

static PyMethodDef methods[] = {
    {"format_rows", format_rows, METH_VARARGS, format_rows_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_csvformat",
    "Exact printf-style CSV formatting of float64 columns (see ins_gnss.io.format_rows).",
    0, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__csvformat(void)
{
    fill_tables();
    return PyModule_Create(&module);
}
