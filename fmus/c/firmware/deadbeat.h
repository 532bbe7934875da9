/* Seed 002's dead-beat torque regulator with its dead-beat observer, one
 * sample per call.  The design (Ackermann's L, the observer gains K) is done
 * on the design side (Python: sessions/controllers/elbow.py) and handed over
 * as numbers; this is the per-sample law:
 *   u(k)  = sat(u_ss − L (x̂ − [0, u_ss + v̂]), ±limit),  u_ss = u_ff − share·v̂,
 *   x̂⁺    = Φ x̂ + Γ u + K (y − C x̂),
 * with x̂ = [τ̂, x̂₂] (n = 2, the paper's observer, v̂ = 0) or [τ̂, x̂₂, v̂]
 * (n = 3, the constant input disturbance observed from the speed).  The
 * deviation from the equilibrium is dead-beat whatever the share of the
 * disturbance the actuator cancels.  The observer is advanced with the
 * saturated voltage, what the motor received. */
#ifndef FW_DEADBEAT_H
#define FW_DEADBEAT_H

typedef struct {
    int n;              /* observer order: 2 or 3 */
    double phi[3][3];   /* Φ (or Φ_a with the disturbance) */
    double gamma[3];    /* Γ */
    double c[3];        /* output row of the measurement */
    double l[2];        /* state feedback L */
    double k[3];        /* observer gain */
    double limit;       /* V */
} FwDeadbeat;

/* Voltage u(k) (V) for the measurement y(k); feedforward u_ff in V; share of the
 * disturbance cancelled, 0 … 1.  x holds x̂(k|k−1) and becomes x̂(k+1|k). */
double fw_deadbeat_step(const FwDeadbeat *r, double x[3], double share, double y,
                        double feedforward);

#endif
