"""The simulator's rooms; `ins_gnss.simulate` is their facade (simulate(), write_scenario and
every name the simulator had), and the place to import them from.

- data.py: SimulatedImu, SimulatedGnss, SimulatedOdometer: datafiles' data classes with the
  simulator's error-free values
- common.py: argument checks, the seed's random streams, the progress stepper
- truth.py: the truth path (Gauss-Legendre collocation), its kinematics, the exact increments,
  the antenna's states and TruthData
- imu_errors.py: the IMU error model (seed Eq. 15-16), its presets, its draw and application
- gnss_fixes.py: the GNSS fixes: white and time-correlated noise, sigmas, outages
- odometer.py: the odometer on a simulated run
- scenario_files.py: the scenario's files (imu.csv, gnss.csv, truth.csv, config.toml,
  odometer.csv) and their number formats
"""
