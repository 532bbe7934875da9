"""Device-level controllers: pure functions and small classes, no I/O.

- :mod:`.bezier` — 10th-order Bézier joint trajectories (sit-to-stand thesis, eq. 6.3–6.6).
- :mod:`.joint_pid` — independent-joint PD / PID regulation and PID tracking with
  torque saturation and anti-windup (eq. 18–21 of the annexed paper, eq. 6.7).
- :mod:`.gpi` — Generalized Proportional-Integral tracking controller (eq. 6.8–6.18).
- :mod:`.elbow` — ARX identification, dead-beat state feedback and observers of the
  elbow assist exoskeleton (seed 002).
- :mod:`.validation` — shared parameter checks (every failure is a ``ValueError``
  naming the offending parameter).
"""
