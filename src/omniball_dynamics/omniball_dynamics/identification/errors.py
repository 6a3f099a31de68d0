"""Why an identification cannot go on: each error carries the reason the user is told."""

from __future__ import annotations


class IdentificationError(Exception):
    """The data cannot give a model (exit status 1): the message says why and what would."""


class BagUnreadable(IdentificationError):
    """The bag cannot be opened or decoded at all (exit status 2)."""
