import numpy as np
import pytest

from ins_gnss import frames


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


@pytest.fixture
def frame():
    return frames.TangentialFrame(35.0, 139.0, 40.0)

# Tests that take over 1.5 s each on this 2-core machine (python -m pytest --durations=80; over
# ~4 s when others share the cores) carry the `slow` marker (@pytest.mark.slow on the test itself): `python -m pytest -n auto
# -m "not slow"` is the fast subset (README, "Start here"). The command-line tests whose content
# is left to the CLI's own owners are marked here by node id instead.
SLOW_TESTS = frozenset((
    "tests/integration/test_allan.py::test_cli_prints_a_pasteable_imu_table_and_draws_the_plot",
    "tests/integration/test_allan.py::test_bad_segments_exit_2_with_one_line",
    "tests/integration/test_batch.py::test_dask_gives_the_same_figures_as_local",
    "tests/integration/test_batch.py::test_dead_process_and_timeout_do_not_stop_the_others",
    "tests/integration/test_batch.py::test_gate_end_to_end_with_fake_engines",
    "tests/integration/test_batch.py::test_real_engine_on_a_short_simulated_case",
    "tests/integration/test_batch.py::test_the_command_leaves_nothing_in_the_temporary_folder",
    "tests/integration/test_batch.py::test_twenty_cases_statuses_and_figures",
    "tests/integration/test_batch.py::test_unreachable_scheduler_is_bad_input",
    "tests/integration/test_cli_bad_input.py::test_console_entry_point_in_a_subprocess",
    "tests/integration/test_cli_tools.py::test_python_dash_m_and_the_kernel_switch",
    "tests/integration/test_input_sources.py::test_a_pipe_the_run_needs_twice_is_refused_by_name",
    "tests/integration/test_input_sources.py::test_run_reads_a_process_substitution_and_stdin",
    "tests/integration/test_input_sources.py::test_stdin_for_two_inputs_is_refused",
    "tests/integration/test_output_safety.py::test_the_console_refuses_a_folder_in_a_subprocess",
))


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: over 1.5 s each (the full suite runs them; "
                                       "-m \"not slow\" leaves them out)")


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    ids = {item.nodeid.split("[")[0] for item in items}
    files = {i.split("::")[0] for i in ids}
    stale = sorted(i for i in SLOW_TESTS if i.split("::")[0] in files and i not in ids)
    if stale:                     # a renamed or moved test would silently lose its marker
        raise pytest.UsageError("tests/conftest.py SLOW_TESTS names no collected test: "
                                + ", ".join(stale))
    for item in items:
        if item.nodeid.split("[")[0] in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)
