"""Simulated hardware (XL-320 servo bus, INA power sensor) and the hardware-in-the-loop suite.

The suite runs the real robot runtime against the simulated bus by default, or against a real
robot when a port is named.
"""
