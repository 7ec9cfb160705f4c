"""evorobogami.files: the shared helpers' own promises (the CLI-level cases are in test_bad_inputs.py)."""

from __future__ import annotations

import math
import os
import stat
from pathlib import Path

import pytest

from evorobogami.files import atomic_write_bytes, atomic_write_text, nan_to_none, read_user_json, read_user_text


class RefusedError(Exception):
    pass


def test_atomic_write_replaces_whole_and_honours_the_umask(tmp_path: Path) -> None:
    path = tmp_path / "out.json"
    path.write_text("old")
    old_umask = os.umask(0o027)
    try:
        atomic_write_text(path, "new ✓")
    finally:
        os.umask(old_umask)
    assert path.read_text(encoding="utf-8") == "new ✓"
    assert stat.S_IMODE(path.stat().st_mode) == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]  # no temporary file left


def test_a_failed_atomic_write_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "out.bin"
    path.write_bytes(b"old")
    with pytest.raises(TypeError):
        atomic_write_bytes(path, "not bytes")  # type: ignore[arg-type]
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bin"]


def test_nan_to_none_reaches_every_depth() -> None:
    value = {"a": math.nan, "b": [1.5, math.inf, (2, -math.inf)], 3: {"c": float("nan")}, "d": "NaN"}
    assert nan_to_none(value) == {"a": None, "b": [1.5, None, [2, None]], "3": {"c": None}, "d": "NaN"}


def test_a_utf8_bom_is_accepted_and_the_limit_is_exact(tmp_path: Path) -> None:
    path = tmp_path / "x.json"
    path.write_bytes(b"\xef\xbb\xbf" + b'{"a": 1}')
    assert read_user_json(path, what="file", max_bytes=11, error=RefusedError) == {"a": 1}
    with pytest.raises(RefusedError, match=r"file .*x\.json is 11 bytes, over the limit of 10 bytes"):
        read_user_text(path, what="file", max_bytes=10, error=RefusedError)


def test_a_fifo_is_refused_without_waiting_for_a_writer(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    with pytest.raises(RefusedError, match="it is a FIFO"):  # would block forever if it were opened for reading
        read_user_json(fifo, what="design file", max_bytes=100, error=RefusedError)
