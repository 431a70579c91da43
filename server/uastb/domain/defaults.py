"""Facts several layers share, each named once: the Python code reads them from here and the
browser gets them from the portal's ``GET /api/meta`` (web/js/meta.js)."""

from __future__ import annotations

DEFAULT_ALT_M = 1000.0
"""Cruise altitude (m above the frame's reference height) of a UAV whose scenario names none,
and of the state reports and 3D glyphs made for it until an operator steers another altitude."""

LINK_LOST_S = 3.0
"""A UAV whose last report is older than this (s of sim time) is shown as "link lost" (the 2D
picture's warning, the tables, the map's flag, the 3D view's grey glyph)."""

DEGRADED_LINK_QUALITY = 0.5
"""A link delivering fewer than this fraction of the expected state reports is "degraded" (the
picture's health warning and the operator alert)."""

DEFAULT_BINGO_PCT = 20.0
"""Energy left (%) at which a UAV whose scenario names no bingo level should head home."""
