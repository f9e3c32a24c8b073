"""Detect-and-avoid companion for ArduPilot/PX4 UAVs, after the ellipse-zone method of
Rawikara, Sasongko and Munthahar (ICAS)."""

__version__ = "0.1.0"
