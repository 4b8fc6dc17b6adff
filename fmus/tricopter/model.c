/* model.c - tilt-rotor tricopter plant with its autopilot's attitude loop.
 * Equations and sign conventions: docs/tricopter.md. Numbers: params.toml (config.h).
 * Frames: local NED, body FRD. Rotor 1 right front (CW from above), rotor 2 left front
 * (CCW), rotor 3 back (CCW), tilted by mu about the body x axis. */
#include <math.h>

#include "model.h"
#include "plant_util.h"

static double wrap(double a) { return atan2(sin(a), cos(a)); }

/* Cheeseman-Bennett in-ground-effect thrust gain, held below ge_ratio_min. */
static double ground_gain(const double v[], double z) {
    const double h = -z + P(rotor_height);
    const double hr = fmax(h / P(rotor_radius), P(ge_ratio_min));
    const double a = 1.0 / (4.0 * hr);
    return P(ground_effect_on) > 0.5 ? 1.0 / (1.0 - a * a) : 1.0;
}

/* Wind force (NED, N) of the two fans at the position (x, y). */
static void fan_force(const double v[], double x, double y, double f[2]) {
    const double w2 = 2.0 * P(fan_width) * P(fan_width);
    const double s1 = x + P(fan_distance) > 0.0 ? exp(-y * y / w2) : 0.0; /* fan 1 -> +x */
    const double s2 = y + P(fan_distance) > 0.0 ? exp(-x * x / w2) : 0.0; /* fan 2 -> +y */
    const double vn = P(wind_on) * P(fan_speed) * s1, ve = P(wind_on) * P(fan_speed) * s2;
    const double q = 0.5 * P(rho_air) * P(CdA) * sqrt(vn * vn + ve * ve);
    f[0] = q * vn;
    f[1] = q * ve;
}

typedef struct {
    double om_cmd[3], mu_cmd;
    double util; /* largest rotor speed the mixer asks for, over omega_max */
    int sat;     /* a rotor speed or the tilt command clipped at its limit */
} Mix;

/* The autopilot: attitude P -> rate set-points -> rate PID (normalised torques) -> mixer.
 * The mixer inverts the static force/moment map (without the drag-in-pitch and gyro terms)
 * for three rotor thrusts and the tilt; then rotor speeds and the tilt are saturated. The
 * mixer does not know a motor's efficiency (a degraded motor is a thrust it does not get),
 * so what it loses then is the rate loop's to make up, not a clipped command. */
static void autopilot(const double v[], const double x[], double dx[], Mix *out) {
    const double e[3] = {P(phi_sp) - x[ix_phi], P(theta_sp) - x[ix_theta],
                         wrap(P(psi_sp) - x[ix_psi])};
    const double kp_att[3] = {P(att_p_roll), P(att_p_pitch), P(att_p_yaw)};
    const double kp[3] = {P(rate_p_roll), P(rate_p_pitch), P(rate_p_yaw)};
    const double ki[3] = {P(rate_i_roll), P(rate_i_pitch), P(rate_i_yaw)};
    const double kd[3] = {P(rate_d_roll), P(rate_d_pitch), P(rate_d_yaw)};
    const double auth[3] = {P(auth_roll), P(auth_pitch), P(auth_yaw)};
    const double rate[3] = {x[ix_p], x[ix_q], x[ix_r]};
    const double filt[3] = {x[ix_fp], x[ix_fq], x[ix_fr]};
    const int ii[3] = {ix_ip, ix_iq, ix_ir}, fi[3] = {ix_fp, ix_fq, ix_fr};
    const double k = P(Kt) / P(Kf);
    double tau[3], f1, f2, f3c, f3s, f[3];
    for (int a = 0; a < 3; a++) {
        const double sp = util_clip(kp_att[a] * e[a], -P(rate_max), P(rate_max));
        const double er = sp - rate[a];
        const double iout = ki[a] * x[ii[a]];
        const double deriv = (rate[a] - filt[a]) / P(d_filter_tau);
        const double wind_up = fabs(iout) >= P(rate_int_lim) && iout * er > 0.0;
        dx[ii[a]] = wind_up ? 0.0 : er;
        dx[fi[a]] = deriv;
        tau[a] = auth[a] * util_clip(kp[a] * er + iout - kd[a] * deriv, -1.0, 1.0);
    }
    {
        const double thrust = util_clip(P(thrust_sp), 0.0, 1.0) * P(thrust_max);
        const double l1 = P(l1), l2 = P(l2), l3 = P(l3);
        f3c = (l3 * thrust - tau[1]) / (l1 + l3);
        f1 = 0.5 * (thrust - f3c - tau[0] / l2);
        f2 = 0.5 * (thrust - f3c + tau[0] / l2);
        f3s = (k * (f2 - f1 + f3c) - tau[2]) / l1;
        f[0] = f1;
        f[1] = f2;
        f[2] = sqrt(f3c * f3c + f3s * f3s);
        const double mu = atan2(f3s, fmax(f3c, 1e-9));
        out->mu_cmd = util_clip(mu, -P(mu_max), P(mu_max));
        out->sat = fabs(mu) > P(mu_max);
    }
    out->util = 0.0;
    for (int i = 0; i < 3; i++) {
        const double om = sqrt(fmax(f[i], 0.0) / P(Kf));
        out->om_cmd[i] = util_clip(om, P(omega_min), P(omega_max));
        out->util = fmax(out->util, om / P(omega_max));
        if (om > P(omega_max) || om < P(omega_min)) out->sat = 1;
    }
}

void model_rhs(const double v[], double t, const double x[], double dx[], double *out) {
    const double m = P(m_empty) + P(payload), g = P(g);
    const double ph = x[ix_phi], th = x[ix_theta], ps = x[ix_psi];
    const double cph = cos(ph), sph = sin(ph), cth = cos(th), sth = sin(th);
    const double cps = cos(ps), sps = sin(ps);
    const double u = x[ix_u], vv = x[ix_v], w = x[ix_w];
    const double p = x[ix_p], q = x[ix_q], r = x[ix_r];
    const double eff[3] = {P(motor_eff_1), P(motor_eff_2), P(motor_eff_3)};
    const int io[3] = {ix_om1, ix_om2, ix_om3};
    const double k = P(Kt), jp = P(Jp), l1 = P(l1), l2 = P(l2), l3 = P(l3);
    const double ge = ground_gain(v, x[ix_z]);
    const double cmu = cos(x[ix_mu]), smu = sin(x[ix_mu]);
    double F[3], om[3], fw[2], fb[3], tx, ty, tz, hx, hy, hz;
    double Ixx = P(Ixx), Iyy = P(Iyy), Izz = P(Izz), Ixz = P(Ixz), det;
    Mix mixer;

    autopilot(v, x, dx, &mixer);
    for (int i = 0; i < 3; i++) {
        om[i] = fmax(x[io[i]], 0.0);
        F[i] = eff[i] * ge * P(Kf) * om[i] * om[i];
        dx[io[i]] = (mixer.om_cmd[i] - x[io[i]]) / P(motor_tau);
    }
    dx[ix_mu] = (mixer.mu_cmd - x[ix_mu]) / P(servo_tau);

    /* wind force NED -> body: R^T f */
    fan_force(v, x[ix_x], x[ix_y], fw);
    fb[0] = cth * cps * fw[0] + cth * sps * fw[1];
    fb[1] = (sph * sth * cps - cph * sps) * fw[0] + (sph * sth * sps + cph * cps) * fw[1];
    fb[2] = (cph * sth * cps + sph * sps) * fw[0] + (cph * sth * sps - sph * cps) * fw[1];

    /* forces (body FRD): thrusts along -z, the back rotor tilted towards +y by mu */
    {
        const double fx = fb[0];
        const double fy = F[2] * smu + fb[1];
        const double fz = -(F[0] + F[1] + F[2] * cmu) + fb[2];
        dx[ix_u] = r * vv - q * w - g * sth + fx / m;
        dx[ix_v] = p * w - r * u + g * sph * cth + fy / m;
        dx[ix_w] = q * u - p * vv + g * cph * cth + fz / m;
    }
    /* moments: r_i x F_i, drag reactions (rotor 1 CW: -z, rotors 2, 3 CCW), gyroscopic */
    tx = l2 * (F[1] - F[0]);
    ty = l3 * (F[0] + F[1]) - l1 * F[2] * cmu - (k / P(Kf)) * F[2] * smu;
    tz = (k / P(Kf)) * (-F[0] + F[1] + F[2] * cmu) - l1 * F[2] * smu;
    hx = 0.0; /* rotor angular momentum J_p Omega a_i, a_1 = +z, a_2 = -z, a_3 = (0, s, -c) */
    hy = jp * om[2] * smu;
    hz = jp * (om[0] - om[1] - om[2] * cmu);
    tx -= q * hz - r * hy;
    ty -= r * hx - p * hz;
    tz -= p * hy - q * hx;
    /* Euler's equations with the xz product of inertia (paper 004 Eq. 20) */
    det = Ixx * Izz - Ixz * Ixz;
    {
        const double cx = tx - (Izz - Iyy) * q * r + Ixz * p * q;
        const double cy = ty - (Ixx - Izz) * p * r + Ixz * (r * r - p * p);
        const double cz = tz - (Iyy - Ixx) * p * q - Ixz * q * r;
        dx[ix_p] = (Izz * cx + Ixz * cz) / det;
        dx[ix_q] = cy / Iyy;
        dx[ix_r] = (Ixz * cx + Ixx * cz) / det;
    }
    /* kinematics: NED <- FRD, Euler rates */
    dx[ix_x] = cth * cps * u + (sph * sth * cps - cph * sps) * vv + (cph * sth * cps + sph * sps) * w;
    dx[ix_y] = cth * sps * u + (sph * sth * sps + cph * cps) * vv + (cph * sth * sps - sph * cps) * w;
    dx[ix_z] = -sth * u + sph * cth * vv + cph * cth * w;
    dx[ix_phi] = p + (sph * q + cph * r) * sth / cth;
    dx[ix_theta] = cph * q - sph * r;
    dx[ix_psi] = (sph * q + cph * r) / cth;
    if (P(ground_contact) > 0.5 && x[ix_z] >= 0.0) {
        /* on the ground: it rests while the forces do not lift it (NED down acceleration of
         * thrust, wind and gravity >= 0); PX4's landed state, without a touchdown model */
        const double fy = F[2] * smu + fb[1], fz = -(F[0] + F[1] + F[2] * cmu) + fb[2];
        const double down = (-sth * fb[0] + sph * cth * fy + cph * cth * fz) / m + g;
        if (down >= 0.0) {
            const int iv[6] = {ix_u, ix_v, ix_w, ix_p, ix_q, ix_r};
            for (int i = 0; i < 6; i++)
                dx[iv[i]] = -x[iv[i]] / P(ground_tau);
            dx[ix_z] = fmin(dx[ix_z], 0.0);
            dx[ix_phi] = dx[ix_theta] = dx[ix_psi] = 0.0;
        }
    }

    if (out) {
        const double on = P(noise_on) > 0.5 ? 1.0 : 0.0, sd = P(noise_seed), dt = P(noise_dt);
        const int ixs[12] = {ix_x, ix_y, ix_z, ix_phi, ix_theta, ix_psi,
                             ix_u, ix_v, ix_w, ix_p, ix_q, ix_r};
        const unsigned vrs[12] = {vr_x_m, vr_y_m, vr_z_m, vr_phi_m, vr_theta_m, vr_psi_m,
                                  vr_u_m, vr_v_m, vr_w_m, vr_p_m, vr_q_m, vr_r_m};
        const double sig[4] = {P(sigma_pos), P(sigma_att), P(sigma_vel), P(sigma_rate)};
        for (int i = 0; i < 12; i++)
            out[vrs[i]] = x[ixs[i]] + on * sig[i / 3] * util_gauss(sd, t, dt, i);
        out[vr_mass] = m;
        out[vr_thrust_n] = sqrt((F[0] + F[1] + F[2] * cmu) * (F[0] + F[1] + F[2] * cmu) +
                                F[2] * smu * F[2] * smu);
        out[vr_ge_gain] = ge;
        out[vr_fdist_n] = fw[0];
        out[vr_fdist_e] = fw[1];
        out[vr_om_cmd3] = mixer.om_cmd[2];
        out[vr_sat] = mixer.sat;
        out[vr_rotor_util] = mixer.util;
    }
}

int model_validate(const double v[], const char **why) {
    if (!(P(m_empty) > 0.0) || P(payload) < 0.0) {
        *why = "m_empty must be positive and payload >= 0";
        return 1;
    }
    if (!(P(Ixx) * P(Izz) - P(Ixz) * P(Ixz) > 0.0) || !(P(Iyy) > 0.0)) {
        *why = "the inertia tensor must be positive definite (Ixx Izz > Ixz^2, Iyy > 0)";
        return 1;
    }
    if (!(P(Kf) > 0.0) || !(P(omega_max) > P(omega_min)) || P(omega_min) < 0.0) {
        *why = "Kf > 0 and 0 <= omega_min < omega_max required";
        return 1;
    }
    if (!(P(motor_tau) > 0.0) || !(P(servo_tau) > 0.0) || !(P(d_filter_tau) > 0.0)) {
        *why = "motor_tau, servo_tau and d_filter_tau must be positive";
        return 1;
    }
    if (!(P(ground_tau) > 0.0)) {
        *why = "ground_tau must be positive";
        return 1;
    }
    if (!(P(rotor_radius) > 0.0) || !(P(ge_ratio_min) > 0.25) || !(P(noise_dt) > 0.0)) {
        *why = "rotor_radius > 0, ge_ratio_min > 0.25 and noise_dt > 0 required";
        return 1;
    }
    return 0;
}
