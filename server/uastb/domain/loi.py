"""Levels of interoperability (STANAG 4586, reference §5.1): what a control station may do."""

from __future__ import annotations

import enum


class Loi(enum.IntEnum):
    """Levels of interoperability (reference §5.1)."""

    MONITOR = 2
    PAYLOAD = 3
    VEHICLE = 4
    LAUNCH_RECOVERY = 5
