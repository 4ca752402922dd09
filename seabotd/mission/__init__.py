"""Missions: the file format (`model`) and the pure state machine (`plan`)."""
