/* model.c - ROV plant: 4-DOF kinetics, six saturated and lagged thrusters, ocean current.
 * Equations: docs/rov_model.md. Numbers: params.toml (via the generated config.h). */
#include <math.h>

#include "model.h"

#define N_THRUSTERS 6

static double saturate(double value, double limit) {
    return value > limit ? limit : (value < -limit ? -limit : value);
}

/* tau = Theta T: generalized force [u, v, w, r] of the applied thrusts T. */
static void allocate_forward(const double v[], const double T[N_THRUSTERS], double tau[4]) {
    const double c = cos(P(chi)), s = sin(P(chi)), cz = cos(P(zeta));
    const double A = 0.5 * P(thr_b) * s + 0.5 * P(thr_a) * c;
    tau[0] = c * (T[0] + T[1] + T[2] + T[3]);
    tau[1] = s * (-T[0] + T[1] + T[2] - T[3]);
    tau[2] = cz * (T[4] + T[5]);
    tau[3] = A * (-T[0] + T[1] - T[2] + T[3]);
}

void model_rhs(const double v[], double t, const double x[], double dx[], double *out) {
    static const int cmd_vr[N_THRUSTERS] = {vr_thrust_cmd_1, vr_thrust_cmd_2, vr_thrust_cmd_3,
                                            vr_thrust_cmd_4, vr_thrust_cmd_5, vr_thrust_cmd_6};
    static const int thr_ix[N_THRUSTERS] = {ix_thrust_1, ix_thrust_2, ix_thrust_3,
                                            ix_thrust_4, ix_thrust_5, ix_thrust_6};
    static const int sat_vr[N_THRUSTERS] = {vr_thrust_sat_1, vr_thrust_sat_2, vr_thrust_sat_3,
                                            vr_thrust_sat_4, vr_thrust_sat_5, vr_thrust_sat_6};
    const double sc = 1.0 + P(model_error);
    const double m11 = P(m) - P(Xudot), m22 = P(m) - P(Yvdot);
    const double m33 = P(m) - P(Zwdot), m44 = P(Iz) - P(Nrdot);
    const double psi = x[ix_psi], u = x[ix_u], vs = x[ix_v], w = x[ix_w], r = x[ix_r];
    const double k = P(current_on) * P(current_gain), sn = sin(P(current_omega) * t);
    const double dist_u = k * (P(current_u_mean) + P(current_u_amp) * sn);
    const double dist_v = k * (P(current_v_mean) + P(current_v_amp) * sn);
    double T[N_THRUSTERS], c[N_THRUSTERS], tau[4];

    for (int i = 0; i < N_THRUSTERS; i++) {
        c[i] = saturate(v[cmd_vr[i]], P(thrust_max));
        T[i] = x[thr_ix[i]];
        dx[thr_ix[i]] = (c[i] - T[i]) / P(thrust_tau);
    }
    allocate_forward(v, T, tau);

    dx[ix_x] = u * cos(psi) - vs * sin(psi);
    dx[ix_y] = u * sin(psi) + vs * cos(psi);
    dx[ix_z] = w;
    dx[ix_psi] = r;
    dx[ix_u] = (tau[0] + dist_u) / (sc * m11) + (m22 * vs * r - (P(Xu) + P(Xuu) * fabs(u)) * u) / m11;
    dx[ix_v] = (tau[1] + dist_v) / (sc * m22) + (-m11 * u * r - (P(Yv) + P(Yvv) * fabs(vs)) * vs) / m22;
    dx[ix_w] = tau[2] / (sc * m33) - (P(Zw) + P(Zww) * fabs(w)) * w / m33;
    dx[ix_r] = tau[3] / (sc * m44) + (-(m22 - m11) * u * vs - (P(Nr) + P(Nrr) * fabs(r)) * r) / m44;

    if (out) {
        for (int i = 0; i < N_THRUSTERS; i++) out[sat_vr[i]] = c[i];
        out[vr_tau_u] = tau[0];
        out[vr_tau_v] = tau[1];
        out[vr_tau_w] = tau[2];
        out[vr_tau_r] = tau[3];
        out[vr_dist_u] = dist_u;
        out[vr_dist_v] = dist_v;
    }
}

int model_validate(const double v[], const char **why) {
    if (!(P(m) - P(Xudot) > 0.0) || !(P(m) - P(Yvdot) > 0.0) || !(P(m) - P(Zwdot) > 0.0) ||
        !(P(Iz) - P(Nrdot) > 0.0)) {
        *why = "M = diag(m - Xudot, m - Yvdot, m - Zwdot, Iz - Nrdot) must be positive";
        return 1;
    }
    if (!(1.0 + P(model_error) > 0.0)) {
        *why = "model_error must be > -1";
        return 1;
    }
    if (!(P(thrust_tau) > 0.0)) {
        *why = "thrust_tau must be positive";
        return 1;
    }
    if (P(thrust_max) < 0.0) {
        *why = "thrust_max must be >= 0";
        return 1;
    }
    if (!(cos(P(zeta)) > 0.0)) {
        *why = "zeta must be in (-pi/2, pi/2)";
        return 1;
    }
    return 0;
}
