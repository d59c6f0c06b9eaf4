"""The C CSV number parser (ins_gnss._csvparse) against float() and the numpy path of
io._parse_block: the same values bit for bit, the same blocks refused, and the same arrays from
io.read_imu with the kernel switched off. No timing assertions."""
from decimal import Decimal, localcontext
from types import SimpleNamespace

import numpy as np
import pytest

from ins_gnss import compiled, io, simulate

KERNEL = compiled.load("_csvparse")
needs_kernel = pytest.mark.skipif(
    KERNEL is None, reason="ins_gnss._csvparse is not built (no C compiler at install time, "
                           "or INS_GNSS_NO_COMPILED is set): the numpy reader runs instead")


def kernel_parse(data, ncols):
    out = np.empty((len(data) // (2 * ncols) + 1, ncols))
    rows = KERNEL.parse_block(data, ncols, out)
    return None if rows is None else out[:rows]


@pytest.fixture
def numpy_parse(monkeypatch):
    """io._parse_block with the kernel switched off."""
    monkeypatch.setattr(io, "_PARSE_KERNEL", None)
    return io._parse_block


def bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def same_result(a, b):
    if a is None or b is None:
        return a is None and b is None
    return a.shape == b.shape and np.array_equal(bits(a), bits(b))


def block(fields, ncols):
    rows = [",".join(fields[i:i + ncols]) for i in range(0, len(fields) - ncols + 1, ncols)]
    return ("\n".join(rows) + "\n").encode()


# ------------------------------------------------------------------------ number spellings
def printf_spellings(rng, n):
    """Random doubles of all magnitudes through printf-style formats."""
    x = rng.standard_normal(n) * 10.0 ** rng.integers(-30, 30, n)
    formats = ["%.17g", "%.6f", "%e", "%.15e", "%.16e", "%.20e", "%.24e", "%+.9E", "%012.5f",
               "%.3e", "%.0f", "%.1f", "%.12g"]
    out = [formats[i % len(formats)] % v for i, v in enumerate(x)]
    return out + [repr(float(v)) for v in x[:n // 4]]


def integer_spellings(rng, n):
    """Integers, leading zeros, and odd integers past 2^53 (halfway between two doubles)."""
    out = [str(int(v)) for v in rng.integers(-10 ** 15, 10 ** 15, n // 4)]
    out += ["0" * int(z) + str(int(v)) for z, v in zip(rng.integers(1, 20, n // 4),
                                                       rng.integers(0, 10 ** 12, n // 4))]
    for b in rng.integers(53, 64, n // 4):
        b = int(b)
        m = 2 ** b + (2 * int(rng.integers(0, 2 ** 20)) + 1) * 2 ** (b - 53)   # a midpoint
        out += [str(m), str(m) + "e0", str(m) + ".0", str(m + 1)]
    return out


def many_digit_spellings(rng, n):
    """17 to 25 significant digits with a point anywhere and exponents to +-30."""
    out = []
    for _ in range(n):
        nd = int(rng.integers(17, 26))
        digits = "".join(str(d) for d in rng.integers(0, 10, nd))
        digits = str(int(rng.integers(1, 10))) + digits[1:]
        point = int(rng.integers(0, nd + 1))
        text = digits[:point] + "." + digits[point:]
        if rng.random() < 0.5:
            text += "e%d" % rng.integers(-30, 31)
        out.append(("-" if rng.random() < 0.3 else "") + text)
    return out


def extended_range_spellings(rng, n):
    """Mantissas in [2^53, 10^19) with exponents to +-27: the extended-precision path."""
    m = rng.integers(2 ** 53, 10 ** 18, n, dtype=np.int64) * rng.integers(1, 10, n)
    return ["%de%d" % (int(a), int(k)) for a, k in zip(m, rng.integers(-27, 28, n))]


def near_midpoint_spellings(rng, n):
    """17-19 digit truncations of the exact midpoints between two doubles, and one unit above:
    values whose 64-bit rounding may land on the midpoint (then float() must decide)."""
    out = []
    with localcontext() as ctx:
        ctx.prec = 1000
        for _ in range(n):
            d = float(rng.uniform(1.0, 10.0)) * 10.0 ** int(rng.integers(-8, 9))
            mid = (Decimal(d) + Decimal(float(np.nextafter(d, np.inf)))) / 2
            sign, digits, exponent = mid.as_tuple()
            for q in (17, 18, 19):
                head = int("".join(map(str, digits[:q])))
                e = exponent + len(digits) - q
                out += ["%de%d" % (head, e), "%de%d" % (head + 1, e)]
    return out


def extreme_spellings(rng, n):
    """Huge and tiny exponents, subnormals, overflow and underflow, zeros, odd spellings."""
    sub = rng.random(n) * 2.2250738585072014e-308
    out = ["%.17g" % v for v in sub] + ["%.5e" % v for v in sub]
    out += ["%de%d" % (int(m), int(k)) for m, k in zip(rng.integers(1, 10 ** 6, n),
                                                        rng.integers(-420, 420, n))]
    out += ["1e400", "-1e400", "1e-400", "-1e-400", "1e308", "1.7976931348623157e308",
            "1.7976931348623159e308", "2.2250738585072014e-308", "2.2250738585072011e-308",
            "4.9406564584124654e-324", "2.4703282292062327e-324", "2.4703282292062328e-324",
            "5e-324", "1e-323", "0e999999", "-0e-999999", "0", "-0", "+0", "-0.0", "0.000",
            ".0", "0.", "+5", "-5", ".5", "5.", "5.e3", "-.5E-3", "+5.E+3", "1e0005",
            "1E-0000", "0.000000000000000000001234", "00000000000000000000000000001",
            "1000000000000000000000", "123456789012345678901234567890", "9007199254740993",
            "18446744073709551616", "18446744073709551615", "1" * 48, "0." + "0" * 45 + "1",
            "1e+99999999999999999999999999999999999999999", "4.35e-7", "0.1", "0.3",
            "1e22", "1e23", "9007199254740991e22", "9007199254740991e-22", "123e-27", "1e27"]
    return out


def all_spellings(rng, n):
    return (printf_spellings(rng, n) + integer_spellings(rng, n) + many_digit_spellings(rng, n)
            + extended_range_spellings(rng, n) + near_midpoint_spellings(rng, n // 4)
            + extreme_spellings(rng, n // 4))


@needs_kernel
def test_spellings_are_in_the_grammar(rng):
    """The generators above give fields the fast readers must accept (1..48 bytes)."""
    values = all_spellings(rng, 200)
    assert all(1 <= len(v) <= 48 and io._NUMBER.fullmatch(v.encode()) for v in values)


@needs_kernel
def test_kernel_values_are_float_bit_for_bit(rng):
    values = all_spellings(rng, 4000)
    got = kernel_parse(block(values, 1), 1)
    assert got is not None and got.shape == (len(values), 1)
    expected = np.array([float(v) for v in values])
    bad = np.flatnonzero(bits(got[:, 0]) != bits(expected))
    assert bad.size == 0, [(values[i], got[i, 0], expected[i]) for i in bad[:10]]


@needs_kernel
@pytest.mark.parametrize("ncols", [1, 2, 3, 7])
def test_kernel_matches_the_numpy_path_on_well_formed_blocks(rng, numpy_parse, ncols):
    values = all_spellings(rng, 600)
    values = [values[i] for i in rng.permutation(len(values))]
    values = values[:len(values) - len(values) % ncols]
    data = block(values, ncols)
    ours, theirs = kernel_parse(data, ncols), numpy_parse(data, ncols)
    assert ours is not None and same_result(ours, theirs)


@needs_kernel
@pytest.mark.parametrize("text", [
    b"1,2\r\n3,4\n",              # CR
    b"1, 2\n", b" 1,2\n", b"1,2 \n", b"1,\t2\n",
    b"1,,2\n", b",1\n", b"1,\n", b"1,2\n\n", b"\n1,2\n",
    b"1,2,3\n", b"1\n", b"1,2\n3\n", b"1,2,3\n4\n",  # ragged, also with the right total count
    b"1,2", b"1,2\n3,4",          # no final newline
    b"1,nan\n", b"1,inf\n", b"1,-inf\n", b"1,NaN\n", b"1,Infinity\n",
    b"1,1.2.3\n", b"1,..5\n", b"1,5..\n", b"1,.\n", b"1,-.\n", b"1,+\n", b"1,-\n", b"1,e5\n",
    b"1,.e5\n", b"1,5e\n", b"1,5e+\n", b"1,5e-\n", b"1,5e5e5\n", b"1,5e5.5\n", b"1,5E+-3\n",
    b"1,--2\n", b"1,+-2\n", b"1,2-3\n", b"1,2+\n", b"1,0x10\n", b"1,1_000\n", b"1,1d5\n",
    b"1," + b"1" * 49 + b"\n", b"1,-" + b"1" * 48 + b"\n", b"1,0." + b"0" * 46 + b"1\n",
    b"1,\xc2\xb2\n", b"1,\xd9\xa3\n", b"1,5\xe2\x80\x8b\n", b"1,\x00\n", b"1,5\x00\n",
    b"1,\xff\n", b"\xef\xbb\xbf1,2\n", b"1,2#\n", b"1;2\n", b"1,2\r",
])
def test_kernel_refuses_what_the_numpy_path_refuses(numpy_parse, text):
    assert numpy_parse(text, 2) is None
    assert kernel_parse(text, 2) is None


@needs_kernel
def test_field_length_limit(numpy_parse):
    for field in (b"1" * 48, b"-" + b"2" * 47, b"1" * 49, b"." + b"5" * 48, b"1" * 30 + b"e-" + b"0" * 16):
        data = b"1," + field + b"\n"
        assert same_result(kernel_parse(data, 2), numpy_parse(data, 2)), field
        assert (kernel_parse(data, 2) is None) == (len(field) > 48), field


@needs_kernel
def test_kernel_matches_the_numpy_path_on_mutated_blocks(rng, numpy_parse):
    """Well-formed blocks with one byte inserted, deleted or replaced, or a piece inserted:
    accepted by both with the same values, or refused by both."""
    pieces = [b"\r", b" ", b",", b"\n", b".", b"e", b"E", b"+", b"-", b"0", b"9", b"nan",
              b"inf", b"\xc2\xb2", b"\x00", b"x", b"\t", b"_", b"1" * 40, b"e-400", b"\r\n"]
    values = all_spellings(rng, 50)
    refused = 0
    for trial in range(1500):
        ncols = int(rng.integers(1, 4))
        chosen = [values[i] for i in rng.integers(0, len(values), ncols * int(rng.integers(1, 4)))]
        data = bytearray(block(chosen, ncols))
        at = int(rng.integers(0, len(data) + 1))
        kind = trial % 3
        if kind == 0:
            data[at:at] = pieces[int(rng.integers(0, len(pieces)))]
        elif kind == 1 and at < len(data):
            del data[at]
        elif at < len(data):
            data[at] = int(rng.choice(list(b"0123456789.+-eE,\n \r")))
        data = bytes(data)
        ours, theirs = kernel_parse(data, ncols), numpy_parse(data, ncols)
        assert same_result(ours, theirs), (data, ncols, ours, theirs)
        refused += ours is None
    assert 300 < refused < 1400                    # both kinds of outcome were exercised


@needs_kernel
def test_kernel_matches_the_numpy_path_on_random_text(rng, numpy_parse):
    """Short random strings over the bytes of the grammar: the acceptance sets coincide."""
    alphabet = np.frombuffer(b"0123456789012345.+-eE,\n\n", np.uint8)
    accepted = 0
    for _ in range(3000):
        data = alphabet[rng.integers(0, len(alphabet), int(rng.integers(1, 16)))].tobytes()
        data += b"\n" if rng.random() < 0.8 else b""
        ncols = int(rng.integers(1, 3))
        ours, theirs = kernel_parse(data, ncols), numpy_parse(data, ncols)
        assert same_result(ours, theirs), (data, ncols, ours, theirs)
        accepted += ours is not None
    assert accepted > 100


# --------------------------------------------------------------------------- the interface
@needs_kernel
def test_buffers_are_validated():
    data = b"1,2\n3,4\n"
    out = np.full((2, 2), np.nan)
    assert KERNEL.parse_block(data, 2, out) == 2 and np.array_equal(out, [[1, 2], [3, 4]])
    assert KERNEL.parse_block(bytearray(data), 2, out) == 2
    assert KERNEL.parse_block(memoryview(data), 2, out.ravel()) == 2
    assert KERNEL.parse_block(data, 2, np.empty(10)) == 2          # room to spare is fine
    unaligned = np.frombuffer(bytearray(33), np.float64, 4, offset=1)
    assert KERNEL.parse_block(data, 2, unaligned) == 2 and np.array_equal(unaligned, [1, 2, 3, 4])
    with pytest.raises(ValueError, match="too small"):
        KERNEL.parse_block(data, 2, np.empty(3))
    with pytest.raises(ValueError, match="too small"):
        KERNEL.parse_block(data, 2, np.empty(0))
    with pytest.raises(TypeError):
        KERNEL.parse_block(data, 2, np.empty(4, np.float32))
    with pytest.raises(TypeError):
        KERNEL.parse_block(data, 2, np.empty(4, np.int64))
    with pytest.raises((TypeError, ValueError, BufferError)):
        KERNEL.parse_block(data, 2, np.empty((2, 4))[:, ::2])       # not contiguous
    read_only = np.empty(4)
    read_only.flags.writeable = False
    for target in (read_only, bytes(32)):
        with pytest.raises((TypeError, ValueError, BufferError)):
            KERNEL.parse_block(data, 2, target)
    with pytest.raises(TypeError):
        KERNEL.parse_block("1,2\n", 2, out)
    with pytest.raises(ValueError):
        KERNEL.parse_block(data, 0, out)
    assert KERNEL.parse_block(b"", 2, out) is None
    assert KERNEL.parse_block(b"1,2\n3", 2, np.empty(2)) is None   # refused before it is short


@needs_kernel
def test_parse_block_runs_the_kernel_when_built(rng, monkeypatch):
    assert io._PARSE_KERNEL is KERNEL
    data = block(printf_spellings(rng, 56), 7)
    calls = []
    spy = SimpleNamespace(parse_block=lambda *args: calls.append(args) or KERNEL.parse_block(*args))
    monkeypatch.setattr(io, "_PARSE_KERNEL", spy)
    ours = io._parse_block(data, 7)
    assert len(calls) == 1 and ours.shape == (10, 7)
    monkeypatch.setattr(io, "_PARSE_KERNEL", None)
    assert same_result(ours, io._parse_block(data, 7))


@pytest.mark.parametrize("form", ["increments", "rates"])
def test_read_imu_identical_without_the_kernel(tmp_path, monkeypatch, form):
    result = simulate.simulate(profile="car", duration=20.0, imu_rate=100.0, seed=4)
    paths = simulate.write_scenario(result, tmp_path, imu_form=form)
    fast = io.read_imu(paths["imu"])
    monkeypatch.setattr(io, "_PARSE_KERNEL", None)
    slow = io.read_imu(paths["imu"])
    for name in ("time", "dtheta_b", "dv_b"):
        assert np.array_equal(bits(getattr(fast, name)), bits(getattr(slow, name))), name


@pytest.mark.parametrize("block_bytes", [5, 64, 1000, 1 << 22])
@pytest.mark.parametrize("newline", [b"\n", b"\r\n"])
def test_read_fast_identical_with_and_without_the_kernel(tmp_path, rng, monkeypatch,
                                                         block_bytes, newline):
    values = all_spellings(rng, 60)
    text = b"a,b,c\n" + block(values[:len(values) - len(values) % 3], 3)
    path = tmp_path / "t.csv"
    path.write_bytes(text.replace(b"\n", newline))
    monkeypatch.setattr(io, "_READ_BLOCK_BYTES", block_bytes)
    with_kernel = io._read_fast(path, 3)
    monkeypatch.setattr(io, "_PARSE_KERNEL", None)
    without = io._read_fast(path, 3)
    assert with_kernel is not None and same_result(with_kernel, without)
    assert same_result(without, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2))
