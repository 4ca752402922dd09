"""Surface navigation: the two thrusters steer the float to a GNSS target (docs/navigation.md)."""
