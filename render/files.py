"""Writing output files, with filesystem trouble reported as one clear RenderError."""

from __future__ import annotations

from pathlib import Path

from evorobogami.files import atomic_write_bytes
from evorobogami.render.errors import RenderError


def write_output(path: str | Path, data: bytes) -> Path:
    """Write bytes to a file, turning filesystem trouble into one clear RenderError.

    Atomically (``evorobogami.files.atomic_write_bytes``): a full disk leaves the old file or none, never a
    partial or empty one, and a link in the output's place is refused rather than written through.
    """
    target = Path(path)
    if not target.parent.is_dir():
        raise RenderError(f"cannot write {target}: folder {target.parent} does not exist")
    try:
        atomic_write_bytes(target, data, what="the output", error=RenderError)
    except OSError as exc:
        raise RenderError(f"cannot write {target}: {exc.strerror or exc}") from exc
    return target
