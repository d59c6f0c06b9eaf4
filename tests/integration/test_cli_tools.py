"""--version, python -m ins_gnss, ins_gnss.__version__ and the progress bars."""
import io as stdio
import subprocess
import sys
from pathlib import Path

import pytest

import ins_gnss
from ins_gnss import cli, compiled
from ins_gnss.progress import Bar

if sys.version_info >= (3, 11):
    import tomllib
else:                                            # pragma: no cover - Python 3.10
    import tomli as tomllib

REPO = Path(__file__).resolve().parents[2]


class Tty(stdio.StringIO):
    def isatty(self):
        return True


def test_version_is_pyproject_version(tmp_path):
    """ins_gnss.__version__ is pyproject.toml's [project] version (parsed here with tomllib), so
    is the installed metadata's, and CHANGELOG.md's newest heading names it. The lookup itself,
    on a copy of ins_gnss/__init__.py: a pyproject.toml of ins_gnss beside the package wins over
    the metadata; one of another project, or none, falls back to the metadata."""
    import importlib.metadata
    import importlib.util
    import re
    version = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    assert ins_gnss.__version__ == version
    assert importlib.metadata.version("ins_gnss") == version, "reinstall: pip install -e ."
    heading = re.search(r"^## (\S+)", (REPO / "CHANGELOG.md").read_text(), re.M)
    assert heading and heading.group(1) == version, heading

    def version_of_a_copy(pyproject):
        (tmp_path / "ins_gnss").mkdir(exist_ok=True)
        (tmp_path / "ins_gnss" / "__init__.py").write_text(
            (REPO / "ins_gnss" / "__init__.py").read_text())
        (tmp_path / "pyproject.toml").unlink(missing_ok=True)
        if pyproject is not None:
            (tmp_path / "pyproject.toml").write_text(pyproject)
        spec = importlib.util.spec_from_file_location("ins_gnss_copy",
                                                      tmp_path / "ins_gnss" / "__init__.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module.__version__

    assert version_of_a_copy('[project]\nname = "ins_gnss"\nversion = "9.8.7"\n') == "9.8.7"
    assert version_of_a_copy('[project]\nname = "other"\nversion = "9.8.7"\n') == version
    assert version_of_a_copy(None) == version


def test_version_option_shows_the_kernels(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--version"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"ins-gnss {ins_gnss.__version__} (Python ")
    for name, used in compiled.status().items():
        assert f"{name} {'in use' if used else 'not in use'}" in out


def test_python_dash_m_and_the_kernel_switch():
    env = {"INS_GNSS_NO_COMPILED": "1", "PATH": "/usr/bin:/bin"}
    p = subprocess.run([sys.executable, "-m", "ins_gnss", "--version"], capture_output=True,
                       text=True, cwd=REPO, env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "_navkernels not in use" in p.stdout and "INS_GNSS_NO_COMPILED" in p.stdout


def test_progress_bar_only_on_a_terminal_and_not_quiet():
    tty = Tty()
    with Bar("navigating", unit=" rows", stream=tty) as bar:
        bar.total = 10
        bar(4)
        bar.stage("half")
        bar(6)
    drawn = tty.getvalue()                       # redraws are rate-limited (mininterval)
    assert "navigating" in drawn and "/10" in drawn and "half" in drawn
    assert drawn.endswith("\r")                  # removed on close (leave=False)
    for stream, quiet in ((stdio.StringIO(), False), (Tty(), True)):
        with Bar("navigating", stream=stream, quiet=quiet) as bar:
            bar.total = 10
            bar(10)
            bar.stage("x")
        assert stream.getvalue() == ""
    silent = Bar("x", stream=Tty())
    silent.close()
    silent(1)                                    # after close: nothing, no error
    assert silent.stream.getvalue() == ""
