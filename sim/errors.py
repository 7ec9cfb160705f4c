"""Errors a user can cause in sim/, each with a message meant for a person."""

from evorobogami.errors import EvorobogamiError


class SimError(EvorobogamiError):
    """Base of every sim/ error that a CLI prints as one line and exits 2."""


class DesignError(SimError, ValueError):
    """A design (JSON or genome) is malformed; the message names the field."""


class UnknownEnvironmentError(SimError, ValueError):
    """An unknown environment name or a malformed environment file."""


class SimulationError(SimError, RuntimeError):
    """The simulator could not be set up (not a failed evaluation: those are Results)."""
