"""DDS isolation: every test run and experiment claims a ROS domain of its own.

A domain is claimed by holding an exclusive ``flock`` on a file in the temporary
directory for as long as the claiming process lives, so two runs on one machine
never pick the same ``ROS_DOMAIN_ID``. Processes started by the claimer inherit the
domain through the environment.
"""

from __future__ import annotations

import fcntl
import os
import random
import tempfile
from pathlib import Path
from typing import IO

# Domain IDs 1..101 map to UDP ports below Linux's ephemeral range (ROS 2 docs).
DOMAIN_RANGE = range(1, 102)
MAX_DOMAIN_ID = 232  # the largest ID Fast DDS's port formula allows on Linux (ROS 2 docs)
_held: list[IO[str]] = []


class DomainClaimError(RuntimeError):
    """No free ROS domain could be claimed."""


def _lock_path(domain_id: int) -> Path:
    return Path(tempfile.gettempdir()) / f"surface_following-domain-{domain_id}.lock"


def claim_domain_id(rng: random.Random | None = None, *, set_environment: bool = True) -> int:
    """Claim a free ROS domain for this process's lifetime and return its ID.

    With ``set_environment`` (the default) it also sets ``ROS_DOMAIN_ID`` and, unless the
    user set it, restricts discovery to this host (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).
    """
    candidates = list(DOMAIN_RANGE)
    (rng or random.Random()).shuffle(candidates)
    for domain_id in candidates:
        handle = open(_lock_path(domain_id), "a", encoding="utf-8")  # noqa: SIM115
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        _held.append(handle)
        if set_environment:
            os.environ["ROS_DOMAIN_ID"] = str(domain_id)
            os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        return domain_id
    raise DomainClaimError(
        f"all ROS domains {DOMAIN_RANGE.start}..{DOMAIN_RANGE.stop - 1} are claimed by other runs"
    )


def choose_domain_id(explicit: int | None = None) -> int:
    """The ROS domain a run uses: ``explicit`` (``--domain-id``), else the user's
    ``ROS_DOMAIN_ID`` (what every ROS user sets to share a domain with a second shell), else
    a free one claimed for this process (:func:`claim_domain_id`). Sets ``ROS_DOMAIN_ID``."""
    if explicit is None and (text := os.environ.get("ROS_DOMAIN_ID", "").strip()):
        try:
            explicit = int(text)
        except ValueError:
            raise DomainClaimError(f"ROS_DOMAIN_ID={text!r} is not an integer") from None
    if explicit is None:
        return claim_domain_id()
    if not 0 <= explicit <= MAX_DOMAIN_ID:
        raise DomainClaimError(f"ROS domain {explicit} is outside 0..{MAX_DOMAIN_ID}")
    os.environ["ROS_DOMAIN_ID"] = str(explicit)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return explicit


def domain_is_claimed(domain_id: int) -> bool:
    """Return True if some live process holds the claim on ``domain_id``."""
    with open(_lock_path(domain_id), "a", encoding="utf-8") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(handle, fcntl.LOCK_UN)
        return False
