"""dexroll.geometry (see docs/architecture.md)."""
