"""Test-wide settings: portals built by tests run their chat without XMPP unless a test asks for
it (tests of the chat service pass ChatSettings(enabled=True) explicitly and start Prosody)."""

import os

os.environ.setdefault("UASTB_CHAT_XMPP", "0")
