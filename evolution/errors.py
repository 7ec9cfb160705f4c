"""Errors a user can cause in evolution/, with a message meant for a person."""


class EvolutionError(Exception):
    """A bad evolution run argument, seed dataset, campaign config or runs folder."""
