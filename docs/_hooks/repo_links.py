"""An mkdocs hook: the site also serves the repository files the docs link to.

The pages link to files outside ``docs/`` (``../results/paper/README.md``, the README, study
outputs) with relative paths that work where they are read most, in the repository. This hook puts
every such file (and, for Markdown, the files it links to in turn) into the site under ``repo/``,
and rewrites each link to where its target lands in the site. A link whose target is not in the
repository is left alone, so that ``mkdocs build --strict`` fails on it.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path
from typing import Any

from mkdocs.structure.files import File, Files, InclusionLevel

LINK = re.compile(r"(\]\()([^)\s]+)((?:\s+\"[^\"]*\")?\))")
EXTERNAL = re.compile(r"^(?:[a-z][a-z0-9+.-]*:|/|#)", re.IGNORECASE)
PREFIX = "repo/"
_state: dict[str, Any] = {}


def _targets(text: str) -> list[str]:
    return [m.group(2) for m in LINK.finditer(text) if not EXTERNAL.match(m.group(2))]


def _resolve(root: Path, source: str, link: str) -> str | None:
    """The repository path a link from ``source`` (a repository path) points at, if it exists;
    a folder stands for its README.md."""
    path = link.split("#", 1)[0]
    if not path:
        return None
    target = posixpath.normpath(posixpath.join(posixpath.dirname(source), path))
    if target.startswith("../"):
        return None
    if (root / target).is_dir() and (root / target / "README.md").is_file():
        target = posixpath.join(target, "README.md")
    return target if (root / target).is_file() else None


def _site_path(repo_path: str, docs: str) -> str:
    if repo_path.startswith(docs + "/"):
        return repo_path[len(docs) + 1:]
    return PREFIX + repo_path


def on_files(files: Files, config: Any) -> Files:
    root = Path(config.config_file_path).parent
    docs = Path(config.docs_dir).relative_to(root).as_posix()
    todo = [f"{docs}/{f.src_uri}" for f in files.documentation_pages()]
    seen = set(todo)
    outside = []
    while todo:
        source = todo.pop()
        for link in _targets((root / source).read_text(encoding="utf-8")):
            target = _resolve(root, source, link)
            if target is None or target in seen:
                continue
            seen.add(target)
            if not target.startswith(docs + "/"):
                outside.append(target)
            if target.endswith(".md"):
                todo.append(target)
    for target in sorted(outside):
        files.append(File.generated(config, PREFIX + target, abs_src_path=str(root / target),
                                    inclusion=InclusionLevel.NOT_IN_NAV))  # reached by links, not the nav
    _state.update(root=root, docs=docs)
    return files


def on_page_markdown(markdown: str, page: Any, config: Any, files: Files) -> str:
    root, docs = _state["root"], _state["docs"]
    src = page.file.src_uri
    source = src[len(PREFIX):] if src.startswith(PREFIX) else f"{docs}/{src}"
    here = posixpath.dirname(_site_path(source, docs))

    def rewrite(m: re.Match[str]) -> str:
        link = m.group(2)
        if EXTERNAL.match(link):
            return m.group(0)
        target = _resolve(root, source, link)
        if target is None:
            return m.group(0)
        anchor = link[len(link.split("#", 1)[0]):]
        new = posixpath.relpath(_site_path(target, docs), here or ".") + anchor
        return m.group(1) + new + m.group(3)

    return LINK.sub(rewrite, markdown)
