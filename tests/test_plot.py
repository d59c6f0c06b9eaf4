"""plot: every PNG is written, is a real non-blank image, and nothing half-written is left."""
import argparse

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from ins_gnss import io  # noqa: E402
from ins_gnss import plot  # noqa: E402
from ins_gnss.errors import InputError  # noqa: E402
from test_evaluate import offset, straight_track, with_sigma  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def files(tmp_path):
    truth = straight_track(duration=60.0, rate=10.0)
    n = truth["time"].size
    dph, mg = np.pi / 180 / 3600, 9.80665e-3
    for a in "xyz":
        truth[f"gyro_bias_{a}"] = np.full(n, 5.0 * dph)
        truth[f"accel_bias_{a}"] = np.full(n, 1.0 * mg)
    tau = np.clip(truth["time"] - truth["time"][0] - 20.0, 0.0, None) * (
        truth["time"] - truth["time"][0] < 35.0)
    sol = with_sigma(offset(truth, dn=0.05 * tau ** 2, de=-0.02 * tau ** 2))
    sol["pos_std_n"] = 0.3 + 0.06 * tau ** 2
    sol["yaw"] = np.mod(sol["yaw"] + 0.3, 360.0)
    for a in "xyz":
        sol[f"gyro_bias_{a}"] = truth[f"gyro_bias_{a}"] * (1 - np.exp(-np.arange(n) / 200))
        sol[f"gyro_bias_std_{a}"] = np.full(n, 2.0 * dph)
        sol[f"accel_bias_{a}"] = truth[f"accel_bias_{a}"] * 0.9
    fmt = {"lat": "%.11f", "lon": "%.11f"}
    io.write_table(tmp_path / "truth.csv", truth, fmt)
    io.write_table(tmp_path / "solution.csv", sol, fmt)
    fixes = truth["time"][::10]
    fixes = fixes[(fixes - fixes[0] <= 20.0) | (fixes - fixes[0] >= 35.0)]
    keep = np.isin(truth["time"], fixes)
    io.write_table(tmp_path / "gnss.csv", {k: truth[k][keep] for k in ("time", "lat", "lon",
                                                                        "height")}, fmt)
    rng = np.random.default_rng(0)
    quality = {"time": fixes, "accepted": (rng.random(fixes.size) > 0.1).astype(float),
               "nis": rng.chisquare(3, fixes.size)}
    for a in "ned":
        quality[f"innov_{a}"] = rng.normal(0.0, 0.5, fixes.size)
    io.write_table(tmp_path / "quality.csv", quality)
    return tmp_path


def assert_png(path):
    from matplotlib.image import imread

    assert path.read_bytes()[:8] == PNG_MAGIC
    img = imread(path)
    assert img.shape[0] > 500 and img.shape[1] > 700
    assert img[..., :3].std() > 0.05                           # not a blank canvas


def test_all_figures_with_truth_gnss_and_quality(files):
    out = files / "figures"
    written = plot.plot_files(files / "solution.csv", out, truth_csv=files / "truth.csv",
                              gnss_csv=files / "gnss.csv", quality_csv=files / "quality.csv")
    names = sorted(p.name for p in written)
    assert names == ["attitude_error.png", "biases.png", "innovations.png", "position_error.png",
                     "track.png", "velocity_error.png"]
    for p in written:
        assert_png(p)
    assert sorted(p.name for p in out.iterdir()) == names       # no temporary files left


def test_plot_command_without_truth_plots_sigma_only(files, capsys):
    parser = argparse.ArgumentParser(prog="ins-gnss")
    plot.add_subcommand(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["plot", str(files / "solution.csv"), "--outages", "400020:400035",
                              "-o", str(files / "cli")])
    assert args.func(args) == 0
    printed = capsys.readouterr().out.split()
    assert sorted(p.rsplit("/", 1)[-1] for p in printed) == [
        "attitude_error.png", "biases.png", "position_error.png", "track.png",
        "velocity_error.png"]                                  # no quality file: no innovations
    assert_png(files / "cli" / "position_error.png")
    args = parser.parse_args(["plot", str(files / "missing.csv"), "-o", str(files / "cli")])
    with pytest.raises(InputError, match="missing.csv: file not found"):
        args.func(args)
