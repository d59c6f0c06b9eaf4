"""A config file written back with some of its values changed, everything else kept as it was.

The input's text is edited line by line: a `key = value` line of a changed key in its `[section]`
gets the new value and a comment (its old comment kept after it); a key the file does not have is
added at the end of its section's keys, or in a new section at the end of the file. The result is
parsed back and must equal the input's document with the changes; when it does not (a layout this
editor does not follow: dotted keys, inline tables, a value over several lines), the whole
document is written out instead (`dump`), the changes' comments kept, the input's others lost.

Values are those of the config's schema: numbers, booleans and lists of numbers.
"""
from __future__ import annotations

import math
import re
import sys

if sys.version_info >= (3, 11):
    import tomllib
else:                                            # pragma: no cover - Python 3.10
    import tomli as tomllib

_HEADER = re.compile(r"^\s*\[\s*([A-Za-z0-9_-]+)\s*\]\s*(#.*)?$")
_KEY_LINE = re.compile(r"^(\s*)([A-Za-z0-9_-]+)\s*=\s*([^#\[\]{}\"']*?)\s*(#.*)?$")
_ANY_KEY = re.compile(r"^\s*[A-Za-z0-9_.\"'-]+\s*=")


def toml_value(value) -> str:
    """A schema value as TOML text: true/false, the shortest float text that reads back to the
    same double (repr), an integer, or a list of them."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, int):
        return str(value)
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"not a TOML number: {value!r}")
    return repr(value)


def changed_document(document: dict, changes: dict) -> dict:
    """A copy of `document` ({section: {key: value}}) with `changes` ({(section, key): (value,
    comment)}) applied."""
    out = {section: dict(table) for section, table in document.items()}
    for (section, key), (value, _) in changes.items():
        out.setdefault(section, {})[key] = value
    return out


def _reads_as(text: str, value) -> bool:
    """Whether the TOML value `text` reads as `value` (a kept value keeps its text)."""
    try:
        return tomllib.loads(f"v = {text}")["v"] == value
    except tomllib.TOMLDecodeError:
        return False


def _line(indent, key, value, comment, old_comment=None, text_of_value=None) -> str:
    text = f"{indent}{key} = {text_of_value or toml_value(value)}"
    if comment:
        text += f"  # {comment}"
    if old_comment:
        text += f" ({old_comment.lstrip('#').strip()})"
    return text


def edited(text: str, changes: dict) -> str:
    """`text` (a TOML document) with each (section, key) of `changes` set to its value and
    commented (module docstring); the layout and every other line kept. Raises ValueError when
    the result does not read back as the input's document with the changes (see `written`)."""
    lines = text.splitlines()
    section = None
    done = set()
    last_key = {}                    # section -> index of its last key line
    headers = {}
    depth = 0                        # open brackets of a value written over several lines
    for i, line in enumerate(lines):
        if depth > 0:
            code = line.split("#", 1)[0]
            depth += code.count("[") - code.count("]")
            if depth <= 0 and section is not None:
                last_key[section] = i
            continue
        head = _HEADER.match(line)
        if head:
            section = head.group(1)
            headers.setdefault(section, i)
            continue
        m = _KEY_LINE.match(line)
        if m and section is not None and (section, m.group(2)) in changes and m.group(3):
            value, comment = changes[(section, m.group(2))]
            lines[i] = _line(m.group(1), m.group(2), value, comment, m.group(4),
                             m.group(3) if _reads_as(m.group(3), value) else None)
            done.add((section, m.group(2)))
        if _ANY_KEY.match(line):
            code = line.split("#", 1)[0]
            depth = code.count("[") - code.count("]")
            if section is not None and depth <= 0:
                last_key[section] = i
    inserts: dict = {}
    tail: dict = {}
    for (section, key), (value, comment) in changes.items():
        if (section, key) in done:
            continue
        if section in headers:
            at = last_key.get(section, headers[section])
            inserts.setdefault(at, []).append(_line("", key, value, comment))
        else:
            tail.setdefault(section, []).append(_line("", key, value, comment))
    out = []
    for i, line in enumerate(lines):
        out.append(line)
        out.extend(inserts.get(i, []))
    for section, added in tail.items():
        if out and out[-1].strip():
            out.append("")
        out.append(f"[{section}]")
        out.extend(added)
    return "\n".join(out) + "\n"


def dump(document: dict, changes: dict, header: str = "") -> str:
    """The whole document as TOML text, `changes` applied and commented; `header` (comment lines
    without their '#') first."""
    full = changed_document(document, changes)
    out = [f"# {line}" if line else "#" for line in header.splitlines()]
    for section, table in full.items():
        if out:
            out.append("")
        out.append(f"[{section}]")
        for key, value in table.items():
            comment = changes.get((section, key), (None, None))[1]
            out.append(_line("", key, value, comment))
    return "\n".join(out) + "\n"


def written(text: str, changes: dict, header: str = "") -> tuple[str, bool]:
    """(the new file's text, whether the input's layout was kept): `edited` when it reads back
    as the input's document with the changes, else `dump` of that document."""
    document = tomllib.loads(text)
    expected = changed_document(document, changes)
    try:
        new = edited(text, changes)
        if header:
            new = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines()) + new
        if tomllib.loads(new) == expected:
            return new, True
    except (ValueError, tomllib.TOMLDecodeError):
        pass
    return dump(document, changes, header), False
