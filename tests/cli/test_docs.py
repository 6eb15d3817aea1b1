"""The README and the docs pages hold together: every relative link (and its #anchor) resolves,
every docs page is linked from the README and opens with one line saying what it is for, and the
README stays a tour (at most 250 lines)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def _prose(page: Path) -> str:
    return FENCE.sub("", page.read_text())


def slug(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation dropped, spaces as hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", ""))
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    found: set[str] = set()
    for line in _prose(page).splitlines():
        m = re.match(r"#{1,6} (.+)", line)
        if m:
            base = slug(m.group(1))
            name, n = base, 0
            while name in found:
                n += 1
                name = f"{base}-{n}"
            found.add(name)
    return found


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_resolve(page: Path) -> None:
    for target in LINK.findall(_prose(page)):
        if re.match(r"[a-z]+:", target):
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        assert dest.exists(), f"{page.name}: broken link {target}"
        if anchor and dest.suffix == ".md":
            assert anchor in anchors(dest), f"{page.name}: no heading #{anchor} in {dest.name}"


def test_every_docs_page_is_linked_from_the_readme() -> None:
    linked = {(ROOT / t.partition("#")[0]).resolve() for t in LINK.findall(_prose(ROOT / "README.md"))}
    for page in PAGES[1:]:
        assert page.resolve() in linked, f"README does not link {page.relative_to(ROOT)}"


# Pages that open with a paragraph instead: results.md is written by `make results`
# (agents/tools/results_page.py), architecture.md and reliability.md are maps kept by their authors.
OPEN_WITH_A_PARAGRAPH = {"results.md", "architecture.md", "reliability.md"}


@pytest.mark.parametrize("page", PAGES[1:], ids=lambda p: p.name)
def test_docs_page_opens_with_its_purpose(page: Path) -> None:
    lines = page.read_text().splitlines()
    assert lines[0].startswith("# ") and not lines[1].strip() and lines[2].strip(), page.name
    if page.name not in OPEN_WITH_A_PARAGRAPH:
        assert not lines[3].strip(), f"{page.name}: the purpose is not one line"


def test_readme_is_a_tour() -> None:
    assert len((ROOT / "README.md").read_text().splitlines()) <= 250
