"""The public import surface: each package's public names are the objects they name, every time they are imported.

A package's ``__getattr__`` (``evorobogami.lazy_getattr``) imports a name's
module on first use. When a public name is also the name of one of the
package's modules, the import system binds the package attribute to that module
as soon as anything imports it, so ``from evorobogami.sim import simulate``
would give the function once and the module after. These tests run in a fresh
interpreter, so nothing imported by other tests hides that.
"""

from __future__ import annotations

import importlib
import pkgutil
import subprocess
import sys
import textwrap

import pytest

PACKAGES = ("sim", "render", "study", "evolution")


@pytest.mark.parametrize("package", PACKAGES)
def test_no_public_name_is_also_a_module_name(package: str) -> None:
    module = importlib.import_module(f"evorobogami.{package}")
    submodules = {info.name for info in pkgutil.iter_modules(module.__path__)}
    assert module.__all__, f"evorobogami.{package} exports nothing"
    assert not set(module.__all__) & submodules, f"evorobogami.{package}: names that are modules too"


@pytest.mark.parametrize("package", PACKAGES)
def test_every_public_name_imports_as_the_same_object_twice(package: str) -> None:
    script = textwrap.dedent(f"""
        import importlib, types
        package = importlib.import_module("evorobogami.{package}")
        for name in package.__all__:
            first = getattr(importlib.import_module("evorobogami.{package}"), name)
            second = getattr(importlib.import_module("evorobogami.{package}"), name)
            assert not isinstance(first, types.ModuleType), name
            assert first is second, name
        print(len(package.__all__))
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr
    assert int(result.stdout) >= 3


def test_simulate_is_the_function_after_its_module_is_imported() -> None:
    script = textwrap.dedent("""
        from evorobogami.sim import simulate as first
        import evorobogami.sim.simulation  # what a worker preloads
        from evorobogami.sim import simulate as second
        assert callable(first) and first is second, (first, second)
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr
