"""The fast CSV paths give what the precise ones give: the vectorized reader the arrays of
np.loadtxt / float() (and the same errors), the vectorized writer the bytes of np.savetxt, and
--output-rate the full-rate rows at the decimated epochs. No timing assertions."""
import csv
import io as _io
import warnings

import numpy as np
import pytest

from ins_gnss import cli, io, pipeline, simulate


def reference(path, ncols):
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def write(tmp_path, text, name="t.csv", newline="\n"):
    path = tmp_path / name
    path.write_bytes(text.replace("\n", newline).encode())
    return path


def tricky_numbers(rng, n):
    """Fields in many spellings: exponents e/E with and without sign, 1-3 exponent digits,
    leading/trailing points, signs, 17-20 significant digits (beyond the exact int64 path),
    ties, subnormals, huge and tiny values, integers, negative zero."""
    x = rng.standard_normal(n) * 10.0 ** rng.integers(-30, 30, n)
    spellings = [
        lambda v: "%.15e" % v, lambda v: "%.17g" % v, lambda v: "%.6f" % v, lambda v: repr(float(v)),
        lambda v: ("%.3E" % v).replace("E+", "E"), lambda v: "%+.9e" % v, lambda v: "%.20e" % v,
        lambda v: "%d" % round(v % 1e6), lambda v: ("%.4f" % v).lstrip("0") or "0",
        lambda v: "%.0f." % (v % 1000), lambda v: "-0.0", lambda v: "4.9e-324",
        lambda v: "1.7976931348623157e308", lambda v: "2.5e-310", lambda v: "0.1250",
        lambda v: "9007199254740993", lambda v: "123456789012345678901234567890",
        lambda v: "1e-400", lambda v: ".5e-0003", lambda v: "+00012.50000",
    ]
    return [spellings[i % len(spellings)](v) for i, v in enumerate(x)]


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_fast_reader_matches_loadtxt_on_tricky_values(tmp_path, rng, newline):
    values = tricky_numbers(rng, 7 * 4000)
    rows = [",".join(values[i:i + 7]) for i in range(0, len(values), 7)]
    path = write(tmp_path, "a,b,c,d,e,f,g\n" + "\n".join(rows) + "\n", newline=newline)
    fast = io._read_fast(path, 7)
    assert fast is not None
    ref = reference(path, 7)
    assert fast.shape == ref.shape
    same = (fast == ref) | (np.isnan(fast) & np.isnan(ref))
    assert same.all()
    assert np.array_equal(np.signbit(fast), np.signbit(ref))        # -0.0 stays -0.0
    assert all(float(v) == fast.ravel()[i] or np.isnan(fast.ravel()[i])
               for i, v in enumerate(values[:500]))


def test_fast_reader_exact_for_random_correctly_rounded_cases(tmp_path, rng):
    """Mantissas of 16-18 digits with exponents that need the extended-precision step."""
    digits = rng.integers(10 ** 15, 10 ** 18, 30000)
    exps = rng.integers(-40, 40, 30000)
    text = "x,y\n" + "".join(f"{d}e{e},{d % 10 ** 17}.{e % 7}\n" for d, e in zip(digits, exps))
    path = write(tmp_path, text)
    fast = io._read_fast(path, 2)
    ref = reference(path, 2)
    assert np.array_equal(fast, ref)


@pytest.mark.parametrize("ending", ["", "\n", "\n\n", "\n\r\n", "\r\n\r\n\r\n"])
def test_fast_reader_file_endings(tmp_path, ending):
    path = write(tmp_path, "t,a\n1.5,2\n3.25,-4e-3" + ending)
    assert np.array_equal(io._read_fast(path, 2), np.array([[1.5, 2.0], [3.25, -4e-3]]))
    assert np.array_equal(io.read_table(path)["a"], [2.0, -4e-3])


def test_fast_reader_across_block_boundaries(tmp_path, rng, monkeypatch):
    values = tricky_numbers(rng, 3 * 3000)
    rows = [",".join(values[i:i + 3]) for i in range(0, len(values), 3)]
    path = write(tmp_path, "a,b,c\n" + "\n".join(rows) + "\n")
    ref = reference(path, 3)
    for block in (7, 64, 100, 1000, 4096):              # some shorter than a line
        monkeypatch.setattr(io, "_READ_BLOCK_BYTES", block)
        assert np.array_equal(io._read_fast(path, 3), ref, equal_nan=True), block


def test_fast_reader_grows_its_estimate(tmp_path, monkeypatch):
    """Long first rows, then short ones: more rows than the first block's size suggests."""
    rows = ["123456.123456789,-1.234567890123456e-05"] * 3 + ["1,2"] * 5000
    path = write(tmp_path, "a,b\n" + "\n".join(rows) + "\n")
    monkeypatch.setattr(io, "_READ_BLOCK_BYTES", 128)
    assert np.array_equal(io._read_fast(path, 2), reference(path, 2))


@pytest.mark.parametrize("text", [
    "a,b\n1, 2\n3,4\n",                 # a space: loadtxt accepts it, the fast path does not
    "a,b\n1,2\n\n3,4\n",                # a blank line inside
    "a,b\n1,2\n# comment\n3,4\n",       # a comment line
    "a,b\n1,2 # comment\n3,4\n",
    "a,b\n1,2\r3,4\r",                  # old Mac line ends
    "a,b\n1,nan\n3,4\n",
    "a,b\n1,inf\n3,4\n",
    "a,b\n1,2\n3,4,5\n",                # ragged
    "a,b\n1,2,3\n4\n",                  # ragged with the right total count
    "a,b\n1,,2\n",
    "a,b\n1,2e\n",
    "a,b\n1,.\n",
    "a,b\n1,--2\n",
    "a,b\n1,2-3\n",
    "a,b\n1,1.2.3\n",
    "a,b\n1,0x10\n",
    "a,b\n1,1_000\n",
])
def test_fast_reader_declines_and_read_table_behaves_as_before(tmp_path, text):
    path = write(tmp_path, text)
    assert io._read_fast(path, 2) is None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError:
        ref = None
    try:
        table = io.read_table(path)
    except io.InputError as exc:
        assert str(path) in str(exc)
        if ref is not None and ref.size and np.isfinite(ref).all() and ref.shape[1] == 2:
            raise
        return
    assert ref is not None
    assert np.array_equal(np.column_stack([table["a"], table["b"]]), ref)


@pytest.mark.parametrize("text", ["a,b\n", "a,b", "a,b\n\n\n", "a,b\r\n\r\n"])
def test_header_only(tmp_path, text):
    path = write(tmp_path, text)
    assert io._read_fast(path, 2).shape == (0, 2)
    with pytest.raises(io.InputError, match="no data rows after the header"):
        io.read_table(path)


def test_read_table_error_messages_name_the_row(tmp_path):
    good = "\n".join(f"{k}.5,{k * 0.25:.6e},{-k}" for k in range(100))
    lines = good.split("\n")
    cases = {
        "text.csv": (8, "1.5,abc,3", "row 10: 'abc' is not a number"),
        "nan.csv": (40, "1.5,nan,3", "row 42: column 'b' is .*nan"),
        "ragged.csv": (70, "1.5,2,3,4", "row 72: 4 values, the header has 3"),
    }
    for name, (k, bad, message) in cases.items():
        rows = list(lines)
        rows[k] = bad
        path = write(tmp_path, "a,b,c\n" + "\n".join(rows) + "\n", name)
        with pytest.raises(io.InputError, match=message):
            io.read_table(path)


def test_read_imu_arrays_identical_to_the_loadtxt_reader(tmp_path):
    """read_imu (fast reader, views, chunked unit checks) against a plain loadtxt rebuild."""
    result = simulate.simulate(profile="car", duration=30.0, imu_rate=100.0, seed=3)
    for form in ("increments", "rates"):
        paths = simulate.write_scenario(result, tmp_path / form, imu_form=form)
        imu = io.read_imu(paths["imu"])
        ref = np.loadtxt(paths["imu"], delimiter=",", skiprows=1)
        dt = np.diff(ref[:, 0], prepend=2 * ref[0, 0] - ref[1, 0])
        scale = dt[:, None] if form == "rates" else 1.0
        assert np.array_equal(imu.time, ref[:, 0])
        assert np.array_equal(imu.dtheta_b, ref[:, 1:4] * scale)
        assert np.array_equal(imu.dv_b, ref[:, 4:7] * scale)


# ---------------------------------------------------------------------------------- writer
def savetxt_bytes(columns, formats):
    buffer = _io.StringIO()
    np.savetxt(buffer, np.column_stack(columns), fmt=formats, delimiter=",")
    return buffer.getvalue().encode()


def adversarial(rng, n, decimals):
    """Values at and next to rounding ties of `decimals`, powers of ten, signs and zeros."""
    k = rng.integers(-10 ** 6, 10 ** 6, n)
    tie = (k + 0.5) / 10.0 ** decimals
    x = np.concatenate([tie, np.nextafter(tie, np.inf), np.nextafter(tie, -np.inf),
                        rng.standard_normal(n) * 10.0 ** rng.integers(-8, 6, n),
                        [0.0, -0.0, -1e-300, 1e-300, 0.5, 1.5, 2.5, -2.5, 0.125, 0.375,
                         9.9999999999999, 99.99999999995, -0.00000049, 1e5 - 1e-9]])
    return x[rng.permutation(len(x))]


@pytest.mark.parametrize("fmt", ["%.0f", "%.1f", "%.4f", "%.5f", "%.6f", "%.10f", "%.12f"])
def test_fixed_point_writer_bytes_identical_to_savetxt(rng, fmt):
    x = adversarial(rng, 3000, int(fmt[2:-1]))
    y = 345600.0 + np.cumsum(rng.random(len(x)))            # a time column
    assert io.format_rows([y, x], ["%.6f", fmt]) == savetxt_bytes([y, x], ["%.6f", fmt])


@pytest.mark.parametrize("fmt", ["%.0e", "%.3e", "%.8e", "%.14e"])
def test_scientific_writer_bytes_identical_to_savetxt(rng, fmt):
    p = int(fmt[2:-1])
    x = np.concatenate([adversarial(rng, 2000, 3),
                        (rng.integers(10 ** p, 10 ** (p + 1), 2000) + 0.5) * 10.0 ** rng.integers(-30, 30, 2000),
                        [9.9999999996e-5, 9.99999999e-5, 1e-99, 9.99e99, 1e100, 1e-100, 5e-324]])
    assert io.format_rows([x], [fmt]) == savetxt_bytes([x], [fmt])


def test_other_formats_and_non_finite_values_fall_back_to_printf(rng):
    x = rng.standard_normal(50) * 1e3
    x[[3, 7, 11]] = [np.nan, np.inf, -np.inf]
    big = np.array([1e17, -3e20] + [1.0] * 48)
    count = np.nan_to_num(np.round(x), nan=0.0, posinf=1.0, neginf=-1.0)
    cols, fmts = [x, x, count, big, x], ["%.9g", "%.4f", "%d", "%.6f", "%.8e"]
    assert io.format_rows(cols, fmts) == savetxt_bytes(cols, fmts)


def test_write_table_matches_the_old_savetxt_writer(tmp_path, rng):
    columns = {"time": 1e5 + np.arange(45000) * 0.01, "x": rng.standard_normal(45000),
               "n": rng.integers(0, 9, 45000).astype(float)}
    fmt = {"time": "%.9f", "n": "%d"}
    io.write_table(tmp_path / "t.csv", columns, fmt)
    expected = b"time,x,n\n" + savetxt_bytes(list(columns.values()), ["%.9f", "%.9g", "%d"])
    assert (tmp_path / "t.csv").read_bytes() == expected


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """A 40 s, 100 Hz car scenario run at full rate and with --output-rate 10."""
    folder = tmp_path_factory.mktemp("run")
    result = simulate.simulate(profile="car", duration=40.0, imu_rate=100.0, seed=5)
    paths = simulate.write_scenario(result, folder)
    full, decimated = folder / "full.csv", folder / "ten_hz.csv"
    pipeline.run_files(paths["imu"], paths["gnss"], paths["config"], full, log=None)
    code = cli.main(["run", str(paths["imu"]), str(paths["gnss"]), "-c", str(paths["config"]),
                     "-o", str(decimated), "--output-rate", "10", "-q"])
    assert code == 0
    return {"full": full, "decimated": decimated, "paths": paths}


def test_solution_csv_parses_with_float_csv_loadtxt_and_pandas(short_run):
    path = short_run["full"]
    text = path.read_text()
    header = text.split("\n", 1)[0].split(",")
    assert header[:25] == list(io.SOLUTION_COLUMNS)
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == header and len(rows) == len(data) + 1
    assert all(len(r) == len(header) for r in rows)
    via_float = np.array([[float(v) for v in r] for r in rows[1:]])
    assert np.array_equal(via_float, data)
    assert np.array_equal(io.read_table(path)["lat"], data[:, 1])
    pandas = pytest.importorskip("pandas")
    frame = pandas.read_csv(path)
    assert list(frame.columns) == header
    assert np.array_equal(frame.to_numpy(), data)


def test_solution_precision_of_each_column(short_run, monkeypatch):
    """The written values are the engine's values rounded to the stated precision: 1e-6 s,
    1e-10 deg, 0.1 mm, 1e-5 m/s, 1e-6 deg, 9 significant digits for sigmas and biases."""
    blocks = []
    paths = short_run["paths"]
    from ins_gnss.config import load_config
    config = load_config(paths["config"])
    pipeline.navigate(config, io.read_imu(paths["imu"]), io.read_gnss(paths["gnss"]),
                      sink=blocks.append)
    exact = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
    written = io.read_table(short_run["full"])
    for name, value in exact.items():
        fmt = pipeline.SOLUTION_FORMATS.get(name, pipeline.OTHER_FORMAT)
        if fmt.endswith("f"):
            bound = 0.5 * 10.0 ** -int(fmt[2:-1]) + 2e-16 * np.abs(value)
        else:
            bound = 5e-9 * np.abs(value) + 1e-300
        assert np.all(np.abs(written[name] - value) <= bound * (1 + 1e-9)), name


def test_output_rate_keeps_the_first_epoch_at_or_after_each_interval(short_run):
    full = io.read_table(short_run["full"])
    dec = io.read_table(short_run["decimated"])
    t = full["time"]
    slot = np.floor((t - t[0]) * 10.0 + 1e-9)
    keep = np.concatenate(([True], np.diff(slot) > 0))
    assert len(dec["time"]) == keep.sum() and 0.09 < np.median(np.diff(dec["time"])) < 0.11
    for name in full:
        assert np.array_equal(dec[name], full[name][keep]), name


@pytest.mark.parametrize("rate", ["0", "-5", "abc", "nan", "inf"])
def test_output_rate_must_be_positive(short_run, capsys, rate, tmp_path):
    paths = short_run["paths"]
    out = tmp_path / "s.csv"
    code = cli.main(["run", str(paths["imu"]), str(paths["gnss"]), "-c", str(paths["config"]),
                     "-o", str(out), "--output-rate", rate, "-q"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "--output-rate" in err and len(err.splitlines()) == 1
    assert not out.exists()
