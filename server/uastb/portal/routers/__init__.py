"""Portal HTTP routers, one per resource (auth and users here; sessions elsewhere)."""
