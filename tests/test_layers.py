"""The layers of docs/architecture.md, checked: import-linter's contracts in pyproject.toml over the real code.

The product's folders sit at the repository root and install beneath ``evorobogami`` through setuptools'
package-dir mapping, which import-linter's graph builder (grimp) cannot follow: it walks the root package's folder.
So each test lays out the installed shape in its own temporary folder, with links to the checkout's folders
(``evorobogami/sim -> sim/``, ...), and runs ``lint-imports`` there with the checkout's contracts.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _package_dirs() -> dict[str, str]:
    """``{"sim": "sim", ...}``: each subpackage of evorobogami and the folder it installs from."""
    settings = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    return {name.removeprefix("evorobogami."): folder for name, folder in settings["package-dir"].items()}


def _installed_shape(tmp_path: Path, *, copy: str | None = None) -> Path:
    """A folder holding ``evorobogami/`` as it installs, made of links to the checkout (``copy``: one subpackage
    copied instead, so that a test can add a module to it without touching the checkout)."""
    top = tmp_path / "shape"
    package = top / "evorobogami"
    package.mkdir(parents=True)
    for module in (ROOT / "evorobogami").glob("*.py"):
        (package / module.name).symlink_to(module)
    for name, folder in _package_dirs().items():
        if name == copy:
            shutil.copytree(ROOT / folder, package / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            (package / name).symlink_to(ROOT / folder, target_is_directory=True)
    shutil.copy(ROOT / "pyproject.toml", top / "pyproject.toml")
    return top


def _lint_imports(top: Path) -> subprocess.CompletedProcess[str]:
    # The installed shape must be what Python finds as "evorobogami", before the editable install's finder.
    env = {**os.environ, "PYTHONPATH": str(top), "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.run(
        [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command as c; "
                               "sys.exit(c.main(args=['pyproject.toml', '--no-cache'], standalone_mode=False))"],
        cwd=top, env=env, capture_output=True, text=True, timeout=300,
    )


def test_every_layer_contract_is_kept(tmp_path: Path) -> None:
    result = _lint_imports(_installed_shape(tmp_path))
    assert result.returncode == 0, result.stdout + result.stderr
    contracts = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["importlinter"]
    assert f"Contracts: {len(contracts['contracts'])} kept, 0 broken." in result.stdout, result.stdout


@pytest.mark.parametrize(("package", "forbidden"), [("sim", "evorobogami.tui.app"), ("study", "textual")])
def test_a_broken_layer_is_reported(tmp_path: Path, package: str, forbidden: str) -> None:
    """The check can fail: one module that imports across a layer breaks its contract, by name."""
    top = _installed_shape(tmp_path, copy=package)
    (top / "evorobogami" / package / "crossing.py").write_text(f"import {forbidden}\n", encoding="utf-8")
    result = _lint_imports(top)
    assert result.returncode != 0, result.stdout
    assert f"evorobogami.{package}.crossing -> {forbidden}" in result.stdout, result.stdout
