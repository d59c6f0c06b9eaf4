"""The command layer (ins_gnss/cli/): every registered subcommand is in `ins-gnss --help`, a
subcommand module that fails at import is an error (not a missing subcommand), a missing
optional extra is exit status 2 with one line naming it, and `ins-gnss run` imports neither the
other subcommands nor any optional extra."""
import importlib.abc
import importlib.util
import json
import re
import subprocess
import sys

import pytest

from ins_gnss import cli, simulate

EXTRA_LIBRARIES = ("matplotlib", "allantools", "distributed", "dask", "rosbags", "pyubx2",
                   "pynmeagps")


def test_every_registered_subcommand_is_in_the_help():
    out = subprocess.run([sys.executable, "-m", "ins_gnss", "--help"], capture_output=True,
                         text=True, check=True).stdout
    choices = re.search(r"\{([a-z,]+)\}", out).group(1).split(",")
    assert choices == list(cli.SUBCOMMAND_MODULES)
    for name in cli.SUBCOMMAND_MODULES:
        assert re.search(rf"^    {name} +\S", out, re.M), name     # with its help line


def test_python_m_ins_gnss_cli_is_the_command():
    out = subprocess.run([sys.executable, "-m", "ins_gnss.cli", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert out.startswith("usage: ins-gnss")


def test_each_subcommand_module_registers_its_command_with_a_run_function():
    import argparse
    for name in cli.SUBCOMMAND_MODULES:
        parser = argparse.ArgumentParser(prog="ins-gnss")
        cli.subcommand_module(name).add_subcommand(parser.add_subparsers(dest="command"))
        assert name in parser._subparsers._group_actions[0].choices
        assert parser._subparsers._group_actions[0].choices[name].get_default("func")


class _Broken(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds ins_gnss.cli.plot and fails while executing it, as a module with a bug would."""

    def find_spec(self, fullname, path, target=None):
        if fullname == "ins_gnss.cli.plot":
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        return None

    def exec_module(self, module):
        raise ImportError("cannot import name 'nothing' from 'ins_gnss.plot' (a bug)")


@pytest.mark.parametrize("argv", [["--help"], ["plot", "solution.csv", "-o", "out"]])
def test_a_subcommand_that_fails_at_import_is_an_error_not_a_missing_command(monkeypatch,
                                                                             argv):
    monkeypatch.delitem(sys.modules, "ins_gnss.cli.plot", raising=False)
    monkeypatch.setattr(sys, "meta_path", [_Broken()] + sys.meta_path)
    with pytest.raises(ImportError, match="a bug"):
        cli.main(argv)


def test_the_other_commands_do_not_need_the_broken_module(monkeypatch, capsys):
    monkeypatch.delitem(sys.modules, "ins_gnss.cli.plot", raising=False)
    monkeypatch.setattr(sys, "meta_path", [_Broken()] + sys.meta_path)
    with pytest.raises(SystemExit) as exc:
        cli.main(["evaluate", "--help"])
    assert exc.value.code == 0 and "SOLUTION_CSV" in capsys.readouterr().out


@pytest.mark.parametrize("argv, library, extra", [
    (["plot", "solution.csv", "-o", "figures"], "matplotlib", "plot"),
    (["allan", "imu.csv"], "allantools", "allan"),
    (["batch", "manifest.toml", "--scheduler", "tcp://127.0.0.1:1"], "distributed", "dask"),
])
def test_a_missing_extra_is_exit_2_and_one_line_naming_it(monkeypatch, capsys, tmp_path,
                                                           argv, library, extra):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setitem(sys.modules, library, None)             # import LIBRARY -> ImportError
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("ins-gnss: error: ")
    assert f'pip install "ins_gnss[{extra}]"' in err
    assert not list(tmp_path.iterdir())                         # nothing written


def test_run_imports_no_other_subcommand_and_no_extra(tmp_path):
    paths = simulate.write_scenario(simulate.simulate(duration=20.0, imu_rate=50.0, seed=2),
                                    tmp_path / "s")
    code = ("import json, sys\nfrom ins_gnss.cli import main\n"
            f"status = main(['run', {str(paths['imu'])!r}, {str(paths['gnss'])!r}, '-c', "
            f"{str(paths['config'])!r}, '-o', {str(tmp_path / 'sol.csv')!r}, '-q'])\n"
            "print(json.dumps([status, sorted(sys.modules)]))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    status, modules = json.loads(out.splitlines()[-1])
    assert status == 0 and (tmp_path / "sol.csv").is_file()
    loaded_cli = {m for m in modules if m.startswith("ins_gnss.cli.")}
    assert loaded_cli == {"ins_gnss.cli.run"}
    assert not [m for m in modules if m.split(".")[0] in EXTRA_LIBRARIES]
    # what only other options need stays unimported: the sensors' files and aiding (--heading,
    # --barometer, --magnetometer), the smoother (--smooth), tqdm (a bar only on a terminal)
    assert not {"ins_gnss.sensor_files", "ins_gnss.sensor_aiding", "ins_gnss.smoother",
                "tqdm"} & set(modules)
