"""The README is the front door: short, its examples run as written, its links land.

The paper's capture in numbers moved to docs/getting_started.md with its check
(``tests/test_docs_pages.py``, which also runs the pages' own examples); the README
links into those pages, and every link must reach a file and, with a ``#fragment``, a
heading of it (GitHub's anchors).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()


def python_blocks(text: str) -> list[str]:
    """Every fenced ```python block of a Markdown text, verbatim."""
    return re.findall(r"^```python\n(.*?)^```", text, re.S | re.M)


BLOCKS = python_blocks(README)
#: The issue's bound on the front door's length.
MAX_README_LINES = 200


def anchor(heading: str) -> str:
    """GitHub's (and MyST's) anchor of a Markdown heading: lower case, every character
    but letters, digits, ``_``, ``-`` and spaces dropped, spaces to ``-``."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def headings(text: str) -> set[str]:
    """The anchors of a Markdown text's ``#`` headings (outside code fences)."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return {anchor(h) for h in re.findall(r"^#{1,6} (.+)$", text, re.M)}


def test_the_readme_has_python_examples():
    assert BLOCKS, "README.md has no ```python block"


# One test per block: the examples run side by side on the suite's workers.
@pytest.mark.parametrize("i", range(len(BLOCKS)))
@pytest.mark.slow
def test_every_python_block_runs_verbatim_from_the_repo_root(tmp_path, i):
    code = BLOCKS[i]
    script = tmp_path / f"readme_block_{i}.py"
    script.write_text(code)  # exactly the block's text: nothing added or replaced
    run = subprocess.run(
        [sys.executable, str(script)], cwd=REPO, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, f"README block {i} failed:\n{code}\n{run.stderr[-3000:]}"


def test_the_readme_is_the_front_door():
    assert len(README.splitlines()) <= MAX_README_LINES
    for part in ("make run", "make test", "CITATION.cff", "docs/getting_started.md"):
        assert part in README, part


def test_the_anchor_rule():
    assert anchor("The paper's capture in numbers") == "the-papers-capture-in-numbers"
    assert anchor("The adaptive law and its sign (Eqs. 32-38)") == (
        "the-adaptive-law-and-its-sign-eqs-32-38"
    )


def test_every_relative_link_of_the_readme_lands():
    links = re.findall(r"\]\(([^)\s]+)\)", README)
    local = [link for link in links if not re.match(r"[a-z]+:", link)]
    assert len(local) >= 10, local  # the feature list links into the site's pages
    for link in local:
        path, _, fragment = link.partition("#")
        target = REPO / path
        assert target.exists(), f"README links to {link}: no such file"
        if fragment:
            assert fragment in headings(target.read_text()), f"README links to {link}: no heading"
