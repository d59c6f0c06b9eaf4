"""Output files: checked before any work, written through temporaries, made visible together.

Every command checks the paths it will write before it reads or computes anything
(check_output_file, check_output_folder), so a bad `-o` ends at once with InputError (exit 2 and
one line at the CLI) instead of after the navigation. Refused: an empty name, a name ending in
a path separator, a folder, a special file (character or block device, FIFO, socket), a
symbolic link to anything but a regular file (a link to a regular file is written through: the
link stays, its target gets the new bytes), and a folder that does not exist (folder outputs:
whose nearest existing parent cannot take it) or cannot be written (tried by creating and
removing a temporary file in it: it holds for root and read-only mounts too).

OutputSet writes several files as one: each goes to a temporary file in its own folder, and
commit() renames them into place, the ones marked `last` (the solution of a run) after the
others; if a rename fails (or the process is interrupted there) the files already renamed are
put back as they were (their previous version restored from a hard link made just before, or
removed when there was none) and every temporary is removed. Until commit() nothing is
visible; an exception before it leaves every target untouched.
"""
from __future__ import annotations

import os
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError

SPECIAL_KINDS = ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                 (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
                 (stat.S_ISDIR, "a folder"))


def _label(path, option) -> str:
    return f"{path} ({option})" if option else f"{path}"


def _kind(mode) -> str | None:
    """What a file of st_mode `mode` is when it is not a regular file ('a folder', ...)."""
    for test, name in SPECIAL_KINDS:
        if test(mode):
            return name
    return None if stat.S_ISREG(mode) else "not a regular file"


def _check_name(path, option) -> None:
    text = os.fspath(path)
    if text == "":
        raise InputError(f"{option or 'output'}: an empty file name; give the name to write")
    if text.endswith(("/", os.sep)):
        raise InputError(f"{_label(text, option)}: names a folder (ends with a separator), "
                         "not a file to write")


def output_target(path, option=None) -> Path:
    """The file that writing `path` replaces, after the checks of the module docstring that
    need no write: `path` itself, or the regular file a symbolic link at `path` points to.
    InputError names the path (and `option`) for anything refused."""
    _check_name(path, option)
    path = Path(path)
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        info = None
    except OSError as exc:
        raise InputError(f"{_label(path, option)}: cannot be examined ({exc.strerror})") from None
    target = path
    if info is not None and stat.S_ISLNK(info.st_mode):
        try:
            pointed = os.stat(path).st_mode
        except OSError:
            raise InputError(f"{_label(path, option)}: a symbolic link to "
                             f"{os.readlink(path)}, which does not exist; refusing to write "
                             "through it") from None
        kind = _kind(pointed)
        if kind is not None:
            raise InputError(f"{_label(path, option)}: a symbolic link to {kind} "
                             f"({os.readlink(path)}), not to a regular file; refusing to "
                             "replace it")
        target = Path(os.path.realpath(path))
    elif info is not None:
        kind = _kind(info.st_mode)
        if kind is not None:
            raise InputError(f"{_label(path, option)}: is {kind}, not a regular file; "
                             "refusing to replace it (give a file name)")
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist"
        raise InputError(f"{_label(path, option)}: output folder {folder} {what}")
    return target


def _probe(folder: Path, path, option) -> None:
    """Create and remove a temporary file in `folder`: InputError if that fails."""
    try:
        fd, name = tempfile.mkstemp(prefix=".ins-gnss-probe.", dir=folder)
    except OSError as exc:
        raise InputError(f"{_label(path, option)}: output folder {folder} cannot be written "
                         f"({exc.strerror})") from None
    os.close(fd)
    os.unlink(name)


def check_output_file(path, option=None) -> Path:
    """Check an output file before any work: output_target() and a write test of its folder.
    Returns the file that will be replaced (the target of a symbolic link)."""
    target = output_target(path, option)
    _probe(target.parent if str(target.parent) else Path("."), path, option)
    return target


def check_output_files(option, paths) -> None:
    """check_output_file for several outputs of one option, each folder tried once."""
    tried = set()
    for path in paths:
        target = output_target(path, option)
        folder = target.parent if str(target.parent) else Path(".")
        if folder.resolve() not in tried:
            _probe(folder, path, option)
            tried.add(folder.resolve())


def check_output_folder(path, option=None, names=(), folders=()) -> Path:
    """Check an output folder before any work (it is not created here): an existing folder
    (or a link to one) that can be written, or a missing one whose nearest existing parent
    is a folder that can be; inside an existing folder, each of `names` (files that will be
    written) passes output_target and each of `folders` is a folder or absent."""
    if os.fspath(path) == "":
        raise InputError(f"{option or 'output'}: an empty folder name; give the folder to write")
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise InputError(f"{_label(path, option)}: exists and is not a folder")
        _probe(path, path, option)
        for name in names:
            output_target(path / name, option)
        for name in folders:
            inner = path / name
            if inner.exists() and not inner.is_dir():
                raise InputError(f"{_label(inner, option)}: exists and is not a folder")
        return path
    parent = path.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(f"{_label(path, option)}: cannot be created: {parent} is not a folder")
    _probe(parent, path, option)
    return path


def same_file(a, b) -> bool:
    """Do paths a and b name one file (os.path.samefile when both exist: links, case-folding
    file systems; else the resolved paths)?"""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return Path(a).resolve() == Path(b).resolve()


def refuse_overwriting_inputs(option: str, outputs: dict, inputs: dict) -> None:
    """InputError when an output ({what: path}, from the command-line `option`) would replace
    an input ({what: path or None}); checked before anything is written."""
    for out_name, out in outputs.items():
        for in_name, source in inputs.items():
            if source is not None and same_file(out, source):
                raise InputError(f"{option}: the {out_name} {out} would overwrite the {in_name} "
                                 f"input {source}; choose another name")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class _Pending:
    """One output of an OutputSet: its target, its temporary file, renamed last or not."""

    def __init__(self, path, target: Path, tmp: str, last: bool):
        self.path, self.target, self.tmp, self.last = path, target, tmp, last
        self.fh = None                   # the open file, closed by commit() if still open
        self.backup = None               # a hard link to the previous version, while committing


class OutputSet:
    """Files made visible together (module docstring): `with OutputSet() as group`, then
    `with group.file(path) as fh` for each (written to a temporary beside `path`), then
    group.commit(). Leaving the `with` without commit() removes every temporary."""

    def __init__(self):
        self.files: list[_Pending] = []
        self.committed = False

    def __enter__(self):
        return self

    def __exit__(self, kind, value, traceback):
        if not self.committed:
            self.discard()

    @contextmanager
    def file(self, path, binary=False, last=False):
        """An open file (text with newline='' or bytes) on a new temporary beside `path`
        (checked by output_target); it is renamed over `path` by commit(), after the others
        when `last`. An exception inside removes the temporary and goes on."""
        target = output_target(path)
        folder = target.parent if str(target.parent) else Path(".")
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
        except OSError as exc:
            raise InputError(f"{path}: output folder {folder} cannot be written "
                             f"({exc.strerror})") from None
        pending = _Pending(path, target, tmp, last)
        self.files.append(pending)
        try:
            with (os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="")) as fh:
                pending.fh = fh
                yield fh
        except BaseException:
            if pending in self.files:
                self.files.remove(pending)
            _unlink(tmp)
            raise

    def commit(self) -> None:
        """Close the files still open (a commit from inside their `with` is complete), then
        rename every temporary over its target: the others in the order they were opened, then
        those opened with last=True. A failure puts back what was renamed (previous versions
        restored, new files removed), removes the temporaries and raises InputError naming the
        file (an interruption is raised as it came)."""
        order = [f for f in self.files if not f.last] + [f for f in self.files if f.last]
        mode = 0o666 & ~_umask()
        done = []
        failed = None
        try:
            for f in order:
                failed = f
                if f.fh is not None and not f.fh.closed:
                    f.fh.close()
            for f in order:
                failed = f
                os.chmod(f.tmp, mode)
                if os.path.lexists(f.target):
                    f.backup = f"{f.tmp}.old"
                    try:
                        os.link(f.target, f.backup)
                    except OSError:          # no hard links here: the old version goes
                        f.backup = None
                os.replace(f.tmp, f.target)
                done.append(f)
        except BaseException as exc:
            for f in reversed(done):
                try:
                    if f.backup is not None:
                        os.replace(f.backup, f.target)
                    else:
                        os.unlink(f.target)
                except OSError:
                    pass
            self.discard()
            if isinstance(exc, OSError):
                raise InputError(f"{failed.path}: cannot be written ({exc.strerror or exc}); "
                                 "no output of this run was kept") from None
            raise
        for f in done:
            if f.backup is not None:
                _unlink(f.backup)
        self.committed = True

    def discard(self) -> None:
        """Remove every temporary (and hard-link backup) of the set."""
        for f in self.files:
            _unlink(f.tmp)
            if f.backup is not None:
                _unlink(f.backup)
        self.files = []


def _unlink(name) -> None:
    try:
        os.unlink(name)
    except FileNotFoundError:
        pass
