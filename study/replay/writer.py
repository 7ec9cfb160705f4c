"""Writing a replay script as JSON with one step per line, so a script reads and diffs as a list of actions."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from evorobogami.study.replay.script import ReplayScript


def save_replay_script(script: ReplayScript, path: str | Path) -> None:
    """Write a script as JSON with one step per line (easy to read and diff)."""
    data = script.to_json()

    def steps(items: list[dict[str, Any]], indent: str) -> str:
        if not items:
            return "[]"
        return "[\n" + ",\n".join(indent + "  " + json.dumps(item) for item in items) + "\n" + indent + "]"

    lines = []
    for key, value in data.items():
        if key == "practice":
            text = steps(value, " ")
        elif key == "environments":
            text = "{\n" + ",\n".join(f"  {json.dumps(env)}: {steps(items, '  ')}" for env, items in value.items())
            text += "\n }"
        elif key == "expected":
            fitness = ",\n".join(f"   {json.dumps(env)}: {json.dumps(v)}" for env, v in value["fitness"].items())
            text = (f'{{"simulation_duration_s": {json.dumps(value["simulation_duration_s"])}, "fitness": {{\n'
                    f"{fitness}\n }}}}")
        else:
            text = json.dumps(value)
        lines.append(f" {json.dumps(key)}: {text}")
    Path(path).write_text("{\n" + ",\n".join(lines) + "\n}\n", encoding="utf-8")
