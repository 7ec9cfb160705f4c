"""The one check every private-part pin test starts with: the version it read the upstream code at.

A test that relies on a library's private part names the version it was checked
against (``checked_against("textual", "8.2.8")``). Upgrading that library in
requirements/constraints.txt, or running against another installed version,
fails there by name: read the new version's code, fix what changed, then update
the version in the test.
"""

from __future__ import annotations

import re
from importlib import metadata
from pathlib import Path

CONSTRAINTS = Path(__file__).resolve().parents[1] / "requirements" / "constraints.txt"


def _normalised(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()  # PEP 503


def pinned_version(distribution: str) -> str:
    """The exact version requirements/constraints.txt pins ``distribution`` to."""
    for line in CONSTRAINTS.read_text(encoding="utf-8").splitlines():
        name, separator, version = line.split("#", 1)[0].strip().partition("==")
        if separator and _normalised(name) == _normalised(distribution):
            return version.strip()
    raise AssertionError(f"{distribution} is not pinned in {CONSTRAINTS.name}")


def checked_against(distribution: str, version: str) -> None:
    """Fail unless ``distribution`` is pinned to, and installed at, the ``version`` the calling test was checked at."""
    pinned = pinned_version(distribution)
    assert pinned == version, (
        f"{distribution} is pinned to {pinned}, but this private part was checked against {version}: "
        f"read {distribution} {pinned}'s code for it, then update the version in this test"
    )
    installed = metadata.version(distribution)
    assert installed == version, f"{distribution} {installed} is installed, not the pinned {version}"
