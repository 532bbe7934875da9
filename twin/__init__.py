"""The viser clinician console: 3D twin, therapist controls, live plots and history."""
