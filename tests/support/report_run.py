"""A short simulated, smoothed run with an outage and gross fixes, for the report tests: the
files `ins-gnss run --smooth --forward-output` writes, the truth and the GNSS file."""
from ins_gnss import cli

OUTLIER_ROWS = (12, 40, 48)          # GNSS file lines (0 = header) moved 0.001 deg (111 m) north


def simulated_run(folder):
    """Simulate 60 s of the car profile (seed 3) with a 10 s GNSS outage from 25 s, move the
    fixes of OUTLIER_ROWS 111 m north (the filter rejects them), and run it smoothed. Returns
    {'solution', 'quality', 'forward', 'truth', 'gnss': path}."""
    assert cli.main(["simulate", "-o", str(folder), "--duration", "60", "--outage", "25:10",
                     "--seed", "3", "-q"]) == 0
    gnss = folder / "gnss.csv"
    lines = gnss.read_text().splitlines()
    for k in OUTLIER_ROWS:
        values = lines[k].split(",")
        values[1] = f"{float(values[1]) + 0.001:.10f}"
        lines[k] = ",".join(values)
    gnss.write_text("\n".join(lines) + "\n")
    assert cli.main(["run", str(folder / "imu.csv"), str(gnss), "-c", str(folder / "config.toml"),
                     "-o", str(folder / "smooth.csv"), "--smooth", "--forward-output",
                     str(folder / "forward.csv"), "-q", "--force"]) == 0
    return {"solution": folder / "smooth.csv", "quality": folder / "smooth.gnss.csv",
            "forward": folder / "forward.csv", "truth": folder / "truth.csv", "gnss": gnss}
