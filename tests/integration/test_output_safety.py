"""Outputs: every output path is checked before any work (a folder, a special file, a
link to anything but a regular file, a folder that cannot be written, an empty name: exit 2,
one line naming it, nothing left behind), whatever the command, and a run's outputs appear
together or not at all (convert's own checks: tests/integration/test_convert.py)."""
import os
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from ins_gnss import cli, datafiles, outputs, pipeline
from ins_gnss.errors import InputError

from test_cli_bad_input import good  # noqa: F401  (the fixture: a 20 s stationary log)

UNWRITABLE = Path("/sys")        # a folder no one can create files in, root included


def cli_run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.err.strip(), captured.out


def run_to(capsys, good, out, *extra):
    return cli_run(capsys, "run", good["imu"], good["gnss"], "-c", good["config"], "-o", out,
                   "-q", *extra)


def assert_refused(code, err, name):
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert str(name) in err, err


def leftovers(folder, before):
    """Files in `folder` that were not in `before` (a set of names)."""
    return sorted(set(os.listdir(folder)) - set(before))


@pytest.fixture
def no_work(monkeypatch):
    """Any reading of the inputs fails the test: the refusal must come first."""
    def forbidden(*args, **kwargs):
        raise AssertionError("the inputs were read before the output was checked")
    monkeypatch.setattr(pipeline, "load_config", forbidden)
    monkeypatch.setattr(pipeline.datafiles, "open_imu", forbidden)
    return forbidden


def _special(kind, path: Path):
    """Make a special file (or link) of `kind` at path; returns a check that it is still one."""
    if kind == "folder":
        path.mkdir()
        return path.is_dir
    if kind == "fifo":
        os.mkfifo(path)
        return lambda: stat.S_ISFIFO(os.lstat(path).st_mode)
    if kind == "socket":
        sock = socket.socket(socket.AF_UNIX)
        sock.bind(str(path))
        sock.close()
        return lambda: stat.S_ISSOCK(os.lstat(path).st_mode)
    if kind == "char-device":
        try:
            os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))    # a private /dev/null
        except (PermissionError, OSError):
            pytest.skip("mknod is not permitted here")
        return lambda: stat.S_ISCHR(os.lstat(path).st_mode)
    if kind == "link-to-folder":
        (path.parent / "elsewhere").mkdir()
        path.symlink_to(path.parent / "elsewhere")
        return path.is_symlink
    if kind == "dangling-link":
        path.symlink_to(path.parent / "nothing-here.csv")
        return path.is_symlink
    if kind == "link-to-fifo":
        os.mkfifo(path.parent / "pipe")
        path.symlink_to(path.parent / "pipe")
        return path.is_symlink
    raise ValueError(kind)


SPECIAL = ("folder", "fifo", "socket", "char-device", "link-to-folder", "dangling-link",
           "link-to-fifo")


@pytest.mark.parametrize("kind", SPECIAL)
def test_run_refuses_a_special_output_before_any_work(capsys, good, no_work, kind):
    """`mkdir d; ins-gnss run ... -o d` navigated the whole log and ended in IsADirectoryError,
    leaving d.gnss.csv; a FIFO, a socket, a device or a link to one was replaced by a regular
    file."""
    out = good["dir"] / "d"
    still_there = _special(kind, out)
    before = os.listdir(good["dir"])
    code, err, _ = run_to(capsys, good, out)
    assert_refused(code, err, out)
    assert still_there()
    assert leftovers(good["dir"], before) == []


@pytest.mark.parametrize("option", ["side", "forward"])
def test_run_refuses_a_folder_as_side_file_or_forward_output(capsys, good, no_work, option):
    before = None
    if option == "side":
        (good["dir"] / "sol.gnss.csv").mkdir()
        before = os.listdir(good["dir"])
        code, err, _ = run_to(capsys, good, good["dir"] / "sol.csv")
        assert_refused(code, err, "sol.gnss.csv")
    else:
        (good["dir"] / "fwd.csv").mkdir()
        before = os.listdir(good["dir"])
        code, err, _ = run_to(capsys, good, good["dir"] / "sol.csv", "--smooth",
                              "--forward-output", good["dir"] / "fwd.csv")
        assert_refused(code, err, "fwd.csv")
    assert leftovers(good["dir"], before) == []


def test_run_refuses_an_empty_name_and_an_unwritable_folder(capsys, good, no_work):
    code, err, _ = run_to(capsys, good, "")
    assert code == 2 and len(err.splitlines()) == 1 and "empty" in err, err
    code, err, _ = run_to(capsys, good, UNWRITABLE / "solution.csv")
    assert_refused(code, err, UNWRITABLE / "solution.csv")
    assert "cannot be written" in err
    code, err, _ = run_to(capsys, good, good["dir"] / "no" / "solution.csv")
    assert_refused(code, err, "solution.csv")
    assert "does not exist" in err


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_run_refuses_a_read_only_folder(capsys, good, no_work, tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        code, err, _ = run_to(capsys, good, folder / "solution.csv")
    finally:
        folder.chmod(0o755)
    assert_refused(code, err, folder / "solution.csv")
    assert os.listdir(folder) == []


def test_a_link_to_a_regular_file_is_written_through(capsys, good):
    """The link stays and its target gets the solution (it was replaced by a regular file)."""
    target = good["dir"] / "real.csv"
    target.write_text("old\n")
    link = good["dir"] / "link.csv"
    link.symlink_to(target)
    code, err, _ = run_to(capsys, good, link)
    assert code == 0, err
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_text().startswith("time,lat,lon")


def test_run_outputs_appear_together_or_not_at_all(good, monkeypatch):
    """The solution is renamed last, after NAME.gnss.csv; when that last rename fails, the side
    file already renamed is put back as it was (it was left beside the old solution)."""
    out = good["dir"] / "sol.csv"
    side = pipeline.quality_path(out)
    pipeline.run_files(good["imu"], good["gnss"], good["config"], out, log=None)
    old = {p: p.read_bytes() for p in (out, side)}
    before = os.listdir(good["dir"])
    real = os.replace
    renamed = []

    def failing(src, dst, *args, **kwargs):
        renamed.append(Path(dst).name)
        if Path(dst) == out:
            raise OSError(28, "No space left on device")
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(InputError, match="sol.csv: cannot be written"):
        pipeline.run_files(good["imu"], good["gnss"], good["config"], out, log=None)
    monkeypatch.setattr(os, "replace", real)
    assert renamed[:2] == ["sol.gnss.csv", "sol.csv"]
    assert {p: p.read_bytes() for p in (out, side)} == old
    assert leftovers(good["dir"], before) == []


def test_a_failed_first_run_leaves_nothing(good, monkeypatch):
    out = good["dir"] / "sol.csv"
    before = os.listdir(good["dir"])
    real = os.replace

    def failing(src, dst, *args, **kwargs):
        if Path(dst) == out:
            raise OSError(5, "Input/output error")
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(InputError):
        pipeline.run_files(good["imu"], good["gnss"], good["config"], out, log=None)
    assert leftovers(good["dir"], before) == []


def test_output_set_restores_and_cleans_up(tmp_path, monkeypatch):
    """The primitive: previous versions restored, temporaries and backups removed."""
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old a")
    real = os.replace

    def failing(src, dst, *args, **kwargs):
        if Path(dst) == b:
            raise KeyboardInterrupt
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(KeyboardInterrupt):
        with outputs.OutputSet() as group:
            with group.file(b, last=True) as fh:
                fh.write("new b")
            with group.file(a) as fh:
                fh.write("new a")
            group.commit()
    assert a.read_text() == "old a" and not b.exists()
    assert sorted(os.listdir(tmp_path)) == ["a.txt"]


def _forbid(monkeypatch, module, name):
    def forbidden(*args, **kwargs):
        raise AssertionError(f"{name} ran before the output was checked")
    monkeypatch.setattr(module, name, forbidden)


def test_simulate_allan_batch_check_their_output_first(capsys, tmp_path, monkeypatch):
    from ins_gnss import allan, batch, simulate
    _forbid(monkeypatch, simulate, "simulate")
    _forbid(monkeypatch, allan.datafiles, "read_imu")
    _forbid(monkeypatch, batch, "load_manifest")
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    blocked = tmp_path / "blocked"
    blocked.mkdir()
    (blocked / "imu.csv").mkdir()                      # a folder where a file will be written
    (blocked / "summary.csv").mkdir()
    for argv, name in (
            (["simulate", "--duration", "10", "-q", "-o", a_file], a_file),
            (["simulate", "--duration", "10", "-q", "-o", blocked], blocked / "imu.csv"),
            (["simulate", "--duration", "10", "-q", "-o", UNWRITABLE], UNWRITABLE),
            (["allan", "imu.csv", "-o", a_file], a_file),
            (["allan", "imu.csv", "-o", UNWRITABLE / "x"], UNWRITABLE / "x"),
            (["batch", "m.toml", "-o", a_file], a_file),
            (["batch", "m.toml", "-o", blocked], blocked / "summary.csv"),
            (["batch", "m.toml", "-o", UNWRITABLE / "b"], UNWRITABLE / "b")):
        before = os.listdir(tmp_path)
        code, err, _ = cli_run(capsys, *argv)
        assert_refused(code, err, name)
        assert leftovers(tmp_path, before) == [], argv


def test_the_console_refuses_a_folder_in_a_subprocess(good):
    """The real process: exit 2, one line, no traceback, nothing written."""
    out = good["dir"] / "d"
    out.mkdir()
    before = os.listdir(good["dir"])
    p = subprocess.run([sys.executable, "-m", "ins_gnss", "run", str(good["imu"]),
                        str(good["gnss"]), "-c", str(good["config"]), "-o", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and str(out) in p.stderr
    assert leftovers(good["dir"], before) == []


def test_atomic_output_refuses_a_folder_at_write_time(tmp_path):
    """Every writer (evaluate -o, plot, the scripts) goes through datafiles.atomic_output."""
    (tmp_path / "d").mkdir()
    with pytest.raises(InputError, match="is a folder"):
        with datafiles.atomic_output(tmp_path / "d") as fh:
            fh.write("x")
    assert os.listdir(tmp_path) == ["d"]
