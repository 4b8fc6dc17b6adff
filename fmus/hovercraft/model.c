/* model.c - hovercraft plant: right-hand side, disturbances, input saturation.
 * Equations: docs/hovercraft_model.md. Numbers: params.toml (via the generated config.h). */
#include <math.h>

#include "model.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

static double saturate(double value, double limit) {
    return value > limit ? limit : (value < -limit ? -limit : value);
}

/* Wind accelerations [surge, sway, yaw] (nominal m and Jz, as in the paper). */
static void wind(const double v[], double t, double a[3]) {
    const double delta_u = 0.15 * pow(P(z_wind) / 20.0, P(a_wind)) * P(V_a);
    const double w_p = 2.0 * M_PI * 0.0025 * P(V_a);
    const double s_wind = delta_u * delta_u / (w_p * (1.0 + 1.5 * P(w_wind) / w_p));
    const double u_wind = 2.0 * s_wind * cos(P(w_wind) * t);
    const double q = 0.5 * P(rho_a) * u_wind * u_wind;
    const double scale = P(wind_on) * P(wind_gain) * q;
    a[0] = scale * sin(P(w_wind) * t) * P(S_PP) / P(m);
    a[1] = scale * sin(P(w_wind) * t) * P(S_HP) / P(m);
    a[2] = scale * cos(P(w_wind) * t) * P(S_PP) * P(l_c) / P(Jz);
}

/* Wave forces and moment [surge, sway, yaw]. */
static void waves(const double v[], double t, double f[3]) {
    const double w = P(w_wave_spec);
    const double s_wave = P(A_wave) * P(g) * P(g) / pow(w, 5) * exp(-P(B_wave) / pow(w, 4));
    f[0] = P(wave_on) * P(wave_gain) * P(rho_w) * P(g) * P(l_c) * s_wave * sin(P(w_wave) * t);
    f[1] = P(wave_v_ratio) * f[0];
    f[2] = P(wave_r_ratio) * f[0];
}

void model_rhs(const double v[], double t, const double x[], double dx[], double *out) {
    const double s = 1.0 + P(uncertainty);
    const double m_p = P(m) * s, jz_p = P(Jz) * s;
    const double psi = x[ix_psi], u = x[ix_u], vs = x[ix_v], r = x[ix_r];
    const double tau_u = saturate(P(tau_u), P(tau_u_max));
    const double tau_r = saturate(P(tau_r), P(tau_r_max));
    double a_wind[3], f_wave[3], dist_u, dist_v, dist_r;

    wind(v, t, a_wind);
    waves(v, t, f_wave);
    dist_u = f_wave[0] / m_p + a_wind[0];
    dist_v = f_wave[1] / m_p + a_wind[1];
    dist_r = f_wave[2] / jz_p + a_wind[2];

    dx[ix_x] = u * cos(psi) - vs * sin(psi);
    dx[ix_y] = u * sin(psi) + vs * cos(psi);
    dx[ix_psi] = r;
    dx[ix_u] = vs * r + (-P(Xu) * s * u - P(Xuu) * s * fabs(u) * u + tau_u) / m_p + dist_u;
    dx[ix_v] = -u * r + (-P(Yv) * s * vs - P(Yvv) * s * fabs(vs) * vs) / m_p + dist_v;
    dx[ix_r] = (-P(Nr) * s * r - P(Nrr) * s * fabs(r) * r + tau_r) / jz_p + dist_r;

    if (out) {
        out[vr_tau_u_applied] = tau_u;
        out[vr_tau_r_applied] = tau_r;
        out[vr_dist_u] = dist_u;
        out[vr_dist_v] = dist_v;
        out[vr_dist_r] = dist_r;
    }
}

int model_validate(const double v[], const char **why) {
    if (!(P(m) > 0.0) || !(P(Jz) > 0.0)) {
        *why = "m and Jz must be positive";
        return 1;
    }
    if (!(1.0 + P(uncertainty) > 0.0)) {
        *why = "uncertainty must be > -1";
        return 1;
    }
    if (P(tau_u_max) < 0.0 || P(tau_r_max) < 0.0) {
        *why = "tau_u_max and tau_r_max must be >= 0";
        return 1;
    }
    if (!(P(V_a) > 0.0) || !(P(w_wave_spec) > 0.0)) {
        *why = "V_a and w_wave_spec must be positive";
        return 1;
    }
    return 0;
}
