"""export: each format read back by an independent reader (gpxpy for GPX, json with geojson's
validation for GeoJSON, lxml for KML); points, UTC times, sigma and quality match the solution
within the printed precision; thinning, Parquet input, the GNSS file's quality columns, and
bad input (suffix, missing --gps-week, bad solution, overwriting an input, missing library)."""
import datetime as dt
import json
import math
import sys

import numpy as np
import pytest

from ins_gnss import datafiles, export
from ins_gnss.cli import main
from ins_gnss.pipeline import OTHER_FORMAT, SOLUTION_FORMATS
from support.scenarios import offset, straight_track, with_sigma

gpxpy = pytest.importorskip("gpxpy")
geojson = pytest.importorskip("geojson")
etree = pytest.importorskip("lxml.etree")
pytest.importorskip("simplekml")

WEEK = 2400
KML = "{http://www.opengis.net/kml/2.2}"
GX = "{http://www.google.com/kml/ext/2.2}"
INS = "{" + export.NAMESPACE + "}"


def utc_of(tow, week=WEEK, leap=18):
    """UTC of GPS week/seconds of week from the definition: 1980-01-06 00:00:00 plus the GPS
    seconds, minus GPS - UTC (18 s since 2017-01-01)."""
    return (dt.datetime(1980, 1, 6, tzinfo=dt.timezone.utc)
            + dt.timedelta(weeks=week, seconds=float(tow) - leap))


@pytest.fixture
def solution(tmp_path):
    """A 40 s, 10 Hz solution (seconds of week from 400000.05) with growing sigmas, a quality
    flag on part of it, written at the run's CSV precision; and a 1 Hz GNSS file with UBX's
    fix_type and num_sv."""
    truth = straight_track(duration=40.0, rate=10.0, t0=400000.05)
    n = truth["time"].size
    sol = with_sigma(offset(truth, dn=0.3, de=-0.2))
    sol["pos_std_n"] = 0.3 + 0.01 * np.arange(n)
    sol["pos_std_e"] = 0.4 + 0.02 * np.arange(n)
    sol["quality"] = (np.arange(n) > 300).astype(float)
    path = tmp_path / "solution.csv"
    datafiles.write_table(path, sol, {k: SOLUTION_FORMATS.get(k, OTHER_FORMAT) for k in sol})
    gnss = {k: truth[k][::10] for k in ("time", "lat", "lon", "height")}
    gnss["time"] = gnss["time"] + 0.02                      # fixes 20 ms after the epochs
    gnss["fix_type"] = np.where(np.arange(gnss["time"].size) % 7 == 3, 2.0, 3.0)
    gnss["num_sv"] = 6.0 + np.arange(gnss["time"].size) % 5
    datafiles.write_table(tmp_path / "gnss.csv", gnss, {"time": "%.6f", "lat": "%.10f",
                                                        "lon": "%.10f"})
    return path


def read_solution(path):
    return datafiles.read_table(path, ("time", "lat", "lon", "height"))


def run(*args):
    return main(["export", *map(str, args)])


def check_points(sol, lat, lon, height, times, sigma, quality, keep=None):
    keep = np.arange(sol["time"].size) if keep is None else keep
    assert len(lat) == keep.size
    np.testing.assert_allclose(lat, sol["lat"][keep], rtol=0, atol=5.1e-10)
    np.testing.assert_allclose(lon, sol["lon"][keep], rtol=0, atol=5.1e-10)
    np.testing.assert_allclose(height, sol["height"][keep], rtol=0, atol=5.1e-5)
    np.testing.assert_allclose(sigma, np.hypot(sol["pos_std_n"], sol["pos_std_e"])[keep],
                               rtol=0, atol=5.1e-5)
    np.testing.assert_array_equal(quality, sol["quality"][keep])
    expected = [utc_of(t) for t in sol["time"][keep]]
    off = [abs((a - b).total_seconds()) for a, b in zip(times, expected)]
    assert max(off) < 1e-6


def test_gpx_read_back_by_gpxpy(solution, tmp_path, capsys):
    out = tmp_path / "track.gpx"
    assert run(solution, "-o", out, "--gps-week", WEEK) == 0
    assert "401 points of 401 epochs" in capsys.readouterr().out
    gpx = gpxpy.parse(out.read_text(encoding="utf-8"))
    points = gpx.tracks[0].segments[0].points
    ext = [{e.tag: e.text for e in p.extensions} for p in points]
    check_points(read_solution(solution), [p.latitude for p in points],
                 [p.longitude for p in points], [p.elevation for p in points],
                 [p.time for p in points], [float(e[INS + "sigma_horizontal"]) for e in ext],
                 [int(e[INS + "quality"]) for e in ext])
    assert all(p.time.utcoffset() == dt.timedelta(0) for p in points)
    assert [float(e[INS + "height"]) for e in ext] == [p.elevation for p in points]


def test_geojson_is_valid_and_read_back_by_json(solution, tmp_path):
    out = tmp_path / "track.geojson"
    assert run(solution, "-o", out, "--gps-week", WEEK, "-q") == 0
    text = out.read_text(encoding="utf-8")
    data = json.loads(text)
    assert data["type"] == "FeatureCollection"
    parsed = geojson.loads(text)
    assert parsed.is_valid, parsed.errors()
    line, points = data["features"][0], data["features"][1:]
    assert line["geometry"]["type"] == "LineString"
    assert all(f["type"] == "Feature" and f["geometry"]["type"] == "Point" for f in points)
    sol = read_solution(solution)
    assert len(line["geometry"]["coordinates"]) == len(points) == sol["time"].size
    assert [f["geometry"]["coordinates"] for f in points] == line["geometry"]["coordinates"]
    lon, lat, height = np.array([f["geometry"]["coordinates"] for f in points]).T
    props = [f["properties"] for f in points]
    times = [dt.datetime.fromisoformat(p["time"].replace("Z", "+00:00")) for p in props]
    check_points(sol, lat, lon, height, times, [p["sigma_horizontal"] for p in props],
                 [p["quality"] for p in props])
    assert all(isinstance(p["quality"], int) for p in props)
    assert line["properties"]["start"] == props[0]["time"]


def test_kml_read_back_by_lxml(solution, tmp_path):
    out = tmp_path / "track.kml"
    assert run(solution, "-o", out, "--gps-week", WEEK, "-q") == 0
    root = etree.parse(str(out)).getroot()
    tracks = root.findall(f".//{GX}Track")
    assert len(tracks) == 1
    track = tracks[0]
    whens = [w.text for w in track.findall(f"{KML}when")]
    coords = np.array([c.text.split() for c in track.findall(f"{GX}coord")], float)
    arrays = {d.get("name"): [v.text for v in d.findall(f"{GX}value")]
              for d in track.findall(f".//{GX}SimpleArrayData")}
    fields = {f.get("name"): f.get("type") for f in root.findall(f".//{KML}Schema/{GX}"
                                                               "SimpleArrayField")}
    assert fields == {"height": "float", "sigma_horizontal": "float", "quality": "int"}
    schema = root.find(f".//{KML}Schema")
    assert track.find(f".//{KML}SchemaData").get("schemaUrl") == "#" + schema.get("id")
    assert track.find(f"{KML}altitudeMode").text == "absolute"
    order = [child.tag for child in track]               # KML 2.2: mode, when*, coord*, data
    assert order[0] == f"{KML}altitudeMode" and order[-1] == f"{KML}ExtendedData"
    assert order.index(f"{GX}coord") == order.index(f"{KML}when") + len(whens)
    times = [dt.datetime.fromisoformat(w.replace("Z", "+00:00")) for w in whens]
    check_points(read_solution(solution), coords[:, 1], coords[:, 0], coords[:, 2], times,
                 [float(v) for v in arrays["sigma_horizontal"]],
                 [int(v) for v in arrays["quality"]])


def test_gnss_quality_of_the_nearest_fix(solution, tmp_path):
    gnss = datafiles.read_table(tmp_path / "gnss.csv", ("time",))
    sol = read_solution(solution)
    out = tmp_path / "track.gpx"
    assert run(solution, "-o", out, "--gps-week", WEEK, "--gnss", tmp_path / "gnss.csv",
               "-q") == 0
    points = gpxpy.parse(out.read_text(encoding="utf-8")).tracks[0].segments[0].points
    ext = [{e.tag.replace(INS, ""): e.text for e in p.extensions} for p in points]
    nearest = np.argmin(np.abs(sol["time"][:, None] - gnss["time"][None, :]), axis=1)
    assert [int(e["gnss_fix_type"]) for e in ext] == gnss["fix_type"][nearest].tolist()
    assert [int(e["gnss_num_sv"]) for e in ext] == gnss["num_sv"][nearest].tolist()
    assert [p.satellites for p in points] == gnss["num_sv"][nearest].astype(int).tolist()
    np.testing.assert_allclose([float(e["gnss_fix_dt"]) for e in ext],
                               gnss["time"][nearest] - sol["time"], atol=5e-7)


def test_gnss_file_without_quality_columns_is_skipped_with_a_note(solution, tmp_path, capsys):
    plain = tmp_path / "plain_gnss.csv"
    table = datafiles.read_table(tmp_path / "gnss.csv", ("time",))
    datafiles.write_table(plain, {k: table[k] for k in ("time", "lat", "lon", "height")})
    out = tmp_path / "track.geojson"
    assert run(solution, "-o", out, "--gps-week", WEEK, "--gnss", plain) == 0
    err = capsys.readouterr().err
    assert "no GNSS quality column" in err and str(plain) in err
    props = json.loads(out.read_text())["features"][1]["properties"]
    assert not any(k.startswith("gnss_") for k in props)


def test_every_keeps_the_first_epoch_at_or_after_each_multiple_and_the_last(solution,
                                                                           tmp_path):
    out = tmp_path / "track.geojson"
    assert run(solution, "-o", out, "--gps-week", WEEK, "--every", 2.5, "-q") == 0
    sol = read_solution(solution)
    t = sol["time"]                                  # 400000.05 ... 400040.05 at 10 Hz
    expected = [0]
    for m in np.arange(math.ceil(t[0] / 2.5), math.floor(t[-1] / 2.5) + 1):
        first = int(np.flatnonzero(t >= m * 2.5 - 1e-9)[0])
        if first not in expected:
            expected.append(first)
    if expected[-1] != t.size - 1:
        expected.append(t.size - 1)
    keep = np.array(expected)
    assert keep.tolist() == list(range(0, 401, 25))  # 400000.05, 400002.55, ..., 400040.05
    props = [f["properties"] for f in json.loads(out.read_text())["features"][1:]]
    times = [dt.datetime.fromisoformat(p["time"].replace("Z", "+00:00")) for p in props]
    coords = np.array([f["geometry"]["coordinates"]
                       for f in json.loads(out.read_text())["features"][1:]])
    check_points(sol, coords[:, 1], coords[:, 0], coords[:, 2], times,
                 [p["sigma_horizontal"] for p in props], [p["quality"] for p in props], keep)


def test_parquet_solution_gives_the_points_of_the_csv(solution, tmp_path):
    table = datafiles.read_table(solution)
    parquet = tmp_path / "solution.parquet"
    datafiles.write_table(parquet, table)
    for source, name in ((solution, "csv.gpx"), (parquet, "parquet.gpx")):
        assert run(source, "-o", tmp_path / name, "--gps-week", WEEK, "-q") == 0
    a, b = (gpxpy.parse((tmp_path / n).read_text()).tracks[0].segments[0].points
            for n in ("csv.gpx", "parquet.gpx"))
    assert [(p.latitude, p.longitude, p.elevation, p.time) for p in a] == \
        [(p.latitude, p.longitude, p.elevation, p.time) for p in b]


def test_time_bases_agree_and_leap_seconds_apply(solution, tmp_path):
    sol = read_solution(solution)
    gps = dict(sol, time=sol["time"] + WEEK * 604800.0)
    unix = dict(sol, time=sol["time"] + WEEK * 604800.0 + 315964800.0 - 18.0)
    for name, table in (("gps", gps), ("unix", unix)):
        datafiles.write_table(tmp_path / f"{name}.csv", table, {"time": "%.6f"})
    utc = {}
    for name, args in (("tow", (solution, "--gps-week", WEEK)),
                       ("gps", (tmp_path / "gps.csv", "--time-base", "gps")),
                       ("unix", (tmp_path / "unix.csv", "--time-base", "unix")),
                       ("leap", (solution, "--gps-week", WEEK, "--leap-seconds", 17))):
        out = tmp_path / f"{name}.geojson"
        assert run(*args, "-o", out, "-q") == 0
        utc[name] = [f["properties"]["time"] for f in json.loads(out.read_text())["features"][1:]]
    assert utc["tow"] == utc["gps"] == utc["unix"]
    assert utc["tow"][0] == utc_of(400000.05).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"
    assert utc["leap"][0] == utc_of(400000.05, leap=17).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


def test_numbers_are_written_without_exponents():
    text = export.decimal_text(np.array([5e-9, -3e-7, 0.0, -0.0, 139.0, 1e-5]), 9).to_pylist()
    assert text == ["0.000000005", "-0.000000300", "0", "0", "139", "0.00001"]


def one_error_line(capsys):
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ins-gnss: error:"), captured.err
    assert "Traceback" not in captured.err
    return lines[0]


def test_unknown_suffix_exit_2(solution, tmp_path, capsys):
    assert run(solution, "-o", tmp_path / "track.txt", "--gps-week", WEEK) == 2
    assert "'.txt'" in one_error_line(capsys)
    assert not (tmp_path / "track.txt").exists()


def test_gps_tow_without_week_exit_2(solution, tmp_path, capsys):
    assert run(solution, "-o", tmp_path / "track.kml") == 2
    assert "--gps-week" in one_error_line(capsys)
    assert not (tmp_path / "track.kml").exists()


def test_seconds_of_week_past_a_week_exit_2(tmp_path, capsys):
    truth = straight_track(duration=5.0, t0=1.7e9)
    datafiles.write_table(tmp_path / "unix.csv", truth, {"time": "%.6f"})
    assert run(tmp_path / "unix.csv", "-o", tmp_path / "t.gpx", "--gps-week", WEEK) == 2
    assert "--time-base gps or unix" in one_error_line(capsys)


def test_bad_solution_exit_2_and_nothing_written(solution, tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    lines = solution.read_text().splitlines()
    lines[5] = lines[5].replace(lines[5].split(",")[1], "abc", 1)
    bad.write_text("\n".join(lines) + "\n")
    assert run(bad, "-o", tmp_path / "t.gpx", "--gps-week", WEEK) == 2
    assert "row 6" in one_error_line(capsys)
    nolat = tmp_path / "nolat.csv"
    datafiles.write_table(nolat, {"time": [1.0, 2.0], "lon": [1.0, 2.0], "height": [0.0, 0.0]})
    assert run(nolat, "-o", tmp_path / "t.gpx", "--gps-week", WEEK) == 2
    assert "'lat'" in one_error_line(capsys)
    assert run(tmp_path / "missing.csv", "-o", tmp_path / "t.gpx", "--gps-week", WEEK) == 2
    one_error_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "gnss.csv", "nolat.csv",
                                                         "solution.csv"]


def test_output_naming_an_input_is_refused(solution, tmp_path, capsys):
    odd = tmp_path / "solution.gpx"                 # a solution CSV under a .gpx name
    odd.write_bytes(solution.read_bytes())
    assert run(odd, "-o", odd, "--gps-week", WEEK) == 2
    assert "overwrite" in one_error_line(capsys)
    assert odd.read_bytes() == solution.read_bytes()


def test_missing_library_names_the_extra(solution, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "gpxpy", None)
    monkeypatch.setitem(sys.modules, "gpxpy.gpx", None)
    assert run(solution, "-o", tmp_path / "t.gpx", "--gps-week", WEEK) == 2
    line = one_error_line(capsys)
    assert "gpxpy" in line and 'ins_gnss[export]' in line
    assert not (tmp_path / "t.gpx").exists()
