"""Input files read or refused by name (tables.py, datafiles.py): gzip, bz2 and zstd CSV read as the
plain file, a pipe or stdin read once in a stream (or refused with one line when a run would
need it twice), CR-only line ends, and GNSS sigmas beyond any receiver refused by the reader
and by the push API."""
import bz2
import gzip
import os
import subprocess
import sys
import threading

import numpy as np
import pyarrow as pa
import pytest

from ins_gnss import cli, datafiles, simulate, tables


@pytest.fixture(scope="module")
def scenario(tmp_path_factory):
    """A 30 s car run written as files (imu.csv, gnss.csv, config.toml, truth.csv)."""
    folder = tmp_path_factory.mktemp("sources")
    result = simulate.simulate("car", duration=30.0, seed=3)
    simulate.write_scenario(result, folder)
    return folder


def compressed(path, kind, out):
    data = path.read_bytes()
    if kind == "gzip":
        out.write_bytes(gzip.compress(data))
    elif kind == "bz2":
        out.write_bytes(bz2.compress(data))
    else:
        with pa.output_stream(str(out), compression="zstd") as stream:
            stream.write(data)
    return out


def run_cli(capsys, imu, gnss, config, out, *more):
    code = cli.main(["run", str(imu), str(gnss), "-c", str(config), "-o", str(out), "-q", *more])
    return code, capsys.readouterr().err.strip()


def same_table(a, b):
    return list(a) == list(b) and all(np.array_equal(a[k], b[k]) for k in a)


# ------------------------------------------------------------------------ compressed CSV
@pytest.mark.parametrize("kind, suffix", [("gzip", ".gz"), ("bz2", ".bz2"), ("zstd", ".zst")])
def test_compressed_csv_reads_as_the_plain_file(scenario, tmp_path, kind, suffix, monkeypatch):
    plain = datafiles.read_table(scenario / "imu.csv")
    packed = compressed(scenario / "imu.csv", kind, tmp_path / f"imu.csv{suffix}")
    assert same_table(datafiles.read_table(packed), plain)
    monkeypatch.setattr(tables, "BLOCK_BYTES", 5000)           # many blocks
    assert same_table(datafiles.read_table(packed), plain)
    gnss = compressed(scenario / "gnss.csv", kind, tmp_path / f"gnss.csv{suffix}")
    assert np.array_equal(datafiles.read_gnss(gnss).sigma_ned, datafiles.read_gnss(scenario / "gnss.csv").sigma_ned)


def test_compression_is_known_by_content_whatever_the_name(scenario, tmp_path):
    packed = compressed(scenario / "gnss.csv", "gzip", tmp_path / "gnss_packed.csv")
    assert same_table(datafiles.read_table(packed), datafiles.read_table(scenario / "gnss.csv"))


def test_compressed_inputs_give_the_plain_run(scenario, tmp_path, capsys):
    code, err = run_cli(capsys, scenario / "imu.csv", scenario / "gnss.csv",
                        scenario / "config.toml", tmp_path / "plain.csv")
    assert code == 0, err
    imu = compressed(scenario / "imu.csv", "zstd", tmp_path / "imu.csv.zst")
    gnss = compressed(scenario / "gnss.csv", "gzip", tmp_path / "gnss.csv.gz")
    code, err = run_cli(capsys, imu, gnss, scenario / "config.toml", tmp_path / "packed.csv")
    assert code == 0, err
    assert (tmp_path / "packed.csv").read_bytes() == (tmp_path / "plain.csv").read_bytes()


@pytest.mark.parametrize("kind, suffix", [("gzip", ".gz"), ("bz2", ".bz2"), ("zstd", ".zst")])
def test_truncated_compressed_file_is_named(scenario, tmp_path, capsys, kind, suffix):
    packed = compressed(scenario / "imu.csv", kind, tmp_path / f"imu.csv{suffix}")
    cut = tmp_path / f"cut.csv{suffix}"
    cut.write_bytes(packed.read_bytes()[: packed.stat().st_size // 2])
    out = tmp_path / "s.csv"
    code, err = run_cli(capsys, cut, scenario / "gnss.csv", scenario / "config.toml", out)
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    said = err.replace(str(cut), "CUT")
    assert "CUT" in said and kind in said and "truncated" in said, err
    assert not out.exists() and not list(tmp_path.glob(".s.csv*"))


@pytest.mark.parametrize("magic, name", [(b"\xfd7zXZ\x00", "xz"), (b"PK\x03\x04", "zip")])
def test_archives_not_read_are_named(tmp_path, magic, name):
    path = tmp_path / "imu.csv"
    path.write_bytes(magic + bytes(range(256)) * 4)
    with pytest.raises(datafiles.InputError, match=name) as info:
        datafiles.read_table(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


# ------------------------------------------------------------------------ pipes and stdin
def pipe_of(data: bytes):
    """A path (/dev/fd/N) of a pipe fed `data` by a thread, as `<(cat file)` gives."""
    r, w = os.pipe()

    def feed():
        with os.fdopen(w, "wb") as fh:
            try:
                fh.write(data)
            except BrokenPipeError:
                pass
    thread = threading.Thread(target=feed, daemon=True)
    thread.start()
    return f"/dev/fd/{r}", r


def test_a_pipe_is_read_in_one_pass(scenario, monkeypatch):
    monkeypatch.setattr(tables, "BLOCK_BYTES", 5000)
    path, fd = pipe_of((scenario / "imu.csv").read_bytes())
    try:
        assert same_table(datafiles.read_table(path), datafiles.read_table(scenario / "imu.csv"))
    finally:
        os.close(fd)
    path, fd = pipe_of(gzip.compress((scenario / "gnss.csv").read_bytes()))
    try:
        assert np.array_equal(datafiles.read_gnss(path).time, datafiles.read_gnss(scenario / "gnss.csv").time)
    finally:
        os.close(fd)


def ins_gnss(*args, stdin=None, cwd=None):
    return subprocess.run([sys.executable, "-m", "ins_gnss.cli", *map(str, args)],
                          capture_output=True, stdin=stdin, cwd=cwd)


def test_run_reads_a_process_substitution_and_stdin(scenario, tmp_path):
    reference = tmp_path / "plain.csv"
    p = ins_gnss("run", scenario / "imu.csv", scenario / "gnss.csv", "-c",
                 scenario / "config.toml", "-o", reference, "-q")
    assert p.returncode == 0, p.stderr
    packed = compressed(scenario / "imu.csv", "gzip", tmp_path / "imu.csv.gz")
    out = tmp_path / "piped.csv"
    script = (f"{sys.executable} -m ins_gnss.cli run <(zcat {packed}) {scenario / 'gnss.csv'} "
              f"-c {scenario / 'config.toml'} -o {out} -q")
    p = subprocess.run(["bash", "-c", script], capture_output=True)
    assert p.returncode == 0, p.stderr
    assert out.read_bytes() == reference.read_bytes()
    out2 = tmp_path / "stdin.csv"
    with open(packed, "rb") as fh:
        p = ins_gnss("run", "-", scenario / "gnss.csv", "-c", scenario / "config.toml",
                     "-o", out2, "-q", stdin=fh)
    assert p.returncode == 0, p.stderr
    assert out2.read_bytes() == reference.read_bytes()


def test_a_pipe_the_run_needs_twice_is_refused_by_name(scenario, tmp_path):
    """[imu] time_offset opens the IMU file again: a pipe cannot give its rows twice."""
    config = tmp_path / "offset.toml"
    config.write_text((scenario / "config.toml").read_text()
                      .replace("[imu]\n", "[imu]\ntime_offset = 0.001\n"))
    out = tmp_path / "s.csv"
    with open(scenario / "imu.csv", "rb") as fh:
        p = ins_gnss("run", "-", scenario / "gnss.csv", "-c", config, "-o", out, stdin=fh)
    err = p.stderr.decode().strip()
    assert p.returncode == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("ins-gnss: error: -: ") and "read once" in err, err
    assert not out.exists() and not list(tmp_path.glob(".s.csv*"))


def test_stdin_for_two_inputs_is_refused(scenario, tmp_path):
    out = tmp_path / "s.csv"
    with open(scenario / "imu.csv", "rb") as fh:
        p = ins_gnss("run", "-", "-", "-c", scenario / "config.toml", "-o", out, stdin=fh)
    err = p.stderr.decode().strip()
    assert p.returncode == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert "-: " in err and "read once" in err, err
    assert not out.exists()


def test_parquet_through_a_pipe_is_refused_by_name(scenario, tmp_path):
    parquet = tmp_path / "imu.parquet"
    datafiles.write_table(parquet, datafiles.read_table(scenario / "imu.csv"))
    path, fd = pipe_of(parquet.read_bytes())
    try:
        with pytest.raises(datafiles.InputError, match="Parquet") as info:
            datafiles.read_table(path)
    finally:
        os.close(fd)
    assert path in str(info.value)


# ------------------------------------------------------------------------ line ends
def test_cr_only_line_ends_read_as_the_file(scenario, tmp_path, monkeypatch):
    text = (scenario / "gnss.csv").read_bytes()
    mac = tmp_path / "gnss_mac.csv"
    mac.write_bytes(text.replace(b"\n", b"\r"))
    reference = datafiles.read_gnss(scenario / "gnss.csv")
    for block in (1 << 22, 300):
        monkeypatch.setattr(tables, "BLOCK_BYTES", block)
        got = datafiles.read_gnss(mac)
        assert np.array_equal(got.time, reference.time) and np.array_equal(got.rows, reference.rows)
        assert np.array_equal(got.vel_ned, reference.vel_ned)


def test_cr_only_file_names_the_line_of_a_bad_value(tmp_path):
    path = tmp_path / "mac.csv"
    path.write_bytes(b"a,b\r1,2\r3,x\r5,6\r")
    with pytest.raises(datafiles.InputError, match=r"row 3: column 'b': 'x' is not a number"):
        datafiles.read_table(path, ["a", "b"])


# ------------------------------------------------------------------------ sigma beyond any receiver
def gnss_with(source, tmp_path, row, column, value, name="gnss_sigma.csv"):
    """`source` (a GNSS file) with `column` of file line `row` set to the text `value`."""
    lines = source.read_text().splitlines(keepends=True)
    header = lines[0].strip().split(",")
    fields = lines[row - 1].strip().split(",")
    fields[header.index(column)] = value
    lines[row - 1] = ",".join(fields) + "\n"
    path = tmp_path / name
    path.write_text("".join(lines))
    return path


@pytest.mark.parametrize("column, value", [("sigma_n", "1e15"), ("sigma_d", "2e5"),
                                           ("sigma_ve", "1e15"), ("sigma_vd", "5000")])
def test_sigma_beyond_any_receiver_is_refused_by_the_reader(scenario, tmp_path, capsys, column,
                                                            value):
    bad = gnss_with(scenario / "gnss.csv", tmp_path, 6, column, value)
    out = tmp_path / "s.csv"
    code, err = run_cli(capsys, scenario / "imu.csv", bad, scenario / "config.toml", out)
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert str(bad) in err and "row 6" in err and column in err and "beyond" in err, err
    assert not out.exists() and not list(tmp_path.glob(".s.csv*"))


def test_sigmas_of_real_receivers_pass_the_reader(scenario, tmp_path):
    """A fix with a 50 km and a 500 m/s sigma (a receiver's way of saying 'no fix') reads."""
    path = gnss_with(scenario / "gnss.csv", tmp_path, 6, "sigma_n", "5e4")
    path = gnss_with(path, tmp_path, 7, "sigma_vn", "500")
    gnss = datafiles.read_gnss(path)
    assert gnss.sigma_ned[4, 0] == 5e4 and gnss.sigma_vel[5, 0] == 500.0


def pushed_run(scenario, bad):
    """The run of the scenario pushed through the API: all fixes with push_gnss_array, after
    `bad(nav, fixes)` tried (and refused) something; the solution and what was refused."""
    from ins_gnss.config import load_config
    from ins_gnss.initialization import find_start
    from ins_gnss.navigator import Navigator
    from ins_gnss.pipeline import observations

    config = load_config(scenario / "config.toml")
    imu, gnss = datafiles.read_imu(scenario / "imu.csv"), datafiles.read_gnss(scenario / "gnss.csv")
    start = find_start(config, imu, gnss)
    nav = Navigator(config, start.initial, frame=start.frame,
                    previous_imu_time=start.previous_imu_time, record=True)
    fixes = list(observations(config, gnss, range(start.next_fix, len(gnss))))
    refused = None
    if bad is not None:
        with pytest.raises(ValueError) as info:
            bad(nav, fixes)
        refused = str(info.value)
    half = len(imu) // 2
    for lo, hi in ((start.first_imu, half), (half, len(imu))):
        for f in fixes:
            if imu.time[lo - 1] < f.time <= imu.time[hi - 1]:
                nav.push_gnss(f)
        nav.push_imu_array(imu.time[lo:hi], imu.dtheta_b[lo:hi], imu.dv_b[lo:hi])
    nav.finish()
    return nav.take_solution(), refused


def test_sigma_beyond_any_receiver_is_refused_by_push_gnss(scenario):
    from dataclasses import replace

    reference, _ = pushed_run(scenario, None)

    def one(nav, fixes):
        nav.push_gnss(replace(fixes[3], sigma_ned=np.array([1e15, 1e15, 1e15])))

    def velocity(nav, fixes):
        nav.push_gnss(replace(fixes[3], sigma_velocity_ned=np.array([0.1, 2e3, 0.1])))

    def many(nav, fixes):
        sigma = np.array([f.sigma_ned for f in fixes])
        sigma[5, 2] = 1e6
        nav.push_gnss_array([f.time for f in fixes], [f.lat_deg for f in fixes],
                            [f.lon_deg for f in fixes], [f.height for f in fixes], sigma)

    for bad, field in ((one, "sigma_ned"), (velocity, "sigma_velocity_ned"), (many, "sigma_ned")):
        solution, refused = pushed_run(scenario, bad)
        assert field in refused and "beyond" in refused and "GNSS fix at t=" in refused, refused
        assert "\n" not in refused
        assert list(solution) == list(reference)
        for k in reference:                                    # the state is intact
            assert np.array_equal(solution[k], reference[k]), k
