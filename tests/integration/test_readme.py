"""Every code block of README.md runs as written, and the figures it quotes are what its commands
give; so do the complete examples of docs/api.md.

Which blocks run, and how:
- ```python blocks: executed one by one (each in a fresh namespace), from a temporary folder that
  holds the repository's data/ (a link), so that their relative paths work and what they write
  stays out of the checkout. A block whose first line is a comment starting with "# sketch" is a
  fragment (its names come from the reader's pipeline) and is only compiled.
- ```bash and ```sh blocks: a block runs when each of its commands (blank and comment lines
  aside) is an `ins-gnss` command; each runs as `python -m ins_gnss ...` (the same entry point,
  the checkout's code) in that temporary folder and must exit 0, within COMMAND_TIMEOUT s each.
  A long one (minutes) is marked by a first line `# slow: ...` and skipped; none is today.
  Blocks with any other command are not run: the installs and the test suite are what the CI
  does (.ci/run runs the README's test command verbatim, and a test below checks they are the
  same), and the `python scripts/...` lines reproduce figures in minutes; of those, the test
  checks that every script named exists.
- Other blocks (```text, ```toml) are not run.
"""
import contextlib
import io as _io
import math
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
API = ROOT / "docs" / "api.md"
MAX_README_LINES = 250
COMMAND_TIMEOUT = 300          # s per ins-gnss command (the slowest, a smoothed run, takes ~10)

_BLOCK = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.S | re.M)


def blocks(path, languages):
    """(index, language, code) of the fenced blocks of `path` in `languages`."""
    text = path.read_text(encoding="utf-8")
    return [(i, lang, code) for i, (lang, code) in enumerate(_BLOCK.findall(text))
            if lang in languages]


def commands(code):
    """The command lines of a shell block, as argument lists (comments and blank lines out)."""
    out = []
    for line in code.splitlines():
        words = shlex.split(line, comments=True)
        if words:
            out.append(words)
    return out


def is_sketch(code):
    return code.lstrip().startswith("# sketch")


def is_slow(code):
    return code.lstrip().startswith("# slow")


def runs(code):
    """A shell block runs when every command in it is an ins-gnss command."""
    cmds = commands(code)
    return bool(cmds) and all(c[0] == "ins-gnss" for c in cmds)


@pytest.fixture
def workdir(tmp_path):
    """A temporary folder with the repository's data/ linked in; the current directory while
    the test runs."""
    (tmp_path / "data").symlink_to(ROOT / "data", target_is_directory=True)
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        yield tmp_path
    finally:
        os.chdir(cwd)


def run_python(code, name):
    namespace = {"__name__": "__readme__"}
    out = _io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, name, "exec"), namespace)
    return namespace, out.getvalue()


def run_ins_gnss(words, cwd):
    assert words[0] == "ins-gnss"
    if words[1:2] == ["plot"]:
        pytest.importorskip("matplotlib")
    done = subprocess.run([sys.executable, "-m", "ins_gnss", *words[1:]], cwd=cwd,
                          capture_output=True, text=True, timeout=COMMAND_TIMEOUT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, (f"{shlex.join(words)} exited {done.returncode}:\n"
                                  f"{done.stderr[-2000:]}")
    return done


def close_to_quoted(value, quoted: str) -> bool:
    """value rounds to the README's figure `quoted` (text, e.g. '0.39'), within one unit of
    its last digit."""
    decimals = len(quoted.split(".")[1]) if "." in quoted else 0
    return abs(value - float(quoted)) <= 10.0 ** -decimals + 1e-12


# ------------------------------------------------------------------ the README's blocks
README_PYTHON = blocks(README, {"python"})
README_SHELL = blocks(README, {"bash", "sh"})


def test_the_readme_is_read_in_five_minutes():
    lines = README.read_text(encoding="utf-8").count("\n")
    assert lines <= MAX_README_LINES, f"README.md has {lines} lines (at most {MAX_README_LINES})"


def test_the_readme_has_code_to_run():
    assert README_PYTHON, "no ```python block in README.md"
    assert any(runs(code) for _, _, code in README_SHELL), "no ins-gnss block in README.md"


@pytest.mark.parametrize("index,language,code", README_PYTHON,
                         ids=[f"block{i}" for i, _, _ in README_PYTHON])
def test_every_python_block_of_the_readme_runs(index, language, code, workdir):
    if is_sketch(code):
        compile(code, f"README.md block {index}", "exec")
        return
    run_python(code, f"README.md block {index}")


def test_the_python_quick_start_navigates_the_whole_log(workdir):
    """The README's Python quick start (its first python block): the whole log, every fix
    after the start applied, one line printed, the end where the last fix says."""
    code = next(code for _, _, code in README_PYTHON if "Navigator" in code)
    namespace, printed = run_python(code, "README.md (Python quick start)")
    nav, gnss, imu = namespace["nav"], namespace["gnss"], namespace["imu"]
    assert len(printed.strip().splitlines()) == 1
    assert nav.time == imu.time[-1]
    fixes = [u for u in nav.updates if u.kind == "gnss_position"]
    assert len(fixes) == int(np.sum(gnss.time > namespace["start"].time)) >= 98
    assert all(u.accepted for u in fixes)
    lat, lon, h = nav.position
    north = np.radians(lat - gnss.lat[-1]) * 6.37e6
    east = np.radians(lon - gnss.lon[-1]) * 6.37e6 * np.cos(np.radians(lat))
    assert np.hypot(north, east) < 15.0          # < 1 s of driving at 12 m/s from the last fix


@pytest.mark.parametrize("index,language,code", README_SHELL,
                         ids=[f"block{i}" for i, _, _ in README_SHELL])
def test_every_ins_gnss_block_of_the_readme_runs(index, language, code, workdir):
    if not runs(code):
        pytest.skip("not an ins-gnss block (installs, the test suite or a figure script)")
    if is_slow(code):
        pytest.skip("marked '# slow' in the README")
    for words in commands(code):
        run_ins_gnss(words, workdir)


def test_the_scripts_the_readme_names_exist():
    named = set(re.findall(r"python (scripts/[\w/]+\.py)",
                           README.read_text(encoding="utf-8")))
    assert named, "the README names no script"
    assert not [s for s in sorted(named) if not (ROOT / s).is_file()]


def test_the_readme_test_command_is_the_ci_command():
    """.ci/run runs the README's test command verbatim: the same line in both."""
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    line = next(l for l in ci.splitlines() if "pytest" in l and not l.startswith("#"))
    shell = [code for _, _, code in README_SHELL if "pytest" in code]
    assert shell and line.strip() in [l.strip() for code in shell for l in code.splitlines()]


def _quick_start_line(verb):
    for _, _, code in README_SHELL:
        for words in commands(code):
            if words[:2] == ["ins-gnss", verb] and "psins_fog_mems" in " ".join(words):
                return words
    raise AssertionError(f"no ins-gnss {verb} on psins_fog_mems in README.md")


@pytest.mark.slow
def test_the_quick_start_figures_are_what_its_commands_give(workdir):
    """The horizontal RMS and roll/pitch/yaw RMS the README quotes for the sample log are what
    its run and evaluate commands give (to the last digit quoted)."""
    from ins_gnss.evaluate import evaluate_files

    text = README.read_text(encoding="utf-8")
    quoted = re.search(r"horizontal RMS of ([\d.]+) m and roll/pitch/yaw RMS of "
                       r"([\d.]+)/([\d.]+)/([\d.]+)°", text)
    assert quoted, "the README's quick-start figures are not where the test looks"
    run = _quick_start_line("run")
    run_ins_gnss(run, workdir)
    evaluate = _quick_start_line("evaluate")
    figures = evaluate_files(evaluate[2], evaluate[3])
    for name, value in zip(("horizontal_rms", "roll_rms", "pitch_rms", "yaw_rms"),
                           quoted.groups()):
        assert close_to_quoted(figures[name], value), (name, figures[name], value)


@pytest.mark.slow
def test_the_smoothed_outage_figures_are_what_their_commands_give(workdir):
    """The headline table's smoothed row: the RMS and worst of the largest horizontal error
    inside the source's 11 outages, from the README's own [2] commands."""
    text = README.read_text(encoding="utf-8")
    row = re.search(r"\| ins_gnss, `--smooth`[^|]*\| ([\d.]+) m \| ([\d.]+) m \|", text)
    assert row, "the headline table's smoothed row is not where the test looks"
    code = next(code for _, _, code in README_SHELL if "--smooth" in code and runs(code))
    for words in commands(code):
        run_ins_gnss(words, workdir)
    import json
    out = next(w for c in commands(code) if c[1] == "evaluate" for w in
               [c[c.index("-o") + 1]])
    figures = json.loads((workdir / out).read_text())
    worst = [o["max_horizontal"] for o in figures["outages"]
             if o["duration"] >= 14.9 and math.isfinite(o.get("max_horizontal", math.nan))]
    assert len(worst) == 11
    rms = math.sqrt(sum(w * w for w in worst) / len(worst))
    assert close_to_quoted(rms, row.group(1)) and close_to_quoted(max(worst), row.group(2))


# ------------------------------------------------------------------ docs/api.md's examples
API_PYTHON = blocks(API, {"python"})


@pytest.mark.parametrize("index,language,code", API_PYTHON,
                         ids=[f"block{i}" for i, _, _ in API_PYTHON])
def test_every_example_of_the_api_page_runs(index, language, code, workdir):
    if is_sketch(code):
        compile(code, f"docs/api.md block {index}", "exec")
        return
    run_python(code, f"docs/api.md block {index}")


def test_the_streaming_example_applies_every_fix_late(workdir):
    """docs/api.md's streaming example (fixes pushed 0.1 s late, reads every 10 samples): the
    whole log navigated, every fix pushed applied, the end where the last fix says."""
    code = next(code for _, _, code in API_PYTHON if "push_imu(" in code and not is_sketch(code))
    namespace, printed = run_python(code, "docs/api.md (streaming)")
    nav, gnss = namespace["nav"], namespace["gnss"]
    assert len(printed.splitlines()) == 2
    assert nav.time == namespace["imu"].time[-1]
    pushed = np.sum((gnss.time > 1.0) & (gnss.time <= nav.time - 0.1))     # 0.1 s late
    assert len([u for u in nav.updates if u.kind == "gnss_position"]) == pushed >= 97
    lat, lon, h = nav.position
    north = np.radians(lat - gnss.lat[-1]) * 6.37e6
    east = np.radians(lon - gnss.lon[-1]) * 6.37e6 * np.cos(np.radians(lat))
    assert np.hypot(north, east) < 15.0
