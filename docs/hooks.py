"""mkdocs hooks of the documentation site (mkdocs.yml): three things the site needs from
outside docs/, taken from their one source rather than copied.

- The notebooks (``notebooks/NN_name.ipynb``) are published as ``notebooks/...`` pages,
  before mkdocs-jupyter renders them.
- ``<!-- include FILE -->`` and ``<!-- include FILE BLOCK -->`` lines are replaced by the
  file, or by the block that ``docs/make_tables.py`` generates between ``<!-- BLOCK ... -->``
  and ``<!-- /BLOCK -->`` (the README's tables), their links read from FILE's folder.
- A link to a repository file outside docs/ (``../benchmarks/reports/x.md``) becomes its
  repository path in code; a link whose target does not exist is left as it is, so that
  ``mkdocs build --strict`` fails on it.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

from mkdocs.plugins import event_priority
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs"))
from make_tables import read_block  # noqa: E402  (docs/ is not a package)

INCLUDE = re.compile(r"^<!-- include (\S+)(?: (\S+))? -->$", re.M)
LINK = re.compile(r"(!?)\[([^\]]*)\]\(([^)\s]+)\)")
PUBLISHED = {"notebooks": ROOT / "notebooks"}  # site folder -> repository folder


@event_priority(100)  # before mkdocs-jupyter wraps the .ipynb files
def on_files(files, config):
    for site_dir, folder in PUBLISHED.items():
        for path in sorted(folder.glob("[0-9]*.ipynb")):  # read in place, from the repository
            files.append(File(f"{site_dir}/{path.name}", src_dir=str(folder.parent),
                              dest_dir=config["site_dir"],
                              use_directory_urls=config["use_directory_urls"]))
    return files


def _site_path(target: Path, docs: Path) -> Path | None:
    """Where a repository file is in the site's source tree, or None (not published)."""
    if target.is_relative_to(docs):
        return target.relative_to(docs)
    for site_dir, folder in PUBLISHED.items():
        if target.is_relative_to(folder):
            return Path(site_dir) / target.relative_to(folder)
    return None


def fix_links(markdown: str, base: Path, page_dir: Path, docs: Path) -> str:
    """Links of ``markdown`` (written in folder ``base``) made relative to the page's folder
    in the site (``page_dir``), or repository paths where the target is not published."""

    def fix(m: re.Match) -> str:
        bang, text, target = m.groups()
        if re.match(r"[a-z]+:|#|/", target):
            return m.group(0)
        path, hash_, anchor = target.partition("#")
        full = Path(os.path.normpath(base / path))
        site = _site_path(full, docs)
        if site is not None:
            rel = os.path.relpath(site, page_dir)
            return f"{bang}[{text}]({Path(rel).as_posix()}{hash_}{anchor})"
        if not full.exists() or bang:
            return m.group(0)  # broken (or an image): mkdocs reports it
        shown = full.relative_to(ROOT).as_posix()
        if text.strip("`") in (full.name, shown):
            return f"`{shown}`"
        return f"{text} (`{shown}`)"

    return LINK.sub(fix, markdown)


def on_page_markdown(markdown, page, config, files):
    if not page.file.src_uri.endswith(".md"):
        return markdown
    docs = Path(config["docs_dir"]).resolve()
    page_dir = Path(page.file.src_uri).parent

    def include(m: re.Match) -> str:
        source = ROOT / m.group(1)
        text = source.read_text()
        if m.group(2):
            text = read_block(text, m.group(2))
            if text is None:
                raise ValueError(f"{page.file.src_uri}: no block {m.group(2)!r} in {source}")
        else:
            text = re.sub(r"\A# .*\n+", "", text)  # the page has its own title
        return fix_links(text, source.parent, page_dir, docs)

    own = fix_links(markdown, Path(page.file.abs_src_path).parent, page_dir, docs)
    return INCLUDE.sub(include, own)
