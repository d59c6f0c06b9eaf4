"""The public face: `import ins_gnss` exposes the nine names of docs/api.md, lazily, each with a
numpydoc docstring that has Parameters and Returns sections."""
import inspect
import re
import subprocess
import sys
import types

import pytest

import ins_gnss

PUBLIC = ("Navigator", "InitialState", "GnssObservation", "load_config", "read_imu",
          "read_gnss", "run_files", "evaluate", "simulate")


def documented(name):
    """The object whose docstring documents ins_gnss.<name>: for the callable modules
    evaluate and simulate, the function they call."""
    obj = getattr(ins_gnss, name)
    return getattr(obj, name) if isinstance(obj, types.ModuleType) else obj


@pytest.mark.parametrize("name", PUBLIC)
def test_the_name_is_exposed_and_callable(name):
    obj = getattr(ins_gnss, name)
    assert callable(obj)
    assert name in ins_gnss.__all__ and name in dir(ins_gnss)
    exec(f"from ins_gnss import {name}", {})


@pytest.mark.parametrize("name", PUBLIC)
def test_the_docstring_has_parameters_and_returns(name):
    doc = inspect.getdoc(documented(name)) or ""
    for section in ("Parameters", "Returns"):
        assert re.search(rf"^{section}\n-{{{len(section)}}}$", doc, re.M), (name, section)


def test_evaluate_and_simulate_are_modules_callable_as_their_function(tmp_path):
    from ins_gnss import evaluate, simulate
    import ins_gnss.evaluate as ev
    assert evaluate is ev and hasattr(evaluate, "evaluate_files")
    assert inspect.signature(simulate) == inspect.signature(simulate.simulate)
    result = ins_gnss.simulate(duration=4.0, imu_rate=50.0, seed=1)
    paths = simulate.write_scenario(result, tmp_path)
    truth = evaluate.read_truth(paths["truth"])
    figures = ins_gnss.evaluate(dict(truth), truth)
    assert figures["epochs_scored"] == truth["time"].size
    assert figures["horizontal_rms"] == pytest.approx(0.0, abs=1e-6)


def test_import_ins_gnss_imports_none_of_them():
    code = ("import sys, ins_gnss; print(sorted(m for m in sys.modules "
            "if m.startswith('ins_gnss.') or m == 'numpy'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"
