"""The layering contracts of pyproject.toml hold: protocol is sans-I/O, device and host are
independent, only the console imports Qt, and the station's packages form a stack in which
nothing imports upward.  The contracts are also shown to bite: a copy of the tree with one
module written to break the stack is refused."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_LINT = (
    "import sys; sys.path.insert(0, '.'); from importlinter.cli import lint_imports_command;"
    " sys.exit(lint_imports_command())"
)


def _lint(cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _LINT, "--no-cache"],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_import_contracts_are_kept() -> None:
    result = _lint(ROOT)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    assert "0 broken" in result.stdout
    assert "the station's layers KEPT" in result.stdout


def test_an_upward_import_breaks_the_layers(tmp_path: Path) -> None:
    for package in ("protocol", "devicesim", "station"):
        shutil.copytree(
            ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__")
        )
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    # physics sits below the scene layer: reaching up into it must be refused
    (tmp_path / "station" / "physics" / "upward.py").write_text(
        '"""Written to break the layers."""\n\nfrom station.scene import bundle  # noqa: F401\n'
    )
    result = _lint(tmp_path)
    assert result.returncode != 0, result.stdout[-2000:]
    assert "the station's layers BROKEN" in result.stdout
    assert "station.physics.upward -> station.scene.bundle" in result.stdout
