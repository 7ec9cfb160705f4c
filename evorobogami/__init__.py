"""evorobogami: the one console entry point; each subcommand lives in its package's cli module.

The product's packages install beneath this one (``evorobogami.sim``,
``evorobogami.render``, ``evorobogami.study``, ``evorobogami.tui``,
``evorobogami.evolution``) and its data as ``evorobogami.data``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from importlib import metadata, resources
from pathlib import Path
from typing import Any

try:
    __version__ = metadata.version("evorobogami")
except metadata.PackageNotFoundError:  # imported from a checkout that was never installed
    __version__ = "0+unknown"


def data_file(*parts: str) -> Path:
    """The path of a file shipped as package data, e.g. ``data_file("environments", "ground.toml")``.

    The package installs unzipped (wheel or editable), so the resource is a real file.
    """
    return Path(str(resources.files("evorobogami.data").joinpath(*parts)))


def lazy_getattr(package: str, public: Mapping[str, str]) -> Callable[[str], Any]:
    """A package's module ``__getattr__`` (PEP 562): ``public`` maps each name to the module it is imported from
    when first used, so importing the package (or one light module of it) loads nothing heavy."""

    def attribute(name: str) -> Any:
        module = public.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(module), name)

    return attribute
