/* model.c - small-scale helicopter plant (issue 13; docs/helicopter.md).
 * Rigid body (paper Eq. 1), thrust T = -g + Z_w w + Z_col d_col (Eq. 3), flapping torques
 * (Eq. 4) with first-order flapping whose steady state is Eq. 5, servos (saturation, rate
 * limit), wind as a velocity field giving d_x = X_u du, d_y = Y_v dv (Sec. 6).
 * Numbers: params.toml (via the generated config.h). */
#include <math.h>

#include "model.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

#define N_TURB 12 /* sinusoids per axis in the turbulence */

static double clip(double value, double limit) {
    return value > limit ? limit : (value < -limit ? -limit : value);
}

/* Deterministic phase in [0, 2 pi) from an index and the seed (hash, no global state). */
static double phase(int k, int axis, double seed) {
    double s = sin(12.9898 * (k + 1) + 78.233 * (axis + 1) + 37.719 * seed) * 43758.5453;
    return 2.0 * M_PI * (s - floor(s));
}

/* Dryden longitudinal spectrum (MIL-F-8785C form, temporal frequency with Taylor's hypothesis):
 * Phi(w) = sigma^2 (2 L / (pi V)) / (1 + (L w / V)^2), as a sum of N_TURB sinusoids with
 * log-spaced frequencies 0.05..10 rad/s and amplitude sqrt(2 Phi dw). */
static double turbulence(const double v[], double t, int axis) {
    const double sig = P(turb_sigma), L = P(turb_L), V = P(turb_V);
    double sum = 0.0;
    if (sig <= 0.0) return 0.0;
    for (int k = 0; k < N_TURB; k++) {
        const double w_lo = 0.05 * pow(200.0, (double)k / N_TURB);
        const double w_hi = 0.05 * pow(200.0, (double)(k + 1) / N_TURB);
        const double w = sqrt(w_lo * w_hi);
        const double phi = sig * sig * (2.0 * L / (M_PI * V)) / (1.0 + (L * w / V) * (L * w / V));
        sum += sqrt(2.0 * phi * (w_hi - w_lo)) * cos(w * t + phase(k, axis, P(turb_seed)));
    }
    return sum;
}

/* Wind velocity [north, east] at position (x, y) and time t. */
static void wind(const double v[], double t, double px, double py, double out[2]) {
    double gust = 0.0;
    out[0] = P(wind_n) + turbulence(v, t, 0);
    out[1] = P(wind_e) + turbulence(v, t, 1);
    if (P(gust_speed) != 0.0 && t >= P(gust_t_on) && t < P(gust_t_off)) {
        const double cd = cos(P(gust_dir)), sd = sin(P(gust_dir));
        const double dx = px - P(gust_x), dy = py - P(gust_y);
        const double along = dx * cd + dy * sd, across = -dx * sd + dy * cd;
        const double ramp_t = P(gust_rise) > 0.0 ? (t - P(gust_t_on)) / P(gust_rise) : 1.0;
        const double ramp = ramp_t >= 1.0 ? 1.0 : 0.5 * (1.0 - cos(M_PI * ramp_t));
        const double r = P(gust_radius);
        if (along > 0.0) /* downstream of the fan only */
            gust = P(gust_speed) * ramp * exp(-(across * across) / (r * r));
        out[0] += gust * cd;
        out[1] += gust * sd;
    }
}

static double servo(const double v[], double cmd, double pos, double limit) {
    return clip((clip(cmd, limit) - pos) / P(servo_tau), P(servo_rate));
}

void model_rhs(const double v[], double t, const double x[], double dx[], double *out) {
    const double s = 1.0 + P(uncertainty);
    const double u = x[ix_u], vv = x[ix_v], w = x[ix_w];
    const double ph = x[ix_phi], th = x[ix_theta], ps = x[ix_psi];
    const double p = x[ix_p], q = x[ix_q], r = x[ix_r], fa = x[ix_a], fb = x[ix_b];
    const double lat = x[ix_s_lat] + P(trim_lat), lon = x[ix_s_lon] + P(trim_lon);
    const double col = x[ix_s_col], ped = x[ix_s_ped] + P(trim_ped);
    const double cf = cos(ph), sf = sin(ph), ct = cos(th), st = sin(th), cp = cos(ps), sp = sin(ps);
    /* R(Theta): body -> NED (paper Eq. 2) */
    const double R[3][3] = {{ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp},
                            {ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp},
                            {-st, sf * ct, cf * ct}};
    double wn[2], ub, vb, wb, d_x, d_y, d_z, thrust;

    wind(v, t, x[ix_x], x[ix_y], wn);
    /* wind in body axes (no vertical wind): R^T [wn, we, 0] */
    ub = R[0][0] * wn[0] + R[1][0] * wn[1];
    vb = R[0][1] * wn[0] + R[1][1] * wn[1];
    wb = R[0][2] * wn[0] + R[1][2] * wn[1];
    /* force disturbances relative to the nominal model (paper Eq. 3): drag on the airspeed
     * (d_x = X_u du, d_y = Y_v dv of Sec. 6), heave damping on airspeed, derivative errors */
    d_x = s * P(X_u) * (u - ub);
    d_y = s * P(Y_v) * (vv - vb);
    thrust = -P(g) + s * (P(Z_w) * (w - wb) + P(Z_col) * col);
    d_z = thrust - (-P(g) + P(Z_w) * w + P(Z_col) * col);

    dx[ix_x] = R[0][0] * u + R[0][1] * vv + R[0][2] * w;
    dx[ix_y] = R[1][0] * u + R[1][1] * vv + R[1][2] * w;
    dx[ix_z] = R[2][0] * u + R[2][1] * vv + R[2][2] * w;
    /* Eq. 1b: V' = -Omega x V + g R^T e3 + F, F = [d_x, d_y, T] */
    dx[ix_u] = -(q * w - r * vv) + P(g) * R[2][0] + d_x;
    dx[ix_v] = -(r * u - p * w) + P(g) * R[2][1] + d_y;
    dx[ix_w] = -(p * vv - q * u) + P(g) * R[2][2] + thrust;
    /* Eq. 1c */
    dx[ix_phi] = p + (q * sf + r * cf) * st / ct;
    dx[ix_theta] = q * cf - r * sf;
    dx[ix_psi] = (q * sf + r * cf) / ct;
    /* Eq. 1d with the torques of Eq. 4 */
    dx[ix_p] = q * r * (P(Iyy) - P(Izz)) / P(Ixx) + s * (P(L_a) * fa + P(L_b) * fb);
    dx[ix_q] = p * r * (P(Izz) - P(Ixx)) / P(Iyy) + s * (P(M_a) * fa + P(M_b) * fb);
    dx[ix_r] = p * q * (P(Ixx) - P(Iyy)) / P(Izz) + s * (P(N_r) * r + P(N_col) * col + P(N_ped) * ped);
    /* first-order flapping; steady state a = -tau q + A_lat lat + A_lon lon (Eq. 5) */
    dx[ix_a] = (-fa - P(tau_f) * q + s * (P(A_lat) * lat + P(A_lon) * lon)) / P(tau_f);
    dx[ix_b] = (-fb - P(tau_f) * p + s * (P(B_lat) * lat + P(B_lon) * lon)) / P(tau_f);
    dx[ix_s_lat] = servo(v, P(d_lat), x[ix_s_lat], P(lat_max));
    dx[ix_s_lon] = servo(v, P(d_lon), x[ix_s_lon], P(lon_max));
    dx[ix_s_col] = servo(v, P(d_col), x[ix_s_col], P(col_max));
    dx[ix_s_ped] = servo(v, P(d_ped), x[ix_s_ped], P(ped_max));

    if (out) {
        out[vr_dist_x] = d_x;
        out[vr_dist_y] = d_y;
        out[vr_dist_z] = d_z;
        out[vr_wind_vn] = wn[0];
        out[vr_wind_ve] = wn[1];
    }
}

int model_validate(const double v[], const char **why) {
    if (!(P(Ixx) > 0.0) || !(P(Iyy) > 0.0) || !(P(Izz) > 0.0)) {
        *why = "Ixx, Iyy and Izz must be positive";
        return 1;
    }
    if (!(P(tau_f) > 0.0) || !(P(servo_tau) > 0.0) || !(P(servo_rate) > 0.0)) {
        *why = "tau_f, servo_tau and servo_rate must be positive";
        return 1;
    }
    if (!(1.0 + P(uncertainty) > 0.0)) {
        *why = "uncertainty must be > -1";
        return 1;
    }
    if (P(turb_sigma) > 0.0 && (!(P(turb_L) > 0.0) || !(P(turb_V) > 0.0))) {
        *why = "turbulence needs turb_L > 0 and turb_V > 0";
        return 1;
    }
    if (!(P(gust_radius) > 0.0)) {
        *why = "gust_radius must be positive";
        return 1;
    }
    return 0;
}
