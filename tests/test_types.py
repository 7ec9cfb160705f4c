"""The type checker over the real code: mypy as pyproject.toml configures it (strict but for the app).

mypy finds modules by walking folders, so it runs over the package as it installs (``installed_shape``, in the
test's own temporary folder, its cache there too). Its cost is one mypy run from a cold cache.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from installed_shape import installed_shape


def _mypy(top: Path, *targets: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mypy", "--cache-dir", str(top.parent / "mypy-cache"), *targets],
        cwd=top, capture_output=True, text=True, timeout=600,
    )


def test_the_code_type_checks(tmp_path: Path) -> None:
    result = _mypy(installed_shape(tmp_path), "-p", "evorobogami")
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.startswith("Success: no issues found"), result.stdout


def test_a_type_error_is_reported(tmp_path: Path) -> None:
    """The check can fail: a module of sim/ that passes a number where a path is wanted, and an unused ignore."""
    top = installed_shape(tmp_path, copy="sim")
    (top / "evorobogami" / "sim" / "mistyped.py").write_text(
        "from evorobogami.sim.design import Design, load_design\n\n"
        "def wrong() -> Design:\n    return load_design(0.5)\n\n"
        "def fine() -> int:\n    return 1  # type: ignore[return-value]\n",
        encoding="utf-8",
    )
    result = _mypy(top, "--follow-imports=silent", "-m", "evorobogami.sim.mistyped")
    assert result.returncode == 1, result.stdout
    wrong_argument = 'mistyped.py:4: error: Argument 1 to "load_design" has incompatible type "float"'
    assert wrong_argument in result.stdout, result.stdout
    assert 'mistyped.py:7: error: Unused "type: ignore" comment' in result.stdout, result.stdout
