"""The root of every error a user can cause, whatever package raises it.

Each package keeps its own family (``SimError``, ``RenderError``,
``StudyError``, ``EvolutionError``, and ``FileRefusedError`` for a refused
path) with messages meant for a person; every family derives from
``EvorobogamiError``, so the CLI catches this one class, prints the line and
exits 2.
"""


class EvorobogamiError(Exception):
    """An error a user can cause and fix (a bad input, a refused path): one line for a person, exit 2 in the CLI."""
