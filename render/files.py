"""Writing output files, with filesystem trouble reported as one clear RenderError."""

from __future__ import annotations

from pathlib import Path

from evorobogami.render.errors import RenderError


def write_output(path: str | Path, data: bytes) -> Path:
    """Write bytes to a file, turning filesystem trouble into one clear RenderError."""
    target = Path(path)
    if not target.parent.is_dir():
        raise RenderError(f"cannot write {target}: folder {target.parent} does not exist")
    try:
        target.write_bytes(data)
    except OSError as exc:
        raise RenderError(f"cannot write {target}: {exc.strerror or exc}") from exc
    return target
