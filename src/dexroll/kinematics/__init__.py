"""dexroll.kinematics (see docs/architecture.md)."""
