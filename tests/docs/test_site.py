"""The documentation site builds with ``mkdocs build --strict`` and covers every page and module.

``--strict`` with mkdocs.yml's ``validation`` turns a link to a missing page, file or anchor,
a page left out of the navigation and an API reference that does not resolve into a failed
build; the tests below also say which page or module is missing, and where to add it.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.support import REPO

DOCS = REPO / "docs"
PACKAGES = sorted(p.name for p in (REPO / "src" / "fepilot").iterdir()
                  if (p / "__init__.py").is_file())


def _nav_files(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    if isinstance(node, list):
        return [f for item in node for f in _nav_files(item)]
    if isinstance(node, dict):
        return [f for value in node.values() for f in _nav_files(value)]
    return []


def _config() -> dict[str, Any]:
    config = yaml.safe_load((REPO / "mkdocs.yml").read_text(encoding="utf-8"))
    assert isinstance(config, dict)
    return config


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("site")
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
         str(REPO / "mkdocs.yml"), "--site-dir", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=600,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert result.returncode == 0, f"mkdocs build --strict failed:\n{result.stderr[-5000:]}"
    return out


@pytest.mark.timeout(600)
def test_the_site_builds_strict_with_every_page(site: Path) -> None:
    for page in _nav_files(_config()["nav"]):
        md = Path(page)   # use_directory_urls: a.md -> a/index.html, x/index.md -> x/index.html
        html = site / (md.parent if md.name == "index.md" else md.with_suffix("")) / "index.html"
        assert html.is_file(), f"{page}: no {html.relative_to(site)} in the built site"
    assert (site / "index.html").is_file()
    assert (site / "search" / "search_index.json").is_file()


@pytest.mark.timeout(600)
def test_the_api_reference_is_generated_from_the_docstrings(site: Path) -> None:
    core = (site / "api" / "core" / "index.html").read_text(encoding="utf-8")
    assert 'id="fepilot.core.policy.integrated_policy"' in core
    # a docstring's text, rendered
    assert "integrated" in core.lower()
    ros = (site / "api" / "ros" / "index.html").read_text(encoding="utf-8")
    # read from the source, without importing rospy
    assert 'id="fepilot.ros.node.run_node"' in ros


@pytest.mark.timeout(600)
def test_tutorials_embed_their_figures(site: Path) -> None:
    for page in sorted((DOCS / "tutorials").glob("*.md")):
        if page.name == "index.md":
            continue
        html = (site / "tutorials" / page.stem / "index.html").read_text(encoding="utf-8")
        assert re.search(r'<img [^>]*src="\.\./\.\./figures/[\w-]+\.png"', html), page.name


def test_every_page_is_in_the_nav() -> None:
    """A new page under docs/ needs a line in mkdocs.yml's nav."""
    in_nav = set(_nav_files(_config()["nav"]))
    pages = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md")}
    missing = sorted(pages - in_nav)
    assert not missing, f"pages missing from the nav of mkdocs.yml: {missing}"
    assert not sorted(in_nav - pages), "the nav names pages that do not exist"


@pytest.mark.parametrize("package", PACKAGES)
def test_every_module_is_in_the_api_reference(package: str) -> None:
    """Each package has its API page, in the nav, with a ``::: module`` line per module."""
    page = DOCS / "api" / f"{package}.md"
    assert page.is_file(), f"no API page docs/api/{package}.md for fepilot.{package}"
    assert f"api/{package}.md" in _nav_files(_config()["nav"])
    text = page.read_text(encoding="utf-8")
    modules = sorted(p.stem for p in (REPO / "src" / "fepilot" / package).glob("*.py")
                     if not p.stem.startswith("_"))
    missing = [m for m in modules if f"::: fepilot.{package}.{m}\n" not in text]
    assert not missing, (f"docs/api/{package}.md does not document "
                         f"{', '.join(f'fepilot.{package}.{m}' for m in missing)}: add a "
                         "`::: fepilot.<package>.<module>` line for each")


def test_tutorial_figures_are_small() -> None:
    for png in sorted((DOCS / "figures").glob("*.png")):
        assert png.stat().st_size < 300_000, f"{png.name}: keep committed figures < 300 KB"


def test_readme_links_resolve() -> None:
    """README.md's links into the repository (docs/...) point at files that exist."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    local = [t for t in targets if "://" not in t and not t.startswith("mailto:")]
    assert local
    missing = sorted(t for t in local if not (REPO / t).exists())
    assert not missing, f"README.md links to files that do not exist: {missing}"
