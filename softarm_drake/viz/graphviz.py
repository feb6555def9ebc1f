"""The Diagram drawn as DOT and SVG (``docs/architecture.md``)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path


def write_diagram_graph(diagram, out_dir: Path, stem: str = "diagram", max_depth: int = 2) -> dict:
    """Write ``stem.dot`` and, if Graphviz's ``dot`` is installed, ``stem.svg``.

    Returns {"dot": name, "svg": name or None, "note": str}.
    """
    dot_text = diagram.GetGraphvizString(max_depth=max_depth)
    (out_dir / f"{stem}.dot").write_text(dot_text)
    exe = shutil.which("dot")
    if exe is None:
        return {
            "dot": f"{stem}.dot",
            "svg": None,
            "note": "Graphviz 'dot' not found: SVG not written "
            "(install it with: sudo apt-get install graphviz)",
        }
    proc = subprocess.run(
        [exe, "-Tsvg", "-o", str(out_dir / f"{stem}.svg")],
        input=dot_text,
        text=True,
        capture_output=True,
        timeout=60,
    )
    if proc.returncode != 0:
        return {"dot": f"{stem}.dot", "svg": None, "note": f"dot failed: {proc.stderr.strip()}"}
    return {"dot": f"{stem}.dot", "svg": f"{stem}.svg", "note": ""}
