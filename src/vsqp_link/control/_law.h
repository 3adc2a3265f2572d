/* The control kernel's constants and state as its C takes them: _inner4.h computes
 * with them, and a module that calls the kernel from C (hil/_crossing.pyx) sees
 * ControlKernel's layout through control/_kernel.pxd, which takes this header, not the
 * lanes' code. */
#ifndef VSQP_LAW_H
#define VSQP_LAW_H

#include <stddef.h>

/* the most actuators and outputs a block holds (the kernel takes the scalar path above) */
#define VSQP_LAW_MAX_N 16
#define VSQP_LAW_MAX_M 4

/* One controller's constants and state, the kernel's arrays (rows of its memoryviews). */
typedef struct {
    ptrdiff_t m, n, c; /* outputs, actuators, filter channels */
    int andi, complementary, filtered, lead_lag, shared, reset;
    double fs;
    double lpf[5]; /* b0, b1, b2, a1, a2 */
    const double *F_u, *F_udot; /* (m, n): the pipeline's model */
    /* per vehicle, (B, .), or one row for all (shared) */
    const double *eps, *mean_fraction, *phi, *eps_a; /* (., n) */
    const double *eps_y; /* (., m) */
    const double *F_udot_fs; /* (., m, n) */
    const double *P; /* (., n, m) */
    const double *ll_gain, *ll_zero, *ll_pole; /* (., n) */
    const double *u_min, *u_max; /* (n) */
    /* state of the vehicles the lanes fly (the scalar path keeps its own, (B, .), in the
     * kernel's arrays), by blocks of four: block ``q`` at
     * ``blocks + q * VSQP_LAW_LANE_VECTORS(n, c) * 4``, each value four lanes side by side,
     * in the order u, u_prev, u_c_prev, du_prev, ll_x, ll_y (n each), gyro_prev (3),
     * s1, s2 (c each) */
    double *blocks;
} vsqp_law;

/* The outer loops' constants (outer.py designs them) and the state of each vehicle
 * they keep, the kernel's arrays, (B, .): ControlKernel._hold and _demand read them a
 * vehicle at a time, vsqp_outer4 four lanes at a time. */
typedef struct {
    int attitude_on, altitude_on;
    double kp_att[3], kd_att[3], max_acc[3]; /* roll, pitch, yaw */
    double kp_alt, kd_alt, capture_rate, gravity;
    double hover[4]; /* the demand at hover, [a_z, p_dot, q_dot, r_dot] */
    double *heading_ref, *altitude_ref; /* (B) */
    double *q_ref_conj; /* (B, 4): conj of the held heading's quaternion */
    unsigned char *braking; /* (B): the yaw loop brakes the rate alone */
} vsqp_outer;

/* vectors of four lanes a block's state holds */
#define VSQP_LAW_LANE_VECTORS(n, c) (6 * (n) + 3 + 2 * (c))

#endif
