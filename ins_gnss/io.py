"""CSV schemas of INTERFACE.md: reading with validation at the edge, atomic writing.

Reading never knows about the filter. Every problem raises InputError naming the file and the
row (1-based line number in the file, the header being line 1) or the column.
"""
from __future__ import annotations

import io as _io
import math
import os
import re
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import compiled
from .errors import InputError

IMU_INCREMENT_COLUMNS = ("time", "dtheta_x", "dtheta_y", "dtheta_z", "dvel_x", "dvel_y", "dvel_z")
IMU_RATE_COLUMNS = ("time", "gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")
GNSS_POSITION_COLUMNS = ("time", "lat", "lon", "height")
GNSS_SIGMA_COLUMNS = ("sigma_n", "sigma_e", "sigma_d")
GNSS_VELOCITY_COLUMNS = ("vel_n", "vel_e", "vel_d")
GNSS_VELOCITY_SIGMA_COLUMNS = ("sigma_vn", "sigma_ve", "sigma_vd")
TRUTH_COLUMNS = ("time", "lat", "lon", "height", "vel_n", "vel_e", "vel_d", "roll", "pitch", "yaw")
SOLUTION_COLUMNS = TRUTH_COLUMNS + (
    "pos_std_n", "pos_std_e", "pos_std_d", "vel_std_n", "vel_std_e", "vel_std_d",
    "roll_std", "pitch_std", "yaw_std",
    "gyro_bias_x", "gyro_bias_y", "gyro_bias_z", "accel_bias_x", "accel_bias_y", "accel_bias_z")


def _header(path: Path) -> list[str]:
    try:
        with open(path, "r", newline="") as fh:
            line = fh.readline()
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not a CSV file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read ({exc.__class__.__name__}: {exc})") from None
    names = [h.strip() for h in line.strip().split(",")]
    if not line.strip() or not names or names == [""]:
        raise InputError(f"{path}: empty file, expected a header row")
    return names


def _locate_bad_value(path: Path, ncols: int) -> str:
    """Scan the file for the first row that is not ncols finite numbers; describe it."""
    with open(path, "r", newline="") as fh:
        fh.readline()
        for lineno, line in enumerate(fh, start=2):
            if not line.strip():
                continue
            fields = line.strip().split(",")
            if len(fields) != ncols:
                return f"row {lineno}: {len(fields)} values, the header has {ncols}"
            for value in fields:
                try:
                    x = float(value)
                except ValueError:
                    return f"row {lineno}: {value.strip()!r} is not a number"
                if not math.isfinite(x):
                    return f"row {lineno}: value {value.strip()!r} is not finite"
    return "unreadable values"


def read_table(path, required=(), what="CSV") -> dict[str, np.ndarray]:
    """Read a numeric CSV with a header row into {column: float array}.

    Raises InputError for a missing file, a missing column from `required` (naming the closest
    misspelling), non-numeric, NaN or infinite values (naming the row), or no data rows.
    """
    path = Path(path)
    names = _header(path)
    data = _read_numbers(path, names, required, what)
    return {name: data[:, i] for i, name in enumerate(names)}


def _read_numbers(path: Path, names, required, what) -> np.ndarray:
    """The (rows, len(names)) float array of a CSV whose header `names` has been read.

    Well-formed files (every row `len(names)` numbers in the strict grammar of _parse_block)
    are parsed by the vectorized reader, block by block into one preallocated array; anything
    else (blank lines, spaces, comments, nan, ragged rows, ...) goes through np.loadtxt and,
    on failure, the row-by-row scan that names the offending row.
    """
    missing = [c for c in required if c not in names]
    if missing:
        raise InputError(f"{path}: missing column {missing[0]!r} in the {what} header "
                         f"(found: {','.join(names)})")
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise InputError(f"{path}: column {dup!r} appears twice in the header")
    data = _read_fast(path, len(names))
    if data is None:
        try:
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=float)
        except ValueError:
            raise InputError(f"{path}: {_locate_bad_value(path, len(names))}") from None
    if data.shape[0] == 0:
        raise InputError(f"{path}: no data rows after the header")
    if data.shape[1] != len(names):
        raise InputError(f"{path}: {_locate_bad_value(path, len(names))}")
    finite = np.isfinite(data)
    if not finite.all():
        row = int(np.argmin(finite.all(axis=1)))
        col = int(np.argmin(finite[row]))
        raise InputError(f"{path}: row {row + 2}: column {names[col]!r} is {data[row, col]!r}, "
                         "expected a finite number")
    return data


# ------------------------------------------------------------- the vectorized CSV number reader
# Byte classes: 0 anything else, 1 digit, 2 '.', 3 sign, 4 exponent mark, 5 ',', 6 newline.
_OTHER, _DIGIT, _POINT, _SIGN, _EXP, _COMMA, _NEWLINE = range(7)
_CLASSES = bytearray(256)
_CLASSES[ord("0"):ord("9") + 1] = bytes([_DIGIT]) * 10
_CLASSES[ord(".")] = _POINT
_CLASSES[ord("+")] = _CLASSES[ord("-")] = _SIGN
_CLASSES[ord("e")] = _CLASSES[ord("E")] = _EXP
_CLASSES[ord(",")] = _COMMA
_CLASSES[ord("\n")] = _NEWLINE
_CLASSES = bytes(_CLASSES)
_NUMBER = re.compile(rb"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_READ_BLOCK_BYTES = 1 << 22        # text parsed per block (bounds the temporaries)
_PAD = 64                          # bytes of padding around a block for the gather windows
_MAX_FIELD = 48                    # longer fields: np.loadtxt
_POW10 = 10.0 ** np.arange(23)                         # exact doubles
_IPOW10 = 10 ** np.arange(19, dtype=np.int64)
_LITTLE_ENDIAN = sys.byteorder == "little"            # the byte-word tricks assume it
_LONG_EXACT = np.finfo(np.longdouble).nmant >= 63      # x87 extended (or quad) precision
_LPOW10 = np.longdouble(10) ** np.arange(28).astype(np.longdouble)   # exact up to 10^27
_PARSE_KERNEL = compiled.load("_csvparse")       # the C parser, or None: the numpy code below


def _read_fast(path: Path, ncols: int):
    """The file's data rows as a (rows, ncols) array, or None when it is not well formed for
    the vectorized reader (the caller then uses the precise, slow path).

    The output is allocated once, from the file size and the first block's bytes per row with
    a factor 2 to spare (pages never written are never resident), and grown if ever short.
    """
    with open(path, "rb") as fh:
        fh.readline()                                    # the header (see _header)
        remaining = os.fstat(fh.fileno()).st_size - fh.tell()
        out, filled = None, 0
        for data in _line_blocks(fh):
            block = _parse_block(data, ncols)
            if block is None:
                return None
            if out is None:
                out = np.empty((2 * remaining * len(block) // len(data) + len(block) + 16, ncols))
            elif filled + len(block) > len(out):         # rows far shorter than the first ones
                grown = np.empty((2 * len(out) + len(block), ncols))
                grown[:filled] = out[:filled]
                out = grown
            out[filled:filled + len(block)] = block
            filled += len(block)
    return np.empty((0, ncols)) if out is None else out[:filled]


def _line_blocks(fh):
    """The rest of `fh` in blocks of whole lines (about _READ_BLOCK_BYTES each), each ending in
    '\n', CRLF read as LF (a lone CR stays and is refused), the blank lines at the end of the
    file left out. A block is bytes or a memoryview of one reused buffer, valid until the next
    block is asked for (fresh 4 MB objects would cost about 2 ms of page faults each)."""
    buf, tail = bytearray(2 * _READ_BLOCK_BYTES), 0    # tail: an unfinished line at the front
    while True:
        if len(buf) < tail + _READ_BLOCK_BYTES:         # a line longer than a block
            buf.extend(bytes(tail + _READ_BLOCK_BYTES - len(buf)))
        with memoryview(buf) as view:
            end = tail + fh.readinto(view[tail:tail + _READ_BLOCK_BYTES])
        if end == tail or not fh.peek(1):              # the last block: blank lines at
            data = bytes(buf[:end]).rstrip(b"\r\n")     # the end of the file do not count
            if data:
                yield _lf(data + b"\n")
            return
        cut = buf.rfind(b"\n", 0, end) + 1
        if cut:
            with memoryview(buf)[:cut] as view:
                yield view if buf.find(b"\r", 0, cut) < 0 else _lf(bytes(view))
            buf[:end - cut] = buf[cut:end]
        tail = end - cut


def _lf(data: bytes) -> bytes:
    """data with CRLF as LF (a lone CR stays, to be refused)."""
    return data.replace(b"\r\n", b"\n") if b"\r" in data else data


def _parse_block(data: bytes, ncols: int):
    """Rows of `ncols` comma-separated numbers, each row ending in '\n', as a float array, or
    None. Every field must match [+-]digits[.digits][(e|E)[+-]digits] (digits on at least one
    side of the point): what np.loadtxt and float() read, without spaces, nan or inf. Values
    are correctly rounded (identical to float()): mantissa digits as an exact int64 M, then
    M * 10^k in one IEEE operation when M < 2^53 and |k| <= 22 (Clinger's fast path), else in
    x87 extended precision with a check for the rare double-rounding midpoint, else float().
    The C kernel _csvparse, where built, does the same (same grammar, same values) in one pass.
    """
    if _PARSE_KERNEL is not None:
        return _parse_block_compiled(data, ncols)
    data = bytes(data)                                   # a memoryview from _line_blocks
    u = np.frombuffer(data, np.uint8)
    cls = np.frombuffer(data.translate(_CLASSES), np.uint8)
    if not cls.all():
        return None
    sep = np.flatnonzero(cls >= _COMMA)
    nrows = sep.size // ncols
    if nrows == 0 or sep.size % ncols or sep[-1] != u.size - 1:
        return None
    ends = sep.reshape(nrows, ncols)
    if (np.count_nonzero(cls[sep] == _NEWLINE) != nrows
            or not np.all(cls[ends[:, -1]] == _NEWLINE)):
        return None                                      # ragged rows
    starts = np.empty_like(sep)
    starts[0] = 0
    starts[1:] = sep[:-1] + 1
    starts = starts.reshape(nrows, ncols)
    lengths = ends - starts
    if lengths.min() < 1 or lengths.max() > _MAX_FIELD:
        return None                                      # empty or very long fields
    padded = None
    out = np.empty((nrows, ncols))
    for c in range(ncols):
        s, e = starts[:, c], ends[:, c]
        parsed = _parse_uniform(u, cls, s, e)
        if parsed is None:
            if padded is None:
                zeros = np.full(_PAD, ord("0"), np.uint8)
                padded = (np.concatenate((zeros, u, zeros)),
                          np.concatenate((cls, np.zeros(_PAD, np.uint8))))
            parsed = _parse_general(*padded, s, e)
            if parsed is None:
                return None
        value, slow = parsed
        for i in np.flatnonzero(slow):
            value[i] = float(data[s[i]:e[i]])
        out[:, c] = value
    return out


def _parse_block_compiled(data: bytes, ncols: int):
    """_parse_block by the C kernel: the same array, or None for the same blocks."""
    # room for every value of any block (a value and its separator take at least 2 bytes);
    # the pages past the rows written are never touched
    out = np.empty((len(data) // (2 * ncols) + 1, ncols))
    rows = _PARSE_KERNEL.parse_block(data, ncols, out)
    return None if rows is None else out[:rows]


def _parse_uniform(u, cls, s, e):
    """A column whose fields all have the first field's layout (digits, point, exponent mark
    and exponent sign at the same places counted from the field's end), each with or without
    a leading sign: (values, slow mask), or None if the column is not like that."""
    first = bytes(u[s[0]:e[0]])
    if not _NUMBER.fullmatch(first):
        return None
    pattern = first[1:] if first[:1] in (b"+", b"-") else first
    width = len(pattern)
    extra = (e - s) - width
    if extra.min() < 0 or extra.max() > 1:
        return None
    signed = extra == 1
    if signed.any() and not np.all(cls[s[signed]] == _SIGN):
        return None
    D = np.lib.stride_tricks.sliding_window_view(u, width)[e - width]      # (n, width)
    if D.tobytes().translate(_CLASSES) != pattern.translate(_CLASSES) * len(s):
        return None
    layout = pattern.translate(_CLASSES)
    mark = layout.find(bytes([_EXP]))
    mantissa_end = width if mark < 0 else mark
    point = layout.find(bytes([_POINT]), 0, mantissa_end)
    frac = 0 if point < 0 else mantissa_end - point - 1
    if point < 0:
        runs = [(0, mantissa_end)]                       # the digit columns of the mantissa
    else:
        runs = [r for r in ((0, point), (point + 1, mantissa_end)) if r[1] > r[0]]
    M = _digits_value(D, runs)
    if M is None:
        return None
    exponent = -frac
    if mark >= 0:
        first_digit = mark + 1 + (layout[mark + 1] == _SIGN)
        if width - first_digit > 4:
            return None
        ev = np.zeros(len(s), np.int64)
        for j in range(first_digit, width):
            ev = ev * 10 + (D[:, j].astype(np.int64) - ord("0"))
        if layout[mark + 1] == _SIGN:
            ev = np.where(D[:, mark + 1] == ord("-"), -ev, ev)
        exponent = ev - frac
    value, slow = _scale(M, exponent)
    if signed.any():
        negative = signed & (u[s] == ord("-"))
        np.negative(value, out=value, where=negative)
    return value, slow


def _digits_value(D, runs):
    """The integer spelt by the digit columns `runs` ([start, stop) column ranges) of the
    (n, width) uint8 matrix D, as int64 (None beyond 18 digits): the digits are packed 8 to a
    uint64, left-padded with '0', and each word is parsed with three multiply-shift steps."""
    nd = sum(b - a for a, b in runs)
    if nd > 18 or not _LITTLE_ENDIAN:
        return None
    groups = (nd + 7) // 8
    packed = np.full((D.shape[0], 8 * groups), ord("0"), np.uint8)
    at = 8 * groups - nd
    for a, b in runs:
        packed[:, at:at + b - a] = D[:, a:b]
        at += b - a
    x = packed.view(np.uint64) - np.uint64(0x3030303030303030)   # little-endian: first digit low
    x = ((x & np.uint64(0x0F0F0F0F0F0F0F0F)) * np.uint64(2561)) >> np.uint64(8)
    x = ((x & np.uint64(0x00FF00FF00FF00FF)) * np.uint64(6553601)) >> np.uint64(16)
    x = ((x & np.uint64(0x0000FFFF0000FFFF)) * np.uint64(42949672960001)) >> np.uint64(32)
    x = x.astype(np.int64)
    M = x[:, 0]
    for g in range(1, groups):
        M = M * 100000000 + x[:, g]
    return M


def _parse_general(padded, cls, s, e):
    """Any column of fields in the strict grammar (see _parse_block): (values, slow mask), or
    None if a field is outside it. `padded` is the block with _PAD bytes of '0' on each side,
    `cls` its classes with _PAD bytes after it."""
    n = len(s)
    lengths = e - s
    width = int(lengths.max())
    C = np.lib.stride_tricks.sliding_window_view(cls, width)[s]          # (n, width)
    C = np.where(np.arange(width) < lengths[:, None], C, _OTHER)
    is_point, is_exp, is_sign = C == _POINT, C == _EXP, C == _SIGN
    n_point, n_exp, n_sign = is_point.sum(axis=1), is_exp.sum(axis=1), is_sign.sum(axis=1)
    if n_point.max() > 1 or n_exp.max() > 1:
        return None
    has_exp = n_exp > 0
    mark = np.where(has_exp, is_exp.argmax(axis=1), lengths)     # exponent mark, or the end
    point = np.where(n_point > 0, is_point.argmax(axis=1), mark)  # the point (implied at the end)
    if np.any(point > mark):
        return None
    lead = C[:, 0] == _SIGN
    after_mark = C[np.arange(n), np.minimum(mark + 1, width - 1)] == _SIGN
    exp_sign = has_exp & (mark + 1 < lengths) & after_mark
    if np.any(n_sign != lead.astype(int) + exp_sign):
        return None                                      # a sign anywhere else
    int_digits = point - lead
    frac = np.where(n_point > 0, mark - point - 1, 0)
    exp_digits = np.where(has_exp, lengths - mark - 1 - exp_sign, 0)
    if np.any(int_digits + frac < 1) or np.any(has_exp & (exp_digits < 1)):
        return None
    K, F = int(int_digits.max()), int(frac.max())
    slow = np.zeros(n, bool)
    if K + F > 18:                                       # too many digits for an exact int64
        return np.zeros(n), np.ones(n, bool)
    # the mantissa, aligned at the point (column K), weights 10^(F + K - 1) ... 10^0
    j = np.arange(K + 1 + F)
    D = np.lib.stride_tricks.sliding_window_view(padded, K + 1 + F)[_PAD + s + point - K]
    inside = (j >= K - int_digits[:, None]) & (j <= K + frac[:, None]) & (j != K)
    w = np.zeros(K + 1 + F, np.int64)
    w[:K] = _IPOW10[F + K - 1:F - 1 if F else None:-1] if K else w[:0]
    w[K + 1:] = _IPOW10[F - 1::-1] if F else w[:0]
    M = np.where(inside, D.astype(np.int64) - ord("0"), 0) @ w
    exponent = np.full(n, -F, np.int64)               # M carries F decimals in every row
    if has_exp.any():
        slow |= exp_digits > 4
        E = np.lib.stride_tricks.sliding_window_view(padded, 4)[_PAD + e - 4].astype(np.int64)
        E = np.where(np.arange(4) >= 4 - np.minimum(exp_digits, 4)[:, None], E - ord("0"), 0)
        ev = E @ _IPOW10[3::-1]
        negative_exp = exp_sign & (padded[_PAD + s + np.minimum(mark + 1, lengths - 1)] == ord("-"))
        exponent += np.where(negative_exp, -ev, ev)
    value, slow_scale = _scale(M, exponent)
    negative = lead & (padded[_PAD + s] == ord("-"))
    if negative.any():
        np.negative(value, out=value, where=negative)
    return value, slow | slow_scale


def _scale(M, k):
    """Correctly rounded M * 10^k for int64 M >= 0 and int k: (values, mask of the few values
    left to float())."""
    k = np.broadcast_to(k, M.shape)
    k_min, k_max = int(k.min()), int(k.max())
    Md = M.astype(float)
    if k_min == k_max and -22 <= k_min <= 22:
        value = Md * _POW10[k_min] if k_min >= 0 else Md / _POW10[-k_min]
    else:
        kk = np.clip(k, -22, 22)
        if k_max <= 0:
            value = Md / _POW10[-kk]
        elif k_min >= 0:
            value = Md * _POW10[kk]
        else:
            value = np.where(kk >= 0, Md * _POW10[np.maximum(kk, 0)], Md / _POW10[np.maximum(-kk, 0)])
    slow = M >= 2 ** 53
    if k_min < -22 or k_max > 22:
        slow |= np.abs(k) > 22
    if not slow.any():
        return value, slow
    if _LONG_EXACT:
        idx = np.flatnonzero(slow & (np.abs(k) <= 27))
        if idx.size:
            Ml, kl = M[idx].astype(np.longdouble), k[idx]
            r = np.where(kl >= 0, Ml * _LPOW10[np.maximum(kl, 0)], Ml / _LPOW10[np.maximum(-kl, 0)])
            d = r.astype(float)
            # r is M 10^k rounded once to 64 bits: rounding it to a double is exact unless r
            # is a midpoint between two doubles (then float() decides)
            toward = np.nextafter(d, np.where(r > d, np.inf, -np.inf))
            midpoint = (r != d) & (r == (d.astype(np.longdouble) + toward) / 2)
            value[idx] = d
            slow[idx[~midpoint]] = False
    return value, slow
def check_time(path, time, what="time") -> None:
    """Strictly increasing time: name the first row where it repeats or goes backwards."""
    dt = np.diff(time)
    bad = np.flatnonzero(dt <= 0.0)
    if bad.size:
        k = int(bad[0]) + 1
        verb = "repeats" if dt[k - 1] == 0.0 else "goes backwards"
        raise InputError(f"{path}: row {k + 2}: {what} {verb} ({time[k]!r} after {time[k - 1]!r})")


@contextmanager
def atomic_output(path, binary=False):
    """Open `path` for writing (text, or bytes with binary=True) through a temporary file in the
    same folder; rename on success, with the permissions a plain open() would give (umask).

    On any exception the temporary file is removed and `path` is left untouched.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{path}: output folder {folder} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    try:
        with (os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="")) as fh:
            yield fh
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_table(path, columns: dict[str, np.ndarray], fmt: dict[str, str] | None = None) -> None:
    """Write {column: array} as CSV atomically; fmt maps a column to a printf format (default
    '%.9g'). The text is np.savetxt's (see format_rows), written WRITE_BLOCK_ROWS at a time."""
    fmt = fmt or {}
    names = list(columns)
    arrays = {n: np.atleast_1d(np.asarray(columns[n], dtype=float)) for n in names}
    rows = len(arrays[names[0]]) if names else 0
    with atomic_output(path) as fh:
        writer = CsvWriter(fh, {n: fmt.get(n, "%.9g") for n in names})
        writer.write_header()
        for lo in range(0, rows, WRITE_BLOCK_ROWS):
            writer.write({n: a[lo:lo + WRITE_BLOCK_ROWS] for n, a in arrays.items()})


WRITE_BLOCK_ROWS = 20000        # rows formatted at a time by write_table


class CsvWriter:
    """Writes blocks of {column: array} rows to an open file (text or binary), the header first.

    `formats` maps each column, in output order, to a printf format; '%.Nf' (N <= 17) and
    '%.Ne' (N <= 14) are formatted by format_rows (the C kernel, else numpy), byte for byte
    what printf writes, any other format by Python's % operator. Columns of a block not in
    `formats` are dropped.
    """

    def __init__(self, fh, formats: dict[str, str]):
        self.fh = fh
        self.names = list(formats)
        self.formats = [formats[n] for n in self.names]
        self.rows = 0
        self._header_done = False

    def _put(self, data: bytes):
        fh = self.fh
        if isinstance(fh, _io.TextIOBase):
            fh.flush()
            fh.buffer.write(data)
        else:
            fh.write(data)

    def write_header(self):
        if not self._header_done:
            self._put((",".join(self.names) + "\n").encode())
            self._header_done = True

    def write(self, block: dict):
        """Append the rows of `block` (arrays of equal length, at least the writer's columns)."""
        self.write_header()
        arrays = [block[n] for n in self.names]
        if len(arrays) and len(arrays[0]):
            self._put(format_rows(arrays, self.formats))
            self.rows += len(arrays[0])


_FORMAT = re.compile(r"%\.(\d+)([fe])")
_DIGITS4 = np.frombuffer(b"".join(b"%04d" % i for i in range(10000)), np.uint32)  # 4 chars each
_SPLIT = 134217729.0                                    # 2^27 + 1 (Veltkamp splitting)
_CSV_KERNEL = compiled.load("_csvformat")             # the C formatter, or None
_EXACT_MAX_DIGITS = {"f": 17, "e": 14}      # the most digits either exact path writes


def format_rows(columns, formats) -> bytes:
    """CSV text of the rows of `columns` (1-d arrays of equal length), one printf format per
    column: the bytes np.savetxt(fmt=formats, delimiter=',') writes.

    When the C extension ins_gnss._csvformat is built (_CSV_KERNEL) and every format is
    '%.Nf' (N <= 17) or '%.Ne' (N <= 14), it writes the text from the float64 columns (read
    in place, strided views included; other dtypes are converted once), exactly rounded as
    printf rounds (see its source). Otherwise this numpy code does the same:
    '%.Nf' and '%.Ne' are formatted with numpy arithmetic: |x| is scaled by a power of ten and
    rounded to an integer as printf rounds (to nearest, ties to even, on the exact binary value:
    where the product's rounding error could matter it is recovered by Dekker's two-product),
    and the digits are written, up to four at a time from a table, into 4-byte words of a
    (rows, words) uint32 matrix laid out once per block; the padding bytes (NUL: an absent
    sign, suppressed leading zeros, word tails) are then deleted. Values the fast path cannot do
    exactly (not finite, too many digits) and all other formats go through Python's %.
    """
    if _CSV_KERNEL is not None and len(columns):
        spec = _kernel_spec(formats)
        if spec is not None:
            return _CSV_KERNEL.format_rows([np.asarray(x, dtype=np.float64) for x in columns],
                                           spec)
    n = len(columns[0])
    items = []
    for i, (x, fmt) in enumerate(zip(columns, formats)):
        if i:
            items.append(("c", ord(",")))
        items.extend(_field_items(np.asarray(x, dtype=float), fmt))
    items.append(("c", ord("\n")))
    words = _pack(items)
    rows = np.zeros((n, len(words)), np.uint32)
    for j, parts in enumerate(words):
        const, acc = 0, None
        for kind, data, offset, extra in parts:
            if kind == "c":
                const |= data << (8 * offset)
                continue
            if kind == "v":
                term = data.astype(np.uint32) << np.uint32(8 * offset)
            else:                                        # digits: data < 10^L, L = extra[0]
                size, blank = extra
                term = _DIGITS4[data.astype(np.intp)]
                shift = 8 * (4 - size - offset)
                if shift:
                    term >>= np.uint32(shift)
                term &= _BYTE_MASKS[offset, size, 0] if blank is None else \
                    _BYTE_MASKS[offset, size][blank]
            acc = term if acc is None else (acc | term)
        if acc is None:
            rows[:, j] = const
        elif const:
            np.bitwise_or(acc, np.uint32(const), out=rows[:, j])
        else:
            rows[:, j] = acc
    return rows.tobytes().replace(b"\0", b"")          # faster than translate: few NULs


def _kernel_spec(formats):
    """The _csvformat spec of `formats` (per column the kind b'f' or b'e' and the number of
    digits, one byte each), or None if a format is not one the extension writes."""
    spec = bytearray()
    for fmt in formats:
        m = _FORMAT.fullmatch(fmt)
        if m is None or int(m.group(1)) > _EXACT_MAX_DIGITS[m.group(2)]:
            return None
        spec += bytes((ord(m.group(2)), int(m.group(1))))
    return bytes(spec)


def _byte_masks():
    """_BYTE_MASKS[o, L, b]: the uint32 keeping bytes o+b .. o+L-1 (little-endian byte order)."""
    masks = np.zeros((4, 5, 5), np.uint32)
    for o in range(4):
        for size in range(5):
            for b in range(5):
                m = 0
                for byte in range(o + min(b, size), min(o + size, 4)):
                    m |= 0xFF << (8 * byte)
                masks[o, size, b] = m
    return masks


_BYTE_MASKS = _byte_masks()


def _pack(items):
    """Lay the row's items out in 4-byte words: a run of digits is split into pieces that each
    fit the rest of a word. Returns a list of words, each a list of (kind, data, offset, extra):
    'c' constant byte, 'v' byte array, 'd' digit piece (values, (size, blank counts or None))."""
    words, current, offset = [], [], 0

    def flush():
        nonlocal current, offset
        words.append(current)
        current, offset = [], 0

    for item in items:
        if item[0] in ("c", "v"):
            if offset == 4:
                flush()
            current.append((item[0], item[1], offset, None))
            offset += 1
            continue
        _, R, ndigits, zeros = item                    # a run of ndigits digits of R
        sizes = []
        left, at = ndigits, offset
        while left:
            if at == 4:
                at = 0
            size = min(left, 4 - at)
            sizes.append(size)
            left -= size
            at += size
        pieces = []                                      # from the right: value of each piece
        r = R
        for size in reversed(sizes):
            q = np.floor(r / _POW10[size])
            pieces.append(r - q * _POW10[size])          # exact: r < 2^52
            r = q
        pieces.reverse()
        before = 0
        for size, piece in zip(sizes, pieces):
            if offset == 4:
                flush()
            blank = None if zeros is None else np.clip(zeros - before, 0, size)
            current.append(("d", piece, offset, (size, blank)))
            offset += size
            before += size
    if current:
        words.append(current)
    return words


def _field_items(x, fmt):
    """The items (see _pack) of one column."""
    m = _FORMAT.fullmatch(fmt)
    items = None
    if m is not None and x.size and _LITTLE_ENDIAN and np.isfinite(x).all():
        digits = int(m.group(1))
        if m.group(2) == "f" and digits <= _EXACT_MAX_DIGITS["f"]:
            items = _fixed_items(x, digits)
        elif m.group(2) == "e" and digits <= _EXACT_MAX_DIGITS["e"]:
            items = _scientific_items(x, digits)
    if items is None:                                    # Python's printf, as np.savetxt
        text = np.array([fmt % v for v in x.tolist()] or [""], dtype=bytes)[:len(x)]
        field = text.view(np.uint8).reshape(len(x), -1) if len(x) else np.zeros((0, 1), np.uint8)
        items = [("v", field[:, j], None) for j in range(field.shape[1])]
        items = [(k, v) for k, v, _ in items]
    return items


def _sign_item(x):
    negative = np.signbit(x)
    return [("v", negative.astype(np.uint8) * np.uint8(ord("-")))] if negative.any() else []


def _fixed_items(x, d):
    """'%.{d}f' of finite x, or None when |x| 10^d is too large for exact float integers."""
    ax = np.abs(x)
    if ax.max() * _POW10[d] >= 2.0 ** 52:
        return None
    R = _round_scaled(ax, d)
    whole = np.floor(R / _POW10[d])                      # exact (R < 2^52)
    Q = len(str(int(whole.max())))                       # integer digits (at least 1)
    zeros = None
    if Q > 1 and whole.min() < _POW10[Q - 1]:            # leading zeros become padding
        zeros = np.full(len(x), Q - 1, np.int64)
        for k in range(1, Q):
            zeros -= whole >= _POW10[k]
    items = _sign_item(x) + [("d", whole, Q, zeros)]
    if d:
        items += [("c", ord(".")), ("d", R - whole * _POW10[d], d, None)]
    return items


def _scientific_items(x, P):
    """'%.{P}e' of finite x (decimal exponents -99..99), or None."""
    ax = np.abs(x)
    zero = ax == 0
    E = np.floor(np.log10(np.where(zero, 1.0, ax))).astype(np.int64)
    lo, hi = _POW10[P], _POW10[P + 1]
    R = np.zeros(len(x))
    todo = np.flatnonzero(~zero)
    for _ in range(3):                                   # log10 may be one off near 10^E
        if not todo.size:
            break
        k = P - E[todo]
        if k.min() < 0 or k.max() > 22:
            return None
        R[todo] = _round_scaled(ax[todo], k)
        big, small = R[todo] >= hi, R[todo] < lo
        E[todo[big]] += 1
        E[todo[small]] -= 1
        todo = todo[big | small]
    if todo.size or np.abs(E).max() > 99:
        return None
    E[zero] = 0
    lead = np.floor(R / _POW10[P])
    items = _sign_item(x) + [("d", lead, 1, None)]
    if P:
        items += [("c", ord(".")), ("d", R - lead * _POW10[P], P, None)]
    items += [("c", ord("e")),
              ("v", np.where(E < 0, np.uint8(ord("-")), np.uint8(ord("+")))),
              ("d", np.abs(E).astype(float), 2, None)]
    return items


def _round_scaled(ax, k):
    """round-half-even(ax * 10^k) of the exact product, as an integer-valued float (ax >= 0,
    0 <= k <= 22 scalar or array, ax 10^k < 2^52)."""
    S = _POW10[k]
    p = ax * S
    r = np.rint(p)
    frac = p - r                                         # exact
    # |product error| <= ulp(p) / 2 <= max(p) 2^-53: only near a half can it change r
    near = np.flatnonzero(np.abs(np.abs(frac) - 0.5) <= float(p.max()) * 2.0 ** -52)
    if near.size:
        a = ax[near]
        b = S if np.ndim(S) == 0 else S[near]
        pn = p[near]
        c = _SPLIT * a
        a_hi = c - (c - a)
        a_lo = a - a_hi
        c = _SPLIT * b
        b_hi = c - (c - b)
        b_lo = b - b_hi
        err = ((a_hi * b_hi - pn) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo   # a b - pn exactly
        fr, rn = frac[near], r[near]
        odd = np.fmod(rn, 2.0) != 0
        above, below = (fr - 0.5) + err, (fr + 0.5) + err
        up = (above > 0) | ((above == 0) & odd)
        down = (below < 0) | ((below == 0) & odd)
        r[near] = rn + up - down
    return r


# ---------------------------------------------------------------------------- IMU and GNSS files
STANDARD_GRAVITY = 9.80665               # m/s^2 per g
MAX_PLAUSIBLE_RATE = 35.0                # rad/s (2000 deg/s, the largest common MEMS range)
PLAUSIBLE_SPECIFIC_FORCE = (2.0, 40.0)   # m/s^2: median |f| of any log on Earth lies inside


class ImuData:
    """IMU samples as increments over (t_{k-1}, t_k]: time (n,), dtheta_b (n, 3) rad,
    dv_b (n, 3) m/s. `form` is the input form ('increments' or 'rates'). The first row's
    interval start is unknown; `first_interval` is taken as the second row's."""

    def __init__(self, path, time, dtheta_b, dv_b, form):
        self.path, self.time, self.dtheta_b, self.dv_b, self.form = path, time, dtheta_b, dv_b, form

    def __len__(self):
        return len(self.time)


def read_imu(path) -> ImuData:
    """Read an IMU CSV of either INTERFACE.md form (detected from the header) and validate it:
    strictly increasing time, finite numbers, and units (rad, rad/s, m/s, m/s^2) plausible."""
    path = Path(path)
    names = _header(path)
    if all(c in names for c in IMU_INCREMENT_COLUMNS):
        form, columns = "increments", IMU_INCREMENT_COLUMNS
    elif all(c in names for c in IMU_RATE_COLUMNS):
        form, columns = "rates", IMU_RATE_COLUMNS
    else:
        inc = [c for c in IMU_INCREMENT_COLUMNS if c not in names]
        rate = [c for c in IMU_RATE_COLUMNS if c not in names]
        missing = inc if len(inc) <= len(rate) else rate
        raise InputError(f"{path}: missing IMU column {missing[0]!r} (expected "
                         f"{','.join(IMU_INCREMENT_COLUMNS)} or {','.join(IMU_RATE_COLUMNS)})")
    data = _read_numbers(path, names, columns, "IMU")
    index = [names.index(c) for c in columns]
    time = data[:, index[0]]
    if len(time) < 2:
        raise InputError(f"{path}: needs at least 2 IMU rows, found {len(time)}")
    check_time(path, time)
    a, b = _triple(data, index[1:4]), _triple(data, index[4:7])   # views when adjacent
    dt = np.diff(time, prepend=2 * time[0] - time[1])
    _check_imu_units(path, form, columns, a, b, dt)
    if form == "rates":                          # rates -> increments, in place
        a *= dt[:, None]
        b *= dt[:, None]
    return ImuData(path, time, a, b, form)


def _triple(data, cols):
    """data[:, cols] for 3 columns: a view if they are adjacent and in order, else a copy."""
    if cols == list(range(cols[0], cols[0] + 3)):
        return data[:, cols[0]:cols[0] + 3]
    return data[:, cols]


_UNITS_CHUNK = 65536             # rows per step of the unit checks (bounded temporaries)


def _check_imu_units(path, form, columns, a, b, dt):
    """Median |f| and peak |omega| plausible. a, b: the file's columns (increments or rates)."""
    n = len(dt)
    f_norm = np.empty(n)
    peak = np.zeros(3)
    for lo in range(0, n, _UNITS_CHUNK):
        sl = slice(lo, lo + _UNITS_CHUNK)
        if form == "rates":
            omega, f = a[sl], b[sl]
        else:
            omega, f = a[sl] / dt[sl, None], b[sl] / dt[sl, None]
        f_norm[sl] = np.sqrt(np.add.reduce(f * f, axis=1))      # = np.linalg.norm(f, axis=1)
        np.maximum(peak, np.abs(omega).max(axis=0), out=peak)
    f_median = np.median(f_norm)
    del f_norm
    low, high = PLAUSIBLE_SPECIFIC_FORCE
    what = "accelerometer" if form == "rates" else "velocity increment"
    cols = ",".join(columns[4:7])
    if f_median < low:
        hint = " (in g instead of m/s^2?)" if 0.5 < f_median < 2.0 else ""
        raise InputError(f"{path}: columns {cols}: median specific force {f_median:.4g} m/s^2 is "
                         f"far below gravity, wrong {what} units{hint}")
    if f_median > high:
        raise InputError(f"{path}: columns {cols}: median specific force {f_median:.4g} m/s^2 is "
                         f"far above gravity, wrong {what} units")
    if peak.max() > MAX_PLAUSIBLE_RATE:
        k = int(np.argmax(peak))
        omega_k = a[:, k] if form == "rates" else a[:, k] / dt
        row = int(np.argmax(np.abs(omega_k))) + 2
        raise InputError(f"{path}: row {row}: column {columns[1 + k]!r}: angular rate "
                         f"{omega_k[row - 2]:.4g} rad/s exceeds {MAX_PLAUSIBLE_RATE:g} rad/s "
                         "(deg/s instead of rad/s?)")


class GnssData:
    """GNSS fixes as arrays: time (n,), lat/lon (deg), height (m), sigma_ned (n, 3) m or None,
    vel_ned (n, 3) m/s or None, sigma_vel (n, 3) or None; `rows` are file line numbers."""

    def __init__(self, path, time, lat, lon, height, sigma_ned, vel_ned, sigma_vel):
        self.path, self.time, self.lat, self.lon, self.height = path, time, lat, lon, height
        self.sigma_ned, self.vel_ned, self.sigma_vel = sigma_ned, vel_ned, sigma_vel
        self.rows = np.arange(2, len(time) + 2)

    def __len__(self):
        return len(self.time)


def _optional_block(path, table, names, columns, what):
    present = [c for c in columns if c in names]
    if not present:
        return None
    if len(present) != len(columns):
        missing = [c for c in columns if c not in names]
        raise InputError(f"{path}: {what} columns incomplete: missing {missing[0]!r}")
    return np.column_stack([table[c] for c in columns])


def read_gnss(path) -> GnssData:
    """Read and validate a GNSS CSV (INTERFACE.md): lat/lon in degrees, sigmas > 0."""
    path = Path(path)
    table = read_table(path, GNSS_POSITION_COLUMNS, "GNSS")
    names = list(table)
    time = table["time"]
    check_time(path, time)
    lat, lon, height = table["lat"], table["lon"], table["height"]
    for name, values, bound in (("lat", lat, 90.0), ("lon", lon, 360.0)):
        bad = np.flatnonzero(np.abs(values) > bound)
        if bad.size:
            raise InputError(f"{path}: row {bad[0] + 2}: {name} {values[bad[0]]!r} is out of "
                             f"range for degrees")
    bad = np.flatnonzero(np.abs(height) > 1.0e6)
    if bad.size:
        raise InputError(f"{path}: row {bad[0] + 2}: height {height[bad[0]]!r} m is implausible")
    sigma = _optional_block(path, table, names, GNSS_SIGMA_COLUMNS, "sigma")
    vel = _optional_block(path, table, names, GNSS_VELOCITY_COLUMNS, "velocity")
    sigma_vel = _optional_block(path, table, names, GNSS_VELOCITY_SIGMA_COLUMNS, "velocity sigma")
    for block, cols in ((sigma, GNSS_SIGMA_COLUMNS), (sigma_vel, GNSS_VELOCITY_SIGMA_COLUMNS)):
        if block is not None and np.any(block <= 0):
            r, c = np.argwhere(block <= 0)[0]
            raise InputError(f"{path}: row {r + 2}: {cols[c]} must be > 0, got {block[r, c]!r}")
    if vel is not None and np.abs(vel).max() > 1000.0:
        r, c = np.unravel_index(np.argmax(np.abs(vel)), vel.shape)
        raise InputError(f"{path}: row {r + 2}: {GNSS_VELOCITY_COLUMNS[c]} {vel[r, c]!r} m/s "
                         "is implausible")
    return GnssData(path, time, lat, lon, height, sigma, vel, sigma_vel)


ODOMETER_COLUMNS = ("time", "speed")
MAX_PLAUSIBLE_SPEED = 150.0              # m/s (540 km/h): beyond it the file is not in m/s


class OdometerData:
    """Odometer speeds as arrays: time (n,) s, speed (n,) m/s (signed, positive forward);
    `rows` are file line numbers."""

    def __init__(self, path, time, speed):
        self.path, self.time, self.speed = path, time, speed
        self.rows = np.arange(2, len(time) + 2)

    def __len__(self):
        return len(self.time)


def read_odometer(path) -> OdometerData:
    """Read and validate an odometer CSV `time,speed` (s, m/s signed; extra columns ignored):
    InputError naming the row for a missing column, a non-finite value, time that does not
    increase, or a speed beyond MAX_PLAUSIBLE_SPEED (km/h or mph instead of m/s?)."""
    path = Path(path)
    table = read_table(path, ODOMETER_COLUMNS, "odometer")
    time, speed = table["time"], table["speed"]
    check_time(path, time)
    bad = np.flatnonzero(np.abs(speed) > MAX_PLAUSIBLE_SPEED)
    if bad.size:
        raise InputError(f"{path}: row {bad[0] + 2}: speed {float(speed[bad[0]])!r} m/s is implausible "
                         f"(over {MAX_PLAUSIBLE_SPEED:g} m/s: km/h instead of m/s?)")
    return OdometerData(path, time, speed)
