"""The documentation site's sources: every page in the nav, every public name with an API entry, no dead links.

``mkdocs build --strict`` itself runs in CI (``.ci/run``); these checks are the fast part of it.
"""

from __future__ import annotations

import re
from pathlib import Path

import pinadapt

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _nav_pages() -> set[str]:
    text = (ROOT / "mkdocs.yml").read_text()
    nav = text[text.index("\nnav:") :]
    return set(re.findall(r"([\w./-]+\.md)\s*$", nav, flags=re.M))


def test_every_docs_page_is_in_the_nav():
    pages = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md")}
    missing = sorted(pages - _nav_pages())
    assert not missing, f"add these pages to the nav of mkdocs.yml: {missing}"


def test_the_nav_names_only_existing_pages():
    absent = sorted(p for p in _nav_pages() if not (DOCS / p).is_file())
    assert not absent, f"mkdocs.yml names pages that do not exist: {absent}"


def test_every_public_name_has_an_api_entry():
    text = "\n".join(p.read_text() for p in (DOCS / "api").glob("*.md"))
    documented = set(re.findall(r"^::: pinadapt\.(\w+)\s*$", text, flags=re.M))
    missing = sorted(set(pinadapt.__all__) - documented)
    assert not missing, f"add '::: pinadapt.NAME' entries to docs/api/ for: {missing}"


def test_readme_links_point_to_files_that_exist():
    text = (ROOT / "README.md").read_text()
    targets = [t for t in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text) if "://" not in t]
    absent = sorted(t for t in targets if not (ROOT / t).exists())
    assert not absent, f"README.md links to missing files: {absent}"


def test_readme_is_a_front_page():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 250
