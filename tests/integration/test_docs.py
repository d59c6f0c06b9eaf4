"""The documentation stands on its own: every relative link of README.md, CHANGELOG.md and
docs/*.md reaches a file of the repository (and a heading of it, for a link with #anchor), no
file of the repository cites the team's notes that live outside it, and the pages carry no
tracker tags (the word issue followed by a number)."""
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", ROOT / "CHANGELOG.md"] + sorted((ROOT / "docs").glob("*.md"))
# the notes outside the repository (spelt in pieces, so that this file does not cite them)
OUTSIDE_NOTES = ["MATH" + ".md", "INTERFACE" + ".md", "STYLE" + ".md", "ARCHI" + "TECTURE.md",
                 "`ARCHI" + "TECTURE`"]

_LINK = re.compile(r"\]\(([^)\s]+)\)")
_FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def anchor(heading: str) -> str:
    """GitHub's anchor of a markdown heading: lower case, punctuation but - and _ dropped,
    spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(path: Path) -> set:
    text = _FENCE.sub("", path.read_text(encoding="utf-8"))
    return {anchor(m.group(1)) for m in re.finditer(r"^#+\s+(.*)$", text, re.M)}


def links(path: Path):
    text = _FENCE.sub("", path.read_text(encoding="utf-8"))
    for target in _LINK.findall(text):
        if not re.match(r"[a-z]+://|mailto:", target):
            yield target


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_every_relative_link_reaches_a_file_and_heading(page):
    broken = []
    for target in links(page):
        file, _, fragment = target.partition("#")
        dest = page if not file else (page.parent / file).resolve()
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif fragment and dest.suffix == ".md" and fragment not in anchors(dest):
            broken.append(f"{target}: no such heading in {dest.name}")
    assert not broken, f"{page.name}: " + "; ".join(broken)


def tracked_text_files():
    listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if listed.returncode != 0:
        pytest.skip("not a git checkout")
    for name in listed.stdout.splitlines():
        path = ROOT / name
        if path.suffix in {".py", ".md", ".toml", ".txt", ".c", ".cfg"} or name == ".ci/run":
            if path.is_file():
                yield path


def test_no_file_cites_the_notes_outside_the_repository():
    """The conventions live in docs/ (math.md, architecture.md, formats.md); a citation of
    the team's early notes, which are not in the repository, is a dead end for a reader."""
    found = []
    for path in tracked_text_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for lineno, line in enumerate(text.splitlines(), 1):
            if any(note in line for note in OUTSIDE_NOTES):
                found.append(f"{path.relative_to(ROOT)}:{lineno}")
    assert not found, "cites notes outside the repository: " + ", ".join(found)


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_the_pages_carry_no_tracker_tags(page):
    text = page.read_text(encoding="utf-8")
    tags = re.findall(r"\bissues? \d+", text, re.I)
    assert not tags, f"{page.name}: {tags}"


def test_the_code_carries_no_tracker_tags():
    """No "issue N" tag in the package, the tests or the scripts either: what a tag named
    belongs in the text beside it."""
    tracked = subprocess.run(["git", "ls-files", "*.py", "*.toml", "*.c"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.split()
    found = []
    for name in tracked:
        for lineno, line in enumerate((ROOT / name).read_text(encoding="utf-8").splitlines(), 1):
            if re.search(r"\bissues? #?\d+", line, re.I) and "re.search" not in line:
                found.append(f"{name}:{lineno}")
    assert not found, "tracker tags: " + ", ".join(found)
