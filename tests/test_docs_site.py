"""The documentation site: ``mkdocs build --strict`` (mkdocs-material) passes, and it fails on a
broken link, also one that leaves ``docs/`` for a repository file (``docs/_hooks/repo_links.py``)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def build(config: Path, site: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config),
                           "-d", str(site)], capture_output=True, text=True, env=env, cwd=config.parent)


def test_the_site_builds_strict_with_the_repository_files_the_pages_link_to(tmp_path):
    p = build(ROOT / "mkdocs.yml", tmp_path / "site")
    assert p.returncode == 0, p.stderr
    site = tmp_path / "site"
    assert (site / "index.html").is_file() and (site / "repo" / "results" / "paper" / "index.html").is_file()
    assert (site / "repo" / "results" / "paper" / "fig5.png").is_file()  # an image a results page shows
    assert 'href="repo/results/paper/"' in (site / "index.html").read_text()


def test_a_broken_link_in_or_out_of_docs_fails_the_build(tmp_path):
    repo = tmp_path / "repo"
    shutil.copytree(ROOT / "docs" / "_hooks", repo / "docs" / "_hooks")
    (repo / "results").mkdir()
    (repo / "results" / "table.md").write_text("# table\n\n[back](../docs/index.md)\n")
    config = (ROOT / "mkdocs.yml").read_text().split("\nnav:")[0]
    (repo / "mkdocs.yml").write_text(config + "\nnav:\n  - index.md\n")
    for link, ok in [("../results/table.md", True), ("../results/none.md", False), ("other.md", False),
                     ("../results/table.md#no-anchor", False)]:
        (repo / "docs" / "index.md").write_text(f"# home\n\n[a link]({link})\n")
        p = build(repo / "mkdocs.yml", tmp_path / "site")
        assert (p.returncode == 0) == ok, (link, p.stderr)
        if not ok:
            assert link.split("#")[0].split("/")[-1] in p.stderr or "anchor" in p.stderr
