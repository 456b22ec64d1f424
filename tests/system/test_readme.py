"""Every ```python block of README.md runs as pasted.

A block that defines ``test_*`` functions is a test a user would paste into a test file:
it is written to a file of its own and run by pytest in a subprocess (the
``service.testing`` example starts the simulated stack: 10-20 s). Any other block runs as
a script in a fresh interpreter. A block that fails fails its case, and the README must
have at least one block of each kind, so the check cannot silently vanish.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"
_FENCE = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.DOTALL | re.MULTILINE)
_TEST_DEF = re.compile(r"^def test_\w*\(", re.MULTILINE)
#: Wall-clock limit of one block [s]: the stack's start and a few simulated seconds.
TIMEOUT = 300


def python_blocks(text: str) -> list[tuple[int, str]]:
    """The ```python blocks of ``text``: (line of the opening fence, code)."""
    return [(text.count("\n", 0, m.start()) + 1, m.group(1)) for m in _FENCE.finditer(text)]


BLOCKS = python_blocks(README.read_text(encoding="utf-8"))


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        args, cwd=cwd, capture_output=True, text=True, timeout=TIMEOUT, check=False
    )


def test_the_readme_has_examples_of_both_kinds() -> None:
    kinds = {bool(_TEST_DEF.search(code)) for _, code in BLOCKS}
    assert kinds == {True, False}, f"README.md python blocks: {len(BLOCKS)}, kinds {kinds}"


@pytest.mark.parametrize(("line", "code"), BLOCKS, ids=[f"line{n}" for n, _ in BLOCKS])
def test_readme_block_runs_as_pasted(line: int, code: str, tmp_path: Path) -> None:
    where = f"README.md, the python block at line {line}"
    if _TEST_DEF.search(code):
        path = tmp_path / f"test_readme_line{line}.py"
        path.write_text(code, encoding="utf-8")
        # Outside the repository, so that none of its pytest configuration applies.
        out = _run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(path)],
                   cwd=tmp_path)  # fmt: skip
        passed = re.search(r"\b(\d+) passed\b", out.stdout)
        assert out.returncode == 0 and passed, f"{where} failed:\n{out.stdout}\n{out.stderr}"
    else:
        path = tmp_path / f"readme_line{line}.py"
        path.write_text(code, encoding="utf-8")
        out = _run([sys.executable, str(path)], cwd=tmp_path)
        assert out.returncode == 0, f"{where} failed:\n{out.stdout}\n{out.stderr}"
