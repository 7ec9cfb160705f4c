"""Errors a user can cause in render/, with a message meant for a person."""


class RenderError(Exception):
    """A rendering request that cannot be met (missing OSMesa, bad output path...)."""


class OSMesaUnavailableError(RenderError):
    """The offscreen OpenGL library (OSMesa) cannot be loaded or used."""
