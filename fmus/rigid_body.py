"""The rigid-body (Pinocchio) view of a device: the reference dynamics.

The URDFs draw the sagittal plane as x–z, so Pinocchio's default gravity
(−z) is the right one; only its magnitude is taken from the parameter set.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass
class RigidBody:
    model: pin.Model
    data: pin.Data

    def gravity_torques(self, q: np.ndarray) -> np.ndarray:
        """G(q), N·m: joint torques that hold the posture q still."""
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, float)).copy()

    def accelerations(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Forward dynamics (ABA)."""
        return pin.aba(
            self.model, self.data, np.asarray(q, float), np.asarray(v, float),
            np.asarray(tau, float),
        ).copy()

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Joint torques for the motion (q, v, a) (RNEA)."""
        return pin.rnea(
            self.model, self.data, np.asarray(q, float), np.asarray(v, float),
            np.asarray(a, float),
        ).copy()

    def inverse_dynamics_columns(self, q: np.ndarray, v: np.ndarray, a: np.ndarray
                                 ) -> np.ndarray:
        """`inverse_dynamics` of many motions in one call: q, v, a are joints × samples,
        so are the torques (N·m), bit-identical to the sample-by-sample RNEA."""
        # Pinocchio's batch RNEA wants one column per sample, in Fortran order (it misreads
        # a C-ordered one-joint matrix); one thread, as the machine is shared.
        q, v, a = (np.asfortranarray(x, dtype=float) for x in (q, v, a))
        tau = np.zeros((self.model.nv, q.shape[1]), order="F")
        pin.rneaInParallel(1, pin.ModelPool(self.model, 1), q, v, a, tau)
        return tau

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        m = pin.crba(self.model, self.data, np.asarray(q, float))
        return np.triu(m) + np.triu(m, 1).T

    def center_of_mass(self, q: np.ndarray) -> np.ndarray:
        """Whole-body CoM (x, z) in the sagittal plane, m."""
        c = pin.centerOfMass(self.model, self.data, np.asarray(q, float))
        return np.array([c[0], c[2]])


def load(urdf_text: str, gravity: float = 9.81, armature: np.ndarray | None = None) -> RigidBody:
    """Build the Pinocchio model of a URDF; `armature` adds reflected rotor
    inertia (kg·m²) on the joints' diagonal, as a geared motor does."""
    model = pin.buildModelFromXML(urdf_text)
    model.gravity = pin.Motion(np.array([0.0, 0.0, -gravity, 0.0, 0.0, 0.0]))
    if armature is not None:
        model.armature = np.asarray(armature, float)
    return RigidBody(model=model, data=model.createData())
