"""dexroll.planning (see docs/architecture.md)."""
