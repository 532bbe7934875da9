#include "deadbeat.h"

double fw_deadbeat_step(const FwDeadbeat *r, double x[3], double share, double y,
                        double feedforward) {
    int n = r->n;
    double v_hat = n == 3 ? x[2] : 0.0;
    double u_ss = feedforward - share * v_hat;
    double u = u_ss - (r->l[0] * x[0] + r->l[1] * (x[1] - (u_ss + v_hat)));
    if (u > r->limit) u = r->limit;
    if (u < -r->limit) u = -r->limit;
    double innovation = y;
    for (int i = 0; i < n; i++) innovation -= r->c[i] * x[i];
    double next[3];
    for (int i = 0; i < n; i++) {
        double s = r->gamma[i] * u + r->k[i] * innovation;
        for (int j = 0; j < n; j++) s += r->phi[i][j] * x[j];
        next[i] = s;
    }
    for (int i = 0; i < n; i++) x[i] = next[i];
    return u;
}
