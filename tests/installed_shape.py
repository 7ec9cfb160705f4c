"""Test helper: the package as it installs, laid out in a temporary folder, for tools that walk folders.

The product's folders sit at the repository root and install beneath ``evorobogami`` through setuptools'
package-dir mapping (``sim/`` is ``evorobogami.sim``). The editable install's import hook follows that mapping, but
tools that find modules by walking folders (import-linter's grimp, mypy) do not. ``installed_shape`` makes
``evorobogami/`` of links to the checkout's folders, with the checkout's pyproject.toml beside it, so that such a
tool run there sees the code as it installs, and writes nothing into the checkout.
"""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def installed_shape(folder: Path, *, copy: str | None = None) -> Path:
    """``folder/shape`` holding ``evorobogami/`` as it installs, made of links to the checkout (``copy``: one
    subpackage, e.g. "sim", copied instead, so that a test can add a module to it without touching the checkout)."""
    top = folder / "shape"
    package = top / "evorobogami"
    package.mkdir(parents=True)
    for module in (ROOT / "evorobogami").glob("*.py"):
        (package / module.name).symlink_to(module)
    package_dirs = pyproject()["tool"]["setuptools"]["package-dir"]
    for name, source in package_dirs.items():
        target = package / name.removeprefix("evorobogami.")
        if name.removeprefix("evorobogami.") == copy:
            shutil.copytree(ROOT / source, target, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            target.symlink_to(ROOT / source, target_is_directory=True)
    shutil.copy(ROOT / "pyproject.toml", top / "pyproject.toml")
    return top
