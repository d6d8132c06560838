"""Run a documentation page's Python example as written, so that a test checks what the page shows."""

from __future__ import annotations

from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"


def run_block(page: str, marker: str) -> dict:
    """Execute the one ```python block of ``docs/<page>`` that contains ``marker``; return its namespace."""
    text = (DOCS / page).read_text()
    blocks = [b.split("```", 1)[0] for b in text.split("```python\n")[1:]]
    (code,) = [b for b in blocks if marker in b]
    scope: dict = {}
    exec(compile(code, page, "exec"), scope)
    return scope
