"""plot: every PNG is written, is a real non-blank image, and nothing half-written is left."""
import argparse
import math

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


@pytest.fixture
def drawn(monkeypatch):
    """The figures plot writes, kept: {file name: matplotlib Figure} (rendered by _save)."""
    figures = {}
    save = plot._save

    def keep(fig, path):
        figures[path.name] = fig
        return save(fig, path)
    monkeypatch.setattr(plot, "_save", keep)
    return figures


def labelled(axis):
    """The visible, non-empty major tick labels of a matplotlib Axis inside its view limits
    (after a draw; a log locator also labels the decades beyond them, never drawn)."""
    lo, hi = sorted(axis.get_view_interval())
    return [t.get_text() for at, t in zip(axis.get_majorticklocs(), axis.get_majorticklabels())
            if lo <= at <= hi and t.get_visible() and t.get_text()]


def velocity_quality(files, shift=3.3):
    """The fixture's quality file with velocity innovations and every innovation's sqrt(S),
    its fixes `shift` s after the solution's first epoch."""
    quality = datafiles.read_table(files / "quality.csv")
    rng = np.random.default_rng(1)
    n = quality["time"].size
    quality["time"] = quality["time"] + shift
    quality["dof"] = np.full(n, 6.0)
    for a in ("vn", "ve", "vd"):
        quality[f"innov_{a}"] = rng.normal(0.0, 0.05, n)
    for a, s in (("n", 0.5), ("e", 0.5), ("d", 0.8), ("vn", 0.05), ("ve", 0.05), ("vd", 0.04)):
        quality[f"innov_std_{a}"] = s * (1.0 + 0.2 * np.sin(np.arange(n)))
    datafiles.write_table(files / "quality_v.csv", quality)
    return quality


@pytest.mark.slow
@pytest.mark.parametrize("with_truth", [True, False])
def test_every_axis_of_every_figure_has_tick_labels(files, drawn, with_truth):
    """Every panel of every figure shows numbers on both axes: the sigma panels' log axes
    whose data span less than a decade (pos_std_e constant, pos_std_n within one) and the
    upper panels of shared time axes included."""
    velocity_quality(files)
    sol = datafiles.read_table(files / "solution.csv")
    u = (sol["time"] - sol["time"][0]) / np.ptp(sol["time"])
    sol["pos_std_e"] = 0.7 + 0.5 * u                  # within a decade: no decade tick inside
    sol["vel_std_d"] = 0.05 * (1.0 + 0.02 * np.sin(20 * u))          # within 4 %
    sol["pitch_std"] = 0.3 + 0.2 * u ** 2
    datafiles.write_table(files / "narrow.csv", sol, {"time": "%.6f", "lat": "%.11f",
                                                      "lon": "%.11f"})
    written = plot.plot_files(files / "narrow.csv", files / "ticks",
                              truth_csv=files / "truth.csv" if with_truth else None,
                              gnss_csv=files / "gnss.csv", quality_csv=files / "quality_v.csv")
    assert len(written) == 6 and sorted(drawn) == sorted(p.name for p in written)
    for name, fig in drawn.items():
        for k, ax in enumerate(fig.axes):
            for which, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
                assert len(labelled(axis)) >= 2, (name, k, which, labelled(axis))


def test_innovations_draw_velocity_with_sqrt_s_bands_on_the_solution_time_origin(files,
                                                                               drawn):
    """Six innovation panels (north/east/down position, then velocity) each with its +-sqrt(S)
    band (the file's innov_std_*, extremes kept), the NIS panel last; every time axis of every
    figure has the one origin, the solution's first epoch, named in the label."""
    from matplotlib.collections import PolyCollection

    quality = velocity_quality(files)
    plot.plot_files(files / "solution.csv", files / "origin", truth_csv=files / "truth.csv",
                    quality_csv=files / "quality_v.csv")
    t0 = float(datafiles.read_table(files / "solution.csv")["time"][0])
    axes = drawn["innovations.png"].axes
    assert len(axes) == 7
    for ax, a in zip(axes, ("n", "e", "d", "vn", "ve", "vd")):
        bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
        assert len(bands) == 1
        y = np.concatenate([p.vertices[:, 1] for p in bands[0].get_paths()])
        assert y.max() == pytest.approx(quality[f"innov_std_{a}"].max(), rel=1e-9)
        assert y.min() == pytest.approx(-quality[f"innov_std_{a}"].max(), rel=1e-9)
        x = ax.lines[0].get_xdata()
        accepted = quality["accepted"] > 0.5
        assert x[0] == pytest.approx(quality["time"][accepted][0] - t0, abs=1e-9)
    assert "velocity" in axes[3].get_title(loc="left")
    label = f"time − {t0:.3f} s (s)"
    for name in ("innovations.png", "position_error.png", "velocity_error.png",
                 "attitude_error.png", "biases.png"):
        labels = {ax.get_xlabel() for ax in drawn[name].axes} - {""}
        assert labels == {label}, name


def test_log_ticks_label_a_sigma_that_hardly_changes():
    """A log axis over less than a decade still gets numbered ticks: evenly spaced for a
    sigma within 5 %, 1-2-5 steps over a decade and a half, decades over more."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    for values, at_least in ((np.linspace(0.70, 0.73, 50), 3), (np.geomspace(0.3, 9.0, 50), 3),
                             (np.geomspace(1e-3, 10.0, 50), 4), (np.full(50, 2.0), 3)):
        fig = Figure()
        FigureCanvasAgg(fig)
        ax = fig.subplots()
        ax.semilogy(np.arange(50), values)
        plot._plain_log_ticks(ax, values)
        fig.canvas.draw()
        lo, hi = ax.get_ylim()
        shown = [float(t.get_text()) for t in ax.get_yticklabels() if t.get_text()
                 and lo <= t.get_position()[1] <= hi]
        assert len(shown) >= at_least, (values[0], values[-1], shown)


@pytest.mark.slow
def test_run_writes_each_innovations_predicted_sigma_last(tmp_path):
    """NAME.gnss.csv ends with innov_std_n..vd, sqrt(diag S) of each fix's innovation: after
    the columns it had (their order kept), finite and positive wherever the innovation is,
    and on a consistent simulated run the share of accepted innovations within +-sqrt(S) is
    the Gaussian 68.3 % within 3 binomial sigmas (0.683 +- 3 sqrt(0.683 * 0.317 / N))."""
    from ins_gnss.cli import main

    assert main(["simulate", "-o", str(tmp_path), "--duration", "90", "--seed", "5", "-q"]) == 0
    assert main(["run", str(tmp_path / "imu.csv"), str(tmp_path / "gnss.csv"), "-c",
                 str(tmp_path / "config.toml"), "-o", str(tmp_path / "sol.csv"), "-q"]) == 0
    header = (tmp_path / "sol.gnss.csv").read_text().splitlines()[0].split(",")
    std = [f"innov_std_{a}" for a in ("n", "e", "d", "vn", "ve", "vd")]
    assert header[-6:] == std and header.index("weight") == len(header) - 7
    q = datafiles.read_table(tmp_path / "sol.gnss.csv")
    ok = q["accepted"] > 0.5
    within = []
    for a in ("n", "e", "d", "vn", "ve", "vd"):
        z, s = q[f"innov_{a}"], q[f"innov_std_{a}"]
        assert np.array_equal(np.isfinite(z), np.isfinite(s)) and np.all(s[np.isfinite(s)] > 0)
        within.append(np.abs(z[ok]) <= s[ok])
    within = np.concatenate(within)
    bound = 3.0 * math.sqrt(0.683 * 0.317 / within.size)
    assert abs(within.mean() - 0.683) < bound, (within.mean(), within.size)
