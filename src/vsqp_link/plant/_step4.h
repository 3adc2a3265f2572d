/* One plant step of four vehicles at once, one vehicle a lane of GCC's vector types.
 *
 * The equations of the plant step and of the truth it ends in (plant/_kernel.pyx states
 * them; rigid_body.py's docstring derives them), written once, for the whole batch: the kernel puts four
 * vehicles' states side by side, steps them here and takes them back (a batch that is
 * not a multiple of four fills its last block with copies of its last vehicle). Each
 * lane computes exactly what a scalar step computes, operation for operation, so a
 * vehicle's result does not depend on its neighbours or on the instruction set; the
 * branches of one vehicle (which way a realistic motor turns, its rate limit, the
 * ground) are selects between lanes' values.
 *
 * Built twice (GCC's target_clones, chosen when the module loads): for AVX2, where a
 * vector is one register and a block of four costs about what one vehicle costs in
 * scalar code, and for the baseline instruction set. Neither contracts a multiply and
 * an add into an FMA (the baseline has none, and "avx2" does not enable them), so both
 * give the same bits.
 */
#ifndef VSQP_STEP4_H
#define VSQP_STEP4_H

#include <math.h>
#include <stddef.h>

#include "_plant.h" /* vsqp_plant: the constants */

/* the helpers take and return vectors: inlined into each clone, so no ABI is crossed
 * (setup.py silences the note GCC prints on it, -Wno-psabi) */

/* an AVX2 build beside the baseline one, picked when the module loads (GCC's ifunc, on
 * x86-64 Linux); elsewhere the vectors are the compiler's generic ones */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define VSQP_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define VSQP_CLONES
#endif

/* a helper inlined whole where it is called, its sizes constants there */
#if defined(__GNUC__)
#define VSQP_STEP_INLINE static inline __attribute__((always_inline))
#else
#define VSQP_STEP_INLINE static inline
#endif

typedef double vsqp_v4 __attribute__((vector_size(32)));
typedef long long vsqp_m4 __attribute__((vector_size(32)));

/* Below this h^2 (h = |w_mean| dt / 2 < 0.05 rad: |w| below 100 rad/s at 1 kHz) the
 * attitude step takes sin(h) / h and cos(h) from their Taylor series to the h^8 and
 * h^10 terms: the first terms left out are below 3e-21 and 6e-25 of 1, past double
 * precision. No square root, division or sincos call; within half an ulp of libm. */
#define VSQP_SERIES_H2 (0.05 * 0.05)

static inline vsqp_v4 vsqp_select(vsqp_m4 mask, vsqp_v4 a, vsqp_v4 b)
{
    return (vsqp_v4)(((vsqp_m4)a & mask) | ((vsqp_m4)b & ~mask));
}

static inline vsqp_v4 vsqp_splat(double x)
{
    return (vsqp_v4){x, x, x, x};
}

/* sin(h) / h of h^2: 1 - h^2/3! + h^4/5! - h^6/7! + h^8/9! (Horner) */
static inline vsqp_v4 vsqp_sin_over(vsqp_v4 h2)
{
    return 1.0 - h2 * (1.0 / 6.0) * (1.0 - h2 * (1.0 / 20.0) * (
        1.0 - h2 * (1.0 / 42.0) * (1.0 - h2 * (1.0 / 72.0))));
}

/* cos(h) of h^2: 1 - h^2/2! + h^4/4! - ... - h^10/10! (Horner) */
static inline vsqp_v4 vsqp_cos_of(vsqp_v4 h2)
{
    return 1.0 - h2 * 0.5 * (1.0 - h2 * (1.0 / 12.0) * (1.0 - h2 * (1.0 / 30.0) * (
        1.0 - h2 * (1.0 / 56.0) * (1.0 - h2 * (1.0 / 90.0)))));
}

static inline void vsqp_gyroscopic(const vsqp_plant *k, vsqp_v4 w0, vsqp_v4 w1, vsqp_v4 w2,
                                   vsqp_v4 *g)
{
    g[0] = w1 * w2 * k->gyro_coeff[0];
    g[1] = w2 * w0 * k->gyro_coeff[1];
    g[2] = w0 * w1 * k->gyro_coeff[2];
}

/* One plant step of four vehicles, in place: x = [p, v, q, w] (13 lanes' vectors),
 * motors u (n), clipped commands c (n); ground: whether each rests on the ground
 * (all ones or zero per lane), before the step and after it. */
VSQP_CLONES
static void vsqp_step4(const vsqp_plant *k, vsqp_v4 *x, vsqp_v4 *u, const vsqp_v4 *c,
                       vsqp_m4 *ground)
{
    const double dt = k->dt;
    vsqp_v4 *p = x, *v = x + 3, *q = x + 6, *w = x + 10;
    vsqp_v4 thrust = vsqp_splat(0.0);
    vsqp_v4 imp[3] = {vsqp_splat(0.0), vsqp_splat(0.0), vsqp_splat(0.0)};
    vsqp_v4 g[3], wh[3], wm[3];
    int i, j, l;
    /* motors: the exact first-order response to the held command, its mean over the
     * step; realistic motors spin up and down at their own rates, rate limited */
    for (i = 0; i < k->n; i++) {
        vsqp_v4 u_old = u[i];
        vsqp_v4 gap = u_old - c[i];
        vsqp_v4 a = vsqp_splat(k->a_up[i]), m = vsqp_splat(k->m_up[i]);
        vsqp_v4 u_mean_i, du;
        if (k->realistic) {
            vsqp_m4 up = gap < 0.0;
            a = vsqp_select(up, a, vsqp_splat(k->a_down[i]));
            m = vsqp_select(up, m, vsqp_splat(k->m_down[i]));
        }
        u[i] = c[i] + gap * a;
        u_mean_i = c[i] + gap * m;
        if (k->realistic) {
            double max_step = k->rate_limit[i] * dt;
            vsqp_m4 over, rising;
            du = u[i] - u_old;
            over = vsqp_select(du < 0.0, -du, du) > max_step;
            rising = du > 0.0;
            du = vsqp_select(rising, vsqp_splat(max_step), vsqp_splat(-max_step));
            u[i] = vsqp_select(over, u_old + du, u[i]);
            u_mean_i = vsqp_select(over, 0.5 * (u_old + u[i]), u_mean_i);
        }
        du = u[i] - u_old;
        thrust += u_mean_i * k->k_over_m[i];
        for (j = 0; j < 3; j++)
            imp[j] += u_mean_i * (k->moment_u[3 * i + j] * dt) + du * k->moment_udot[3 * i + j];
    }
    if (k->bench)
        return;
    /* rotation: the motors' impulse; w x (I w) at the midpoint rate */
    vsqp_gyroscopic(k, w[0], w[1], w[2], g);
    for (j = 0; j < 3; j++)
        wh[j] = w[j] + (0.5 * imp[j] - g[j] * (0.5 * dt)) * k->inv_inertia[j];
    vsqp_gyroscopic(k, wh[0], wh[1], wh[2], g);
    for (j = 0; j < 3; j++) {
        wm[j] = w[j];
        w[j] = w[j] + (imp[j] - g[j] * dt) * k->inv_inertia[j];
        wm[j] = 0.5 * (wm[j] + w[j]);
    }
    /* attitude: q exp(w_mean dt / 2); with h = |w_mean| dt / 2: cos(h), and
     * sin(h) / |w_mean| = (dt / 2) sin(h) / h */
    vsqp_v4 qw = q[0], qx = q[1], qy = q[2], qz = q[3];
    vsqp_v4 h2 = (wm[0] * wm[0] + wm[1] * wm[1] + wm[2] * wm[2]) * (0.25 * dt * dt);
    vsqp_v4 scale = (0.5 * dt) * vsqp_sin_over(h2);
    vsqp_v4 ch = vsqp_cos_of(h2);
    for (l = 0; l < 4; l++) {
        if (!(h2[l] < VSQP_SERIES_H2)) { /* a fast turn: libm */
            double half = sqrt(h2[l]);
            scale[l] = (0.5 * dt) * sin(half) / half;
            ch[l] = cos(half);
        }
    }
    q[0] = ch * qw + scale * (-(qx * wm[0] + qy * wm[1] + qz * wm[2]));
    q[1] = ch * qx + scale * (qw * wm[0] + qy * wm[2] - qz * wm[1]);
    q[2] = ch * qy + scale * (qw * wm[1] + qz * wm[0] - qx * wm[2]);
    q[3] = ch * qz + scale * (qw * wm[2] + qx * wm[1] - qy * wm[0]);
    /* translation: thrust along body -z at the start's attitude, and gravity */
    vsqp_v4 zx = 2.0 * (qx * qz + qw * qy);
    vsqp_v4 zy = 2.0 * (qy * qz - qw * qx);
    vsqp_v4 zz = qw * qw - qx * qx - qy * qy + qz * qz;
    vsqp_v4 acc0 = -zx * thrust;
    vsqp_v4 acc1 = -zy * thrust;
    vsqp_v4 acc2 = k->gravity - zz * thrust;
    vsqp_v4 v0 = v[0], v1 = v[1], v2 = v[2];
    v[0] = v0 + acc0 * dt;
    v[1] = v1 + acc1 * dt;
    v[2] = v2 + acc2 * dt;
    p[0] = p[0] + (v0 + v[0]) * (0.5 * dt);
    p[1] = p[1] + (v1 + v[1]) * (0.5 * dt);
    p[2] = p[2] + (v2 + v[2]) * (0.5 * dt);
    /* the ground at z = 0: no sinking; pressed onto it, no motion and no turning */
    vsqp_m4 below = p[2] >= 0.0;
    vsqp_m4 resting = below & (acc2 >= 0.0);
    vsqp_m4 stays = resting & *ground;
    p[2] = vsqp_select(below, vsqp_splat(0.0), p[2]);
    for (j = 0; j < 3; j++) {
        v[j] = vsqp_select(resting, vsqp_splat(0.0), v[j]);
        w[j] = vsqp_select(resting, vsqp_splat(0.0), w[j]);
    }
    q[0] = vsqp_select(stays, qw, q[0]);
    q[1] = vsqp_select(stays, qx, q[1]);
    q[2] = vsqp_select(stays, qy, q[2]);
    q[3] = vsqp_select(stays, qz, q[3]);
    *ground = resting;
}

/* The truth of four vehicles at an instant: thrust -sum k u / m along body z,
 * (moment(u, u_dot) - w x (I w)) / I, the motors' rates towards their targets (spin-up
 * or spin-down and the rate limit for realistic motors); resting on the ground, the
 * ground's reaction -R^T g and no rotation. */
VSQP_CLONES
static void vsqp_truth4(const vsqp_plant *k, const vsqp_v4 *q, const vsqp_v4 *w,
                        const vsqp_v4 *u, const vsqp_v4 *target, const vsqp_m4 *on_ground,
                        vsqp_v4 *force, vsqp_v4 *alpha, vsqp_v4 *u_dot)
{
    /* (by address: a vector passed by value would cross the clones' two ABIs) */
    vsqp_m4 ground = *on_ground;
    vsqp_v4 thrust = vsqp_splat(0.0);
    vsqp_v4 mom[3] = {vsqp_splat(0.0), vsqp_splat(0.0), vsqp_splat(0.0)};
    vsqp_v4 g[3];
    int i, j;
    for (i = 0; i < k->n; i++) {
        vsqp_v4 rate;
        if (k->realistic) {
            vsqp_v4 e = vsqp_select(target[i] > u[i], vsqp_splat(k->e_up[i]),
                                    vsqp_splat(k->e_down[i]));
            vsqp_v4 limit = vsqp_splat(k->rate_limit[i]);
            rate = (target[i] - u[i]) * e;
            rate = vsqp_select(rate > limit, limit, vsqp_select(rate < -limit, -limit, rate));
        } else {
            rate = (target[i] - u[i]) * k->e_up[i];
        }
        u_dot[i] = rate;
        thrust += u[i] * k->k_over_m[i];
        for (j = 0; j < 3; j++)
            mom[j] += u[i] * k->moment_u[3 * i + j] + rate * k->moment_udot[3 * i + j];
    }
    vsqp_gyroscopic(k, w[0], w[1], w[2], g);
    /* -R^T (0, 0, g): gravity's direction in the body, reversed */
    force[0] = vsqp_select(ground, -k->gravity * 2.0 * (q[1] * q[3] - q[0] * q[2]),
                           vsqp_splat(0.0));
    force[1] = vsqp_select(ground, -k->gravity * 2.0 * (q[2] * q[3] + q[0] * q[1]),
                           vsqp_splat(0.0));
    force[2] = vsqp_select(ground,
                           -k->gravity * (q[0] * q[0] - q[1] * q[1] - q[2] * q[2] + q[3] * q[3]),
                           -thrust);
    for (j = 0; j < 3; j++)
        alpha[j] = vsqp_select(ground, vsqp_splat(0.0), (mom[j] - g[j]) * k->inv_inertia[j]);
}

/* The truth's arrays of ``lanes`` vehicles from their lanes: specific force and angular
 * acceleration (lanes, 3), motor rates (lanes, n), the controlled outputs
 * [a_z, p_dot, q_dot, r_dot] (lanes, 4). */
VSQP_STEP_INLINE void vsqp_put_truth(int lanes, int n, const vsqp_v4 *F,
                                     const vsqp_v4 *A, const vsqp_v4 *D, double *force,
                                     double *alpha, double *u_dot, double *outputs)
{
    int l, j;
    for (l = 0; l < lanes; l++) {
        for (j = 0; j < 3; j++) {
            force[3 * l + j] = F[j][l];
            alpha[3 * l + j] = A[j][l];
        }
        for (j = 0; j < n; j++)
            u_dot[n * l + j] = D[j][l];
        outputs[4 * l] = F[2][l];
        for (j = 0; j < 3; j++)
            outputs[4 * l + 1 + j] = A[j][l];
    }
}

/* Lanes of two vectors picked by index (0-3 the first's, 4-7 the second's). */
#if defined(__clang__)
#define VSQP_SHUF(a, b, i0, i1, i2, i3) __builtin_shufflevector((a), (b), i0, i1, i2, i3)
#else
#define VSQP_SHUF(a, b, i0, i1, i2, i3) __builtin_shuffle((a), (b), (vsqp_m4){i0, i1, i2, i3})
#endif

/* The same vector where memory holds it: aligned to its doubles only (numpy's arrays). */
typedef double vsqp_v4u __attribute__((vector_size(32), aligned(8)));

/* Four rows of four (a, b, c, d) as four columns (out[0..3]), or back: the transpose is
 * its own inverse. */
#define VSQP_TRANSPOSE4(a, b, c, d, out)                                                 \
    do {                                                                                 \
        vsqp_v4 t0_ = VSQP_SHUF((a), (b), 0, 4, 2, 6);                                   \
        vsqp_v4 t1_ = VSQP_SHUF((a), (b), 1, 5, 3, 7);                                   \
        vsqp_v4 t2_ = VSQP_SHUF((c), (d), 0, 4, 2, 6);                                   \
        vsqp_v4 t3_ = VSQP_SHUF((c), (d), 1, 5, 3, 7);                                   \
        (out)[0] = VSQP_SHUF(t0_, t2_, 0, 1, 4, 5);                                      \
        (out)[1] = VSQP_SHUF(t1_, t3_, 0, 1, 4, 5);                                      \
        (out)[2] = VSQP_SHUF(t0_, t2_, 2, 3, 6, 7);                                      \
        (out)[3] = VSQP_SHUF(t1_, t3_, 2, 3, 6, 7);                                      \
    } while (0)

/* Four rows of three, twelve doubles from ``src``, as three columns (out[0..2]). */
#define VSQP_COLUMNS3(src, out)                                                          \
    do {                                                                                 \
        vsqp_v4 m0_ = *(const vsqp_v4u *)(src), m1_ = *(const vsqp_v4u *)((src) + 4);    \
        vsqp_v4 m2_ = *(const vsqp_v4u *)((src) + 8);                                    \
        vsqp_v4 a_ = VSQP_SHUF(m0_, m1_, 0, 3, 6, 6);                                    \
        vsqp_v4 b_ = VSQP_SHUF(m0_, m1_, 1, 4, 7, 7);                                    \
        vsqp_v4 c_ = VSQP_SHUF(m0_, m1_, 2, 5, 5, 5);                                    \
        (out)[0] = VSQP_SHUF(a_, m2_, 0, 1, 2, 5);                                       \
        (out)[1] = VSQP_SHUF(b_, m2_, 0, 1, 2, 6);                                       \
        (out)[2] = VSQP_SHUF(c_, m2_, 0, 1, 4, 7);                                       \
    } while (0)

/* Three columns (x, y, z) back as four rows of three, twelve doubles into ``dst``. */
#define VSQP_ROWS3(x, y, z, dst)                                                         \
    do {                                                                                 \
        vsqp_v4 a_ = VSQP_SHUF((x), (y), 0, 4, 1, 1);                                    \
        vsqp_v4 b_ = VSQP_SHUF((y), (z), 1, 5, 2, 2);                                    \
        vsqp_v4 c_ = VSQP_SHUF((z), (x), 2, 7, 3, 3);                                    \
        *(vsqp_v4u *)(dst) = VSQP_SHUF(a_, (z), 0, 1, 4, 2);                             \
        *(vsqp_v4u *)((dst) + 4) = VSQP_SHUF(b_, (x), 0, 1, 6, 2);                       \
        *(vsqp_v4u *)((dst) + 8) = VSQP_SHUF(c_, (y), 0, 1, 7, 2);                       \
    } while (0)

/* Four columns (a, b, c, d) back as four rows of four, sixteen doubles into ``dst``. */
#define VSQP_ROWS4(a, b, c, d, dst)                                                      \
    do {                                                                                 \
        vsqp_v4 r_[4];                                                                   \
        int i_;                                                                          \
        VSQP_TRANSPOSE4((a), (b), (c), (d), r_);                                         \
        for (i_ = 0; i_ < 4; i_++)                                                       \
            *(vsqp_v4u *)((dst) + 4 * i_) = r_[i_];                                      \
    } while (0)

/* A whole block of four vehicles of four motors into its lanes (X, U, C) by whole
 * vectors and their shuffles. */
VSQP_STEP_INLINE void vsqp_block_in(const double *p, const double *v, const double *q,
                                    const double *w, const double *u, const double *c,
                                    vsqp_v4 *X, vsqp_v4 *U, vsqp_v4 *C)
{
    VSQP_COLUMNS3(p, X);
    VSQP_COLUMNS3(v, X + 3);
    VSQP_COLUMNS3(w, X + 10);
    VSQP_TRANSPOSE4(*(const vsqp_v4u *)q, *(const vsqp_v4u *)(q + 4),
                    *(const vsqp_v4u *)(q + 8), *(const vsqp_v4u *)(q + 12), X + 6);
    VSQP_TRANSPOSE4(*(const vsqp_v4u *)u, *(const vsqp_v4u *)(u + 4),
                    *(const vsqp_v4u *)(u + 8), *(const vsqp_v4u *)(u + 12), U);
    VSQP_TRANSPOSE4(*(const vsqp_v4u *)c, *(const vsqp_v4u *)(c + 4),
                    *(const vsqp_v4u *)(c + 8), *(const vsqp_v4u *)(c + 12), C);
}

/* A whole block's lanes (X, U) back into its rows. */
VSQP_STEP_INLINE void vsqp_block_out(const vsqp_v4 *X, const vsqp_v4 *U, double *p,
                                     double *v, double *q, double *w, double *u)
{
    VSQP_ROWS3(X[0], X[1], X[2], p);
    VSQP_ROWS3(X[3], X[4], X[5], v);
    VSQP_ROWS3(X[10], X[11], X[12], w);
    VSQP_ROWS4(X[6], X[7], X[8], X[9], q);
    VSQP_ROWS4(U[0], U[1], U[2], U[3], u);
}

/* vsqp_put_truth of a whole block of four motors, by whole vectors. */
VSQP_STEP_INLINE void vsqp_block_truth(const vsqp_v4 *F, const vsqp_v4 *A, const vsqp_v4 *D,
                                       double *force, double *alpha, double *u_dot,
                                       double *outputs)
{
    VSQP_ROWS3(F[0], F[1], F[2], force);
    VSQP_ROWS3(A[0], A[1], A[2], alpha);
    VSQP_ROWS4(D[0], D[1], D[2], D[3], u_dot);
    VSQP_ROWS4(F[2], A[0], A[1], A[2], outputs);
}

/* vsqp_steps' work with the block's lanes and motors as arguments: inlined where they
 * are constants (a whole block of the VSQP's four motors), the compiler unrolls the
 * moves between the batch's rows and the lanes, with their offsets known. */
VSQP_STEP_INLINE void vsqp_steps_sized(const vsqp_plant *k, int steps, const int lanes,
                                       const int n, const double *p, const double *v,
                                       const double *q, const double *w, const double *u,
                                       const double *c, const unsigned char *ground,
                                       double *p_new, double *v_new, double *q_new,
                                       double *w_new, double *u_new,
                                       unsigned char *ground_new, double *force,
                                       double *alpha, double *u_dot, double *outputs)
{
    vsqp_v4 X[13], U[64], C[64], F[3], A[3], D[64];
    vsqp_m4 G;
    int s, j, l;
    const int whole = lanes == 4 && n == 4; /* (a constant where inlined) */
    if (whole)
        vsqp_block_in(p, v, q, w, u, c, X, U, C);
    for (l = 0; l < 4; l++) {
        int b = l < lanes ? l : lanes - 1;
        G[l] = ground[b] ? -1 : 0;
        if (whole)
            continue;
        for (j = 0; j < 3; j++) {
            X[j][l] = p[3 * b + j];
            X[3 + j][l] = v[3 * b + j];
            X[10 + j][l] = w[3 * b + j];
        }
        for (j = 0; j < 4; j++)
            X[6 + j][l] = q[4 * b + j];
        for (j = 0; j < n; j++) {
            U[j][l] = u[n * b + j];
            C[j][l] = c[n * b + j];
        }
    }
    for (s = 0; s < steps; s++)
        vsqp_step4(k, X, U, C, &G);
    if (whole)
        vsqp_block_out(X, U, p_new, v_new, q_new, w_new, u_new);
    for (l = 0; l < lanes; l++) {
        ground_new[l] = G[l] != 0;
        if (whole)
            continue;
        for (j = 0; j < 3; j++) {
            p_new[3 * l + j] = X[j][l];
            v_new[3 * l + j] = X[3 + j][l];
            w_new[3 * l + j] = X[10 + j][l];
        }
        for (j = 0; j < 4; j++)
            q_new[4 * l + j] = X[6 + j][l];
        for (j = 0; j < n; j++)
            u_new[n * l + j] = U[j][l];
    }
    if (force != NULL) { /* the truth of the new state */
        vsqp_truth4(k, X + 6, X + 10, U, C, &G, F, A, D);
        if (whole)
            vsqp_block_truth(F, A, D, force, alpha, u_dot, outputs);
        else
            vsqp_put_truth(lanes, n, F, A, D, force, alpha, u_dot, outputs);
    }
}

/* ``steps`` plant steps of ``lanes`` (1 to 4) vehicles, one after the other in the
 * batch's arrays (p, v, w (lanes, 3), q (lanes, 4), u and the clipped commands c
 * (lanes, n, at most 64 motors), ground (lanes)): put side by side (the unused lanes
 * copies of the last vehicle), stepped, and written into the new arrays. Built for AVX2
 * too: the moves between rows and lanes are then shuffles of whole registers. */
VSQP_CLONES
static void vsqp_steps(const vsqp_plant *k, int steps, int lanes, const double *p,
                       const double *v, const double *q, const double *w, const double *u,
                       const double *c, const unsigned char *ground, double *p_new,
                       double *v_new, double *q_new, double *w_new, double *u_new,
                       unsigned char *ground_new, double *force, double *alpha,
                       double *u_dot, double *outputs)
{
    if (lanes == 4 && k->n == 4)
        vsqp_steps_sized(k, steps, 4, 4, p, v, q, w, u, c, ground, p_new, v_new, q_new,
                         w_new, u_new, ground_new, force, alpha, u_dot, outputs);
    else
        vsqp_steps_sized(k, steps, lanes, k->n, p, v, q, w, u, c, ground, p_new, v_new,
                         q_new, w_new, u_new, ground_new, force, alpha, u_dot, outputs);
}

/* The truth of ``lanes`` (1 to 4) vehicles at an instant, from the batch's arrays q
 * (lanes, 4), w (lanes, 3), u and target (lanes, n), ground (lanes). */
static void vsqp_truths(const vsqp_plant *k, int lanes, const double *q, const double *w,
                        const double *u, const double *target, const unsigned char *ground,
                        double *force, double *alpha, double *u_dot, double *outputs)
{
    vsqp_v4 Q[4], W[3], U[64], T[64], F[3], A[3], D[64];
    vsqp_m4 G;
    int j, l, n = k->n;
    for (l = 0; l < 4; l++) {
        int b = l < lanes ? l : lanes - 1;
        for (j = 0; j < 4; j++)
            Q[j][l] = q[4 * b + j];
        for (j = 0; j < 3; j++)
            W[j][l] = w[3 * b + j];
        for (j = 0; j < n; j++) {
            U[j][l] = u[n * b + j];
            T[j][l] = target[n * b + j];
        }
        G[l] = ground[b] ? -1 : 0;
    }
    vsqp_truth4(k, Q, W, U, T, &G, F, A, D);
    vsqp_put_truth(lanes, n, F, A, D, force, alpha, u_dot, outputs);
}

#undef VSQP_SHUF
#undef VSQP_TRANSPOSE4
#undef VSQP_COLUMNS3
#undef VSQP_ROWS3
#undef VSQP_ROWS4

#endif
