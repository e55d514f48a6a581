"""Benchmarks of the station and the device it drives (``station bench ...``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

__all__ = ["write_report"]


def write_report(report: dict[str, Any], path: Path | None) -> None:
    """Write ``report`` as indented JSON to ``path`` (``--json``), creating its folder."""
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(report, indent=2) + "\n")
