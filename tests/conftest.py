"""Test-wide settings: portals built by tests run their chat without XMPP unless a test asks for
it (tests of the chat service pass ChatSettings(enabled=True) explicitly and start Prosody)."""

import os

os.environ.setdefault("UASTB_CHAT_XMPP", "0")


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``--dist loadgroup``, server/bootstrap.sh test): the tests of a
    module run on one worker, so a module's shared fixtures (a flown Kabul mission, a Prosody)
    are built once — except in modules that set ``XDIST_SPREAD = True``, whose tests are
    independent and long (whole missions), and are spread over the workers one by one."""
    import pytest

    for item in items:
        module = getattr(item, "module", None)
        if module is None or getattr(module, "XDIST_SPREAD", False):
            continue
        item.add_marker(pytest.mark.xdist_group(module.__name__))
