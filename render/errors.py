"""Errors a user can cause in render/, with a message meant for a person."""

from evorobogami.errors import EvorobogamiError


class RenderError(EvorobogamiError):
    """A rendering request that cannot be met (missing OSMesa, bad output path...)."""


class OSMesaUnavailableError(RenderError):
    """The offscreen OpenGL library (OSMesa) cannot be loaded or used."""
