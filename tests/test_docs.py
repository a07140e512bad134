"""The docs run: every ```python block in README.md and docs/*.md is executed."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"```python\n(.*?)```", re.S)


def blocks():
    for path in DOCS:
        if not path.exists():
            continue
        text = path.read_text()
        # blocks of one file share a namespace, in order (a page is a script)
        code = BLOCK.findall(text)
        if code and "<!-- no-run -->" not in text:
            yield pytest.param(path, code, id=path.name)


@pytest.mark.parametrize("path,code", list(blocks()))
def test_doc_examples_run(path, code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "__doc_example__"}
    for i, block in enumerate(code):
        try:
            exec(compile(block, f"{path.name}[block {i}]", "exec"), namespace)
        except Exception as e:  # noqa: BLE001 - re-raised with the block named
            raise AssertionError(f"{path.name} block {i} failed: {e!r}\n{block}") from e


def test_readme_quick_start_is_two_commands():
    text = (ROOT / "README.md").read_text()
    for marker in ("<!-- main-command -->", "<!-- test-command -->"):
        assert marker in text
        after = text.split(marker, 1)[1].split("```", 2)[1].strip().splitlines()
        assert len(after) == 1, f"{marker}: quick start must be exactly one command line"
    main_cmd = text.split("<!-- main-command -->", 1)[1].split("```", 2)[1]
    assert "rbil run sapientino" in main_cmd


@pytest.mark.parametrize("path", sorted((ROOT / "notebooks").glob("*.ipynb")), ids=lambda p: p.name)
def test_notebooks_are_valid_nbformat_with_cell_ids(path):
    """Every notebook validates as stored (nbformat >= 4.5 wants an ``id`` on every cell;
    ``nbformat.read`` would add missing ones silently, with a warning that becomes an error)."""
    import json

    import nbformat

    raw = json.loads(path.read_text())
    assert (raw["nbformat"], raw["nbformat_minor"]) >= (4, 5)
    assert all("id" in cell for cell in raw["cells"]), path.name
    nbformat.validate(raw)
