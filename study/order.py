"""Environment order per participant: seeded random, or balanced Latin-square counterbalancing.

``random`` derives the participant's shuffle from sha256(seed, participant ID),
a hash that is the same in every process and Python version (Python's own
``hash()`` of a string is salted per process). The order is recorded in the
capture log at the participant's first open, and a resumed session reads it
from there, so it never depends on this code staying the same.

``latin_square`` uses a Williams design: for n environments, rows of a Latin
square in which every environment directly follows every other equally often
(n rows for even n; for odd n the square and its mirror, 2n rows). Participant
number k (1, 2, ... in order of first registration in the data folder, see
``study.registry``) gets row (k - 1) mod the row count.
"""

from __future__ import annotations

import hashlib
import random
from collections.abc import Sequence
from enum import StrEnum
from typing import assert_never

from evorobogami.study.errors import ConfigError


class OrderMode(StrEnum):
    """How a participant's environment order is chosen; the value is the config's and the capture log's string."""

    RANDOM = "random"
    LATIN_SQUARE = "latin_square"


def random_order(environments: Sequence[str], *, seed: int, participant_id: str) -> tuple[str, ...]:
    digest = hashlib.sha256(f"evorobogami-order:{seed}:{participant_id}".encode()).digest()
    order = list(environments)
    random.Random(int.from_bytes(digest[:8], "big")).shuffle(order)
    return tuple(order)


def balanced_latin_square(count: int) -> list[list[int]]:
    """Williams rows over range(count): every ordered pair of neighbours appears equally often."""
    first = [0]
    low, high = 1, count - 1
    while len(first) < count:
        first.append(low)
        low += 1
        if len(first) < count:
            first.append(high)
            high -= 1
    rows = [[(value + shift) % count for value in first] for shift in range(count)]
    if count % 2 == 1:
        rows += [list(reversed(row)) for row in rows]
    return rows


def latin_square_order(environments: Sequence[str], *, participant_number: int) -> tuple[str, ...]:
    if participant_number < 1:
        raise ConfigError(f"participant number must be at least 1, got {participant_number}")
    rows = balanced_latin_square(len(environments))
    row = rows[(participant_number - 1) % len(rows)]
    return tuple(environments[i] for i in row)


def environment_order(
    mode: OrderMode, environments: Sequence[str], *, seed: int, participant_id: str, participant_number: int
) -> tuple[str, ...]:
    match mode:
        case OrderMode.RANDOM:
            return random_order(environments, seed=seed, participant_id=participant_id)
        case OrderMode.LATIN_SQUARE:
            return latin_square_order(environments, participant_number=participant_number)
        case _:
            assert_never(mode)  # the config's reader admits only these
