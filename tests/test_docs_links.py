"""Every relative link in the repository's Markdown pages points at a file or folder that exists,
and the README stays the first hour's page (at most 10 KB)."""

from __future__ import annotations

import re
from pathlib import Path

from conftest import committed_files

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"\]\(([^)\s]+)\)")


def test_relative_links_resolve():
    broken = []
    for page in committed_files("*.md"):
        name = page.relative_to(ROOT)
        for target in LINK.findall(page.read_text()):
            path = target.split("#", 1)[0]
            if not path or target.startswith(("http://", "https://", "mailto:")):
                continue
            if not (page.parent / path).exists():
                broken.append(f"{name}: {target}")
    assert not broken, f"{len(broken)} broken links, e.g. {broken[:5]}"


def test_readme_is_at_most_10_kb():
    assert len((ROOT / "README.md").read_bytes()) <= 10_000
