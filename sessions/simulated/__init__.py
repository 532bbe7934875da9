"""Simulated devices: a plant FMU, the device's own controller and safety
supervisor, and a simulated patient, stepped together at the control rate."""
