"""Facts several layers share, each named once: the Python code reads them from here and the
browser gets them from the portal's ``GET /api/meta`` (web/js/meta.js)."""

from __future__ import annotations

DEFAULT_ALT_M = 1000.0
"""Cruise altitude (m above the frame's reference height) of a UAV whose scenario names none,
and of the state reports and 3D glyphs made for it until an operator steers another altitude."""

LINK_LOST_S = 3.0
"""A UAV whose last report is older than this (s of sim time) is shown as "link lost" (the 2D
picture's warning, the tables, the map's flag, the 3D view's grey glyph)."""
