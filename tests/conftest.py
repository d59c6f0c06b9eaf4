import numpy as np
import pytest

from ins_gnss import frames


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


@pytest.fixture
def frame():
    return frames.TangentialFrame(35.0, 139.0, 40.0)

# The tests that take over 1.5 s each on this 2-core machine (python -m pytest --durations=80),
# marked `slow`: `python -m pytest -n auto -m "not slow"` is the fast subset (README, Tests).
SLOW_TESTS = frozenset((
    "tests/test_allan.py::test_cli_prints_a_pasteable_imu_table_and_draws_the_plot",
    "tests/test_batch.py::test_dask_gives_the_same_figures_as_local",
    "tests/test_batch.py::test_dead_process_and_timeout_do_not_stop_the_others",
    "tests/test_batch.py::test_gate_end_to_end_with_fake_engines",
    "tests/test_batch.py::test_the_command_leaves_nothing_in_the_temporary_folder",
    "tests/test_batch.py::test_twenty_cases_statuses_and_figures",
    "tests/test_consistency.py::test_estimated_misalignment_states_are_consistent",
    "tests/test_consistency.py::test_monte_carlo_attitude_nees_of_the_consumer_robot",
    "tests/test_consistency.py::test_monte_carlo_nees_catches_mis_scaled_noise",
    "tests/test_consistency.py::test_monte_carlo_nees_fails_when_the_model_ignores_them",
    "tests/test_consistency.py::test_monte_carlo_nees_inside_chi_square_bounds",
    "tests/test_consistency.py::test_monte_carlo_nees_over_three_bias_correlation_times",
    "tests/test_consistency.py::test_monte_carlo_nees_with_correlated_gnss_and_misalignment",
    "tests/test_consistency.py::test_monte_carlo_nees_with_gnss_velocity_latency",
    "tests/test_consistency.py::test_monte_carlo_nees_with_gyro_vibration_noise",
    "tests/test_consistency.py::test_monte_carlo_nees_with_scale_factor_states",
    "tests/test_faults.py::test_a_permanent_step_is_followed_after_the_recovery_time",
    "tests/test_faults.py::test_a_sixty_second_fault_is_coasted_through",
    "tests/test_faults.py::test_gnss_outside_the_imu_span_is_skipped",
    "tests/test_faults.py::test_imu_mounting_rotation",
    "tests/test_faults.py::test_ten_hour_log_keeps_the_covariance_positive_definite_and_honest",
    "tests/test_faults.py::test_without_gating_the_spikes_do_harm",
    "tests/test_input_sources.py::test_run_reads_a_process_substitution_and_stdin",
    "tests/test_navigation.py::test_covariance_interval_does_not_change_accuracy",
    "tests/test_navigation.py::test_imu_forms_give_the_same_solution",
    "tests/test_navigation.py::test_mems_ten_minutes_consistent",
    "tests/test_navigation.py::test_mems_without_gnss_velocity_is_consistent_too",
    "tests/test_navkernels.py::test_kernels_clean_under_address_and_undefined_behaviour_sanitizers",
    "tests/test_output_safety.py::test_the_console_refuses_a_folder_in_a_subprocess",
    "tests/test_plausibility.py::test_real_logs_pass_with_margin",
    "tests/test_plausibility.py::test_run_notes_a_velocity_latency_the_config_misses",
    "tests/test_plot.py::test_all_figures_with_truth_gnss_and_quality",
    "tests/test_real_data.py::test_rtklib_drift_in_withheld_windows",
    "tests/test_real_data.py::test_rtklib_follows_the_rtk_fixes",
    "tests/test_real_data.py::test_rtklib_source_outages_meet_the_honest_sigma_criterion",
    "tests/test_regression_gate.py::test_regression_gate_passes_against_the_committed_baseline",
    "tests/test_robust_estimation.py::test_a_correctly_tuned_run_keeps_its_scales_near_one",
    "tests/test_robust_estimation.py::test_optimistic_receiver_sigma_keeps_the_track_and_learns_the_scale",
    "tests/test_self_alignment.py::test_car_log_aligns_itself",
    "tests/test_self_alignment.py::test_real_parked_car_aligns_itself",
    "tests/test_smoother.py::test_ctrl_c_during_a_smoothed_run_leaves_nothing",
    "tests/test_smoother.py::test_evaluate_and_plot_compare_forward_and_smoothed",
    "tests/test_smoother.py::test_vehicle_aids_and_the_odometer_are_smoothed",
    "tests/test_streaming.py::test_misalignment_estimates_move_towards_the_truth",
    "tests/test_streaming.py::test_reading_never_changes_the_result",
))


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: over 1.5 s each (the full suite runs them; "
                                       "-m \"not slow\" leaves them out)")


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.nodeid.split("[")[0] in SLOW_TESTS or item.get_closest_marker("slow"):
            item.add_marker(pytest.mark.slow)
