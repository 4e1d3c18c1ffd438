"""Simulated thruster ECU firmware: holds the last pitch command, applies the backlash-like
hysteresis of eq. (5) and reports actual pitch and thrust."""
