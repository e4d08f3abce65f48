"""The README's Python quickstart runs as written."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_quickstart_runs():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Quickstart \(Python\)\s+```python\n(.*?)```", text, re.S).group(1)
    assert len(block.strip().splitlines()) <= 5
    scope: dict = {}
    exec(compile(block, "README quickstart", "exec"), scope)
    assert "params" in scope and "step" in scope
