"""The C formatter ins_gnss._csvformat writes, byte for byte, what Python's % operator writes
(the text of np.savetxt): random values of every magnitude, exact ties, neighbours of rounding
boundaries, carries, special values, long tables, and it refuses bad arguments with an
exception. io.format_rows gives the same bytes with and without it. No timing assertions."""
import importlib
from decimal import Decimal

import numpy as np
import pytest

from ins_gnss import io

try:
    csvformat = importlib.import_module("ins_gnss._csvformat")
except ImportError:
    csvformat = None

needs_kernel = pytest.mark.skipif(
    csvformat is None, reason="the C extension ins_gnss._csvformat is not built "
                              "(build it with `python setup.py build_ext --inplace`)")

FIXED = ["%.0f", "%.1f", "%.2f", "%.4f", "%.5f", "%.6f", "%.8f", "%.10f", "%.12f", "%.15f", "%.17f"]
SCIENTIFIC = ["%.0e", "%.1e", "%.3e", "%.6e", "%.8e", "%.10e", "%.14e"]


def reference(columns, formats) -> bytes:
    """What np.savetxt(fmt=formats, delimiter=',') writes: the joined row format, by %."""
    row_format = ",".join(formats) + "\n"
    return "".join(row_format % row for row in zip(*(c.tolist() for c in columns))).encode()


def spec(formats) -> bytes:
    return b"".join(bytes((ord(f[-1]), int(f[2:-1]))) for f in formats)


def kernel(columns, formats) -> bytes:
    return csvformat.format_rows([np.asarray(c, dtype=np.float64) for c in columns], spec(formats))


def assert_same(x, fmt):
    """The kernel's text of the values x in one column is the % text, line by line."""
    x = np.asarray(x, dtype=np.float64)
    got, want = kernel([x], [fmt]), reference([x], [fmt])
    if got != want:
        pairs = zip(got.split(b"\n"), want.split(b"\n"), x.tolist())
        bad = [(v, g, w) for g, w, v in pairs if g != w][:5]
        pytest.fail(f"{fmt}: {bad or 'the lengths differ'}")


def digits(fmt) -> int:
    return int(fmt[2:-1])


def random_magnitudes(rng, n):
    """Signed values with log-uniform magnitudes from 1e-320 (subnormal) to 1e300."""
    x = rng.uniform(1, 10, n) * 10.0 ** rng.uniform(-320, 300, n)
    return np.where(rng.random(n) < 0.5, -x, x)


# --------------------------------------------------------------------- agreement with %
@needs_kernel
@pytest.mark.parametrize("fmt", FIXED + SCIENTIFIC)
def test_random_magnitudes_match_printf(rng, fmt):
    assert_same(random_magnitudes(rng, 12000), fmt)


@needs_kernel
@pytest.mark.parametrize("fmt", FIXED + SCIENTIFIC)
def test_realistic_magnitudes_match_printf(rng, fmt):
    """The magnitudes of a solution file, where nearly every value takes the exact path."""
    n = 8000
    x = np.concatenate([345600.0 + np.cumsum(rng.random(n)), rng.standard_normal(n) * 30,
                        10.0 ** rng.uniform(-8, 2, n), 0.6 + rng.standard_normal(n) * 1e-4])
    assert_same(np.where(rng.random(len(x)) < 0.5, -x, x), fmt)


@needs_kernel
@pytest.mark.parametrize("fmt", ["%.0f", "%.6f", "%.17f", "%.0e", "%.8e", "%.14e"])
def test_random_bit_patterns_match_printf(rng, fmt):
    """Any 64-bit pattern: every exponent, subnormals, NaN payloads of both signs."""
    bits = rng.integers(0, 2 ** 64, 5000, dtype=np.uint64, endpoint=False)
    assert_same(bits.view(np.float64), fmt)


# --------------------------------------------------------------------- rounding
def fixed_ties(rng, d):
    """Exact ties of '%.{d}f': m 2^-(d+1) with m odd, so x 10^d = m 5^d / 2 is k + 1/2."""
    m = 2 * rng.integers(0, 2 ** 40 >> d, 3000) + 1
    small = 2 * np.arange(200) + 1
    return np.concatenate([m, small]) * 2.0 ** -(d + 1)


def scientific_ties(rng, p):
    """Exact ties of '%.{p}e': doubles whose exact decimal expansion has p + 2 significant
    digits, the last a 5: (M + 1/2) 10^q for M of p + 1 digits, and m 2^-j sifted."""
    M = rng.integers(10 ** p, 10 ** (p + 1), 2000)
    q = rng.integers(0, 16 - p, 2000)
    big = (M + 0.5) * 10.0 ** q
    big = big[[Decimal(float(v)) == (Decimal(int(m)) + Decimal("0.5")) * 10 ** int(e)
               for v, m, e in zip(big, M, q)]]               # keep the exactly representable
    candidates = (2 * rng.integers(0, 2 ** 20, 4000) + 1) * 2.0 ** -rng.integers(1, 40, 4000)
    small = [v for v in candidates.tolist()
             if len(Decimal(v).as_tuple().digits) == p + 2]    # m 2^-j ends in 5
    return np.concatenate([big, small, [0.125, 0.375, 2.5, 25.0, 125.0, 1.5e-1]])


@needs_kernel
@pytest.mark.parametrize("fmt", FIXED)
def test_exact_fixed_ties_round_half_to_even(rng, fmt):
    x = fixed_ties(rng, digits(fmt))
    assert_same(np.concatenate([x, -x]), fmt)


def test_tie_examples_are_what_printf_writes():
    """The reference itself: ties go to even on the exact binary value."""
    assert ["%.2f" % v for v in (0.125, 0.375, -0.125)] == ["0.12", "0.38", "-0.12"]
    assert "%.0f" % 2.5 == "2" and "%.0e" % 25.0 == "2e+01" and "%.1e" % 0.125 == "1.2e-01"


@needs_kernel
@pytest.mark.parametrize("fmt", SCIENTIFIC)
def test_exact_scientific_ties_round_half_to_even(rng, fmt):
    x = scientific_ties(rng, digits(fmt))
    assert len(x) > 20
    assert_same(np.concatenate([x, -x]), fmt)


@needs_kernel
@pytest.mark.parametrize("fmt", FIXED + SCIENTIFIC)
def test_neighbours_of_rounding_boundaries(rng, fmt):
    """The doubles nearest to the decimal midpoints (k + 1/2) 10^-N and 1-3 ulps around."""
    d = digits(fmt)
    k = rng.integers(0, 10 ** 7, 1500)
    if fmt.endswith("f"):
        mid = (k + 0.5) / 10.0 ** d
    else:
        mid = (10 ** d + k % (9 * 10 ** d) + 0.5) * 10.0 ** rng.integers(-30 - d, 30 - d, len(k))
    x, up, down = [mid], mid, mid
    for _ in range(3):
        up, down = np.nextafter(up, np.inf), np.nextafter(down, -np.inf)
        x += [up, down]
    x = np.concatenate(x)
    assert_same(np.concatenate([x, -x]), fmt)


@needs_kernel
def test_carries_to_the_next_power_of_ten():
    for fmt, values in [
            ("%.9f", [9.9999999996, 9.99999999951, 99.9999999996, 0.9999999999]),
            ("%.0f", [9.5, 99.5, 999.7, 0.5, 1.5, 0.49999999999999994]),
            ("%.2f", [9.995, 9.996, 99.999, 0.995, 0.999]),
            ("%.17f", [0.0449999999999999999, 0.009999999999999999999, 0.099999999999999999]),
            ("%.8e", [9.999999999e5, 9.9999999996e-5, 9.99999999e-5, 9.9999999951, 99999999.96,
                      9.9999999999e21, 9.9999999999e22, 9.9999999999e-22, 9.9999999999e30]),
            ("%.0e", [9.5, 95.0, 9.6e-7, 0.95, 9.5e20]),
            ("%.14e", [9.999999999999996, 9.9999999999999996e10, 0.99999999999999995]),
            ("%.3e", [9.9995, 9.9996e10, 999.96, 0.99996])]:
        x = np.array(values)
        for scale in (1.0, 1e3, 1e-3):
            assert_same(np.concatenate([x * scale, -x * scale]), fmt)
    assert kernel([np.array([9.9999999996])], ["%.9f"]) == b"10.000000000\n"
    assert kernel([np.array([9.999999999e5])], ["%.8e"]) == b"1.00000000e+06\n"


# --------------------------------------------------------------------- special values
SPECIAL = [0.0, -0.0, np.nan, -np.nan, np.inf, -np.inf, 5e-324, -5e-324, 2.2250738585072009e-308,
           2.2250738585072014e-308, 1e-310, 1e300, -1e300, 1.7976931348623157e308, 1e22, 1e23,
           2.0 ** 52, 2.0 ** 52 - 0.5, 2.0 ** 53, 4503599627370495.5, 0.5, 1.0, 1e15, 1e16]


@needs_kernel
@pytest.mark.parametrize("fmt", FIXED + SCIENTIFIC)
def test_special_values(fmt):
    x = np.array(SPECIAL)
    assert np.signbit(x[3]) and np.isnan(x[3])           # -nan prints 'nan', as % does
    for scale in (1.0, 1e-8, 1e8):
        with np.errstate(over="ignore"):
            assert_same(x * scale, fmt)


@needs_kernel
def test_special_value_texts():
    x = np.array([-0.0, np.nan, -np.nan, np.inf, -np.inf, 1e5, 1e-300, 1e100])
    assert kernel([x], ["%.3f"]).split(b"\n")[:5] == [b"-0.000", b"nan", b"nan", b"inf", b"-inf"]
    assert kernel([x[5:]], ["%.1e"]) == b"1.0e+05\n1.0e-300\n1.0e+100\n"
    assert kernel([np.array([1e300])], ["%.10f"]) == ("%.10f" % 1e300 + "\n").encode()


# --------------------------------------------------------------------- tables
@needs_kernel
def test_large_table_in_one_call(rng):
    """100,000 rows of solution-like columns (1-d arrays and strided and reversed views),
    with a few values of every special kind scattered in."""
    n = 100_000
    vel, sig = rng.standard_normal((n, 3)) * 10, 10.0 ** rng.uniform(-9, 2, (n, 3))
    cols = [345600.0 + np.arange(n) * 0.01, 0.6 + rng.standard_normal(n) * 1e-3,
            vel[:, 0], vel[::-1, 2], sig[:, 0], sig[:, 1], random_magnitudes(rng, n)]
    cols[1][rng.integers(0, n, 50)] = rng.choice(SPECIAL, 50)
    fmts = ["%.6f", "%.10f", "%.5f", "%.4f", "%.8e", "%.14e", "%.3e"]
    assert kernel(cols, fmts) == reference(cols, fmts)


@needs_kernel
def test_output_grows_for_long_fallback_texts(rng):
    """Rows far longer than the exact path's widths ('%.17f' of 1e300 is 319 bytes)."""
    x = 10.0 ** rng.uniform(290, 308, 3000)
    cols, fmts = [x, -x, x[::-1], np.zeros(3000)], ["%.17f", "%.17f", "%.0f", "%.17f"]
    assert kernel(cols, fmts) == reference(cols, fmts)


@needs_kernel
def test_empty_table():
    assert csvformat.format_rows([np.zeros(0), np.zeros(0)], b"f\x03e\x02") == b""


@needs_kernel
@pytest.mark.parametrize("columns, spec_bytes, error", [
    ([np.zeros(3), np.zeros(4)], b"f\x01f\x01", ValueError),       # lengths differ
    ([np.zeros(3)], b"f\x01f\x01", ValueError),                     # spec longer than columns
    ([np.zeros(3), np.zeros(3)], b"f\x01", ValueError),             # spec shorter
    ([np.zeros(3)], b"f", ValueError),                              # odd spec
    ([np.zeros(3)], b"f\x12", ValueError),                          # '%.18f'
    ([np.zeros(3)], b"e\x0f", ValueError),                          # '%.15e'
    ([np.zeros(3)], b"g\x03", ValueError),                          # not f or e
    ([], b"", ValueError),                                          # no columns
    ([np.arange(3)], b"f\x01", TypeError),                          # int64
    ([np.zeros(3, np.float32)], b"f\x01", TypeError),
    ([np.zeros(3, ">f8" if np.little_endian else "<f8")], b"f\x01", TypeError),
    ([np.zeros((3, 2))], b"f\x01", TypeError),                      # 2-d
    ([b"12345678"], b"f\x01", TypeError),                           # bytes, not float64
    ([None], b"f\x01", TypeError),                                  # no buffer
    (5.0, b"f\x01", TypeError),                                     # not a sequence
    ([np.zeros(3)], "f\x01", TypeError),                            # spec not bytes
])
def test_bad_arguments_raise(columns, spec_bytes, error):
    with pytest.raises(error):
        csvformat.format_rows(columns, spec_bytes)


# --------------------------------------------------------------------- io.format_rows
@needs_kernel
def test_io_format_rows_same_bytes_with_and_without_the_kernel(rng, monkeypatch):
    n = 5000
    att = rng.standard_normal((n, 3))
    cols = [345600.0 + np.arange(n) * 0.01, att[:, 1], rng.integers(-50, 50, n),
            10.0 ** rng.uniform(-7, 1, n), np.where(rng.random(n) < 0.01, np.nan, att[:, 2])]
    for fmts in (["%.6f", "%.6f", "%.2f", "%.8e", "%.4f"],       # the kernel's formats
                 ["%.6f", "%.9g", "%d", "%.8e", "%.4f"],         # others: the numpy path
                 ["%.18f", "%.6f", "%.1f", "%.15e", "%.4f"]):    # beyond the kernel's digits
        monkeypatch.setattr(io, "_CSV_KERNEL", csvformat)
        with_kernel = io.format_rows(cols, fmts)
        monkeypatch.setattr(io, "_CSV_KERNEL", None)
        without = io.format_rows(cols, fmts)
        assert with_kernel == without == reference([np.asarray(c, float) for c in cols], fmts)


def test_io_format_rows_calls_the_kernel_only_for_its_formats(monkeypatch):
    calls = []

    class Spy:
        @staticmethod
        def format_rows(columns, spec_bytes):
            calls.append(spec_bytes)
            return b"kernel"

    monkeypatch.setattr(io, "_CSV_KERNEL", Spy)
    cols = [np.arange(3.0), np.arange(3)]
    assert io.format_rows(cols, ["%.17f", "%.14e"]) == b"kernel"
    assert calls == [b"f\x11e\x0e"]
    for fmts in (["%.18f", "%.3e"], ["%.3f", "%.15e"], ["%.3f", "%.3g"], ["%d", "%.3e"]):
        assert io.format_rows(cols, fmts) == reference([np.arange(3.0)] * 2, fmts)
    assert len(calls) == 1
