"""A documentation page's runnable blocks as one bash script: what a user runs when they follow the page.

    python scripts/doc_session.py docs/tutorial.md > session.sh

A block is runnable when the line before its fence is ``<!-- runnable -->`` (a shell block runs as it is, a
``python`` block as ``python``), or ``<!-- runnable: NAME -->``: the block (a TOML file, say) is written to NAME
where the page says to save it. tests/test_docs.py runs every page's script in a fresh-clone folder;
scripts/figures.sh runs the Tutorial's to make its figures, so the page, the test and the figures are one.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path

RUNNABLE = re.compile(r"^<!-- runnable(?:: (?P<file>[\w.-]+))? -->$")
FENCE = re.compile(r"^(?P<indent>\s*)(?P<fence>```+)(?P<lang>[\w-]*)\s*$")


@dataclass(frozen=True)
class Block:
    path: Path
    line: int
    lang: str
    text: str
    runnable: bool
    file: str | None = None  # a runnable block saved to this file rather than run


def code_blocks(path: Path) -> list[Block]:
    """The fenced blocks of a Markdown file (indented fences in list items included)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    blocks = []
    i = 0
    while i < len(lines):
        match = FENCE.match(lines[i])
        if not match:
            i += 1
            continue
        previous = next((line.strip() for line in reversed(lines[:i]) if line.strip()), "")
        marker = RUNNABLE.match(previous)
        start, indent, fence = i, match["indent"], match["fence"]
        body = []
        i += 1
        while i < len(lines) and lines[i].strip() != fence:
            body.append(lines[i][len(indent):] if lines[i].startswith(indent) else lines[i])
            i += 1
        blocks.append(Block(path, start + 1, match["lang"], "\n".join(body), marker is not None,
                            marker["file"] if marker else None))
        i += 1
    return blocks


def page_session(blocks: list[Block]) -> str:
    """The runnable ``blocks`` as one bash script; each block's output starts after a line of its own."""
    parts = []
    for block in blocks:
        parts.append(f"echo '@@block {block.line}@@'")
        if block.file is not None:
            parts.append(f"cat > {block.file} <<'EVOROBOGAMI_FILE'\n{block.text}\nEVOROBOGAMI_FILE")
        elif block.lang == "python":
            parts.append(f"python - <<'EVOROBOGAMI_PY'\n{block.text}\nEVOROBOGAMI_PY")
        else:
            parts.append(block.text)
    return "\n".join(parts) + "\n"


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: doc_session.py PAGE.md", file=sys.stderr)
        return 2
    try:
        blocks = [block for block in code_blocks(Path(argv[0])) if block.runnable]
    except OSError as error:
        print(f"doc_session.py: cannot read {argv[0]}: {error.strerror}", file=sys.stderr)
        return 2
    if not blocks:
        print(f"doc_session.py: {argv[0]} has no runnable block", file=sys.stderr)
        return 2
    sys.stdout.write(page_session(blocks))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
