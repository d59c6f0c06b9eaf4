"""`evaluate` refuses a pair of files that cannot belong together: a truth whose
track lies far (median over 1 km) from the solution's, and SOLUTION and TRUTH given the wrong
way round. Exit 2, one line naming the files (and the median distance), nothing written;
--force evaluates anyway. Through the API: InputError with the same line."""
import json
import re

import pytest

from ins_gnss import cli, pipeline, simulate
from ins_gnss import evaluate as ev
from ins_gnss.errors import InputError


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A 60 s car run (solution.csv, truth.csv) and the truth of another drive 5.5 km north
    (other_truth.csv, the same times)."""
    folder = tmp_path_factory.mktemp("pair")
    simulate.write_scenario(simulate.simulate("car", duration=60.0, seed=8), folder)
    pipeline.run_files(folder / "imu.csv", folder / "gnss.csv", folder / "config.toml",
                       folder / "solution.csv", log=None)
    other = tmp_path_factory.mktemp("other")
    simulate.write_scenario(simulate.simulate("car", duration=60.0, seed=9,
                                              origin=(35.05, 139.0, 40.0)), other)
    (other / "truth.csv").rename(folder / "other_truth.csv")
    return folder


def evaluate(capsys, *args):
    code = cli.main(["evaluate", *map(str, args)])
    captured = capsys.readouterr()
    return code, captured.out, captured.err.strip()


def assert_refused(code, out, err, *names):
    assert code == 2 and out == "" and len(err.splitlines()) == 1, (code, out, err)
    assert "Traceback" not in err and "--force" in err, err
    for name in names:
        assert str(name) in err, err


def test_the_right_pair_is_evaluated(files, capsys):
    code, out, err = evaluate(capsys, files / "solution.csv", files / "truth.csv")
    assert code == 0 and "horizontal" in out, err


def test_a_truth_of_another_trajectory_is_refused_naming_the_median_distance(files, capsys):
    written = files / "figures.json"
    code, out, err = evaluate(capsys, files / "solution.csv", files / "other_truth.csv",
                              "-o", written)
    assert_refused(code, out, err, files / "solution.csv", files / "other_truth.csv")
    assert re.search(r"a median 5\.5\d* km", err) and "another trajectory" in err, err
    assert not written.exists()
    with pytest.raises(InputError, match=r"median 5\.5\d* km"):
        ev.evaluate_files(files / "solution.csv", files / "other_truth.csv")
    code, out, err = evaluate(capsys, files / "solution.csv", files / "other_truth.csv",
                              "--force", "--json")
    assert code == 0, err
    assert json.loads(out)["horizontal_rms"] > 5000.0


def test_swapped_arguments_are_refused(files, capsys):
    code, out, err = evaluate(capsys, files / "truth.csv", files / "solution.csv")
    assert_refused(code, out, err, files / "truth.csv", files / "solution.csv")
    assert "swapped" in err and "pos_std_n" in err, err
    with pytest.raises(InputError, match="swapped"):
        ev.evaluate_files(files / "truth.csv", files / "solution.csv")
    code, out, err = evaluate(capsys, files / "truth.csv", files / "solution.csv", "--force")
    assert code == 0, err                       # a reference of our own: --force allows it


def test_a_solution_against_itself_is_fine(files, capsys):
    """Both with sigma columns (a forward solution against a smoothed one): no refusal."""
    code, out, err = evaluate(capsys, files / "solution.csv", files / "solution.csv")
    assert code == 0, err
