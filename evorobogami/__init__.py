"""evorobogami: the one console entry point; each subcommand lives in its package's cli module.

The product's packages install beneath this one (``evorobogami.sim``,
``evorobogami.render``, ``evorobogami.study``, ``evorobogami.tui``,
``evorobogami.evolution``) and its data as ``evorobogami.data``.
"""

from __future__ import annotations

from importlib import metadata, resources
from pathlib import Path

try:
    __version__ = metadata.version("evorobogami")
except metadata.PackageNotFoundError:  # imported from a checkout that was never installed
    __version__ = "0+unknown"


def data_file(*parts: str) -> Path:
    """The path of a file shipped as package data, e.g. ``data_file("environments", "ground.toml")``.

    The package installs unzipped (wheel or editable), so the resource is a real file.
    """
    return Path(str(resources.files("evorobogami.data").joinpath(*parts)))
