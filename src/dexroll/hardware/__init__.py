"""dexroll.hardware (see docs/architecture.md)."""
