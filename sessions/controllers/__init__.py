"""Device controllers' design side: pure functions and small classes, no I/O. The laws
run per tick in the firmware (fmus/c/firmware/); what is designed here reaches it as
the virtual-device FMU's parameters (:mod:`.firmware_parameters`).

- :mod:`.bezier` — 10th-order Bézier joint trajectories (sit-to-stand thesis, eq. 6.3–6.6).
- :mod:`.joint_pid` — the independent-joint PD / PID gains of the thesis' Tables 4–5.
- :mod:`.gpi` — the Generalized Proportional-Integral controller's gains and its sampled
  loop's stability (eq. 6.8–6.18).
- :mod:`.elbow` — ARX identification, the dead-beat state feedback and observers of the
  elbow assist exoskeleton (seed 002), and the closed loop they make.
- :mod:`.knee_ankle` — the knee–ankle's human intent from its springs (seed 000).
- :mod:`.validation` — shared parameter checks (every failure is a ``ValueError``
  naming the offending parameter).
"""
