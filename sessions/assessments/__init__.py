"""Clinical assessments: sessions with a fixed procedure whose results go into the
patient's file (docs/assessments.md). Each is a protocol (it drives the device like a
training protocol does) with a `results` method that computes its findings from the
record, with the twin's estimate of the patient's torque (sessions/human_torque.py)."""

# The protocol registry (sessions/protocols/__init__.py) lists the assessments, and they
# build on sessions.protocols.base: importing the registry first, whichever module is
# imported first, keeps that cycle in order.
import sessions.protocols  # noqa: F401, E402
