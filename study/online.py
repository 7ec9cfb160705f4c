"""The online study's rules, without UI: signed participant links, the ID a link names, and a finished participant.

A signed link names its participant and carries ``key``, an HMAC-SHA256 of the
ID under the study's link secret (``DATA/link-secret``, 32 random bytes made on
first use, readable by its owner only). Without the secret no one can make a
link for another ID or change the ID in theirs: the key is checked with a
constant-time comparison. With ``participant_id_from = "url_parameter"`` the ID
is the recruitment panel's (e.g. Prolific's ``PROLIFIC_PID``), unsigned: the
panel makes the IDs, and they are long random strings.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import os
import secrets
from collections.abc import Mapping
from pathlib import Path
from urllib.parse import urlencode, urlsplit

from evorobogami.files import open_in_folder
from evorobogami.study.config import StudyConfig
from evorobogami.study.errors import ParticipantError, StudyError
from evorobogami.study.events import SessionEnd
from evorobogami.study.log import read_log
from evorobogami.study.participant import validate_participant_id
from evorobogami.study.registry import ensure_dir, events_path

LINK_SECRET_FILE = "link-secret"
LINK_ID_PARAMETER = "participant"
LINK_KEY_PARAMETER = "key"
_SECRET_BYTES = 32
_KEY_BYTES = 16  # 128 bits: not guessable
_DOMAIN = b"evorobogami participant link v1\0"


class LinkError(StudyError):
    """A study link that names no participant, or one whose key does not match; the message is for the participant."""


def link_secret(data_dir: Path) -> bytes:
    """The study's link secret, made (0600, O_EXCL) in the data folder on first use."""
    data_dir = Path(data_dir)
    ensure_dir(data_dir)
    path = data_dir / LINK_SECRET_FILE
    try:
        fd = open_in_folder(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, root=data_dir, what="the link secret",
                            error=StudyError, mode=0o600)
    except FileExistsError:
        pass
    else:
        try:
            os.write(fd, secrets.token_hex(_SECRET_BYTES).encode() + b"\n")
            os.fsync(fd)
        finally:
            os.close(fd)
    fd = open_in_folder(path, os.O_RDONLY, root=data_dir, what="the link secret", error=StudyError)
    try:
        text = os.read(fd, 4 * _SECRET_BYTES).decode("ascii", "replace").strip()
    finally:
        os.close(fd)
    try:
        secret = bytes.fromhex(text)
    except ValueError:
        secret = b""
    if len(secret) < _SECRET_BYTES // 2:
        raise StudyError(f"the link secret {path} is damaged; remove it only if no link was sent out yet "
                         "(every link made before stops working)")
    return secret


def link_key(secret: bytes, participant_id: str) -> str:
    digest = hmac.new(secret, _DOMAIN + participant_id.encode("ascii"), hashlib.sha256).digest()[:_KEY_BYTES]
    return base64.urlsafe_b64encode(digest).rstrip(b"=").decode("ascii")


def participant_link(base_url: str, participant_id: str, secret: bytes) -> str:
    """``base_url`` (the address browsers open) with the participant's ID and key."""
    participant_id = validate_participant_id(participant_id)
    parts = urlsplit(base_url)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise StudyError(f"the study address must be http://... or https://..., got {base_url!r}")
    query = urlencode({LINK_ID_PARAMETER: participant_id, LINK_KEY_PARAMETER: link_key(secret, participant_id)})
    path = parts.path or "/"
    return f"{parts.scheme}://{parts.netloc}{path}?{query}"


NO_LINK = ("This study is opened from the personal link you were given. Please open that link exactly as you "
           "received it.")
BAD_LINK = ("This link is not valid: it may be incomplete or changed. Please open the link exactly as you "
            "received it, or contact the researcher.")


def participant_from_link(query: Mapping[str, str], config: StudyConfig, secret: bytes | None) -> str | None:
    """The participant ID a page's query names, by the config's ``participant_id_from``.

    None for ``typed`` (the participant types it in the app); LinkError when the link names no valid
    participant, or (signed) its key does not match.
    """
    if config.participant_id_from == "typed":
        return None
    name = LINK_ID_PARAMETER if config.participant_id_from == "signed_link" else config.participant_url_parameter
    text = query.get(name, "")
    if not text:
        raise LinkError(NO_LINK)
    try:
        participant_id = validate_participant_id(text)
    except ParticipantError:
        raise LinkError(BAD_LINK) from None
    if config.participant_id_from == "signed_link":
        assert secret is not None
        if not hmac.compare_digest(query.get(LINK_KEY_PARAMETER, ""), link_key(secret, participant_id)):
            raise LinkError(BAD_LINK)
    return participant_id


def participant_finished(data_dir: Path, participant_id: str) -> bool:
    """Whether the participant's log has its ``session_end`` (the last environment saved); read, no lock taken."""
    path = events_path(Path(data_dir), participant_id)
    if not path.exists():
        return False
    contents = read_log(path, root=data_dir)
    return any(isinstance(event, SessionEnd) for _line, event in contents.events)


def expected_session_s(config: StudyConfig) -> float:
    """A first guess at one participant's time in the app, before any session on this server has ended: the
    practice limit, then per simulation its duration, the gap and half a minute of design."""
    practice = config.practice_time_limit_s if config.practice_enabled else 0.0
    per_simulation = config.simulation_duration_s + config.min_seconds_between_simulations + 30.0
    return 120.0 + practice + len(config.environments) * config.simulations_per_environment * per_simulation


def estimate_wait_s(place: int, remaining_s: list[float], session_s: float, capacity: int) -> float:
    """How long the ``place``-th in the queue (1: next) waits: the admitted free their places after
    ``remaining_s`` (one per place taken, at most ``capacity``), and each one let in stays ``session_s``."""
    free_at = sorted(remaining_s)[:capacity] + [0.0] * max(0, capacity - len(remaining_s))
    wait = 0.0
    for _ in range(place):
        free_at.sort()
        wait = free_at.pop(0)
        free_at.append(wait + session_s)
    return max(0.0, wait)
