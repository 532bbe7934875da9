"""Patients, protocols, device-level controllers, simulated patients, metrics and the store."""
