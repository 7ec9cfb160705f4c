"""Errors a user can cause in study/, with a message meant for a person."""


class StudyError(Exception):
    """A bad study config, participant ID, data folder, log or replay script."""
