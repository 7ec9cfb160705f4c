"""The layers of docs/architecture.md, checked: import-linter's contracts in pyproject.toml over the real code.

import-linter's graph builder walks folders, so each test runs it over the package as it installs
(``installed_shape``, in the test's own temporary folder) with the checkout's contracts.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from installed_shape import installed_shape, pyproject


def _lint_imports(top: Path) -> subprocess.CompletedProcess[str]:
    # The installed shape must be what Python finds as "evorobogami", before the editable install's finder.
    env = {**os.environ, "PYTHONPATH": str(top), "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.run(
        [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command as c; "
                               "sys.exit(c.main(args=['pyproject.toml', '--no-cache'], standalone_mode=False))"],
        cwd=top, env=env, capture_output=True, text=True, timeout=300,
    )


def test_every_layer_contract_is_kept(tmp_path: Path) -> None:
    result = _lint_imports(installed_shape(tmp_path))
    assert result.returncode == 0, result.stdout + result.stderr
    contracts = pyproject()["tool"]["importlinter"]
    assert f"Contracts: {len(contracts['contracts'])} kept, 0 broken." in result.stdout, result.stdout


@pytest.mark.parametrize(("package", "forbidden"), [("sim", "evorobogami.tui.app"), ("study", "textual")])
def test_a_broken_layer_is_reported(tmp_path: Path, package: str, forbidden: str) -> None:
    """The check can fail: one module that imports across a layer breaks its contract, by name."""
    top = installed_shape(tmp_path, copy=package)
    (top / "evorobogami" / package / "crossing.py").write_text(f"import {forbidden}\n", encoding="utf-8")
    result = _lint_imports(top)
    assert result.returncode != 0, result.stdout
    assert f"evorobogami.{package}.crossing -> {forbidden}" in result.stdout, result.stdout
