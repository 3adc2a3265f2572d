/* A control tick of four vehicles at once, one vehicle a lane of GCC's vector types:
 * the outer loops' demand (vsqp_outer4), then the inner loop (vsqp_inner4): the
 * measurement pipeline, the law (ANDI, INDI, LL-INDI), the pseudo-inverse allocation,
 * LL-INDI's lead-lag and the actuator model.
 *
 * control/_kernel.pyx holds the equations, in ``ControlKernel._demand`` and ``_inner``
 * (a vehicle at a time, the path of a single vehicle, of WLS allocation, of outer-loop
 * references and of a batch's last vehicles that do not fill a block). These are those
 * functions over four lanes, operation for operation and in the same order, so a
 * vehicle's commands do not depend on its neighbours, on the block it falls in or on
 * the instruction set: the tests hold a batch to its vehicles flown alone, to the bit.
 * The law's state of the vehicles a block holds is stored by lanes (``vsqp_law.blocks``),
 * read and written a vector at a time; their inputs and outputs, (B, .) as the rest of
 * the tick has them, are gathered into lanes and put back.
 *
 * Built twice (GCC's target_clones, chosen when the module loads), for AVX2 and for
 * the baseline, as plant/_step4.h is; neither contracts a multiply and an add into an
 * FMA (the build says -ffp-contract=off), so both give the scalar code's bits.
 */
#ifndef VSQP_INNER4_H
#define VSQP_INNER4_H

#include <stddef.h>

#include "_law.h" /* vsqp_law: the constants and state, the block limits */

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define VSQP_INNER_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define VSQP_INNER_CLONES
#endif

/* the helpers take and return vectors: inlined into each clone whole, so that no call
 * (GCC would split a helper's tail into a function of its own, built for the baseline)
 * crosses between the AVX2 build and the baseline's ABI */
#if defined(__GNUC__)
#define VSQP_INNER_INLINE static inline __attribute__((always_inline))
#else
#define VSQP_INNER_INLINE static inline
#endif

typedef double vsqp_l4 __attribute__((vector_size(32)));
typedef long long vsqp_lm4 __attribute__((vector_size(32)));
/* the same vector where memory holds it: aligned to its doubles only (numpy's arrays) */
typedef double vsqp_l4u __attribute__((vector_size(32), aligned(8)));

VSQP_INNER_INLINE vsqp_l4 vsqp_law_select(vsqp_lm4 mask, vsqp_l4 a, vsqp_l4 b)
{
    return (vsqp_l4)(((vsqp_lm4)a & mask) | ((vsqp_lm4)b & ~mask));
}

/* _clip: u_min if x < u_min, else u_max if x > u_max, else x (NaN stays NaN) */
VSQP_INNER_INLINE vsqp_l4 vsqp_law_clip(vsqp_l4 x, double lo, double hi)
{
    vsqp_l4 vlo = {lo, lo, lo, lo}, vhi = {hi, hi, hi, hi};
    return vsqp_law_select((vsqp_lm4)(x < vlo), vlo, vsqp_law_select((vsqp_lm4)(x > vhi), vhi, x));
}

/* _lpf: the second-order section of channel ``s1``/``s2`` (_biquad, _biquad_reset) */
VSQP_INNER_INLINE vsqp_l4 vsqp_law_lpf(const vsqp_law *k, vsqp_l4 *s1, vsqp_l4 *s2, vsqp_l4 x)
{
    const double *c = k->lpf;
    vsqp_l4 y;
    if (!k->filtered)
        return x;
    if (k->reset) {
        *s2 = (c[2] - c[4]) * x;
        *s1 = (1.0 - c[0]) * x;
    }
    y = c[0] * x + *s1;
    *s1 = c[1] * x - c[3] * y + *s2;
    *s2 = c[2] * x - c[4] * y;
    return y;
}

/* Four lanes' values, built in registers: a vector stored a lane at a time and then
 * read whole would wait for the stores to retire (no store forwarding). */
#define VSQP_GATHER(src, i0, i1, i2, i3) ((vsqp_l4){(src)[i0], (src)[i1], (src)[i2], (src)[i3]})

/* A per-vehicle constant of each lane: row ``r[l]`` of a (., width) array, column j
 * (one row for all: broadcast). */
#define VSQP_LANES(dst, src, width, j)                                                   \
    do {                                                                                 \
        if (shared) {                                                                    \
            double x_ = (src)[(j)];                                                      \
            (dst) = (vsqp_l4){x_, x_, x_, x_};                                           \
        } else {                                                                         \
            (dst) = VSQP_GATHER((src), r[0] * (width) + (j), r[1] * (width) + (j),       \
                                r[2] * (width) + (j), r[3] * (width) + (j));             \
        }                                                                                \
    } while (0)

/* vsqp_inner4's work, with the law's sizes (``m``, ``n``, ``c``: k's) and whether its
 * constants are one row for all (``shared``) as arguments: inlined where they are
 * constants, the compiler unrolls the loops over outputs and actuators and drops the
 * tests of ``shared``; the operations and their order are the same. */
VSQP_INNER_INLINE void vsqp_inner4_sized(const vsqp_law *k, ptrdiff_t q,
                                         const double *accel, const double *gyro,
                                         double *internals, double *u_c, const ptrdiff_t m,
                                         const ptrdiff_t n, const ptrdiff_t c,
                                         const int shared)
{
    const ptrdiff_t w = 4 * m + 2 * n;
    const double fs = k->fs;
    vsqp_l4u *const st = (vsqp_l4u *)(k->blocks + 4 * q * VSQP_LAW_LANE_VECTORS(n, c));
    vsqp_l4u *const st_g = st + 6 * n, *const st_s1 = st + 6 * n + 3, *const st_s2 = st_s1 + c;
    ptrdiff_t b[4], r[4];
    vsqp_l4 U[VSQP_LAW_MAX_N], Up[VSQP_LAW_MAX_N], Ucp[VSQP_LAW_MAX_N], Dup[VSQP_LAW_MAX_N];
    vsqp_l4 uu[VSQP_LAW_MAX_N], du[VSQP_LAW_MAX_N], dfs[VSQP_LAW_MAX_N];
    vsqp_l4 ud[VSQP_LAW_MAX_N], mean[VSQP_LAW_MAX_N], Lx[VSQP_LAW_MAX_N], Ly[VSQP_LAW_MAX_N];
    vsqp_l4 S1[VSQP_LAW_MAX_M + VSQP_LAW_MAX_N], S2[VSQP_LAW_MAX_M + VSQP_LAW_MAX_N];
    vsqp_l4 G[3], Gp[3], ymeas[VSQP_LAW_MAX_M], y[VSQP_LAW_MAX_M], yd[VSQP_LAW_MAX_M];
    vsqp_l4 v[VSQP_LAW_MAX_M], rhs[VSQP_LAW_MAX_M];
    vsqp_l4 model, meas, acc, x, cst, cst2;
    ptrdiff_t i, j;
    int l;

    for (l = 0; l < 4; l++) {
        b[l] = 4 * q + l;
        r[l] = shared ? 0 : b[l];
    }
    /* the lanes' state, and their inputs gathered */
    for (j = 0; j < n; j++) {
        U[j] = st[j];
        Up[j] = st[n + j];
        Ucp[j] = st[2 * n + j];
        Dup[j] = st[3 * n + j];
        if (k->lead_lag) {
            Lx[j] = st[4 * n + j];
            Ly[j] = st[5 * n + j];
        }
    }
    for (i = 0; i < 3; i++) {
        G[i] = VSQP_GATHER(gyro, 3 * b[0] + i, 3 * b[1] + i, 3 * b[2] + i, 3 * b[3] + i);
        Gp[i] = st_g[i];
    }
    ymeas[0] = VSQP_GATHER(accel, 3 * b[0] + 2, 3 * b[1] + 2, 3 * b[2] + 2, 3 * b[3] + 2);
    if (k->filtered)
        for (i = 0; i < c; i++) {
            S1[i] = st_s1[i];
            S2[i] = st_s2[i];
        }
    for (i = 0; i < m; i++)
        yd[i] = VSQP_GATHER(internals, w * b[0] + 2 * m + i, w * b[1] + 2 * m + i,
                            w * b[2] + 2 * m + i, w * b[3] + 2 * m + i);
    /* y_meas = [accelerometer z, (w[k] - w[k-1]) f_s] */
    if (k->reset)
        for (i = 0; i < 3; i++)
            Gp[i] = G[i];
    for (i = 0; i < 3; i++) {
        ymeas[1 + i] = (G[i] - Gp[i]) * fs;
        Gp[i] = G[i];
    }
    if (!k->complementary) {
        for (i = 0; i < m; i++)
            y[i] = vsqp_law_lpf(k, &S1[i], &S2[i], ymeas[i]);
        for (j = 0; j < n; j++)
            uu[j] = vsqp_law_lpf(k, &S1[m + j], &S2[m + j], U[j]);
    } else {
        for (j = 0; j < n; j++) {
            VSQP_LANES(cst, k->eps, n, j);
            ud[j] = cst * (Ucp[j] - U[j]);
            VSQP_LANES(cst, k->mean_fraction, n, j);
            mean[j] = Up[j] + cst * (Ucp[j] - Up[j]);
            dfs[j] = (U[j] - Up[j]) * fs;
        }
        for (i = 0; i < m; i++) {
            vsqp_l4 f1, f2;
            model = (vsqp_l4){0.0, 0.0, 0.0, 0.0};
            meas = (vsqp_l4){0.0, 0.0, 0.0, 0.0};
            for (j = 0; j < n; j++) {
                model = model + (k->F_u[i * n + j] * U[j] + k->F_udot[i * n + j] * ud[j]);
                meas = meas + (k->F_u[i * n + j] * mean[j] + k->F_udot[i * n + j] * dfs[j]);
            }
            if (i == 0) /* the accelerometer sees the instantaneous state */
                meas = model;
            f1 = vsqp_law_lpf(k, &S1[i], &S2[i], ymeas[i]);
            f2 = vsqp_law_lpf(k, &S1[m + i], &S2[m + i], meas);
            y[i] = model + f1 - f2;
        }
        for (j = 0; j < n; j++)
            uu[j] = U[j];
    }
    /* the law: ANDI (7)-(8) and (5) with F_x x_dot = 0; INDI and LL-INDI (10) */
    for (j = 0; j < n; j++) {
        if (k->andi) {
            VSQP_LANES(cst, k->eps_a, n, j);
            dfs[j] = Dup[j] * cst;
        } else {
            dfs[j] = Dup[j] * 1.0;
        }
    }
    for (i = 0; i < m; i++) {
        if (k->andi) {
            VSQP_LANES(cst, k->eps_y, m, i);
            v[i] = cst * (yd[i] - y[i]);
        } else {
            v[i] = yd[i] - y[i];
        }
        acc = v[i];
        for (j = 0; j < n; j++) {
            VSQP_LANES(cst, k->F_udot_fs, m * n, i * n + j);
            acc = acc + cst * dfs[j];
        }
        rhs[i] = acc;
    }
    for (j = 0; j < n; j++) {
        acc = (vsqp_l4){0.0, 0.0, 0.0, 0.0};
        for (i = 0; i < m; i++) {
            VSQP_LANES(cst, k->P, n * m, j * m + i);
            acc = acc + cst * rhs[i];
        }
        du[j] = acc;
    }
    for (j = 0; j < n; j++) {
        x = vsqp_law_clip(uu[j] + du[j], k->u_min[j], k->u_max[j]);
        if (k->lead_lag) { /* (28), after the allocation, which does not know it */
            VSQP_LANES(cst, k->ll_gain, n, j);
            VSQP_LANES(cst2, k->ll_zero, n, j);
            acc = cst * (x - cst2 * Lx[j]);
            VSQP_LANES(cst, k->ll_pole, n, j);
            acc = acc + cst * Ly[j];
            Lx[j] = x;
            Ly[j] = acc;
            x = vsqp_law_clip(acc, k->u_min[j], k->u_max[j]);
        }
        Dup[j] = du[j];
        VSQP_LANES(cst, k->phi, n, j);
        Up[j] = U[j];
        Ucp[j] = x;
        U[j] = U[j] + cst * (x - U[j]);
        for (l = 0; l < 4; l++)
            u_c[b[l] * n + j] = x[l];
    }
    /* the lanes' state back, and their internals put into each vehicle's row */
    for (j = 0; j < n; j++) {
        st[j] = U[j];
        st[n + j] = Up[j];
        st[2 * n + j] = Ucp[j];
        st[3 * n + j] = Dup[j];
        if (k->lead_lag) {
            st[4 * n + j] = Lx[j];
            st[5 * n + j] = Ly[j];
        }
    }
    for (i = 0; i < 3; i++)
        st_g[i] = Gp[i];
    if (k->filtered)
        for (i = 0; i < c; i++) {
            st_s1[i] = S1[i];
            st_s2[i] = S2[i];
        }
    for (l = 0; l < 4; l++) {
        double *out = internals + w * b[l];
        for (j = 0; j < n; j++) {
            out[4 * m + j] = du[j][l];
            out[4 * m + n + j] = uu[j][l];
        }
        for (i = 0; i < m; i++) {
            out[i] = ymeas[i][l];
            out[m + i] = y[i][l];
            out[3 * m + i] = v[i][l];
        }
    }
}

/* The outer loops' demand y_d of block ``q`` (vehicles 4 q .. 4 q + 3) into their rows
 * of ``internals`` (B, w), at column 2 m, from their attitude (B, 4), body rates (B, 3),
 * position and velocity (B, 3); with the run's references (``ref_values`` where
 * ``ref_active``) and no outer-loop reference (ControlKernel._demand takes those).
 * ControlKernel._demand over four lanes, operation for operation and in its order; the
 * vehicles' bookkeeping (the held heading and altitude, braking) is done, a vehicle at
 * a time, before. */
static void VSQP_INNER_CLONES vsqp_outer4(const vsqp_outer *o, ptrdiff_t q,
                                          const double *attitude, const double *gyro,
                                          const double *position, const double *velocity,
                                          const double *ref_values,
                                          const unsigned char *ref_active,
                                          double *internals, ptrdiff_t w, ptrdiff_t m)
{
    const vsqp_lm4 sign_bit = (vsqp_lm4)(vsqp_l4){-0.0, -0.0, -0.0, -0.0};
    const vsqp_l4 two = {2.0, 2.0, 2.0, 2.0};
    ptrdiff_t b[4];
    vsqp_l4 yd[4], qv[4];
    int i, l;
    for (l = 0; l < 4; l++)
        b[l] = 4 * q + l;
    for (i = 0; i < 4; i++)
        yd[i] = (vsqp_l4){o->hover[i], o->hover[i], o->hover[i], o->hover[i]};
    for (i = 0; i < 4; i++)
        qv[i] = VSQP_GATHER(attitude, 4 * b[0] + i, 4 * b[1] + i, 4 * b[2] + i, 4 * b[3] + i);
    if (o->attitude_on) {
        vsqp_l4 qc[4], e[4], wv[3], err, demand, lim, twice;
        vsqp_lm4 braking = {o->braking[b[0]] ? -1 : 0, o->braking[b[1]] ? -1 : 0,
                            o->braking[b[2]] ? -1 : 0, o->braking[b[3]] ? -1 : 0};
        for (i = 0; i < 4; i++)
            qc[i] = VSQP_GATHER(o->q_ref_conj, 4 * b[0] + i, 4 * b[1] + i, 4 * b[2] + i,
                                4 * b[3] + i);
        for (i = 0; i < 3; i++)
            wv[i] = VSQP_GATHER(gyro, 3 * b[0] + i, 3 * b[1] + i, 3 * b[2] + i, 3 * b[3] + i);
        /* _quat_multiply(q_c, q) */
        e[0] = qc[0] * qv[0] - qc[1] * qv[1] - qc[2] * qv[2] - qc[3] * qv[3];
        e[1] = qc[0] * qv[1] + qc[1] * qv[0] + qc[2] * qv[3] - qc[3] * qv[2];
        e[2] = qc[0] * qv[2] - qc[1] * qv[3] + qc[2] * qv[0] + qc[3] * qv[1];
        e[3] = qc[0] * qv[3] + qc[1] * qv[2] - qc[2] * qv[1] + qc[3] * qv[0];
        /* copysign(2.0, e[0]) */
        twice = (vsqp_l4)(((vsqp_lm4)two & ~sign_bit) | ((vsqp_lm4)e[0] & sign_bit));
        for (i = 0; i < 3; i++) {
            err = twice * e[1 + i];
            demand = (-o->kp_att[i]) * err - o->kd_att[i] * wv[i];
            if (i == 2)
                demand = vsqp_law_select(braking, (-o->kd_att[2]) * wv[2], demand);
            lim = (vsqp_l4){o->max_acc[i], o->max_acc[i], o->max_acc[i], o->max_acc[i]};
            yd[1 + i] = vsqp_law_select((vsqp_lm4)(demand < -lim), -lim,
                                        vsqp_law_select((vsqp_lm4)(demand > lim), lim, demand));
        }
    }
    if (o->altitude_on) {
        const vsqp_l4 floor = {0.2, 0.2, 0.2, 0.2};
        vsqp_l4 r33 = 1.0 - 2.0 * (qv[1] * qv[1] + qv[2] * qv[2]);
        vsqp_l4 held = VSQP_GATHER(o->altitude_ref, b[0], b[1], b[2], b[3]);
        vsqp_l4 down = VSQP_GATHER(position, 3 * b[0] + 2, 3 * b[1] + 2, 3 * b[2] + 2,
                                   3 * b[3] + 2);
        vsqp_l4 sink = VSQP_GATHER(velocity, 3 * b[0] + 2, 3 * b[1] + 2, 3 * b[2] + 2,
                                   3 * b[3] + 2);
        vsqp_l4 a_down = o->kp_alt * (held - down);
        a_down = a_down - o->kd_alt * sink;
        yd[0] = (a_down - o->gravity) / vsqp_law_select((vsqp_lm4)(r33 > floor), r33, floor);
    }
    for (i = 0; i < 4; i++)
        if (ref_active[i])
            yd[i] = (vsqp_l4){ref_values[i], ref_values[i], ref_values[i], ref_values[i]};
    for (l = 0; l < 4; l++)
        for (i = 0; i < 4; i++)
            internals[w * b[l] + 2 * m + i] = yd[i][l];
}

/* Block ``q``: vehicles 4 q .. 4 q + 3, their state ``k->blocks``'. ``accel``, ``gyro``
 * (B, 3); ``internals`` (B, 4 m + 2 n), its y_d already written by the outer loops;
 * ``u_c`` (B, n). A law of four outputs and four actuators (the VSQP's) runs with its
 * sizes known to the compiler; any other, with them read from ``k``. */
static void VSQP_INNER_CLONES vsqp_inner4(const vsqp_law *k, ptrdiff_t q, const double *accel,
                                          const double *gyro, double *internals, double *u_c)
{
    if (k->m == 4 && k->n == 4 && k->c == 8 && k->shared)
        vsqp_inner4_sized(k, q, accel, gyro, internals, u_c, 4, 4, 8, 1);
    else if (k->m == 4 && k->n == 4 && k->c == 8)
        vsqp_inner4_sized(k, q, accel, gyro, internals, u_c, 4, 4, 8, 0);
    else
        vsqp_inner4_sized(k, q, accel, gyro, internals, u_c, k->m, k->n, k->c, k->shared);
}

#undef VSQP_LANES
#undef VSQP_GATHER

#endif
