"""Tables (tables.py, datafiles.py) in CSV and Parquet: values exactly those of float(), odd files read as
np.loadtxt reads them (or refused with the row and column named), the quirks of spreadsheets and
receivers (a byte-order mark, extra text columns), the written precision of each column, and
--output-rate. No timing assertions."""
import csv
import warnings

import numpy as np
import pytest

from ins_gnss import cli, evaluate, datafiles, pipeline, simulate, tables


def reference(path, ncols):
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def write(tmp_path, text, name="t.csv", newline="\n"):
    path = tmp_path / name
    path.write_bytes(text.replace("\n", newline).encode())
    return path


def as_array(path, names):
    table = datafiles.read_table(path, names)
    return np.column_stack([table[n] for n in names])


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


NAMES7 = list("abcdefg")


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_reader_values_are_those_of_float_on_tricky_values(tmp_path, rng, newline):
    values = tricky_numbers(rng, 7 * 4000)
    rows = [",".join(values[i:i + 7]) for i in range(0, len(values), 7)]
    path = write(tmp_path, "a,b,c,d,e,f,g\n" + "\n".join(rows) + "\n", newline=newline)
    got = as_array(path, NAMES7)
    assert np.array_equal(got, reference(path, 7))
    expected = np.array([float(v) for v in values]).reshape(-1, 7)
    assert np.array_equal(got, expected)
    assert np.array_equal(np.signbit(got), np.signbit(expected))        # -0.0 stays -0.0


def test_reader_exact_for_random_correctly_rounded_cases(tmp_path, rng):
    """Mantissas of 16-18 digits with exponents far from 10^0."""
    digits = rng.integers(10 ** 15, 10 ** 18, 30000)
    exps = rng.integers(-40, 40, 30000)
    text = "x,y\n" + "".join(f"{d}e{e},{d % 10 ** 17}.{e % 7}\n" for d, e in zip(digits, exps))
    path = write(tmp_path, text)
    assert np.array_equal(as_array(path, ["x", "y"]), reference(path, 2))


@pytest.mark.parametrize("ending", ["", "\n", "\n\n", "\n\r\n", "\r\n\r\n\r\n"])
def test_reader_file_endings(tmp_path, ending):
    path = write(tmp_path, "t,a\n1.5,2\n3.25,-4e-3" + ending)
    assert np.array_equal(as_array(path, ["t", "a"]), np.array([[1.5, 2.0], [3.25, -4e-3]]))


def test_reader_across_block_boundaries(tmp_path, rng, monkeypatch):
    values = tricky_numbers(rng, 3 * 3000)
    rows = [",".join(values[i:i + 3]) for i in range(0, len(values), 3)]
    path = write(tmp_path, "a,b,c\n" + "\n".join(rows) + "\n")
    ref = reference(path, 3)
    for block in (7, 64, 100, 1000, 4096):              # some shorter than a line
        monkeypatch.setattr(tables, "BLOCK_BYTES", block)
        assert np.array_equal(as_array(path, list("abc")), ref), block


def test_rows_are_named_by_file_line_across_blocks_and_odd_lines(tmp_path, monkeypatch):
    """A blank line and a comment before the bad value: the line named is the file's."""
    rows = [f"{k},{k * 0.5}" for k in range(300)]
    rows[50], rows[120] = "", "# a comment"
    rows[250] = "250,abc"
    path = write(tmp_path, "a,b\n" + "\n".join(rows) + "\n")
    for block in (64, 1 << 22):
        monkeypatch.setattr(tables, "BLOCK_BYTES", block)
        with pytest.raises(datafiles.InputError, match=r"row 252: column 'b': 'abc' is not a number"):
            datafiles.read_table(path, ["a", "b"])


@pytest.mark.parametrize("text", [
    "a,b\n1, 2\n3,4\n",                 # a space: loadtxt accepts it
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
def test_odd_files_read_as_loadtxt_reads_them_or_are_refused(tmp_path, text):
    path = write(tmp_path, text)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError:
        ref = None
    try:
        table = datafiles.read_table(path, ["a", "b"])
    except datafiles.InputError as exc:
        assert str(path) in str(exc) and "row " in str(exc)
        if ref is not None and ref.size and np.isfinite(ref).all() and ref.shape[1] == 2:
            raise
        return
    assert ref is not None
    assert np.array_equal(np.column_stack([table["a"], table["b"]]), ref)


@pytest.mark.parametrize("text", ["a,b\n", "a,b", "a,b\n\n\n", "a,b\r\n\r\n"])
def test_header_only(tmp_path, text):
    path = write(tmp_path, text)
    with pytest.raises(datafiles.InputError, match="no data rows after the header"):
        datafiles.read_table(path)


def test_read_table_error_messages_name_the_row_and_column(tmp_path):
    good = "\n".join(f"{k}.5,{k * 0.25:.6e},{-k}" for k in range(100))
    lines = good.split("\n")
    cases = {
        "text.csv": (8, "1.5,abc,3", "row 10: column 'b': 'abc' is not a number"),
        "nan.csv": (40, "1.5,nan,3", "row 42: column 'b' is 'nan'"),
        "empty.csv": (41, "1.5,,3", "row 43: column 'b': '' is not a number"),
        "ragged.csv": (70, "1.5,2,3,4", "row 72: 4 values, the header has 3"),
    }
    for name, (k, bad, message) in cases.items():
        rows = list(lines)
        rows[k] = bad
        path = write(tmp_path, "a,b,c\n" + "\n".join(rows) + "\n", name)
        with pytest.raises(datafiles.InputError, match=message):
            datafiles.read_table(path, ["a", "b", "c"])


def test_byte_order_mark_and_quoted_names(tmp_path):
    """Excel's UTF-8 export: a BOM before the header, names in quotes."""
    text = "\ufeff" + '"time","lat",lon,height\n1.0,35.0,139.0,40.0\n2.0,35.0,139.0,40.5\n'
    path = write(tmp_path, text)
    gnss = datafiles.read_gnss(path)
    assert np.array_equal(gnss.height, [40.0, 40.5])


def test_unknown_columns_are_ignored_known_ones_named(tmp_path, monkeypatch):
    rows = [f"{k}.0,35.0,139.0,40.0,{'FIX' if k % 3 else 'FLOAT'},,{k}" for k in range(1, 200)]
    path = write(tmp_path, "time,lat,lon,height,RTK,empty,sats\n" + "\n".join(rows) + "\n")
    gnss = datafiles.read_gnss(path)
    assert len(gnss) == 199
    table = datafiles.read_table(path, ["time"])
    assert "sats" in table and "RTK" not in table and "empty" not in table
    # an unknown column that turns to text later is dropped, wherever the blocks are cut
    rows[150] = rows[150].rsplit(",", 1)[0] + ",n/a"
    path = write(tmp_path, "time,lat,lon,height,RTK,empty,sats\n" + "\n".join(rows) + "\n")
    for block in (200, 1 << 22):
        monkeypatch.setattr(tables, "BLOCK_BYTES", block)
        assert "sats" not in datafiles.read_table(path, ["time"])
        assert len(datafiles.read_gnss(path)) == 199
    rows[20] = "21.0,35.0,FIX,40.0,FIX,,3"
    path = write(tmp_path, "time,lat,lon,height,RTK,empty,sats\n" + "\n".join(rows) + "\n")
    with pytest.raises(datafiles.InputError, match=r"row 22: column 'lon': 'FIX' is not a number"):
        datafiles.read_gnss(path)


def test_read_imu_arrays_identical_to_a_loadtxt_rebuild(tmp_path, monkeypatch):
    """read_imu (blocks, validation, rates -> increments) against a plain loadtxt rebuild."""
    result = simulate.simulate(profile="car", duration=30.0, imu_rate=100.0, seed=3)
    monkeypatch.setattr(tables, "BLOCK_BYTES", 20000)       # many blocks
    for form in ("increments", "rates"):
        paths = simulate.write_scenario(result, tmp_path / form, imu_form=form)
        imu = datafiles.read_imu(paths["imu"])
        ref = np.loadtxt(paths["imu"], delimiter=",", skiprows=1)
        dt = np.diff(ref[:, 0], prepend=2 * ref[0, 0] - ref[1, 0])
        scale = dt[:, None] if form == "rates" else 1.0
        assert np.array_equal(imu.time, ref[:, 0])
        assert np.array_equal(imu.dtheta_b, ref[:, 1:4] * scale)
        assert np.array_equal(imu.dv_b, ref[:, 4:7] * scale)
        stream = datafiles.open_imu(paths["imu"])
        parts = list(stream.blocks(5, rows=777))
        assert [len(p) for p in parts[:-1]] == [777] * (len(parts) - 1)
        assert np.array_equal(np.concatenate([p.time for p in parts]), ref[5:, 0])
        assert np.array_equal(np.concatenate([p.dv_b for p in parts]), ref[5:, 4:7] * (
            scale[5:] if form == "rates" else 1.0))


def test_streamed_run_is_the_run_on_arrays_in_memory(tmp_path, monkeypatch):
    """pipeline.navigate on an ImuStream (small file blocks, a start head grown twice) gives
    exactly what it gives on the whole arrays in memory."""
    from ins_gnss.config import load_config
    result = simulate.simulate(profile="car", duration=60.0, imu_rate=100.0, seed=4)
    paths = simulate.write_scenario(result, tmp_path)
    text = paths["config"].read_text()                        # self-alignment: no attitude
    paths["config"].write_text("\n".join(l for l in text.splitlines()
                                         if not l.startswith("attitude")))
    config = load_config(paths["config"])
    gnss = datafiles.read_gnss(paths["gnss"])
    memory, streamed, heads = [], [], []
    pipeline.navigate(config, datafiles.read_imu(paths["imu"]), gnss, sink=memory.append)
    monkeypatch.setattr(tables, "BLOCK_BYTES", 30000)
    monkeypatch.setattr(pipeline, "START_SAMPLES", 500)      # the start needs more: grown
    find_start = pipeline.find_start
    monkeypatch.setattr(pipeline, "find_start",
                        lambda c, imu, *a: heads.append(len(imu)) or find_start(c, imu, *a))
    pipeline.navigate(config, datafiles.open_imu(paths["imu"]), gnss, sink=streamed.append)
    assert len(heads) >= 2 and heads == sorted(heads)          # the head was grown
    assert len(memory) == len(streamed)
    for a, b in zip(memory, streamed):
        for key in a:
            assert np.array_equal(a[key], b[key]), key


def test_imu_errors_late_in_a_file_name_the_row(tmp_path, monkeypatch):
    result = simulate.simulate(profile="car", duration=20.0, imu_rate=100.0, seed=3)
    paths = simulate.write_scenario(result, tmp_path)
    lines = paths["imu"].read_text().splitlines()
    monkeypatch.setattr(tables, "BLOCK_BYTES", 5000)
    for k, edit, message in (
            (1500, lambda v: v[:1] + ["1e9"] + v[2:], r"row 1501: column 'dtheta_x': angular rate"),
            (1700, lambda v: [lines[1600].split(",")[0]] + v[1:], r"row 1701: time goes backwards"),
            (1900, lambda v: v[:3] + ["x"] + v[4:], r"row 1901: column 'dtheta_z': 'x' is not")):
        bad = list(lines)
        bad[k] = ",".join(edit(bad[k].split(",")))
        path = tmp_path / "bad.csv"
        path.write_text("\n".join(bad) + "\n")
        with pytest.raises(datafiles.InputError, match=message):
            datafiles.read_imu(path)


def test_check_imu_units_on_arrays_names_the_row():
    """The unit checks for arrays in memory (what other readers, e.g. converters, call)."""
    n = 400
    dt = np.full(n, 0.01)
    a, b = np.zeros((n, 3)), np.tile([0.0, 0.0, -9.8], (n, 1))
    datafiles.check_imu_units("x.csv", "rates", datafiles.IMU_RATE_COLUMNS, a, b, dt)
    a[123, 1] = 50.0
    with pytest.raises(datafiles.InputError, match=r"x.csv: row 125: column 'gyro_y'"):
        datafiles.check_imu_units("x.csv", "rates", datafiles.IMU_RATE_COLUMNS, a, b, dt)
    with pytest.raises(datafiles.InputError, match="in g instead of m/s"):
        datafiles.check_imu_units("x.csv", "rates", datafiles.IMU_RATE_COLUMNS, a * 0, b / 9.8, dt)


def test_imu_time_in_milliseconds_is_named(tmp_path):
    result = simulate.simulate(profile="car", duration=20.0, imu_rate=100.0, seed=3)
    paths = simulate.write_scenario(result, tmp_path)
    table = datafiles.read_table(paths["imu"])
    table["time"] = table["time"] * 1000.0
    datafiles.write_table(tmp_path / "ms.csv", table, {"time": "%.3f"})
    with pytest.raises(datafiles.InputError, match=r"'time'.*milliseconds instead of seconds"):
        datafiles.read_imu(tmp_path / "ms.csv")


def test_imu_missing_column_shows_the_header_found(tmp_path):
    path = write(tmp_path, "t,gx,gy,gz,ax,ay,az\n1,0,0,0,0,0,-9.8\n2,0,0,0,0,0,-9.8\n")
    with pytest.raises(datafiles.InputError, match=r"missing IMU column 'time'.*found: t,gx,gy,gz"):
        datafiles.read_imu(path)


def test_messages_never_show_numpy_scalar_reprs(tmp_path):
    path = write(tmp_path, "time,lat,lon,height\n1.5,35,139,40\n1.5,35,139,40\n")
    with pytest.raises(datafiles.InputError) as info:
        datafiles.read_gnss(path)
    assert "np.float64" not in str(info.value) and "1.5 after 1.5" in str(info.value)


# ---------------------------------------------------------------------------------- writer
@pytest.fixture(params=["polars", "pyarrow"])
def csv_writer(request, monkeypatch):
    """Both CSV writers: polars (the 'fast-csv' extra) and pyarrow (without it)."""
    if request.param == "polars":
        pytest.importorskip("polars")
    monkeypatch.setenv("INS_GNSS_CSV_WRITER", request.param)
    return request.param


def test_rounded_to_each_format_and_shortest_text(rng, tmp_path, csv_writer):
    """The written value is x rounded to the format's precision (within one unit of rounding
    of the product), and its text has no more digits than the format writes (either writer)."""
    x = np.concatenate([rng.standard_normal(5000) * 10.0 ** rng.integers(-12, 6, 5000),
                        [0.0, -0.0, 0.5, 2.5, -2.5, 1e-300, 123456.789]])
    for fmt in ("%.0f", "%.4f", "%.6f", "%.10f", "%.8e", "%.3e", "%.9g", "%d"):
        path = tmp_path / "r.csv"
        datafiles.write_table(path, {"x": x}, {"x": fmt})
        text = path.read_text().split("\n")[1:-1]
        back = np.array([float(v) for v in text])
        assert np.array_equal(back, tables.rounded(x, fmt)), fmt
        if fmt.endswith("f") or fmt == "%d":
            d = 0 if fmt == "%d" else int(fmt[2:-1])
            assert np.all(np.abs(back - x) <= 0.5 * 10.0 ** -d * (1 + 1e-9) + 2e-16 * np.abs(x))
            assert all(len(v.split(".")[1]) <= d for v in text if "." in v and "e" not in v)
        else:
            sig = int(fmt[2:-1]) + (fmt[-1] == "e")
            assert np.all(np.abs(back - x) <= 0.5 * 10.0 ** (1 - sig) * np.abs(x) * (1 + 1e-9))
            assert all(len(v.lstrip("-").split("e")[0].replace(".", "").strip("0")) <= sig
                       for v in text), fmt


def test_table_round_trip_csv_and_parquet(tmp_path, rng, csv_writer):
    columns = {"time": 1e5 + np.arange(70000) * 0.01, "x": rng.standard_normal(70000),
               "n": rng.integers(0, 9, 70000).astype(float)}
    for name in ("t.csv", "t.parquet"):
        datafiles.write_table(tmp_path / name, columns, {"time": "%.9f", "n": "%d", "x": "%.17g"})
        back = datafiles.read_table(tmp_path / name, ["time", "x", "n"])
        assert list(back) == list(columns)
        for k in columns:
            assert np.array_equal(back[k], columns[k]), (name, k)


def test_parquet_inputs_and_output_give_the_csv_run(tmp_path):
    """The same log as CSV and as Parquet (inputs and -o): the same solution."""
    result = simulate.simulate(profile="car", duration=40.0, imu_rate=100.0, seed=5)
    paths = simulate.write_scenario(result, tmp_path)
    for kind in ("imu", "gnss"):
        datafiles.write_table(tmp_path / f"{kind}.parquet", datafiles.read_table(paths[kind]),
                       {n: "%.17g" for n in datafiles.read_table(paths[kind])})
    code = cli.main(["run", str(paths["imu"]), str(paths["gnss"]), "-c", str(paths["config"]),
                     "-o", str(tmp_path / "csv.csv"), "-q"])
    assert code == 0
    code = cli.main(["run", str(tmp_path / "imu.parquet"), str(tmp_path / "gnss.parquet"), "-c",
                     str(paths["config"]), "-o", str(tmp_path / "pq.parquet"), "-q"])
    assert code == 0
    assert (tmp_path / "pq.gnss.parquet").exists()
    csv_sol = datafiles.read_table(tmp_path / "csv.csv")
    pq_sol = datafiles.read_table(tmp_path / "pq.parquet")
    assert list(pq_sol) == list(csv_sol)
    for name, fmt in ((n, pipeline.SOLUTION_FORMATS.get(n, pipeline.OTHER_FORMAT)) for n in csv_sol):
        assert np.array_equal(tables.rounded(pq_sol[name], fmt), csv_sol[name]), name
    a = evaluate.evaluate_files(tmp_path / "csv.csv", paths["truth"])
    b = evaluate.evaluate_files(tmp_path / "pq.parquet", paths["truth"])
    assert a["horizontal_rms"] == pytest.approx(b["horizontal_rms"], rel=1e-6)


def test_evaluate_reads_the_printf_form_of_earlier_versions(tmp_path):
    """Solutions written by earlier versions ('%.10f', '%.8e' text) read the same."""
    result = simulate.simulate(profile="car", duration=30.0, imu_rate=100.0, seed=5)
    paths = simulate.write_scenario(result, tmp_path)
    cli.main(["run", str(paths["imu"]), str(paths["gnss"]), "-c", str(paths["config"]),
              "-o", str(tmp_path / "new.csv"), "-q"])
    sol = datafiles.read_table(tmp_path / "new.csv")
    fmts = [pipeline.SOLUTION_FORMATS.get(n, pipeline.OTHER_FORMAT) for n in sol]
    np.savetxt(tmp_path / "old.csv", np.column_stack(list(sol.values())), fmt=fmts, delimiter=",",
               header=",".join(sol), comments="")
    old = datafiles.read_table(tmp_path / "old.csv")
    for n in sol:
        assert np.allclose(old[n], sol[n], rtol=1e-8, atol=1e-10), n
    a = evaluate.evaluate_files(tmp_path / "new.csv", paths["truth"])
    b = evaluate.evaluate_files(tmp_path / "old.csv", paths["truth"])
    assert a["horizontal_rms"] == pytest.approx(b["horizontal_rms"], rel=1e-6)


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
    assert header[:25] == list(datafiles.SOLUTION_COLUMNS)
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == header and len(rows) == len(data) + 1
    assert all(len(r) == len(header) for r in rows)
    via_float = np.array([[float(v) for v in r] for r in rows[1:]])
    assert np.array_equal(via_float, data)
    assert np.array_equal(datafiles.read_table(path)["lat"], data[:, 1])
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
    pipeline.navigate(config, datafiles.read_imu(paths["imu"]), datafiles.read_gnss(paths["gnss"]),
                      sink=blocks.append)
    exact = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
    written = datafiles.read_table(short_run["full"])
    for name, value in exact.items():
        fmt = pipeline.SOLUTION_FORMATS.get(name, pipeline.OTHER_FORMAT)
        if fmt.endswith("f"):
            bound = 0.5 * 10.0 ** -int(fmt[2:-1]) + 2e-16 * np.abs(value)
        else:
            bound = 5e-9 * np.abs(value) + 1e-300
        assert np.all(np.abs(written[name] - value) <= bound * (1 + 1e-9)), name


def test_output_rate_keeps_the_first_epoch_at_or_after_each_interval(short_run):
    full = datafiles.read_table(short_run["full"])
    dec = datafiles.read_table(short_run["decimated"])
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
