"""plot: every PNG is written, is a real non-blank image, and nothing half-written is left."""
import argparse

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from ins_gnss import datafiles  # noqa: E402
from ins_gnss import plot  # noqa: E402
from ins_gnss.errors import InputError  # noqa: E402
from support.scenarios import offset, straight_track, with_sigma  # noqa: E402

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
    datafiles.write_table(tmp_path / "truth.csv", truth, fmt)
    datafiles.write_table(tmp_path / "solution.csv", sol, fmt)
    fixes = truth["time"][::10]
    fixes = fixes[(fixes - fixes[0] <= 20.0) | (fixes - fixes[0] >= 35.0)]
    keep = np.isin(truth["time"], fixes)
    datafiles.write_table(tmp_path / "gnss.csv", {k: truth[k][keep] for k in ("time", "lat", "lon",
                                                                        "height")}, fmt)
    rng = np.random.default_rng(0)
    quality = {"time": fixes, "accepted": (rng.random(fixes.size) > 0.1).astype(float),
               "nis": rng.chisquare(3, fixes.size)}
    for a in "ned":
        quality[f"innov_{a}"] = rng.normal(0.0, 0.5, fixes.size)
    datafiles.write_table(tmp_path / "quality.csv", quality)
    return tmp_path


def assert_png(path):
    from matplotlib.image import imread

    assert path.read_bytes()[:8] == PNG_MAGIC
    img = imread(path)
    assert img.shape[0] > 500 and img.shape[1] > 700
    assert img[..., :3].std() > 0.05                           # not a blank canvas


@pytest.mark.slow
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


@pytest.mark.slow
def test_plot_command_without_truth_plots_sigma_only(files, capsys):
    parser = argparse.ArgumentParser(prog="ins-gnss")
    from ins_gnss.cli import plot as command
    command.add_subcommand(parser.add_subparsers(dest="command"))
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


def test_decimate_keeps_every_extreme(rng=np.random.default_rng(3)):
    n = 1_000_003
    y = np.cumsum(rng.standard_normal(n))
    y[123_457] += 500.0                               # a one-sample spike
    z = rng.standard_normal(n)
    k = plot.decimate(y, points=4000)
    assert k.size <= 4002 and np.all(np.diff(k) > 0) and k[0] == 0 and k[-1] == n - 1
    assert 123_457 in k and y[k].max() == y.max() and y[k].min() == y.min()
    for part in np.array_split(np.arange(n), 7):      # extremes of any stretch survive
        inside = k[(k >= part[0]) & (k <= part[-1])]
        assert abs(y[inside].max() - y[part].max()) <= np.ptp(y) * 2e-3
    both = plot.decimate(y, z, points=4000)
    assert z[both].max() == z.max() and y[both].min() == y.min() and both.size <= 8002
    assert np.array_equal(plot.decimate(y[:100]), np.arange(100))
    with_nan = y[:10_000].copy()
    with_nan[:5000] = np.nan
    assert np.nanmax(with_nan[plot.decimate(with_nan, points=100)]) == np.nanmax(with_nan)


@pytest.mark.slow
def test_long_logs_are_drawn_decimated(files, monkeypatch):
    """No curve handed to matplotlib is longer than MAX_POINTS (+ the ends): a 200,000-epoch
    solution draws at most a few thousand points per curve."""
    from matplotlib.axes import Axes

    longest = []
    for name in ("plot", "semilogy", "fill_between"):
        original = getattr(Axes, name)

        def spy(self, *args, _original=original, **kwargs):
            longest.append(max((np.size(a) for a in args if np.ndim(a) == 1), default=0))
            return _original(self, *args, **kwargs)
        monkeypatch.setattr(Axes, name, spy)
    monkeypatch.setattr(plot, "MAX_POINTS", 1000)
    sol = datafiles.read_table(files / "solution.csv")
    n = 200_000
    t = np.linspace(sol["time"][0], sol["time"][-1], n)
    long = {k: np.interp(t, sol["time"], v) for k, v in sol.items()}
    datafiles.write_table(files / "long.csv", long, {"time": "%.6f", "lat": "%.11f", "lon": "%.11f"})
    plot.plot_files(files / "long.csv", files / "long", truth_csv=files / "truth.csv")
    assert max(longest) <= 2 * 1000 + 2


def test_innovations_gate_follows_each_fix_dof(files):
    """The line drawn is the navigator's gate (consistency.chi_square_quantile per fix dof),
    which is within 4 % of the tabulated chi-square quantiles (21.108 and 27.856 at 0.9999,
    12.592 for 6 dof at 0.95; Wilson-Hilferty is 3.5 % high at 3 dof, 0.9999)."""
    from ins_gnss.consistency import chi_square_quantile

    gate = plot.nis_gate([3, 6, 3], 0.9999)
    assert gate.tolist() == [chi_square_quantile(0.9999, d) for d in (3, 6, 3)]
    assert gate == pytest.approx([21.108, 27.856, 21.108], rel=0.04)
    assert plot.nis_gate([6], 0.95) == pytest.approx([12.592], rel=0.01)
    quality = datafiles.read_table(files / "quality.csv")
    quality["dof"] = np.where(np.arange(quality["time"].size) % 2, 6.0, 3.0)
    assert_png(plot.plot_innovations(quality, files / "mixed.png", gate_probability=0.999))
