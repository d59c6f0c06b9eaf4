"""batch: 20 cases in parallel processes with broken ones, reports that parse, Dask = local,
the regression gate's rule; a real-engine case when the navigator exists."""
import argparse
import csv
import importlib.util
import io as stdio
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from ins_gnss import batch
from ins_gnss import datafiles
from ins_gnss.errors import InputError
from support.scenarios import offset, straight_track, with_sigma

REPO = Path(__file__).resolve().parents[2]
N_CASES = 20
BROKEN, OVER_LIMIT, CRASH = 7, 13, 17        # indices of the deliberately bad cases
LIMIT = 2.5                                  # [defaults] max horizontal_rms (m)


# ----------------------------------------------------------------------------- fake engines
# Top-level functions: they reach the spawned processes and Dask workers by reference.

def fake_engine(imu, gnss, config, solution_csv, extra_north=0.0):
    """A stand-in for `ins-gnss run`: the truth beside the GNSS file, displaced north by the
    config's [fake] north (m) + extra_north, with 1 m position sigmas."""
    folder = Path(gnss).parent
    fake = {}
    if config is not None:
        with open(config, "rb") as fh:
            fake = tomllib.load(fh).get("fake", {})
    if fake.get("crash"):
        raise RuntimeError("fake engine crashed on purpose")
    if fake.get("die"):
        os._exit(3)
    if fake.get("sleep"):
        time.sleep(fake["sleep"])
    Path(imu).stat()                                     # a missing IMU file must fail the case
    source = folder / "source.csv"                      # the trajectory to replay
    truth = datafiles.read_table(source if source.exists() else folder / "truth.csv")
    datafiles.write_table(solution_csv, with_sigma(offset(truth, dn=fake.get("north", 0.0)
                                                   + extra_north)),
                   fmt={"lat": "%.11f", "lon": "%.11f"})


def worse_engine(imu, gnss, config, solution_csv):
    fake_engine(imu, gnss, config, solution_csv, extra_north=0.5)


def north_offset(k):
    return 0.1 * (k + 1)


def write_case(folder, north=None, config_extra="", drop_height=False):
    folder.mkdir(parents=True)
    truth = straight_track(duration=30.0, rate=10.0)
    datafiles.write_table(folder / "source.csv", truth, fmt={"lat": "%.11f", "lon": "%.11f"})
    if drop_height:                                     # the evaluation's truth is broken
        truth = {k: v for k, v in truth.items() if k != "height"}
    datafiles.write_table(folder / "truth.csv", truth, fmt={"lat": "%.11f", "lon": "%.11f"})
    fixes = truth["time"][::10]
    keep = (fixes - fixes[0] <= 10.0) | (fixes - fixes[0] >= 20.0)   # a 10 s outage
    datafiles.write_table(folder / "gnss.csv", {"time": fixes[keep], "lat": truth["lat"][::10][keep],
                                         "lon": truth["lon"][::10][keep],
                                         "height": np.full(keep.sum(), 50.0)},
                   fmt={"lat": "%.11f", "lon": "%.11f"})
    datafiles.write_table(folder / "imu.csv", {"time": fixes[:2], "gyro_x": np.zeros(2)})
    text = "[fake]\n" + (f"north = {north}\n" if north is not None else "") + config_extra
    (folder / "config.toml").write_text(text)


def manifest_text(entries, defaults=f"[defaults]\nmax = {{ horizontal_rms = {LIMIT} }}\n"):
    lines = [defaults]
    for name, folder in entries:
        lines += ["[[case]]", f'name = "{name}"', f'imu = "{folder}/imu.csv"',
                  f'gnss = "{folder}/gnss.csv"', f'truth = "{folder}/truth.csv"',
                  f'config = "{folder}/config.toml"', ""]
    return "\n".join(lines)


@pytest.fixture(scope="module")
def twenty(tmp_path_factory):
    """20 cases, run once locally with 2 processes: #7 has a truth without height, #13 is over
    the horizontal_rms limit, #17 raises inside the engine."""
    root = tmp_path_factory.mktemp("batch20")
    entries = []
    for k in range(N_CASES):
        name = f"case{k:02d}"
        if k == OVER_LIMIT:
            write_case(root / name, north=3.0)
        elif k == CRASH:
            write_case(root / name, config_extra="crash = true\n")
        else:
            write_case(root / name, north=north_offset(k), drop_height=(k == BROKEN))
        entries.append((name, name))
    (root / "manifest.toml").write_text(manifest_text(entries))
    started = time.monotonic()
    summary = batch.run_batch(root / "manifest.toml", root / "out", jobs=2, quiet=True,
                              navigate=fake_engine)
    return root, summary, time.monotonic() - started


def test_twenty_cases_statuses_and_figures(twenty):
    root, summary, _ = twenty
    results = summary["cases"]
    assert [r["name"] for r in results] == [f"case{k:02d}" for k in range(N_CASES)]
    assert summary["counts"] == {"passed": 17, "failed": 1, "error": 2}
    for k, r in enumerate(results):
        if k == BROKEN:
            assert r["status"] == "error" and "missing column 'height'" in r["message"]
            assert "truth.csv" in r["message"]
        elif k == CRASH:
            assert r["status"] == "error"
            assert r["message"] == "RuntimeError: fake engine crashed on purpose"
            assert "Traceback" in (Path(r["workdir"]) / "traceback.txt").read_text()
        elif k == OVER_LIMIT:
            assert r["status"] == "failed"
            assert r["violations"] == [f"horizontal_rms = 3 m > {LIMIT:g} (--max)"]
            assert r["figures"]["horizontal_rms"] == pytest.approx(3.0, abs=1e-5)
        else:
            assert r["status"] == "passed", r
            f = r["figures"]
            assert f["horizontal_rms"] == pytest.approx(north_offset(k), abs=1e-5)
            assert f["pos_n_mean"] == pytest.approx(north_offset(k), abs=1e-5)
            assert f["outage_count"] == 1 and f["outages"][0]["duration"] == pytest.approx(10.0)
            assert json.loads((Path(r["workdir"]) / "evaluation.json").read_text()) == f


def test_summary_csv(twenty):
    root, summary, _ = twenty
    with open(root / "out" / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == N_CASES
    assert rows[0]["name"] == "case00" and rows[0]["status"] == "passed"
    assert float(rows[3]["horizontal_rms"]) == pytest.approx(north_offset(3), abs=1e-5)
    assert rows[BROKEN]["status"] == "error" and rows[BROKEN]["horizontal_rms"] == ""
    assert "horizontal_rms = 3" in rows[OVER_LIMIT]["message"]
    assert set(batch.SUMMARY_FIGURES) <= set(rows[0])


def test_summary_json(twenty):
    root, summary, _ = twenty
    doc = json.loads((root / "out" / "summary.json").read_text())
    assert doc["counts"] == summary["counts"] and len(doc["cases"]) == N_CASES
    assert doc["scheduler"] == "local"


def test_junit_xml_parses_with_one_testcase_per_case(twenty):
    root, _, _ = twenty
    tree = ET.parse(root / "out" / "junit.xml")
    suite = tree.getroot().find("testsuite")
    assert suite.get("tests") == "20" and suite.get("failures") == "1"
    assert suite.get("errors") == "2"
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == [f"case{k:02d}" for k in range(N_CASES)]
    failure = cases[OVER_LIMIT].find("failure")
    assert failure is not None and failure.get("message").startswith("horizontal_rms = 3 m")
    assert "missing column 'height'" in cases[BROKEN].find("error").get("message")
    assert cases[0].find("failure") is None and cases[0].find("error") is None
    assert "horizontal_rms = 0.1 m" in cases[0].find("system-out").text


def test_each_case_ran_in_its_own_process(twenty):
    """The cases' work folders are separate and 20 results came back although one crashed."""
    root, summary, elapsed = twenty
    folders = {r["workdir"] for r in summary["cases"]}
    assert len(folders) == N_CASES
    assert elapsed < 60.0


def test_dead_process_and_timeout_do_not_stop_the_others(tmp_path):
    write_case(tmp_path / "dies", north=0.1, config_extra="die = true\n")
    write_case(tmp_path / "slow", north=0.1, config_extra="sleep = 30\n")
    write_case(tmp_path / "fine", north=0.2)
    text = manifest_text([("dies", "dies"), ("slow", "slow"), ("fine", "fine")])
    text = text.replace('name = "slow"', 'name = "slow"\ntimeout = 2')
    (tmp_path / "m.toml").write_text(text)
    summary = batch.run_batch(tmp_path / "m.toml", tmp_path / "out", jobs=3, quiet=True,
                              navigate=fake_engine)
    dies, slow, fine = summary["cases"]
    assert dies["status"] == "error" and "process died (exit code 3)" in dies["message"]
    assert slow["status"] == "error" and slow["message"] == "timed out after 2 s"
    assert fine["status"] == "passed"
    assert fine["figures"]["horizontal_rms"] == pytest.approx(0.2, abs=1e-5)


def test_dask_gives_the_same_figures_as_local(twenty):
    distributed = pytest.importorskip("distributed")
    root, local, _ = twenty
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        remote = batch.run_batch(root / "manifest.toml", root / "out_dask",
                                 scheduler=cluster.scheduler_address, quiet=True,
                                 navigate=fake_engine)
    assert remote["scheduler"] == cluster.scheduler_address
    assert remote["counts"] == local["counts"]
    for a, b in zip(local["cases"], remote["cases"]):
        assert (a["name"], a["status"], a["message"]) == (b["name"], b["status"], b["message"])
        strip = lambda f: {k: v for k, v in f.items() if k != "info"}   # noqa: E731 (paths)
        assert strip(a["figures"]) == strip(b["figures"])                # bit-identical
    assert ET.parse(root / "out_dask" / "junit.xml").getroot().find("testsuite").get(
        "tests") == "20"


def test_unreachable_scheduler_is_bad_input(tmp_path):
    pytest.importorskip("distributed")
    write_case(tmp_path / "a", north=0.1)
    (tmp_path / "m.toml").write_text(manifest_text([("a", "a")]))
    with pytest.raises(InputError, match="--scheduler"):
        batch._run_dask(batch.load_manifest(tmp_path / "m.toml"), [tmp_path / "w"],
                        "tcp://127.0.0.1:1", None, batch._Progress(1, False),
                        connect_timeout=1.0)


def test_run_case_simulates_then_navigates_then_evaluates(tmp_path, monkeypatch):
    """In-process: the simulator writes the scenario, the (monkeypatched) engine runs on it."""
    calls = []

    def engine(imu, gnss, config, solution_csv):
        calls.append((Path(imu).name, Path(gnss).name, Path(config).name))
        fake_engine(imu, gnss, None, solution_csv, extra_north=0.25)
    monkeypatch.setattr(batch, "_run_navigation", engine)
    (tmp_path / "m.toml").write_text(
        '[[case]]\nname = "sim"\n'
        'simulate = { profile = "car", duration = 20, imu = "mems", seed = 3, '
        'imu_rate = 50, outages = [[8, 5]] }\nmax = { horizontal_rms = 1.0 }\nskip = 2\n')
    (case,) = batch.load_manifest(tmp_path / "m.toml")
    result = batch.run_case(case, tmp_path / "work")
    assert calls == [("imu.csv", "gnss.csv", "config.toml")]
    assert result["status"] == "passed", result
    assert result["figures"]["epochs_left_out"] > 0          # the case's skip reached evaluate
    assert result["figures"]["horizontal_rms"] == pytest.approx(0.25, abs=1e-5)
    assert result["figures"]["outage_count"] == 1
    assert result["figures"]["outages"][0]["duration"] == pytest.approx(6.0)   # 1 Hz fixes
    assert "gyro_bias_x_rms" in result["figures"]          # the simulator's truth has biases


@pytest.mark.parametrize("text, match", [
    ('[[case]]\nname = "a"\nimu = "i"\ngnss = "g"\ntruth = "t"\ncolor = 1\n',
     r"case 'a': unknown key 'color'"),
    ('[[case]]\nname = "a"\nimu = "i"\ngnss = "g"\n', r"case 'a': 'truth' is required"),
    ('[[case]]\nname = "a"\nsimulate = {}\n[[case]]\nname = "a"\nsimulate = {}\n',
     "used twice"),
    ('[[case]]\nname = "a/b"\nsimulate = {}\n', "'name' must be"),
    ('[defaults]\nmax = { horizantal_rms = 1 }\n[[case]]\nname = "a"\nsimulate = {}\n',
     "did you mean horizontal_rms"),
    ('[[case]]\nname = "a"\nsimulate = { durtion = 5 }\n', "unknown simulate key 'durtion'"),
    ('[[case]]\nname = "a"\nsimulate = {}\noutages = "5"\n', "outages '5'"),
    ('[[case]]\nname = "a"\nsimulate = {}\ntimeout = -1\n', "'timeout' must be a positive"),
    ('[[case]]\nname = "a"\nsimulate = {}\nskip = -1\n', "'skip' must be seconds >= 0"),
    ('[[case]]\nname = "a"\nsimulate = {}\nwindow = "9:3"\n', "window '9:3'"),
    ('[[case]]\nname = "a"\nsimulate = {}\nwindow = 3\n', "'window' must be"),
    ('[case\n', "not a valid TOML manifest"),
    ('[defaults]\nmax = {}\n', "no \\[\\[case\\]\\] entries"),
])
def test_bad_manifests_name_the_file_and_case(tmp_path, text, match):
    (tmp_path / "m.toml").write_text(text)
    with pytest.raises(InputError, match=match) as info:
        batch.load_manifest(tmp_path / "m.toml")
    assert str(tmp_path / "m.toml") in str(info.value)


def test_manifest_paths_are_relative_to_the_manifest_and_thresholds_merge(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "m.toml").write_text(
        '[defaults]\nmax = { horizontal_rms = 5.0, yaw_rms = 1.0 }\ngap_factor = 4\n'
        '[[case]]\nname = "a"\nimu = "d/imu.csv"\ngnss = "d/gnss.csv"\ntruth = "../t.csv"\n'
        'max = { horizontal_rms = 2.0 }\nmin = { within_3sigma_pos_n = 0.9 }\n'
        'outages = [[10, 20], [1, 2]]\nskip = 30\nwindow = [5, 500]\n')
    (case,) = batch.load_manifest(tmp_path / "sub" / "m.toml")
    assert case["imu"] == str(tmp_path / "sub" / "d" / "imu.csv")
    assert case["truth"] == str(tmp_path / "t.csv") and case["config"] is None
    assert case["max"] == {"horizontal_rms": 2.0, "yaw_rms": 1.0}
    assert case["min"] == {"within_3sigma_pos_n": 0.9}
    assert case["outages"] == [(1.0, 2.0), (10.0, 20.0)] and case["gap_factor"] == 4.0
    assert case["skip"] == 30.0 and case["window"] == (5.0, 500.0)


def test_progress_bar_only_on_a_terminal():
    class Tty(stdio.StringIO):
        def isatty(self):
            return True
    stream = Tty()
    bar = batch._Progress(4, enabled=stream.isatty(), stream=stream)
    for status in ("passed", "failed", "error", "passed"):
        bar.update({"status": status})
    bar.close()
    assert "4/4  passed 2  failed 1  errors 1" in stream.getvalue()
    assert stream.getvalue().count("\r") == 5 and stream.getvalue().endswith("\n")
    silent = stdio.StringIO()
    bar = batch._Progress(4, enabled=silent.isatty(), stream=silent)
    bar.update({"status": "passed"})
    bar.close()
    assert silent.getvalue() == ""


# ----------------------------------------------------------------------------- regression gate

def load_gate():
    from ins_gnss import regression_gate
    return regression_gate


def test_shipped_regression_manifest_is_valid():
    cases = batch.load_manifest(REPO / "data" / "regression" / "manifest.toml")
    assert len(cases) >= 2 and all(c["simulate"] is not None for c in cases)
    for c in cases:
        assert c["simulate"]["duration"] <= 180 and "seed" in c["simulate"]
    baseline = REPO / "data" / "regression" / "baseline.json"
    if baseline.exists():
        doc = json.loads(baseline.read_text())
        assert set(doc["cases"]) == {c["name"] for c in cases}


def test_gate_rule():
    gate = load_gate()
    rel, add = gate.MARGINS["horizontal_rms"]
    assert (rel, add) == (0.10, 0.05)
    assert gate.limit("horizontal_rms", 2.0) == pytest.approx(2.0 * 1.10 + 0.05)
    verdicts = gate.compare({"a": {"horizontal_rms": 2.0, "yaw_rms": 0.5}},
                            {"a": {"status": "passed", "figures": {"horizontal_rms": 2.24,
                                                                   "yaw_rms": 0.6}}})
    bad = [v for v in verdicts if not v["ok"]]
    assert [v["figure"] for v in bad] == ["yaw_rms"]         # 0.6 > 0.5 * 1.1 + 0.02
    verdicts = gate.compare({"a": {"horizontal_rms": 2.0}}, {"a": {"status": "error",
                                                                   "figures": {}}})
    assert not verdicts[0]["ok"] and "error" in verdicts[0]["note"]
    verdicts = gate.compare({}, {"new": {"status": "passed", "figures": {"horizontal_rms": 1}}})
    assert not verdicts[0]["ok"] and "--update-baseline" in verdicts[0]["note"]


def test_gate_end_to_end_with_fake_engines(tmp_path, capsys):
    """Baseline from one engine; the same engine passes; an engine 0.5 m worse fails."""
    gate = load_gate()
    for name in ("a", "b"):
        write_case(tmp_path / name, north=0.3 if name == "a" else 0.6)
    (tmp_path / "m.toml").write_text(manifest_text([("a", "a"), ("b", "b")]))
    baseline = tmp_path / "baseline.json"
    common = ["--manifest", str(tmp_path / "m.toml"), "--baseline", str(baseline), "-o",
              str(tmp_path / "out"), "--jobs", "2", "--quiet"]
    assert gate.main(common + ["--update-baseline"], navigate=fake_engine) == 0
    doc = json.loads(baseline.read_text())
    assert doc["cases"]["a"]["horizontal_rms"] == pytest.approx(0.3, abs=1e-5)
    assert "rule" in doc
    assert gate.main(common, navigate=fake_engine) == 0
    assert "regression gate: passed" in capsys.readouterr().out
    assert gate.main(common, navigate=worse_engine) == 1
    out = capsys.readouterr().out
    assert "regression gate: FAILED" in out and "horizontal_rms" in out


# ----------------------------------------------------------------------------- the real engine

def test_the_command_leaves_nothing_in_the_temporary_folder(tmp_path):
    """`ins-gnss batch` left a pymp-* folder (the fork server's socket) in the temporary folder
    on every run: the command ends with os._exit, which skipped multiprocessing's clean-up."""
    # a short folder of its own: the fork server's socket path must fit AF_UNIX's 108 bytes,
    # which pytest's own tmp_path under xdist workers does not leave room for
    temp = Path(tempfile.mkdtemp(prefix="b", dir="/tmp" if os.path.isdir("/tmp") else None))
    (tmp_path / "m.toml").write_text('[[case]]\nname = "missing"\nimu = "imu.csv"\n'
                                     'gnss = "gnss.csv"\ntruth = "truth.csv"\n')
    env = dict(os.environ, TMPDIR=str(temp))
    p = subprocess.run([sys.executable, "-m", "ins_gnss", "batch", str(tmp_path / "m.toml"),
                        "-o", str(tmp_path / "out"), "-j", "1", "-q"], capture_output=True,
                       text=True, env=env, timeout=300)
    assert p.returncode == 1, p.stderr                     # the case's files are missing
    assert "1 cases: 0 passed, 0 failed, 1 errors" in p.stdout
    assert (tmp_path / "out" / "summary.json").exists()
    try:
        assert os.listdir(temp) == []
    finally:
        shutil.rmtree(temp, ignore_errors=True)


def _have_navigator():
    return importlib.util.find_spec("ins_gnss.navigator") is not None


@pytest.mark.skipif(not _have_navigator(), reason="the navigation engine is not there yet")
def test_real_engine_on_a_short_simulated_case(tmp_path, capsys):
    (tmp_path / "m.toml").write_text(
        '[[case]]\nname = "car"\n'
        'simulate = { profile = "car", duration = 60, imu = "mems", seed = 5, '
        'outages = [[30, 10]] }\nmax = { horizontal_rms = 10.0 }\n')
    parser = argparse.ArgumentParser(prog="ins-gnss")
    from ins_gnss.cli import batch as command
    command.add_subcommand(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["batch", str(tmp_path / "m.toml"), "-o", str(tmp_path / "out"),
                              "-j", "1", "-q"])
    status = args.func(args)
    out = capsys.readouterr().out
    doc = json.loads((tmp_path / "out" / "summary.json").read_text())
    (case,) = doc["cases"]
    assert case["status"] == "passed", case["message"]
    assert status == 0 and "1 cases: 1 passed" in out
    f = case["figures"]
    assert 0.0 < f["horizontal_rms"] < 10.0 and math.isfinite(f["nees_pos_mean"])
    assert f["outage_count"] == 1
