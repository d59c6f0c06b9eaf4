"""ins-gnss report: one self-contained HTML page; its traces, the decimation that bounds them
while the summary uses every row, the truth panels only with --truth, and bad input (exit 2)."""
import re
import sys

import numpy as np
import pytest

pytest.importorskip("plotly")

from ins_gnss import cli, datafiles  # noqa: E402
from ins_gnss import evaluate as ev  # noqa: E402
from ins_gnss import report  # noqa: E402
from ins_gnss import report_panels as rp  # noqa: E402
from support.report_run import OUTLIER_ROWS, simulated_run  # noqa: E402
from support.scenarios import offset, straight_track, with_sigma  # noqa: E402


@pytest.fixture(scope="module")
def run_files(tmp_path_factory):
    return simulated_run(tmp_path_factory.mktemp("report_run"))


def trace_names(fig):
    return [t.name for t in fig.data]


def test_full_report_is_self_contained_with_every_panel(run_files, tmp_path):
    out = tmp_path / "report.html"
    r = report.write_report(run_files["solution"], out, truth_csv=run_files["truth"],
                            gnss_csv=run_files["gnss"], quality_csv=run_files["quality"],
                            forward_csv=run_files["forward"])
    text = out.read_text(encoding="utf-8")
    assert r.size == out.stat().st_size
    # plotly.js inline, no script or stylesheet from the network
    assert not re.search(r"<script[^>]*\bsrc=", text)
    assert not re.search(r"<link[^>]*\bhref=[\"']?https?:", text)
    from plotly.offline import get_plotlyjs
    assert get_plotlyjs()[:2000] in text
    assert text.count("Plotly.newPlot(") == 2 and 'id="map"' in text and 'id="panels"' in text
    names = trace_names(r.figures["map"])
    quality = datafiles.read_table(run_files["quality"], ("time", "accepted"))
    rejected = int(np.sum(quality["accepted"] < 0.5))
    assert rejected == len(OUTLIER_ROWS)
    assert f"rejected fixes ({rejected})" in names
    assert "recoveries (0)" in names
    assert any(n.startswith("GNSS outages (1, ") for n in names)
    assert {"truth", "forward", "start"} <= set(names)
    assert all(t.type == "scattermap" for t in r.figures["map"].data)
    assert r.figures["map"].layout.map.style == "open-street-map"
    titles = r.panel_titles
    for expected in ("position 1σ", "velocity 1σ", "attitude 1σ", "north position error",
                     "yaw error", "GNSS position innovations", "GNSS velocity innovations",
                     "gyro bias", "accelerometer bias"):
        assert any(t.startswith(expected) for t in titles), expected
    has_s = report.sqrt_s(datafiles.read_table(run_files["quality"], ("time",)), "n") is not None
    assert all(("with ±√S" if has_s else "S is not in the file") in t
               for t in titles if "innovations" in t)
    assert len([a for a in r.figures["panels"].layout if a.startswith("yaxis")]) == len(titles)
    summary = dict((row[0], row[1:]) for row in r.summary)
    accepted = quality["time"].size - rejected
    assert summary["fixes accepted / rejected"][0].startswith(f"{accepted:,} / {rejected:,}")
    assert "horizontal position error: RMS / max" in summary
    assert len(summary["horizontal position error: RMS / max"]) == 2      # smoothed, forward
    assert "<th>forward</th>" in text


def test_truth_panels_and_rms_only_with_a_truth(run_files, tmp_path):
    r = report.write_report(run_files["solution"], tmp_path / "r.html",
                            quality_csv=run_files["quality"])
    assert not any("error" in t for t in r.panel_titles)
    assert not any("RMS" in row[0] for row in r.summary)
    assert "solution − truth" not in (tmp_path / "r.html").read_text(encoding="utf-8")
    # the outages come from the fix times of the innovation file without --gnss
    assert any(n.startswith("GNSS outages (1, ") for n in trace_names(r.figures["map"]))
    with_truth = report.write_report(run_files["solution"], tmp_path / "t.html",
                                     truth_csv=run_files["truth"])
    assert sum("error" in t for t in with_truth.panel_titles) == 9


@pytest.mark.parametrize("columns", ["S", "innov_std", None])
def test_innovation_covariance_columns_draw_sqrt_s(run_files, tmp_path, columns):
    """S_* (variances) or innov_std_* (sqrt S): +-sqrt(S) drawn; neither: the titles say so."""
    quality = datafiles.read_table(run_files["quality"], ("time",))
    quality = {k: v for k, v in quality.items() if not k.startswith(("innov_std_", "S_"))}
    for a in ("n", "e", "d", "vn", "ve", "vd") if columns else ():
        root = 2.0 if a in "ned" else 0.1
        quality[f"{columns}_{a}"] = np.full(quality["time"].size,
                                            root ** 2 if columns == "S" else root)
    quality["recovery"][5] = 1.0
    path = tmp_path / "copy.gnss.csv"
    datafiles.write_table(path, quality)
    r = report.write_report(run_files["solution"], tmp_path / "r.html", quality_csv=path)
    titles = [t for t in r.panel_titles if "innovations" in t]
    roots = [t for t in r.figures["panels"].data if (t.name or "").startswith("±√S")]
    assert len(titles) == 2
    if columns:
        assert all("with ±√S" in t for t in titles)
        assert len(roots) == 6
        assert np.allclose(np.asarray(roots[0].y, float), 2.0)
        assert np.allclose(np.asarray(roots[3].y, float), 0.1)
    else:
        assert all("S is not in the file" in t for t in titles) and roots == []
    assert "recoveries (1)" in trace_names(r.figures["map"])


def long_solution(rows=120_000, rate=200.0):
    """A straight-track solution of `rows` epochs with one error spike and one sigma spike
    (single samples), and its truth."""
    truth = straight_track(duration=(rows - 1) / rate, rate=rate)
    n = truth["time"].size
    dn = 0.2 * np.sin(np.arange(n) / 500.0)
    dn[n // 3] = 9.0                                  # one epoch far out
    sol = with_sigma(offset(truth, dn=dn))
    sol["pos_std_n"] = np.full(n, 0.5)
    sol["pos_std_n"][2 * n // 3] = 40.0               # one epoch's sigma
    return sol, truth


def test_decimation_bounds_traces_while_the_summary_uses_every_row():
    sol, truth = long_solution()
    data = report.Inputs(solution=sol, truth=truth, names={"solution": "s", "truth": "t"})
    figures, titles, summary = report.build_figures(data, points=600, map_points=500)
    for trace in figures["panels"].data:
        assert len(trace.x) <= 602
    for trace in figures["map"].data:
        assert trace.lat is None or len(trace.lat) <= 502
    rows = dict((row[0], row[1]) for row in summary)
    assert rows["epochs"] == f"{sol['time'].size:,}"
    al = ev.align(sol, truth)
    rms = np.sqrt(np.mean(al.mag["horizontal"] ** 2))
    assert rows["horizontal position error: RMS / max"] == (
        f"{rms:.4g} / {np.max(al.mag['horizontal']):.4g} m")
    assert rows["horizontal position error: RMS / max"].endswith("/ 9 m")
    sigma_h = np.hypot(sol["pos_std_n"], sol["pos_std_e"])
    assert rows["horizontal 1σ: median / max / last"] == (
        f"{np.median(sigma_h):.3g} / {np.max(sigma_h):.3g} / {sigma_h[-1]:.3g} m")
    # the single-epoch spikes survive the decimation of the curves drawn
    north = next(t for t in figures["panels"].data if t.name == "error")
    assert np.max(np.asarray(north.y, float)) == pytest.approx(9.0, abs=1e-3)
    sigma = next(t for t in figures["panels"].data if t.name == "north")
    assert np.max(np.asarray(sigma.y, float)) == pytest.approx(40.0)
    assert any(t.startswith("north position error (m), solution − truth: rms") for t in titles)


def test_decimate_keeps_extremes_and_bounds_the_count():
    rng = np.random.default_rng(1)
    y = rng.normal(size=100_001)
    z = rng.normal(size=100_001)
    k = rp.decimate(y, z, points=1000)
    assert k.size <= 1002 and np.all(np.diff(k) > 0)
    assert {0, 100_000, int(np.argmax(y)), int(np.argmin(y)), int(np.argmax(z))} <= set(k.tolist())
    assert rp.decimate(y[:50], points=1000).size == 50


def run_cli(capsys, *argv):
    code = cli.main(["report", *map(str, argv)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err.strip()


def test_command_writes_the_page_and_prints_its_path(run_files, tmp_path, capsys):
    out = tmp_path / "page.html"
    code, stdout, err = run_cli(capsys, run_files["solution"], "--gnss", run_files["gnss"],
                                "-o", out)
    assert code == 0 and str(out) in stdout and err == ""
    assert out.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["page.html"]     # no temporary left


@pytest.mark.parametrize("case", ["missing", "quality_without_columns", "overwrite_input",
                                  "bad_outages", "truth_elsewhere", "max_points"])
def test_bad_input_exits_2_with_one_line(run_files, tmp_path, capsys, case):
    out = tmp_path / "r.html"
    sol = run_files["solution"]
    argv, must = {
        "missing": ([tmp_path / "nope.csv", "-o", out], "nope.csv"),
        "quality_without_columns": ([sol, "--quality", run_files["gnss"], "-o", out],
                                    "gnss.csv"),
        "overwrite_input": ([sol, "--truth", run_files["truth"], "-o", run_files["truth"]],
                            "overwrite"),
        "bad_outages": ([sol, "--outages", "5:1", "-o", out], "--outages"),
        "truth_elsewhere": ([sol, "--truth", tmp_path / "far.csv", "-o", out], "far.csv"),
        "max_points": ([sol, "--max-points", "5", "-o", out], "--max-points"),
    }[case]
    if case == "truth_elsewhere":
        far = straight_track(duration=10.0, t0=100.0)
        datafiles.write_table(tmp_path / "far.csv", far)
    before = run_files["truth"].read_bytes()
    code, _, err = run_cli(capsys, *argv)
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("ins-gnss: error: ") and must in err
    assert "Traceback" not in err
    assert not out.exists()
    assert run_files["truth"].read_bytes() == before


def test_missing_plotly_names_the_extra(run_files, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "plotly", None)           # import plotly -> ImportError
    code, _, err = run_cli(capsys, run_files["solution"], "-o", tmp_path / "r.html")
    assert code == 2 and len(err.splitlines()) == 1
    assert 'ins_gnss[report]' in err and "plotly" in err


def test_chunked_truth_errors_equal_one_alignment_with_gaps_and_partial_cover(monkeypatch):
    sol, truth = long_solution(rows=30_000)
    keep = np.ones(truth["time"].size, bool)
    keep[:4000] = False                                 # the truth starts later
    keep[12_000:12_500] = False                         # and has a 2.5 s gap
    keep[-3000:] = False                                # and ends earlier
    truth = {k: v[keep] for k, v in truth.items()}
    truth["yaw"] = np.mod(truth["yaw"] + np.linspace(0.0, 1000.0, truth["yaw"].size), 360.0)
    monkeypatch.setattr(report, "ALIGN_CHUNK", 7000)
    errors = report.truth_errors(sol, truth)
    al = ev.align(sol, truth)
    assert errors.epochs == al.time.size
    for name in ("pos_n", "vel_e", "yaw", "horizontal", "att_angle"):
        e = al.mag[name] if name in al.mag else al.err[name]
        assert errors.rms[name] == pytest.approx(np.sqrt(np.mean(e ** 2)), rel=1e-9)
        assert errors.peak[name] == pytest.approx(np.max(np.abs(e)), rel=1e-9)


@pytest.mark.parametrize("low, high", [(0.42, 0.59), (0.1, 1000.0), (0.3, 0.8), (0.3, 30.0)])
def test_colour_bar_ticks_lie_inside_the_sigma_range(low, high):
    where, text = rp._log_ticks(np.log10(low), np.log10(high))
    values = [float(t) for t in text]
    assert 3 <= len(values) <= 7
    assert all(low * (1 - 1e-9) <= v <= high * (1 + 1e-9) for v in values)
    assert np.allclose(where, np.log10(values))


def test_a_plotly_without_map_traces_is_named(run_files, tmp_path, capsys, monkeypatch):
    import types

    import plotly

    monkeypatch.setattr(plotly, "graph_objects", types.SimpleNamespace(), raising=False)
    monkeypatch.setattr(plotly, "__version__", "5.23.0")
    code, _, err = run_cli(capsys, run_files["solution"], "-o", tmp_path / "r.html")
    assert code == 2 and len(err.splitlines()) == 1 and "plotly 5.24 or later" in err
    assert not (tmp_path / "r.html").exists()
