"""README.md and docs/: every relative link resolves, the README stays short and keeps the patent notice."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").rglob("*.md"))]

#: ``[text](target)`` and ``![alt](target)``; the target ends at whitespace (a title may follow) or ``)``.
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^```.*?^```", re.MULTILINE | re.DOTALL)
CODE_SPAN = re.compile(r"`[^`\n]*`")


def relative_links(page: Path) -> list[str]:
    """Link targets of ``page`` that name a file of this repository (no scheme, no bare anchor).

    Fenced blocks and inline code are skipped: text there is shown, not linked."""
    text = CODE_SPAN.sub("", FENCE.sub("", page.read_text(encoding="utf-8")))
    targets = []
    for target in LINK.findall(text):
        if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target) or target.startswith("#"):
            continue  # http(s), mailto, ... and links within the page
        targets.append(target.split("#", 1)[0])
    return targets


def broken_links(page: Path) -> list[str]:
    return [t for t in relative_links(page) if not (page.parent / t).exists()]


def test_there_are_docs_pages_and_they_have_links():
    assert len(PAGES) > 1 and all(relative_links(p) for p in (README, ROOT / "docs" / "index.md"))


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    assert broken_links(page) == [], f"{page.relative_to(ROOT)} links to missing files"


def test_a_broken_link_is_caught(tmp_path):
    page = tmp_path / "page.md"
    (tmp_path / "there.md").write_text("x")
    page.write_text("[ok](there.md#a) ![img](missing.png) [web](https://example.org) `[code](nope.md)`\n"
                    "```\n[fenced](nope.md)\n```\n[gone](sub/gone.md \"title\") [here](#anchor)\n")
    assert broken_links(page) == ["missing.png", "sub/gone.md"]


def test_readme_is_short():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 300, f"README.md has {len(lines)} lines; the limit is 300"


def test_readme_keeps_the_patent_notice():
    text = README.read_text(encoding="utf-8")
    assert "US 12,333,441" in text and "patent" in text.lower()
