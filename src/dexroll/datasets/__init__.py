"""dexroll.datasets (see docs/architecture.md)."""
