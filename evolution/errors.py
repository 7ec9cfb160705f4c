"""Errors a user can cause in evolution/, with a message meant for a person."""

from evorobogami.errors import EvorobogamiError


class EvolutionError(EvorobogamiError):
    """A bad evolution run argument, seed dataset, campaign config or runs folder."""


class SeedDatasetError(EvolutionError, ValueError):
    """A design dataset (``--designs``) that cannot be read or holds too few usable designs."""


class RunDirectoryError(EvolutionError):
    """A run folder that is missing, already used by another run, or holds a damaged checkpoint."""


class CampaignConfigError(EvolutionError, ValueError):
    """A campaign (``experiment``) TOML file with a missing or bad key."""


class AnalysisError(EvolutionError):
    """A runs folder that holds nothing to analyse, or runs that cannot be compared."""


class RunConfigError(EvolutionError, ValueError):
    """A run setting out of range. ``key`` is the ``RunConfig`` field, so each caller can name it its own way
    (the CLI as its option, a campaign as its TOML key)."""

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(f"{key} {problem}")
        self.key = key
        self.problem = problem
