"""dexroll.explore (see docs/architecture.md)."""
