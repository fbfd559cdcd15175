"""The documentation site: its generated references are the code's, it builds with
mkdocs --strict (a broken link or a page left out of the nav fails), the README is an
entry page."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

from tests.support.common import ROOT

#: computation only (no real-time process)
pytestmark = pytest.mark.lockstep


def _copy_tree(tmp_path):
    """The files the site is built from, copied: a test may break them."""
    dst = tmp_path / "tree"
    shutil.copytree(ROOT, dst, ignore=shutil.ignore_patterns(".venv", ".git", ".vm", "node_modules", "out", "site",
                                                             "__pycache__", "*.egg-info", ".hypothesis"))
    return dst


def test_the_generated_references_are_the_code_s_and_a_stale_one_is_named(tmp_path):
    r = subprocess.run([sys.executable, "scripts/gen_docs.py", "--check"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    tree = _copy_tree(tmp_path)
    cfg = tree / "smofc_daemon" / "core" / "config.py"
    old = 'param(8.0, "rpm", "the base threshold'
    assert old in cfg.read_text()  # the mutation below changes a default, not nothing
    cfg.write_text(cfg.read_text().replace(old, 'param(9.0, "rpm", "the base threshold'))
    r = subprocess.run([sys.executable, "scripts/gen_docs.py", "--check"], cwd=tree, capture_output=True, text=True)
    assert r.returncode == 1 and "docs/reference/config.md" in r.stderr, r.stderr
    # the key, its default and unit as the reader sees them
    text = (ROOT / "docs" / "reference" / "config.md").read_text()
    assert "| `core.fdi.threshold_rpm` | `8` | rpm |" in text
    assert "| `plant.motor.R` | `1.01` | ohm | > 0 |" in text
    cli = (ROOT / "docs" / "reference" / "cli.md").read_text()
    assert "## smofc identify" in cli and "--max-current" in cli


def _build(tree, tmp_path):
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}  # mkdocs-material's banner about its successor
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")],
                          cwd=tree, capture_output=True, text=True, timeout=300, env=env)


def test_the_site_builds_strict_with_the_readme_as_its_home_and_a_broken_link_fails(tmp_path):
    tree = _copy_tree(tmp_path)
    r = _build(tree, tmp_path)
    assert r.returncode == 0, r.stderr
    home = (tmp_path / "site" / "index.html").read_text()
    assert "fault-resilient speed control" in home and "guide/drive/" in home  # README, links made relative
    for page in ("guide/core", "reference/config", "reference/cli", "reference/protocol", "performance"):
        assert (tmp_path / "site" / page / "index.html").exists(), page
    page = tree / "docs" / "guide" / "core.md"
    page.write_text(page.read_text() + "\n[a page that is not there](nowhere.md)\n")
    r = _build(tree, tmp_path)
    assert r.returncode != 0 and "nowhere.md" in r.stderr, r.stderr


def test_the_readme_is_an_entry_page():
    """At most ~200 lines, the two commands first, no issue numbers; every link resolves."""
    import re

    text = (ROOT / "README.md").read_text()
    lines = text.splitlines()
    assert len(lines) <= 200, len(lines)
    block = text[text.index("```sh"):text.index("```", text.index("```sh") + 5)]
    assert [ln.split()[0] for ln in block.splitlines()[1:] if ln.strip()] == ["scripts/demo.sh", "scripts/test.sh"]
    assert not re.search(r"\bissue \d+", text, re.I)
    for target in re.findall(r"\]\(([^)#]+)\)", text):
        assert (ROOT / target).exists(), target
