"""The documentation: the README stays short and every relative link in it and in docs/ resolves (cheap, no mkdocs);
the mkdocs site builds with --strict and without a single warning (slow; skipped without the docs extra,
`pip install -e ".[docs]"` or `make docs`)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README_MAX_LINES = 400

FENCE = re.compile(r"^ {0,8}(```|~~~).*?^ {0,8}\1", re.S | re.M)
INLINE_CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[[^\]\n]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
HTML_SRC = re.compile(r"""(?:src|href)=["']([^"']+)["']""")


def doc_files() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def relative_links(path: Path) -> list[str]:
    """The link and image targets of a Markdown file that point into the repository (no scheme, not a bare
    anchor), outside code blocks and code spans."""
    text = INLINE_CODE.sub("", FENCE.sub("", path.read_text()))
    targets = LINK.findall(text) + HTML_SRC.findall(text)
    return [t for t in targets if not re.match(r"^[a-z][a-z0-9+.-]*:", t, re.I) and not t.startswith("#")]


def test_readme_is_short():
    n = len((ROOT / "README.md").read_text().splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines, more than {README_MAX_LINES}: move text into docs/"


def test_docs_pages_exist():
    assert (ROOT / "mkdocs.yml").is_file()
    assert (ROOT / "docs" / "index.md").is_file()


@pytest.mark.parametrize("path", doc_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(path: Path):
    missing = []
    for target in relative_links(path):
        file_part = target.split("#", 1)[0]
        if not file_part:
            continue
        if not (path.parent / file_part).exists():
            missing.append(target)
    assert not missing, f"{path.relative_to(ROOT)} links to files that do not exist: {missing}"


@pytest.mark.slow
def test_mkdocs_build_strict_without_warnings(tmp_path: Path):
    pytest.importorskip("mkdocs", reason="the docs extra is not installed (pip install -e '.[docs]')")
    pytest.importorskip("material", reason="mkdocs-material (the docs extra) is not installed")
    pytest.importorskip("mkdocstrings", reason="mkdocstrings (the docs extra) is not installed")
    pytest.importorskip("mkdocstrings_handlers.python", reason="mkdocstrings-python (the docs extra) is not installed")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}  # mkdocs-material's banner about its successor
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"mkdocs build --strict failed (exit {proc.returncode}):\n{out}"
    warnings = [line for line in out.splitlines() if "WARNING" in line]
    assert not warnings, "mkdocs build printed warnings:\n" + "\n".join(warnings)
    assert (tmp_path / "site" / "index.html").is_file()


def test_every_module_has_an_api_page_in_the_nav():
    """Each module of exo_gym/ (not a package __init__, not __main__) has its page docs/api/<dotted>.md, rendered by
    mkdocstrings (``::: exo_gym.<dotted>``) and listed in mkdocs.yml's nav: a new module cannot go undocumented."""
    nav = (ROOT / "mkdocs.yml").read_text()
    missing = []
    for p in sorted((ROOT / "exo_gym").rglob("*.py")):
        if p.name in ("__init__.py", "__main__.py"):
            continue
        dotted = ".".join(p.relative_to(ROOT / "exo_gym").with_suffix("").parts)
        page = ROOT / "docs" / "api" / f"{dotted}.md"
        if not page.exists() or f"::: exo_gym.{dotted}" not in page.read_text() or f"api/{dotted}.md" not in nav:
            missing.append(dotted)
    assert not missing, f"modules without an API page in docs/api/ and mkdocs.yml's nav: {missing}"
