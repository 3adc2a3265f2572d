/* The plant kernel's constants as its C takes them: _step4.h steps with them, and a
 * module that calls the kernel from C (hil/_crossing.pyx) sees PlantKernel's layout
 * through plant/_kernel.pxd, which takes this header, not the step's code. */
#ifndef VSQP_PLANT_H
#define VSQP_PLANT_H

/* The constants of one airframe's plant, the kernel's arrays. */
typedef struct {
    int n;
    int realistic, bench;
    double dt, gravity;
    const double *k_over_m, *inv_inertia, *gyro_coeff;
    const double *moment_u, *moment_udot; /* (n, 3) */
    const double *a_up, *a_down, *m_up, *m_down, *e_up, *e_down, *rate_limit;
} vsqp_plant;

#endif
