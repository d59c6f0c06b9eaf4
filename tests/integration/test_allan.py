"""`ins-gnss allan`: noise figures of a simulated stationary log come back within 10 %."""
import subprocess
import sys

import numpy as np
import pytest

from ins_gnss import allan, datafiles, simulate
from ins_gnss.config import parse_config, tomllib

pytest.importorskip("allantools")

TRUE = dict(gyro_arw=0.3, accel_vrw=0.1, gyro_bias_instability=3.0, accel_bias_instability=0.2,
            bias_corr_time=100.0)
RATE, DURATION = 2.0, 100000.0       # Hz, s: 1000 correlation times


@pytest.fixture(scope="module")
def stationary_log(tmp_path_factory):
    """A stationary IMU log with the simulator's own error model (simulate.apply_imu_errors,
    the MEMS grade with tau = 100 s) on the exact increments of rest (specific force -g up,
    the Earth rate), 100000 s at 2 Hz: the bias needs a log of hundreds of correlation times,
    and simulate.simulate's truth path (0.02 s collocation steps) would take minutes for it."""
    errors = simulate.ImuErrorModel.preset("mems", bias_corr_time=TRUE["bias_corr_time"])
    rngs = dict(zip(simulate.SEED_STREAMS, (np.random.default_rng(s) for s in
                                            np.random.SeedSequence(5).spawn(9))))
    n, dt = int(DURATION * RATE), 1.0 / RATE
    omega_ie_b = np.array([6.0e-5, 0.0, -4.2e-5])          # rad/s, 35 deg latitude, level
    f_b = np.array([0.0, 0.0, -9.797])                      # m/s^2
    dtheta, dv, _, _ = simulate.apply_imu_errors(np.tile(omega_ie_b * dt, (n, 1)),
                                                 np.tile(f_b * dt, (n, 1)), dt,
                                                 errors.realize(rngs["imu_constants"]), rngs)
    path = tmp_path_factory.mktemp("still") / "imu.csv"
    cols = dict(zip(datafiles.IMU_INCREMENT_COLUMNS, [dt * np.arange(1, n + 1)]
                    + [dtheta[:, k] for k in range(3)] + [dv[:, k] for k in range(3)]))
    datafiles.write_table(path, cols, {c: "%.15e" for c in cols})
    return path


def test_figures_of_a_simulated_stationary_log(stationary_log):
    result = allan.analyse(datafiles.read_imu(stationary_log))
    for key, value in TRUE.items():
        assert result.table[key] == pytest.approx(value, rel=0.10), (key, result.table)
    assert result.bias_seen


def test_cli_prints_a_pasteable_imu_table_and_draws_the_plot(stationary_log, tmp_path):
    out = subprocess.run([sys.executable, "-m", "ins_gnss.cli", "allan", str(stationary_log),
                          "-o", str(tmp_path / "plot")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    doc = tomllib.loads(out.stdout)
    assert set(doc) == {"imu"} and set(doc["imu"]) == set(TRUE)
    config = parse_config(doc, "allan output")
    assert config.imu.bias_corr_time == pytest.approx(TRUE["bias_corr_time"], rel=0.1)
    assert (tmp_path / "plot" / "allan.png").stat().st_size > 10000


def test_model_allan_variance_limits():
    """White noise: N^2 / tau; a Gauss-Markov bias: (2 s^2 T / tau) (1 - ...) -> s^2 tau / T
    for tau << T (a random walk of PSD 2 s^2 / T has AVAR q tau / 3) and 2 s^2 T / tau for
    tau >> T."""
    assert allan.model_avar(4.0, 0.5, 0.0, 1.0) == pytest.approx(0.25 / 4.0)
    s, T = 2.0, 1000.0
    assert allan.model_avar(1e-2, 0.0, s, T) == pytest.approx(2 * s ** 2 / T * 1e-2 / 3, rel=1e-3)
    assert allan.model_avar(1e6, 0.0, s, T) == pytest.approx(2 * s ** 2 * T / 1e6, rel=1e-2)


@pytest.mark.parametrize("args, message", [(["--segment", "5:1"], "--segment"),
                                           (["--segment", "1e9:2e9"], "outside the log")])
def test_bad_segments_exit_2_with_one_line(stationary_log, args, message):
    out = subprocess.run([sys.executable, "-m", "ins_gnss.cli", "allan", str(stationary_log)]
                         + args, capture_output=True, text=True)
    assert out.returncode == 2 and message in out.stderr and len(out.stderr.splitlines()) == 1
