"""Identifying a patient's model and their device's from stored sessions."""
