"""Shared test support: an async test bounded in time (pytest-asyncio)."""

from __future__ import annotations

import asyncio
import functools

import pytest


def bounded(seconds: float):
    """Mark an async test for pytest-asyncio and fail it if it runs longer than ``seconds``."""

    def wrap(fn):
        @functools.wraps(fn)
        async def run(*args, **kwargs):
            await asyncio.wait_for(fn(*args, **kwargs), seconds)

        return pytest.mark.asyncio(run)

    return wrap
