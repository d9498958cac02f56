"""Every Python example in the README and in docs/ runs as written."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


BLOCKS = [
    (f"{page.relative_to(ROOT)} example {i}", block)
    for page in PAGES
    for i, block in enumerate(python_blocks(page))
]


def test_readme_has_examples():
    assert len(python_blocks(README)) >= 3


def test_doc_links_resolve():
    """Every relative link of the README and docs/ names a file that exists."""
    missing = []
    for page in PAGES:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" not in target and not (page.parent / target).exists():
                missing.append(f"{page.relative_to(ROOT)}: {target}")
    assert not missing


@pytest.mark.parametrize("name, block", BLOCKS, ids=[name for name, _ in BLOCKS])
def test_readme_example_runs(name, block):
    exec(compile(block, name, "exec"), {})
