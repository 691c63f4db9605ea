/* duct_cleaning: the loop's ODE by hand, one right-hand side, plain fixed-step RK4.
   The peer of benchmarks case 1 (benchmarks/hand_rk4.py, which produced this file once from
   the blocks' equations and documents it). Build: cc -std=c99 -O2 -ffp-contract=off.
   usage: duct_rk4 stop step output_every repeats out.bin
   Prints the best wall time of `repeats` runs [s] and the number of rows; writes the rows
   (time, then the 6 states) at the start and every output_every steps to out.bin. */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#ifndef M_PI
#define M_PI 3.141592653589793238462643
#endif

#define NX 6

/* the parameters and fixed inputs, named constants: the compiler folds what depends on them
   alone (and merges what their values make equal) */
static const double p_reference_vx = 0.05;
static const double p_reference_vy = 0.05;
static const double p_reference_x0 = 0.0;
static const double p_reference_y0 = 0.0;
static const double p_brush_F_s = 50.0;
static const double p_brush_mu = 0.1;
static const double p_brush_D_X = 0.4;
static const double p_brush_D_Y = 0.3;
static const double p_brush_W = 0.23;
static const double p_brush_dy = 0.0;
static const double p_brush_dw = 0.0;
static const double p_brush_period = 1.0;
static const double p_brush_spin = 1.0;
static const double p_brush_wall_reaction = 0.0;
static const double p_platform_m = 7.823;
static const double p_platform_I = 0.19;
static const double p_platform_a = 0.15;
static const double p_platform_b = 0.15;
static const double p_platform_W = 0.23;
static const double p_platform_r = 0.05;
static const double p_platform_d = 0.05;
static const double p_platform_mu_x = 0.895;
static const double p_platform_mu_y = 0.1;
static const double p_platform_g = 9.81;
static const double p_platform_v_eps = 0.01;
static const double p_platform_X_start = -0.03535533905932738;
static const double p_platform_Y_start = -0.035355339059327376;
static const double p_platform_phi_start = 0.7853981633974483;
static const double p_platform_p1_start = 0.01;
static const double p_platform_p2_start = -0.001;
static const double p_tracker_m = 7.823;
static const double p_tracker_I = 0.19;
static const double p_tracker_a = 0.15;
static const double p_tracker_b = 0.15;
static const double p_tracker_W = 0.23;
static const double p_tracker_r = 0.05;
static const double p_tracker_d = 0.05;
static const double p_tracker_mu_x = 0.895;
static const double p_tracker_mu_y = 0.1;
static const double p_tracker_g = 9.81;
static const double p_tracker_v_eps = 0.01;
static const double p_tracker_ka = 4.0;
static const double p_tracker_kv = 28.0;
static const double p_tracker_kp = 75.0;
static const double p_tracker_load_model = 1.0;
static const double p_tracker_p1_min = 0.001;
static const double p_tracker_kappa_start = 0.0;
static const double p_motor_tau_max = 0.5;
static const double p_motor_gear_ratio = 10.0;

static void rhs(double t, const double *x, double *dx)
{
    const double w0 = p_brush_F_s*p_brush_mu;
    const double w1 = (1.0/2.0)*p_brush_D_X;
    const double w2 = atan2(p_brush_D_Y, w1);
    const double w3 = cos(2.0*M_PI*t/p_brush_period);
    const double w4 = (1.0/2.0)*M_PI*(1.0 - w3);
    const double w5 = w2 >= w4;
    const double w6 = w2 - M_PI >= -w4;
    const double w7 = w5 || w6;
    const double w8 = ((w7) ? (w0) : (p_brush_F_s));
    const double w9 = (1.0/4.0)*w8;
    const double w10 = p_brush_F_s*p_brush_wall_reaction*((w5) ? (1.0) : (((w6) ? (-1.0) : (0.0))));
    const double w11 = M_PI*(1.0/2.0 - 1.0/2.0*w3);
    const double w12 = sin(w11);
    const double w13 = sqrt((1.0/4.0)*pow(p_brush_D_X, 2.0) + pow(p_brush_D_Y, 2.0));
    const double w14 = ((w5) ? (w1) : (((w6) ? (-w1) : (p_brush_D_Y*((w12 > p_brush_D_Y/w13) ? (1.0/w12) : (w13/p_brush_D_Y))*cos(w11)))));
    const double w15 = p_brush_dw - w14;
    const double w16 = (1.0/2.0)*(-w15*w8 + (p_brush_D_Y - p_brush_dy)*((w7) ? (-w10) : (p_brush_spin*w0)))/p_brush_W;
    const double w17 = w16 + w9;
    const double w18 = -w16 + w9;
    const double w19 = (1.0/4.0)*w10;
    const double w20 = 1.0/(2.0*p_brush_D_Y - 2.0*p_brush_dy);
    const double w21 = (1.0/2.0)*p_brush_W;
    const double w22 = w17*w20*(-w15 - w21) + w19;
    const double w23 = w18*w20*(-p_brush_dw + w14 + w21) + w19;
    const double w24 = pow(x[5], 2.0);
    const double w25 = 1.0/p_tracker_d;
    const double w26 = p_tracker_m*w25;
    const double w27 = (1.0/4.0)*p_tracker_g*p_tracker_m;
    const double brush_dFz_5 = w17;
    const double w28 = brush_dFz_5*p_tracker_load_model + w27;
    const double w29 = w28 > 0.0;
    const double w30 = ((w29) ? (w28) : (0.0));
    const double w31 = 1.0/p_tracker_v_eps;
    const double w32 = w25*x[5];
    const double w33 = (1.0/2.0)*p_tracker_W;
    const double w34 = w32*w33;
    const double w35 = p_tracker_mu_x*tanh(w31*(w34 + x[4]));
    const double w36 = w30*w35;
    const double brush_dFz_6 = w18;
    const double w37 = brush_dFz_6*p_tracker_load_model + w27;
    const double w38 = w37 > 0.0;
    const double w39 = ((w38) ? (w37) : (0.0));
    const double w40 = -x[4];
    const double w41 = tanh(w31*(-w34 - w40));
    const double w42 = p_tracker_mu_x*w41;
    const double brush_dFz_7 = w18;
    const double w43 = brush_dFz_7*p_tracker_load_model + w27;
    const double w44 = w43 > 0.0;
    const double w45 = ((w44) ? (w43) : (0.0));
    const double brush_dFz_8 = w17;
    const double w46 = brush_dFz_8*p_tracker_load_model + w27;
    const double w47 = w46 > 0.0;
    const double w48 = ((w47) ? (w46) : (0.0));
    const double w49 = w35*w48;
    const double w50 = (1.0/2.0)*p_tracker_r*(p_tracker_m*x[0] + w24*w26 + w36 + w39*w42 + w42*w45 + w49);
    const double w51 = pow(p_tracker_d, -2.0);
    const double w52 = sin(x[3]);
    const double w53 = w52*x[4];
    const double w54 = cos(x[3]);
    const double w55 = w54*x[0];
    const double w56 = 2.0*w32;
    const double w57 = w24*w51;
    const double w58 = w52*x[0];
    const double reference_zd_1 = p_reference_vy*t + p_reference_y0;
    const double w59 = p_tracker_ka*(w25*w54*x[4]*x[5] - w58) + p_tracker_kp*(-p_tracker_d*w52 + reference_zd_1 - x[2]) + p_tracker_kv*(p_reference_vy - w53) + w53*w57 + w55*w56;
    const double w60 = 1.0/p_tracker_p1_min;
    const double w61 = ((p_tracker_p1_min <= fabs(x[4])) ? (1.0/x[4]) : (((x[4] >= 0.0) ? (w60) : (-w60))));
    const double w62 = p_tracker_d*w54;
    const double w63 = w54*x[4];
    const double reference_zd_0 = p_reference_vx*t + p_reference_x0;
    const double w64 = p_tracker_ka*(-w32*w53 - w55) + p_tracker_kp*(reference_zd_0 - w62 - x[1]) + p_tracker_kv*(p_reference_vx - w63) - w56*w58 + w57*w63;
    const double w65 = p_tracker_mu_y*tanh(w31*(p_tracker_b*w32 + x[5]));
    const double brush_dFy_11 = w23;
    const double w66 = w45*w65 + ((w44) ? (brush_dFy_11*p_tracker_load_model) : (0.0));
    const double brush_dFy_12 = w22;
    const double w67 = w48*w65 + ((w47) ? (brush_dFy_12*p_tracker_load_model) : (0.0));
    const double w68 = -x[5];
    const double w69 = p_tracker_mu_y*tanh(w31*(-p_tracker_a*w32 - w68));
    const double brush_dFy_9 = w22;
    const double w70 = w30*w69 + ((w29) ? (brush_dFy_9*p_tracker_load_model) : (0.0));
    const double brush_dFy_10 = w23;
    const double w71 = w39*w69 + ((w38) ? (brush_dFy_10*p_tracker_load_model) : (0.0));
    const double w72 = p_tracker_d*p_tracker_r*(-w25*((1.0/2.0)*p_tracker_W*p_tracker_mu_x*w39*w41 + (1.0/2.0)*p_tracker_W*p_tracker_mu_x*w41*w45 + p_tracker_a*w70 + p_tracker_a*w71 - p_tracker_b*w66 - p_tracker_b*w67 - w33*w36 - w33*w49) - w26*x[4]*x[5] + w66 + w67 + w70 + w71 + (p_tracker_I*w51 + p_tracker_m)*(p_tracker_d*w52*w61*w64 - w59*w61*w62))/p_tracker_W;
    const double w73 = -p_motor_tau_max;
    const double w74 = 1.0/p_motor_gear_ratio;
    const double tracker_tau_cmd_0 = w50 - w72;
    const double w75 = tracker_tau_cmd_0*w74;
    const double tracker_tau_cmd_1 = w50 + w72;
    const double w76 = tracker_tau_cmd_1*w74;
    const double w77 = 1.0/p_platform_d;
    const double w78 = w77*x[5];
    const double w79 = 1.0/p_platform_r;
    const double w80 = (1.0/4.0)*p_platform_g*p_platform_m;
    const double w81 = brush_dFz_5 + w80;
    const double w82 = w81 > 0.0;
    const double w83 = ((w82) ? (w81) : (0.0));
    const double w84 = 1.0/p_platform_v_eps;
    const double w85 = (1.0/2.0)*p_platform_W;
    const double w86 = w78*w85;
    const double w87 = p_platform_mu_x*tanh(w84*(w86 + x[4]));
    const double w88 = w83*w87;
    const double w89 = brush_dFz_6 + w80;
    const double w90 = w89 > 0.0;
    const double w91 = ((w90) ? (w89) : (0.0));
    const double w92 = tanh(w84*(-w40 - w86));
    const double w93 = p_platform_mu_x*w92;
    const double w94 = brush_dFz_7 + w80;
    const double w95 = w94 > 0.0;
    const double w96 = ((w95) ? (w94) : (0.0));
    const double w97 = brush_dFz_8 + w80;
    const double w98 = w97 > 0.0;
    const double w99 = ((w98) ? (w97) : (0.0));
    const double w100 = w87*w99;
    const double w101 = p_platform_mu_y*tanh(w84*(p_platform_b*w78 + x[5]));
    const double w102 = w101*w96 + ((w95) ? (brush_dFy_11) : (0.0));
    const double w103 = w101*w99 + ((w98) ? (brush_dFy_12) : (0.0));
    const double w104 = p_platform_mu_y*tanh(w84*(-p_platform_a*w78 - w68));
    const double w105 = w104*w83 + ((w82) ? (brush_dFy_9) : (0.0));
    const double w106 = w104*w91 + ((w90) ? (brush_dFy_10) : (0.0));
    const double motor_tau_0 = p_motor_gear_ratio*((p_motor_tau_max < -w75) ? (w73) : (((p_motor_tau_max < w75) ? (p_motor_tau_max) : (w75))));
    const double motor_tau_1 = p_motor_gear_ratio*((p_motor_tau_max < -w76) ? (w73) : (((p_motor_tau_max < w76) ? (p_motor_tau_max) : (w76))));
    dx[0] = w52*w59 + w54*w64;
    dx[1] = -w52*x[5] + w63;
    dx[2] = w53 + w54*x[5];
    dx[3] = -w78;
    dx[4] = (motor_tau_0*w79 + motor_tau_1*w79 - p_platform_m*w24*w77 - w100 - w88 - w91*w93 - w93*w96)/p_platform_m;
    dx[5] = (-motor_tau_0*w77*w79*w85 + (1.0/2.0)*motor_tau_1*p_platform_W*w77*w79 + p_platform_m*w77*x[4]*x[5] - w102 - w103 - w105 - w106 + w77*((1.0/2.0)*p_platform_W*p_platform_mu_x*w91*w92 + (1.0/2.0)*p_platform_W*p_platform_mu_x*w92*w96 + p_platform_a*w105 + p_platform_a*w106 - p_platform_b*w102 - p_platform_b*w103 - w100*w85 - w85*w88))/(p_platform_I/pow(p_platform_d, 2.0) + p_platform_m);
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int main(int argc, char **argv)
{
    const double x0[NX] = {p_tracker_kappa_start, p_platform_X_start, p_platform_Y_start, p_platform_phi_start, p_platform_p1_start, p_platform_p2_start};
    double x[NX], xs[NX], k1[NX], k2[NX], k3[NX], k4[NX], best = 1e300;
    long long n, every, rows = 0, k;
    int repeats, rep, i;
    double stop, h, *out;
    FILE *fo;
    if (argc != 6) {
        fprintf(stderr, "usage: %s stop step output_every repeats out.bin\n", argv[0]);
        return 2;
    }
    stop = atof(argv[1]);
    h = atof(argv[2]);
    every = atoll(argv[3]);
    repeats = atoi(argv[4]);
    n = (long long)(stop / h + 0.5);
    if (!(h > 0.0) || n < 1 || every < 1 || repeats < 1) {
        fprintf(stderr, "bad arguments\n");
        return 2;
    }
    out = malloc(sizeof(double) * (size_t)((n / every + 1) * (NX + 1)));
    if (!out) {
        fprintf(stderr, "out of memory\n");
        return 2;
    }
    for (rep = 0; rep < repeats; rep++) {
        double t0 = now(), *row = out;
        for (i = 0; i < NX; i++)
            x[i] = x0[i];
        row[0] = 0.0;
        for (i = 0; i < NX; i++)
            row[i + 1] = x[i];
        rows = 1;
        for (k = 0; k < n; k++) {
            double t = k * h;
            rhs(t, x, k1);
            for (i = 0; i < NX; i++) xs[i] = x[i] + h / 2 * k1[i];
            rhs(t + h / 2, xs, k2);
            for (i = 0; i < NX; i++) xs[i] = x[i] + h / 2 * k2[i];
            rhs(t + h / 2, xs, k3);
            for (i = 0; i < NX; i++) xs[i] = x[i] + h * k3[i];
            rhs(t + h, xs, k4);
            for (i = 0; i < NX; i++) x[i] += h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
            if ((k + 1) % every == 0) {
                row = out + rows++ * (NX + 1);
                row[0] = (k + 1) * h;
                for (i = 0; i < NX; i++)
                    row[i + 1] = x[i];
            }
        }
        t0 = now() - t0;
        if (t0 < best)
            best = t0;
        for (i = 0; i < NX; i++)
            if (!isfinite(x[i])) {
                fprintf(stderr, "state %d is %g at t = %g s\n", i, x[i], n * h);
                return 1;
            }
    }
    fo = fopen(argv[5], "wb");
    if (!fo || fwrite(out, sizeof(double), (size_t)(rows * (NX + 1)), fo) !=
                   (size_t)(rows * (NX + 1))) {
        fprintf(stderr, "cannot write %s\n", argv[5]);
        return 2;
    }
    fclose(fo);
    printf("%.9f %lld\n", best, rows);
    free(out);
    return 0;
}
