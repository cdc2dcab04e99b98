"""dexroll.estimation (see docs/architecture.md)."""
