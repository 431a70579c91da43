"""Scenario schema (pydantic) and XML loaders for scenarios/ and xml_routes/."""
