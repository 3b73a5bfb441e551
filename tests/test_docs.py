"""The design documents: every section the code cites exists, the architecture names every
package, and the README links both documents."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "uavpose"
DESIGN = ROOT / "docs" / "design.md"
ARCHITECTURE = ROOT / "docs" / "architecture.md"
README = ROOT / "README.md"

PACKAGES = ("filter", "models", "aiding", "io", "eval", "sim", "vo", "app")

_NUM = r"\d+(?:\.\d+)?"
# "design.md section 6", "docs/design.md 3.4", "DESIGN.md sections 1, 7, 9 and 12",
# "DESIGN.md 4.1-4.4", "DESIGN 5.1" (the old name, with or without ".md").
CITATION = re.compile(
    r"(?:\b(?:docs/)?design\.md|\bDESIGN\.md|\bDESIGN)\s+(?:sections?\s+)?"
    rf"({_NUM}(?:\s*(?:,|and|-|–)\s*{_NUM})*)",
    re.IGNORECASE,
)
HEADING = re.compile(r"^#{1,6}\s+(\d+(?:\.\d+)*)\.?\s", re.MULTILINE)


def _expand(numbers: str) -> set[str]:
    """Section numbers of one citation: lists and ranges ("4.1-4.4" -> 4.1, 4.2, 4.3, 4.4)."""
    out: set[str] = set()
    for part in re.split(r"\s*(?:,|\band\b)\s*", numbers.strip()):
        if not part:
            continue
        ends = re.split(r"\s*[-–]\s*", part)
        if len(ends) == 2 and ends[0].count(".") == 1 and ends[1].count(".") == 1 \
                and ends[0].split(".")[0] == ends[1].split(".")[0]:
            major, lo, hi = ends[0].split(".")[0], int(ends[0].split(".")[1]), int(ends[1].split(".")[1])
            out |= {f"{major}.{k}" for k in range(lo, hi + 1)}
        else:
            out |= set(ends)
    return out


def citations(text: str) -> set[str]:
    """Every section number a text cites as design.md / DESIGN.md section N."""
    found: set[str] = set()
    for m in CITATION.finditer(text):
        found |= _expand(m.group(1))
    return found


def headings(markdown: str) -> set[str]:
    return set(HEADING.findall(markdown))


def missing_sections(cited: set[str], markdown: str) -> set[str]:
    return cited - headings(markdown)


def _cited_in_source() -> dict[str, set[str]]:
    """Section number -> the files under src/uavpose that cite it."""
    where: dict[str, set[str]] = {}
    for path in sorted(SRC.rglob("*")):
        if not path.is_file() or "__pycache__" in path.parts or path.suffix not in (".py", ".j2", ".md", ".txt", ".html"):
            continue
        for n in citations(path.read_text(encoding="utf-8")):
            where.setdefault(n, set()).add(str(path.relative_to(ROOT)))
    return where


def test_citation_parser_finds_lists_and_ranges() -> None:
    text = ("(DESIGN.md sections 1, 7, 9 and 12) DESIGN.md 4.1-4.4; docs/design.md section 3.4, "
            "design.md 11.9; (DESIGN 5.1); DESIGN.md 3.3 step 5; DESIGN.md order")
    assert citations(text) == {"1", "7", "9", "12", "4.1", "4.2", "4.3", "4.4", "3.4", "11.9", "5.1", "3.3"}


def test_missing_section_is_reported() -> None:
    doc = "# title\n\n## 3. Filter\n\n### 3.4 Visual pose\n"
    assert missing_sections({"3", "3.4"}, doc) == set()
    assert missing_sections(citations("see docs/design.md section 99 and 3.5"), doc) == {"99", "3.5"}


def test_every_cited_section_exists() -> None:
    assert DESIGN.is_file(), f"{DESIGN} is missing"
    cited = _cited_in_source()
    assert cited, "no design.md citation found under src/uavpose: the parser or the tree changed"
    missing = missing_sections(set(cited), DESIGN.read_text(encoding="utf-8"))
    assert not missing, "sections cited but not headings in docs/design.md: " + "; ".join(
        f"{n} (cited in {', '.join(sorted(cited[n]))})" for n in sorted(missing))


def test_design_sections_are_numbered_in_order() -> None:
    top = [int(n) for n in headings(DESIGN.read_text(encoding="utf-8")) if "." not in n]
    assert sorted(top) == list(range(1, max(top) + 1))


def _package_dirs() -> set[str]:
    return {p.parent.name for p in SRC.glob("*/__init__.py")}


@pytest.mark.parametrize("name", sorted(set(PACKAGES) | _package_dirs()))
def test_architecture_names_every_package(name: str) -> None:
    assert ARCHITECTURE.is_file(), f"{ARCHITECTURE} is missing"
    text = ARCHITECTURE.read_text(encoding="utf-8")
    assert re.search(rf"(?<![\w.]){re.escape(name)}/", text), f"docs/architecture.md does not name {name}/"


@pytest.mark.parametrize("doc", ["docs/design.md", "docs/architecture.md"])
def test_readme_links_the_documents(doc: str) -> None:
    text = README.read_text(encoding="utf-8")
    assert re.search(rf"\]\(\.?/?{re.escape(doc)}\)", text), f"README.md does not link {doc}"
