"""GNSS that ends before the IMU: `run` names the unaided tail (its length and what
the horizontal sigma grows to) in a note line, and `evaluate --gnss` counts it as an outage."""
import json

import numpy as np
import pytest

from ins_gnss import cli, datafiles, simulate
from ins_gnss import evaluate as ev
from ins_gnss.outages import outages_from_gnss, unaided_tail

TAIL = 150.0          # s without fixes at the end of the log


@pytest.fixture(scope="module")
def short_gnss(tmp_path_factory):
    """A 300 s car drive whose gnss.csv ends TAIL s before the IMU (gnss_full.csv: all of it)."""
    folder = tmp_path_factory.mktemp("tail")
    simulate.write_scenario(simulate.simulate("car", duration=300.0, seed=6), folder)
    gnss = datafiles.read_table(folder / "gnss.csv")
    end = datafiles.read_table(folder / "imu.csv", ("time",))["time"][-1]
    keep = gnss["time"] <= end - TAIL
    (folder / "gnss.csv").rename(folder / "gnss_full.csv")
    datafiles.write_table(folder / "gnss.csv", {k: v[keep] for k, v in gnss.items()},
                   {"time": "%.6f", "lat": "%.12f", "lon": "%.12f"})
    return folder


def run(capsys, folder, gnss="gnss.csv", out="solution.csv", *extra):
    code = cli.main(["run", str(folder / "imu.csv"), str(folder / gnss), "-c",
                     str(folder / "config.toml"), "-o", str(folder / out), *extra])
    return code, capsys.readouterr().err.strip()


def test_run_names_the_unaided_tail_and_the_sigma_it_reaches(short_gnss, capsys):
    code, err = run(capsys, short_gnss)
    assert code == 0, err
    notes = [line for line in err.splitlines() if "unaided" in line]
    assert len(notes) == 1 and notes[0].startswith("ins-gnss: note: "), err
    note = notes[0]
    assert str(short_gnss / "gnss.csv") in note and "before the IMU log" in note, note
    solution = datafiles.read_table(short_gnss / "solution.csv")
    last_fix = datafiles.read_table(short_gnss / "gnss.csv", ("time",))["time"][-1]
    length = solution["time"][-1] - last_fix
    assert abs(length - TAIL) < 1.5 and f"the last {length:.1f} s are unaided" in note, note
    sigma = np.hypot(solution["pos_std_n"], solution["pos_std_e"])
    at_fix = sigma[np.searchsorted(solution["time"], last_fix)]
    assert f"grows from {at_fix:.3g} m to {sigma[-1]:.3g} m" in note, note
    assert sigma[-1] > 3.0 * at_fix


def test_run_with_fixes_to_the_end_says_nothing_of_a_tail(short_gnss, capsys):
    code, err = run(capsys, short_gnss, "gnss_full.csv", "full.csv")
    assert code == 0 and "unaided" not in err, err


def test_evaluate_counts_the_unaided_tail_as_an_outage(short_gnss, capsys):
    code, err = run(capsys, short_gnss, "gnss.csv", "for_evaluate.csv", "-q")
    assert code == 0, err
    args = ["evaluate", str(short_gnss / "for_evaluate.csv"), str(short_gnss / "truth.csv"),
            "--gnss", str(short_gnss / "gnss.csv")]
    assert cli.main(args) == 0
    text = capsys.readouterr().out
    assert "GNSS outages: 1," in text, text
    assert cli.main(args + ["--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    (row,) = figures["outages"]
    solution_end = datafiles.read_table(short_gnss / "for_evaluate.csv", ("time",))["time"][-1]
    assert row["end"] == pytest.approx(solution_end) and abs(row["duration"] - TAIL) < 1.5
    assert figures["outage_horizontal_max"] == figures["horizontal_max"]   # the tail's drift


def test_tail_rule():
    fixes = 100.0 + np.arange(50.0)                        # 1 Hz, last fix at 149
    assert unaided_tail(fixes, 151.0) is None               # 2 s: within 3 intervals
    assert unaided_tail(fixes, 160.0) == (149.0, 160.0)
    assert unaided_tail(fixes, 120.0) is None               # fixes after the end: none
    gapped = np.concatenate((fixes[:10], fixes[20:]))
    assert outages_from_gnss(gapped, end_time=170.0) == [(109.0, 120.0),
                                                         (149.0, np.nextafter(170.0, 171.0))]
    assert outages_from_gnss(gapped) == ev.outages_from_gnss(gapped) == [(109.0, 120.0)]


def test_a_few_seconds_at_the_end_are_no_note(short_gnss):
    """rtklibexplorer_drive's fixes end 2.9 s before its IMU (4 Hz): an outage for evaluate,
    too short for a note from run."""
    from ins_gnss.outages import UnaidedTail
    fixes = 100.0 + 0.25 * np.arange(400)                  # to 199.75 s
    watch = UnaidedTail(lambda block: None, fixes)
    for lo, hi in ((15000, 19000), (19000, 20265)):      # rows every 10 ms to 202.65 s
        t = 0.01 * np.arange(lo + 1, hi + 1)
        watch({"time": t, "pos_std_n": np.ones(t.size), "pos_std_e": np.ones(t.size)})
    assert unaided_tail(fixes, watch.end[0]) is not None and watch.describe("g.csv") is None
    watch({"time": np.array([215.0]), "pos_std_n": [3.0], "pos_std_e": [4.0]})
    assert "the last 15.2 s are unaided" in watch.describe("g.csv")
    assert "grows from 1.41 m to 5 m" in watch.describe("g.csv")
