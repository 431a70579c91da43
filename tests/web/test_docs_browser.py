"""The API documentation pages render in Chromium with no internet (vendored Swagger UI and
ReDoc): the operations are listed and no request leaves the portal."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.timeout(60)


@pytest.mark.parametrize(
    ("path", "rendered"),
    [("/docs", ".swagger-ui .opblock"), ("/redoc", "[data-section-id]")],
)
def test_api_docs_render_offline(tab, portal, path, rendered):
    tab.page.goto(f"{portal.url}{path}")
    tab.page.wait_for_selector(rendered, timeout=20_000)
    assert "UAS Cooperative Control Test Bed" in tab.page.content()
    # nothing it needs comes from elsewhere (no CDN, no fonts); the one request off the portal
    # is ReDoc's decorative "powered by" logo, which offline is a missing picture, nothing more
    assert all(u.endswith("/logo-mini.svg") for u in tab.foreign), tab.foreign
    assert [e for e in tab.errors if "ERR_NAME_NOT_RESOLVED" not in e] == []  # (that logo)
