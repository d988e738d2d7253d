"""Closed-loop landings against a real ArduPilot (SITL): ``padpose sitl``."""
