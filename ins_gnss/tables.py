"""Numeric tables in CSV or Parquet files, read and written in blocks with pyarrow.

A table is a set of named float64 columns. The file's extension chooses the format: `.parquet`
is Parquet (any numeric column types, read as float64), anything else is CSV: a header row of
column names (a UTF-8 byte-order mark and quotes around names are accepted), then one row per
line of comma-separated numbers. Blank lines and `#` comments are skipped, as np.loadtxt skips
them; every value of a column that is read must be a finite number.

Columns are either *known* (the caller names them: required or optional ones of a schema) or
unknown. An unknown column is read while it holds numbers and dropped from the table at its first
text or empty value (a receiver's `RTK` status column, an empty column left by a spreadsheet); a
bad value in a known column is an error naming the file, the row and the column. Rows are named
by file line (the header is line 1) in CSV files and by data row (the first is 1) in Parquet.

A CSV file may be compressed with gzip, bz2 or zstd (known by its first bytes, whatever its
name: `imu.csv.gz`, `.bz2`, `.zst`), and may be a pipe or stdin (`-`, `<(zcat imu.csv.gz)`): it
is read once, front to back (_CsvSource); a run that would need a pipe's rows a second time is
refused by name. Lines may end in LF, CR LF or (old Mac files) CR alone.

CSV is parsed by pyarrow block by block (whole lines, about BLOCK_BYTES each); a block that
pyarrow refuses or that holds a non-finite value is parsed again line by line in Python, which
names the offending line. Values are exactly those of float() (correctly rounded).
Written CSV holds each value rounded to the column's stated precision (a printf format such as
'%.6f' or '%.8e') in the shortest text that reads back as that double.
"""
from __future__ import annotations

import math
import os
import re
import stat
import sys
import weakref
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from .errors import InputError

BLOCK_BYTES = 1 << 22          # CSV text parsed per block (bounds the temporaries)
PARQUET_BLOCK_ROWS = 1 << 16   # rows per block read from Parquet
HEADER_BYTES = 1 << 16         # CSV text read at a time while looking for the header's end
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
                     r"|[+-]?(?:nan|inf|infinity)", re.IGNORECASE)


def is_parquet(path) -> bool:
    return Path(path).suffix.lower() == ".parquet"


def _parquet():
    import pyarrow.parquet as pq            # only where a Parquet file is used (import time)
    return pq


def _polars():
    """polars, where installed (the optional extra 'fast-csv'), else None (pyarrow writes).
    polars formats the same shortest round-trip text about 3x faster than pyarrow (120,000 rows x
    31 columns: 0.47 s against 1.33 s of CPU) but its library adds about 60 MB of resident
    memory, which a 10-hour run cannot spare under 300 MB; so it is an extra, not the default
    (docs/performance.md). INS_GNSS_CSV_WRITER=pyarrow keeps pyarrow's where both are."""
    if os.environ.get("INS_GNSS_CSV_WRITER", "") == "pyarrow":
        return None
    try:
        import polars
    except ImportError:
        return None
    return polars


def _unreadable(path, exc) -> InputError:
    if isinstance(exc, FileNotFoundError):
        return InputError(f"{path}: file not found")
    if isinstance(exc, IsADirectoryError):
        return InputError(f"{path}: is a directory, not a data file")
    return InputError(f"{path}: cannot be read ({exc.__class__.__name__}: {exc})")


# The first bytes of the compressed forms read (by the stdlib's gzip and bz2, pyarrow's zstd
# codec) and of those refused with a hint.
_COMPRESSED = ((b"\x1f\x8b", "gzip"), (b"BZh", "bz2"), (b"\x28\xb5\x2f\xfd", "zstd"))
_NOT_READ = ((b"\xfd7zXZ\x00", "xz-compressed: not read (gzip, bz2 and zstd are); "
                                 "decompress it first (xz -d)"),
             (b"PK\x03\x04", "a zip archive, not a CSV file: unzip it first"),
             (b"PAR1", "a Parquet file, which is read from its end: give it as a regular "
                       "file named .parquet, not through a pipe or stdin"))
_PIPES_READ = weakref.WeakValueDictionary()     # (st_dev, st_ino) of a pipe -> its _CsvSource


class _CsvSource:
    """The bytes of a CSV file in order, read once: a regular file, a pipe or stdin ('-'),
    gzip/bz2/zstd-compressed or not (by its first bytes). read(n) gives up to about n bytes
    (b"" at the end) with CR-only line ends turned into LF once set_cr_only() is called;
    errors (a truncated or corrupt compressed stream, an I/O error) are InputErrors naming the
    file. A pipe (anything but a regular file) can be opened once while the source that read
    it lives: a second open (the same pipe given twice, or a run that reads a file again) is
    refused, as its rows are gone."""

    def __init__(self, path):
        self.path = path
        self.stdin = str(path) == "-"
        try:
            raw = sys.stdin.buffer if self.stdin else open(path, "rb")
        except (OSError, AttributeError) as exc:
            raise _unreadable(path, exc) from None
        self._raw, self._stream, self._cr_only, self._held, self._pushed = raw, raw, False, b"", b""
        try:
            info = os.fstat(raw.fileno())
        except (OSError, ValueError):
            info = None
        self.regular = not self.stdin and info is not None and stat.S_ISREG(info.st_mode)
        if not self.regular and info is not None:
            key = (info.st_dev, info.st_ino)
            if key in _PIPES_READ:
                self.close()
                raise InputError(f"{path}: a pipe or stdin is read once, and its rows were read "
                                 "already (the same pipe given twice, or a run that reads the "
                                 "file again: [imu] time_offset, [vehicle] zero_velocity); save "
                                 "it to a file first")
            _PIPES_READ[key] = self
        self.compression = None
        try:
            magic = raw.peek(8)[:8]
        except OSError as exc:
            self.close()
            raise _unreadable(path, exc) from None
        for prefix, hint in _NOT_READ:
            if magic.startswith(prefix):
                self.close()
                raise InputError(f"{path}: {hint}")
        for prefix, kind in _COMPRESSED:
            if magic.startswith(prefix):
                self.compression = kind
                self._stream = self._decompressed(kind)

    def _decompressed(self, kind):
        if kind == "gzip":
            import gzip
            return gzip.GzipFile(fileobj=self._raw, mode="rb")
        if kind == "bz2":
            import bz2
            return bz2.BZ2File(self._raw, "rb")
        if not pa.Codec.is_available("zstd"):
            self.close()
            raise InputError(f"{self.path}: zstd-compressed, and this pyarrow was built without "
                             "zstd: decompress it first (zstd -d) or install a pyarrow wheel")
        return pa.CompressedInputStream(pa.PythonFile(self._raw, mode="r"), "zstd")

    def push_back(self, data: bytes):
        """Give `data` (bytes read from this source) back: the next read starts with them."""
        self._pushed, self._held = data + self._held, b""

    def set_cr_only(self):
        """From now on CR ends a line (CR LF stays one line end)."""
        self._cr_only = True

    def read(self, n) -> bytes:
        if not self._cr_only:
            return self._read(n)
        while True:
            chunk = self._read(n)
            data, self._held = self._held + chunk, b""
            if chunk and data.endswith(b"\r"):                 # a '\n' may come next
                data, self._held = data[:-1], b"\r"
                if not data:
                    continue
            return data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")

    def _read(self, n) -> bytes:
        if self._pushed:
            data, self._pushed = self._pushed, b""
            return data
        try:
            return self._stream.read(n)
        except (OSError, EOFError, ValueError, pa.ArrowException) as exc:
            if self.compression is None:
                raise _unreadable(self.path, exc) from None
            raise InputError(f"{self.path}: {self.compression} data is truncated or corrupt "
                             f"({exc.__class__.__name__}: {exc})") from None

    def close(self):
        """Release the file (stdin stays open: pyarrow's zstd stream would close it too)."""
        for stream in () if self.stdin else (self._stream, self._raw):
            if stream is not None:
                try:
                    stream.close()
                except Exception:                             # closing after an error
                    pass
        self._stream = self._raw = None


class Block:
    """Rows of a table: {name: float64 (n,)} and where they are in the file."""

    def __init__(self, columns: dict, first_row: int, parquet: bool, lines=None):
        self.columns = columns
        self.first_row = first_row          # CSV: line of the first row; Parquet: data row
        self.parquet = parquet
        self.lines = lines                  # CSV rows not on consecutive lines: their lines

    def __len__(self):
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def row(self, i) -> str:
        """'row N' (CSV line) or 'data row N' (Parquet) of the block's i-th row."""
        if self.parquet:
            return f"data row {self.first_row + int(i)}"
        return f"row {int(self.lines[i]) if self.lines is not None else self.first_row + int(i)}"


class TableReader:
    """A CSV or Parquet table opened for block reading. `names`: the columns in the file;
    `required`: columns that must be there (else InputError naming the first missing one, with
    the header found); `known`: the columns the caller understands (required included);
    unknown=False: the other columns are not read at all (CSV: not converted)."""

    def __init__(self, path, required=(), optional=(), what="CSV", unknown=True):
        self.path = Path(path)
        self.what = what
        self.parquet = is_parquet(self.path)
        self.names = self._parquet_names() if self.parquet else self._csv_header()
        if len(set(self.names)) != len(self.names):
            dup = next(n for n in self.names if self.names.count(n) > 1)
            raise InputError(f"{self.path}: column {dup!r} appears twice in the header")
        missing = [c for c in required if c not in self.names]
        if missing:
            raise InputError(f"{self.path}: missing column {missing[0]!r} in the {what} header "
                             f"(found: {','.join(self.names)})")
        self.known = [n for n in self.names if n in set(required) | set(optional)]
        self.unknown_numeric = None if unknown else set()  # decided from the first block

    # ------------------------------------------------------------------ header / schema
    def _csv_header(self) -> list[str]:
        source, line = self._open_csv()
        if source.regular:
            source.close()                   # blocks() opens it again
            self._source = None
        else:
            self._source = source            # a pipe: its rows follow, read once
        self._pipe = None if source.regular else source    # lives as long as the reader
        try:
            text = line.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            if self._source is not None:
                self._source.close()
            raise InputError(f"{self.path}: not a text CSV file: the header is not UTF-8 "
                             f"({exc.reason} at byte {exc.start})") from None
        names = [h.strip().strip('"').strip() for h in text.strip().split(",")]
        if not text.strip() or names == [""]:
            raise InputError(f"{self.path}: empty file, expected a header row")
        return names

    def _open_csv(self):
        """(a _CsvSource of the file whose next read gives the line after the header, the
        header line's bytes). The first line end decides the file's line ends: a CR alone
        makes it an old-Mac file, read with every CR a line end."""
        source = _CsvSource(self.path)
        data, size = b"", min(BLOCK_BYTES, HEADER_BYTES)
        while True:
            chunk = source.read(size)
            data += chunk
            lf, cr = data.find(b"\n"), data.find(b"\r")
            if cr >= 0 and (lf < 0 or cr < lf):
                if cr + 1 < len(data) or not chunk:
                    if data[cr + 1:cr + 2] != b"\n":
                        source.set_cr_only()
                    break
            elif lf >= 0 or not chunk:
                break
        source.push_back(data)               # read again, through the line-end rule
        data = b""
        while True:
            chunk = source.read(size)
            data += chunk
            end = data.find(b"\n")
            if end >= 0 or not chunk:
                end = len(data) if end < 0 else end + 1
                break
        source.push_back(data[end:])
        return source, data[:end]

    def _parquet_names(self) -> list[str]:
        try:
            self._pq_file = _parquet().ParquetFile(self.path)
        except OSError as exc:
            raise _unreadable(self.path, exc) from None
        except (pa.ArrowException, ValueError) as exc:
            raise InputError(f"{self.path}: not a readable Parquet file ({exc})") from None
        schema = self._pq_file.schema_arrow
        self._pq_numeric = [f.name for f in schema
                            if pa.types.is_integer(f.type) or pa.types.is_floating(f.type)
                            or pa.types.is_decimal(f.type)]
        return list(schema.names)

    # ------------------------------------------------------------------ blocks
    def blocks(self):
        """The table's rows in blocks (Block), every known column in each; unknown columns while
        they hold numbers. Raises InputError at the first bad value of a known column."""
        return self._parquet_blocks() if self.parquet else self._csv_blocks()

    def _parquet_blocks(self):
        bad = [n for n in self.known if n not in self._pq_numeric]
        if bad:
            raise InputError(f"{self.path}: column {bad[0]!r} is not numeric in the Parquet schema")
        columns = [n for n in self.names if n in self._pq_numeric
                   and (self.unknown_numeric is None or n in self.known)]
        row = 1
        try:
            batches = self._pq_file.iter_batches(batch_size=PARQUET_BLOCK_ROWS, columns=columns)
            for batch in batches:
                arrays = {}
                for name in columns:
                    col = batch.column(name)
                    if col.null_count and name in self.known:
                        i = int(np.flatnonzero(col.is_null().to_numpy(zero_copy_only=False))[0])
                        raise InputError(f"{self.path}: data row {row + i}: column {name!r} "
                                         "is missing (null)")
                    arrays[name] = np.asarray(col.to_numpy(zero_copy_only=False), dtype=float)
                block = Block(arrays, row, True)
                self._check_finite(block)
                row += len(batch)
                yield block
        except (pa.ArrowException, OSError) as exc:
            raise InputError(f"{self.path}: cannot be read as Parquet ({exc})") from None

    def _csv_blocks(self):
        source, self._source = self._source, None
        if source is None:
            if self._pipe is not None:
                raise InputError(f"{self.path}: a pipe or stdin is read once, and its rows "
                                 "were read already")
            source, _ = self._open_csv()
        try:
            for first_line, data in _line_blocks(source):
                yield self._csv_block(first_line, data)
        finally:
            source.close()

    def _csv_block(self, first_line: int, data: bytes) -> Block:
        if self.unknown_numeric is None:
            self.unknown_numeric = self._numeric_unknown(data)
        wanted = [n for n in self.names if n in self.known or n in self.unknown_numeric]
        try:
            table = pacsv.read_csv(
                pa.py_buffer(data),
                read_options=pacsv.ReadOptions(column_names=self.names),
                parse_options=pacsv.ParseOptions(ignore_empty_lines=False),
                convert_options=pacsv.ConvertOptions(
                    include_columns=wanted, column_types={n: pa.float64() for n in wanted},
                    null_values=[], quoted_strings_can_be_null=False))
        except pa.ArrowInvalid:
            return self._scan(first_line, data)
        block = Block({n: table.column(n).to_numpy() for n in wanted}, first_line, False)
        if not all(np.isfinite(block.columns[n]).all() for n in self.known):
            return self._scan(first_line, data)
        return block

    def _numeric_unknown(self, data: bytes) -> set:
        """The unknown columns pyarrow reads as numbers in the first block."""
        unknown = [n for n in self.names if n not in self.known]
        if not unknown:
            return set()
        try:
            table = pacsv.read_csv(pa.py_buffer(data),
                                   read_options=pacsv.ReadOptions(column_names=self.names),
                                   convert_options=pacsv.ConvertOptions(include_columns=unknown))
        except pa.ArrowInvalid:
            return set(unknown)              # odd rows: the line scan decides
        return {n for n in unknown if pa.types.is_integer(table.column(n).type)
                or pa.types.is_floating(table.column(n).type)}

    def _scan(self, first_line: int, data: bytes) -> Block:
        """The block parsed line by line: blank lines and '#' comments skipped, every known
        column a finite number (else InputError naming line and column), an unknown column
        dropped at its first value that is not a number."""
        text = data.decode("utf-8", errors="replace").split("\n")[:-1]
        wanted = [n for n in self.names if n in self.known or n in self.unknown_numeric]
        index = {n: self.names.index(n) for n in wanted}
        values = {n: [] for n in wanted}
        lines = []
        for offset, raw in enumerate(text):
            line = first_line + offset
            fields = raw.split("#", 1)[0].strip()
            if not fields:
                continue
            fields = fields.split(",")
            if len(fields) != len(self.names):
                raise InputError(f"{self.path}: row {line}: {len(fields)} values, the header "
                                 f"has {len(self.names)}")
            lines.append(line)
            for name, i in index.items():
                field = fields[i].strip()
                x = float(field) if _NUMBER.fullmatch(field) else None
                if x is None or not math.isfinite(x):
                    if name not in self.known:
                        self.unknown_numeric.discard(name)
                        x = math.nan
                    elif x is None:
                        raise InputError(f"{self.path}: row {line}: column {name!r}: "
                                         f"{field!r} is not a number")
                    else:
                        raise InputError(f"{self.path}: row {line}: column {name!r} is "
                                         f"{field!r}, expected a finite number")
                values[name].append(x)
        kept = [n for n in wanted if n in self.known or n in self.unknown_numeric]
        return Block({n: np.array(values[n], dtype=float) for n in kept}, first_line, False,
                     np.array(lines, dtype=np.int64))

    def _check_finite(self, block: Block):
        for name in self.known:
            finite = np.isfinite(block.columns[name])
            if not finite.all():
                i = int(np.argmin(finite))
                raise InputError(f"{self.path}: {block.row(i)}: column {name!r} is "
                                 f"{float(block.columns[name][i])!r}, expected a finite number")


def _line_blocks(source):
    """(line number of the first line, bytes) of the rest of a _CsvSource (from the line after
    the header) in blocks of whole lines of about BLOCK_BYTES, each ending in '\\n'; the blank
    lines at the end of the file left out."""
    line = 2
    pending = None
    tail = b""
    while True:
        data = source.read(BLOCK_BYTES)
        if not data:
            break
        data = tail + data if tail else data
        cut = data.rfind(b"\n") + 1
        if not cut:
            tail = data
            continue
        if pending is not None:
            yield pending
            line += pending[1].count(b"\n")
        pending, tail = (line, data[:cut]), data[cut:]
    last = (pending[1] if pending is not None else b"") + tail
    last = last.rstrip(b"\r\n\t ")
    if last:
        yield (pending[0] if pending is not None else line), last + b"\n"


def read_columns(path, required=(), optional=(), what="CSV", with_rows=True, unknown=True):
    """The whole table: ({name: float64 array}, the row number of every row (CSV line or
    Parquet data row, see Block; None without with_rows)). Columns dropped in any block are
    dropped from the result; unknown=False reads the required and optional columns only."""
    reader = TableReader(path, required, optional, what, unknown)
    parts, rows = {}, []
    for block in reader.blocks():
        for name, values in block.columns.items():
            parts.setdefault(name, []).append(values)
        rows.append(row_numbers([block]) if with_rows else np.empty(len(block), np.int8))
        for name in [n for n in parts if n not in block.columns]:
            del parts[name]                    # dropped: text further down
    if not rows or not sum(len(r) for r in rows):
        raise InputError(f"{reader.path}: no data rows after the header")
    count = len(rows)
    columns = {n: np.concatenate(parts[n]) for n in reader.names
               if n in parts and len(parts[n]) == count}
    return columns, np.concatenate(rows) if with_rows else None


def join_blocks(a: Block, b: Block) -> Block:
    """The rows of a, then those of b (the columns of both)."""
    names = [n for n in a.columns if n in b.columns]
    lines = None if a.parquet else row_numbers([a, b])
    return Block({n: np.concatenate((a.columns[n], b.columns[n])) for n in names}, a.first_row,
                 a.parquet, lines)


def row_numbers(blocks) -> np.ndarray:
    """The file line (CSV) or data row (Parquet) of every row of `blocks`."""
    parts = []
    for b in blocks:
        parts.append(b.lines if b.lines is not None else b.first_row + np.arange(len(b)))
    return np.concatenate(parts) if parts else np.zeros(0, np.int64)


# ---------------------------------------------------------------------------------- writing
_FORMAT = re.compile(r"%\.(\d+)([feEg])|%d")
_EXACT = 2.0 ** 52             # |x| 10^k below this: x 10^k has a fractional part to round
_EXACT_POWERS = 22             # 10^k is a double exactly for k <= 22
_POWERS_OF_TEN = np.array([float(10 ** k) for k in range(_EXACT_POWERS + 1)])  # = 10.0 ** k


def rounded(x, fmt: str):
    """x rounded to the precision of printf format `fmt`: '%.Nf' N decimals, '%.Ne' N + 1 and
    '%.Ng' N significant digits, '%d' an integer; x itself for other formats. The rounding is
    rint(x 10^k) / 10^k, which for 10^k exact (|k| <= 22) gives the double nearest to the
    rounded decimal, so its shortest text is at most the format's digits (other k: the value of
    Python's printf text). Halfway cases may round either way (x 10^k is a rounded product)."""
    x = np.asarray(x, dtype=float)
    m = _FORMAT.fullmatch(fmt)
    if m is None:
        return x
    if fmt == "%d":
        return np.rint(x)
    digits, kind = int(m.group(1)), m.group(2)
    if kind == "f":
        with np.errstate(over="ignore", invalid="ignore"):
            r = np.round(x, digits)
            return np.where(np.abs(x) * 10.0 ** digits < _EXACT, r, x)   # else: x has fewer
    significant = digits + 1 if kind in "eE" else max(digits, 1)          # digits than asked
    if significant >= 17:
        return x                                         # every double has 17 digits
    ax = np.abs(x)
    ok = np.isfinite(ax) & (ax > 0)
    exponent = np.floor(np.log10(np.where(ok, ax, 1.0))).astype(np.int64)
    k = significant - 1 - exponent
    far = np.abs(k)
    scale = _POWERS_OF_TEN[np.minimum(far, _EXACT_POWERS)]   # |k| > 22: replaced below
    with np.errstate(over="ignore", invalid="ignore"):
        r = np.rint(x * scale) / scale                  # k >= 0: all the solution's values
        below = np.flatnonzero(k < 0)
        if below.size:
            r[below] = np.rint(x[below] / scale[below]) * scale[below]
    r = np.where(ok & np.isfinite(r), r, x)
    for i in np.flatnonzero(ok & (far > _EXACT_POWERS)):  # 10^k inexact: Python's exact printf
        r[i] = float(f"{x[i]:.{significant - 1}e}")
    return r


_INTEGER_FORMATS = ("%d", "%.0f")


def _integral(x):
    """Rounded values as int64 where all are finite and in range (polars writes a float 3.0 as
    '3.0', pyarrow and printf as '3'), else the floats themselves."""
    if np.all(np.isfinite(x)) and np.all(np.abs(x) < 2.0 ** 53):
        return x.astype(np.int64)
    return x


class TableWriter:
    """Writes blocks {name: array} to an open binary file as CSV or (parquet=True) Parquet.

    `formats` maps each column, in output order, to its precision (a printf format, see
    `rounded`); columns of a block not in `formats` are dropped. CSV: the header, then each
    block's rows (values rounded, shortest round-trip text); Parquet: float64 columns at full
    precision (one row group per block).

    The conversion and writing run on a worker thread (pyarrow releases the GIL while it
    formats and writes), at most PENDING_BLOCKS blocks behind the caller, so they overlap with
    the computation of the next block; the arrays handed to write() must not change after.
    close() waits for the worker and finishes the file; abort() waits and leaves it unfinished.
    """

    PENDING_BLOCKS = 2

    def __init__(self, fh, formats: dict[str, str], parquet=False):
        self.fh = fh
        self.names = list(formats)
        self.formats = formats
        self.parquet = parquet
        self.rows = 0
        self._schema = pa.schema([(n, pa.float64()) for n in self.names])
        self._polars = None if parquet else _polars()
        if parquet:
            self._writer = _parquet().ParquetWriter(fh, self._schema)
        elif self._polars is not None:
            self._writer = None
            fh.write((",".join(self.names) + "\n").encode())
        else:
            self._writer = pacsv.CSVWriter(fh, self._schema, write_options=pacsv.WriteOptions(
                quoting_style="none", quoting_header="none"))
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ins_gnss-writer")
        self._pending = deque()

    def _write_now(self, arrays):
        if not self.parquet:
            arrays = [rounded(a, self.formats[n]) for a, n in zip(arrays, self.names)]
        if self._polars is not None:
            columns = {n: _integral(a) if self.formats[n] in _INTEGER_FORMATS else a
                       for n, a in zip(self.names, arrays)}
            self._polars.DataFrame(columns).write_csv(self.fh, include_header=False)
            return
        self._writer.write_table(pa.Table.from_arrays(arrays, schema=self._schema))

    def write(self, block: dict):
        arrays = [np.asarray(block[n], dtype=float) for n in self.names]
        while len(self._pending) >= self.PENDING_BLOCKS:
            self._pending.popleft().result()             # re-raises the worker's error
        self._pending.append(self._worker.submit(self._write_now, arrays))
        self.rows += len(arrays[0]) if arrays else 0

    def close(self):
        try:
            while self._pending:
                self._pending.popleft().result()
        finally:
            self._worker.shutdown(wait=True)
        if self._writer is not None:
            self._writer.close()

    def abort(self):
        """Stop writing (after an error elsewhere): wait for the worker, ignore its errors."""
        for future in self._pending:
            future.exception()
        self._pending.clear()
        self._worker.shutdown(wait=True)
