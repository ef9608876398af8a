/*
 * Invariant checker of the fuzz and sanitizer drivers (test code, not firmware).
 *
 * The drivers own a climbgen_t, drive it through the host port's HAL (host_hal: the encoder
 * counters or the ISR decoders in, the bridge pins out) and call climbgen_tick().  After every
 * tick fz_check_tick() verifies, per axis:
 *   - outputs: command in [-GPI_CMD_ONE, GPI_CMD_ONE]; compare <= CLIMBGEN_PWM_TOP; IN1, IN2,
 *     enable are 0 or 1; and they are exactly the L298N mapping of the command (direction,
 *     rounding, brake/coast at 0, invert_motor);
 *   - encoder: the position moved by exactly the signed 16-bit counter step (inverted if
 *     invert_encoder);
 *   - controller: every internal value of gpi_step_<axis>() -- acc1, acc2, y1, y2, y1 - y2, the
 *     four terms of v, w, v, u_w, u_w - y1, both accumulator updates, e and dy -- recomputed in
 *     int64 from the state before the tick, the measured position and the reference, is within
 *     the bound that design.json proves for it (the CLIMBGEN_<AXIS>_BOUND_* macros), and the
 *     recomputation lands exactly on the C's command and new state (so the values checked are
 *     the C's own);
 *   - trajectory: while moving, theta* and theta_ref are within 1 LSB (Q4) of the exact values
 *     16 P0 + 16 D s(tau) and 16 P0 + 16 D (s + 2a s' + a^2 s'')(tau) (long double; the
 *     documented guarantee "rounded down or up"), theta_ref = theta* for moves without
 *     feedforward, both are exactly 16 P (the held target or the start) when not evaluating,
 *     and the offset from 16 P0 stays below 2^31 - 2^12;
 *   - faults (fault.h): a latched code stays latched (only climbgen_fault_clear() ends it; it
 *     only gains PLAUSIBILITY and HOLD_TIMEOUT); an axis in fault after the tick follows its
 *     reaction: a hold drives the mapped command within the hold limit, BRAKE command 0 and
 *     the bridge braked, COAST the bridge off; open loop, brake and coast leave the controller
 *     and the trajectory frozen, a closed-loop hold's trajectory holds;
 *   - the power-up wiring check (a tree with fault_check = true, CLIMBGEN_FAULT_CHECK = 1): while
 *     it runs the trajectory and both references wait, the command is the check's push
 *     (fault_check_cmd() of its state, +duty then -duty) mapped onto the bridge; the tick it
 *     passes the controller restarts at the position with load 0 and the command is 0; a
 *     fault that latches during it is WIRING with a REVERSED / NO_MOTION / UNDECIDED verdict,
 *     or another detector's with ABORTED;
 * and that the tick counter advanced by one.  A violation prints one line naming the tick,
 * axis, signal, value and bound, and calls abort() (libFuzzer and the sanitizers report it).
 *
 * Needs fz_axes.h, written by sim/fuzz/build.py from design.json:
 *     #define FZ_AXES(X) X(LEFT, left) X(RIGHT, right)
 */
#ifndef FZ_CHECK_H
#define FZ_CHECK_H

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "climbgen.h"
#include "host_port.h"
#include "fz_axes.h"

/* Every bounded signal of design.json's axes.<name>.bounds, in its sorted order. */
#define FZ_SIGNALS(X) \
    X(ACC1, acc1) X(ACC1_UPDATE, acc1_update) X(ACC2, acc2) X(ACC2_UPDATE, acc2_update) \
    X(DY, dy) X(E, e) X(TERM_ALPHA, term_alpha) X(TERM_M0, term_m0) X(TERM_T0, term_t0) \
    X(TERM_Y2, term_y2) X(U, u) X(U_MINUS_Y1, u_minus_y1) X(U_W, u_w) X(V, v) X(W, w) \
    X(Y1, y1) X(Y1_MINUS_Y2, y1_minus_y2) X(Y2, y2)

enum {
#define FZ_SIG_ENUM(N, n) FZ_##N,
    FZ_SIGNALS(FZ_SIG_ENUM)
#undef FZ_SIG_ENUM
    FZ_NSIG
};

static const char *const fz_signal_names[FZ_NSIG] = {
#define FZ_SIG_NAME(N, n) #n,
    FZ_SIGNALS(FZ_SIG_NAME)
#undef FZ_SIG_NAME
};

/* The integer controller of one axis, from climbgen_config.h. */
typedef struct {
    const char *name;
    int index;
    int64_t dy_max, e_max, s, y_round, y2_scale, alpha, alpha_scale, m0, m0_scale, t0, t0_scale;
    int64_t v_shift, v_round, uw_shift, lam, g1, g1_scale, g2, g2_scale;
    int64_t bound[FZ_NSIG];
} fz_axis_t;

/* The bounds of axis A in the order of FZ_SIGNALS. */
#define FZ_SIG_BOUNDS(A) \
    CLIMBGEN_##A##_BOUND_ACC1, CLIMBGEN_##A##_BOUND_ACC1_UPDATE, CLIMBGEN_##A##_BOUND_ACC2, \
    CLIMBGEN_##A##_BOUND_ACC2_UPDATE, CLIMBGEN_##A##_BOUND_DY, CLIMBGEN_##A##_BOUND_E, \
    CLIMBGEN_##A##_BOUND_TERM_ALPHA, CLIMBGEN_##A##_BOUND_TERM_M0, \
    CLIMBGEN_##A##_BOUND_TERM_T0, CLIMBGEN_##A##_BOUND_TERM_Y2, CLIMBGEN_##A##_BOUND_U, \
    CLIMBGEN_##A##_BOUND_U_MINUS_Y1, CLIMBGEN_##A##_BOUND_U_W, CLIMBGEN_##A##_BOUND_V, \
    CLIMBGEN_##A##_BOUND_W, CLIMBGEN_##A##_BOUND_Y1, CLIMBGEN_##A##_BOUND_Y1_MINUS_Y2, \
    CLIMBGEN_##A##_BOUND_Y2

#define FZ_AXIS_ENTRY(A, a) \
    { #a, CLIMBGEN_##A##_INDEX, CLIMBGEN_##A##_DY_MAX, CLIMBGEN_##A##_E_MAX, CLIMBGEN_##A##_S, \
      CLIMBGEN_##A##_Y_ROUND, CLIMBGEN_##A##_Y2_SCALE, CLIMBGEN_##A##_ALPHA, \
      CLIMBGEN_##A##_ALPHA_SCALE, CLIMBGEN_##A##_M0, CLIMBGEN_##A##_M0_SCALE, \
      CLIMBGEN_##A##_T0, CLIMBGEN_##A##_T0_SCALE, CLIMBGEN_##A##_V_SHIFT, \
      CLIMBGEN_##A##_V_ROUND, CLIMBGEN_##A##_UW_SHIFT, CLIMBGEN_##A##_LAM, CLIMBGEN_##A##_G1, \
      CLIMBGEN_##A##_G1_SCALE, CLIMBGEN_##A##_G2, CLIMBGEN_##A##_G2_SCALE, \
      { FZ_SIG_BOUNDS(A) } },

static const fz_axis_t fz_axes[CLIMBGEN_NUM_AXES] = { FZ_AXES(FZ_AXIS_ENTRY) };

/* The exact Bezier polynomials s(tau), ascending powers (trajectory.h, TRAJ_ORDER). */
#if TRAJ_ORDER == 10
static const long double fz_tau_poly[11] = {0, 0, 0, 0, 0, 252, -1050, 1800, -1575, 700, -126};
#define FZ_TAU_DEG 10
#elif TRAJ_ORDER == 5
static const long double fz_tau_poly[6] = {0, 0, 0, 10, -15, 6};
#define FZ_TAU_DEG 5
#else
#error "fz_check.h knows the Bezier polynomials of order 10 and 5 only"
#endif

/* Output offsets of the trajectory stay below this (trajectory_data.OUT_LIMIT, Q4 LSB). */
#define FZ_TRAJ_OUT_LIMIT (2147483648.0L - 4096.0L)

/* Everything the checker remembers between ticks, plus the peaks it saw. */
typedef struct {
    climbgen_t cg;
    gpi_state_t gpi_before[CLIMBGEN_NUM_AXES];
    traj_state_t traj_before[CLIMBGEN_NUM_AXES];
    int32_t ref_before[CLIMBGEN_NUM_AXES];
    int32_t desired_before[CLIMBGEN_NUM_AXES];
    uint8_t fault_before[CLIMBGEN_NUM_AXES];
    int32_t pos_before[CLIMBGEN_NUM_AXES];
    uint16_t raw_before[CLIMBGEN_NUM_AXES];
    uint32_t ticks_before;
    uint64_t ticks_total;
    int64_t peak[CLIMBGEN_NUM_AXES][FZ_NSIG];
    uint64_t evaluated[CLIMBGEN_NUM_AXES];      /* ticks with a Bezier evaluation */
    uint64_t evaluated_ff[CLIMBGEN_NUM_AXES];   /* ... of which with feedforward */
    uint64_t faulted_ticks[CLIMBGEN_NUM_AXES];  /* ticks that ended with the axis in fault */
    uint64_t faults[CLIMBGEN_NUM_AXES];         /* faults that latched */
    uint8_t fault_bits_seen[CLIMBGEN_NUM_AXES]; /* OR of every latched code */
    uint8_t check_before[CLIMBGEN_NUM_AXES];    /* climbgen_check() before the tick */
    uint64_t check_ticks[CLIMBGEN_NUM_AXES];    /* ticks that ended with the check pushing */
    uint32_t check_verdicts[CLIMBGEN_NUM_AXES]; /* OR of 1 << every verdict that ended one */
    long double traj_err_max;                   /* largest |q - exact| seen, Q4 LSB */
    double bound_scale;                         /* 1.0; < 1 only to prove the checker bites */
} fz_world_t;

static inline void fz_fail(const fz_world_t *w, int axis, const char *what, long long value,
                           long long limit)
{
    fprintf(stderr, "fz: VIOLATION after %llu ticks: axis %s: %s = %lld (limit %lld)\n",
            (unsigned long long)w->ticks_total, axis >= 0 ? fz_axes[axis].name : "-", what,
            value, limit);
    abort();
}

static inline void fz_require(const fz_world_t *w, int axis, int ok, const char *what,
                              long long value, long long expected)
{
    if (!ok) {
        fz_fail(w, axis, what, value, expected);
    }
}

/* x modulo 2^32 as a signed value. */
static inline int64_t fz_wrap32(int64_t x)
{
    uint32_t u = (uint32_t)(uint64_t)x;
    return u >= UINT32_C(0x80000000) ? (int64_t)u - (INT64_C(1) << 32) : (int64_t)u;
}

/* floor(x / 2^n) without shifting a negative value. */
static inline int64_t fz_floor_shift(int64_t x, int64_t n)
{
    int64_t d = INT64_C(1) << n;
    int64_t q = x / d;
    if (x % d != 0 && x < 0) {
        q--;
    }
    return q;
}

static inline int64_t fz_clamp(int64_t x, int64_t lim)
{
    return x > lim ? lim : (x < -lim ? -lim : x);
}

static inline int64_t fz_see(fz_world_t *w, int axis, int sig, int64_t value)
{
    int64_t a = value < 0 ? -value : value;
    int64_t bound = fz_axes[axis].bound[sig];
    if (w->bound_scale < 1.0) {
        bound = (int64_t)((double)bound * w->bound_scale);
    }
    if (a > w->peak[axis][sig]) {
        w->peak[axis][sig] = a;
    }
    if (a > bound) {
        fz_fail(w, axis, fz_signal_names[sig], (long long)value, (long long)bound);
    }
    return value;
}

/* Snapshot the state the next check compares with, after a call between ticks that changed
 * it without reading the encoders (climbgen_fault_clear, climbgen_move): the encoder
 * reference (position and the counter value the firmware last read) stays as it was. */
static inline void fz_snapshot(fz_world_t *w)
{
    int i;
    for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
        w->gpi_before[i] = w->cg.axis[i].gpi;
        w->traj_before[i] = w->cg.axis[i].traj;
        w->ref_before[i] = w->cg.axis[i].ref_q4;
        w->desired_before[i] = w->cg.axis[i].desired_q4;
        w->fault_before[i] = climbgen_fault(&w->cg, (uint8_t)i);
        w->check_before[i] = climbgen_check(&w->cg, (uint8_t)i);
    }
    w->ticks_before = w->cg.ticks;
}

/* The same after a tick or climbgen_init(), which read the encoder counters. */
static inline void fz_snapshot_read(fz_world_t *w)
{
    int i;
    fz_snapshot(w);
    for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
        w->pos_before[i] = w->cg.axis[i].pos;
        w->raw_before[i] = host_hal.quad[i].count;
    }
}

/* host_hal zeroed, climbgen_init(), peaks kept. */
static inline void fz_init(fz_world_t *w)
{
    host_hal_reset();
    climbgen_init(&w->cg);
    fz_snapshot_read(w);
}

/* Fresh world: zero peaks and counters. */
static inline void fz_new_world(fz_world_t *w)
{
    memset(w, 0, sizeof *w);
    w->bound_scale = 1.0;
    fz_init(w);
}

static inline void fz_check_controller(fz_world_t *w, int i)
{
    const fz_axis_t *a = &fz_axes[i];
    const gpi_state_t *g0 = &w->gpi_before[i];
    const climbgen_axis_t *ax = &w->cg.axis[i];
    int64_t pos = ax->pos;
    int64_t dy, e, y1, y2, d12, t_y2, t_al, t_m0, wv, t_t0, v, u, u_w, du, acc1, acc2;

    dy = fz_see(w, i, FZ_DY, fz_clamp(fz_wrap32(pos - g0->pos_prev), a->dy_max));
    e = fz_see(w, i, FZ_E, fz_clamp(fz_wrap32((int64_t)ax->ref_q4 - pos * 16), a->e_max));
    fz_see(w, i, FZ_ACC1, g0->acc1);
    fz_see(w, i, FZ_ACC2, g0->acc2);
    y1 = fz_see(w, i, FZ_Y1, fz_floor_shift(g0->acc1 + a->y_round, a->s));
    y2 = fz_see(w, i, FZ_Y2, fz_floor_shift(g0->acc2 + a->y_round, a->s));
    d12 = fz_see(w, i, FZ_Y1_MINUS_Y2, y1 - y2);
    t_y2 = fz_see(w, i, FZ_TERM_Y2, y2 * a->y2_scale);
    t_al = fz_see(w, i, FZ_TERM_ALPHA, a->alpha * d12 * a->alpha_scale);
    t_m0 = fz_see(w, i, FZ_TERM_M0, a->m0 * dy * a->m0_scale);
    wv = fz_see(w, i, FZ_W, t_y2 + t_al + t_m0);
    t_t0 = fz_see(w, i, FZ_TERM_T0, a->t0 * e * a->t0_scale);
    v = fz_see(w, i, FZ_V, wv + t_t0);
    u = fz_see(w, i, FZ_U, fz_clamp(fz_floor_shift(v + a->v_round, a->v_shift), GPI_CMD_ONE));
    fz_require(w, i, u == ax->cmd_q14, "command (C) vs recomputed", ax->cmd_q14, (long long)u);
    u_w = fz_see(w, i, FZ_U_W, fz_floor_shift(u, a->uw_shift));
    du = fz_see(w, i, FZ_U_MINUS_Y1, u_w - y1);
    acc1 = fz_see(w, i, FZ_ACC1_UPDATE, g0->acc1 + a->lam * du + a->g1 * dy * a->g1_scale);
    acc2 = fz_see(w, i, FZ_ACC2_UPDATE, g0->acc2 + a->lam * d12 + a->g2 * dy * a->g2_scale);
    fz_require(w, i, acc1 == ax->gpi.acc1, "acc1 (C) vs recomputed", ax->gpi.acc1,
               (long long)acc1);
    fz_require(w, i, acc2 == ax->gpi.acc2, "acc2 (C) vs recomputed", ax->gpi.acc2,
               (long long)acc2);
    fz_require(w, i, ax->gpi.pos_prev == ax->pos, "pos_prev vs pos", ax->gpi.pos_prev, ax->pos);
}

static inline void fz_check_output(const fz_world_t *w, int i)
{
    const l298n_cfg_t *c = &l298n_cfg[i];
    int32_t cmd = w->cg.axis[i].cmd_q14;
    uint16_t cmp = host_hal.compare[i];
    uint8_t in1 = host_hal.in1[i], in2 = host_hal.in2[i], en = host_hal.enable[i];

    fz_require(w, i, cmd >= -GPI_CMD_ONE && cmd <= GPI_CMD_ONE, "command range", cmd,
               GPI_CMD_ONE);
    fz_require(w, i, cmp <= CLIMBGEN_PWM_TOP, "compare", cmp, CLIMBGEN_PWM_TOP);
    fz_require(w, i, in1 <= 1U && in2 <= 1U && en <= 1U, "pin level (in1*100+in2*10+en)",
               in1 * 100 + in2 * 10 + en, 1);
    if (cmd == 0) {
        if (c->zero_brake != 0U) {
            fz_require(w, i, in1 == 0U && in2 == 0U && en == 1U && cmp == c->pwm_top,
                       "brake at command 0 (compare)", cmp, c->pwm_top);
        } else {
            fz_require(w, i, en == 0U && cmp == 0U, "coast at command 0 (enable)", en, 0);
        }
    } else {
        int forward = (cmd > 0) != (c->invert != 0U);
        uint32_t mag = (uint32_t)(cmd < 0 ? -cmd : cmd);
        uint32_t lo = c->min_compare < c->pwm_top ? c->min_compare : c->pwm_top;
        uint32_t expect = lo + ((mag * ((uint32_t)c->pwm_top - lo) + 8192U) >> 14);
        fz_require(w, i, en == 1U && in1 == (uint8_t)forward && in2 == (uint8_t)!forward,
                   "direction pins (in1)", in1, forward);
        fz_require(w, i, cmp == expect, "compare vs L298N mapping", cmp, expect);
    }
}

static inline void fz_check_encoder(const fz_world_t *w, int i)
{
    /* the counter step (negated with invert_encoder) modulo 2^16, read as -32768 .. 32767 */
    uint16_t step16 = (uint16_t)(host_hal.quad[i].count - w->raw_before[i]);
    int64_t moved = fz_wrap32((int64_t)w->cg.axis[i].pos - w->pos_before[i]);
    int64_t step;
    if (enc_cfg[i].invert != 0U) {
        step16 = (uint16_t)(0U - step16);
    }
    step = (int16_t)step16;
    fz_require(w, i, moved == step, "position step vs counter step", (long long)moved,
               (long long)step);
}

static inline long double fz_poly(const long double *c, int deg, long double x)
{
    long double r = c[deg];
    int j;
    for (j = deg - 1; j >= 0; j--) {
        r = r * x + c[j];
    }
    return r;
}

static inline void fz_check_trajectory(fz_world_t *w, int i)
{
    const traj_state_t *t = &w->cg.axis[i].traj;
    const traj_cfg_t *cfg = &traj_cfg[i];
    int64_t des = w->cg.axis[i].desired_q4;
    int64_t ref = w->cg.axis[i].ref_q4;

    if (t->mode == 1U && t->k >= 1U && t->k < t->n) {
        long double s[FZ_TAU_DEG + 1], s1[FZ_TAU_DEG + 1], s2[FZ_TAU_DEG + 1];
        long double tau = (long double)t->k / (long double)t->n;
        long double d = (long double)fz_wrap32((int64_t)t->target - t->start);
        long double x_des, x_ref, a, err;
        int64_t off_des = fz_wrap32(des - (int64_t)t->start * 16);
        int64_t off_ref = fz_wrap32(ref - (int64_t)t->start * 16);
        int j;
        for (j = 0; j <= FZ_TAU_DEG; j++) {
            s[j] = fz_tau_poly[j];
            s1[j] = j + 1 <= FZ_TAU_DEG ? (j + 1) * fz_tau_poly[j + 1] : 0.0L;
            s2[j] = j + 2 <= FZ_TAU_DEG ? (j + 1) * (j + 2) * fz_tau_poly[j + 2] : 0.0L;
        }
        x_des = 16.0L * d * fz_poly(s, FZ_TAU_DEG, tau);
        err = x_des - (long double)off_des;
        err = err < 0 ? -err : err;
        if (err > w->traj_err_max) {
            w->traj_err_max = err;
        }
        fz_require(w, i, err < 1.0L + 1e-6L, "theta* - exact (x 1e6, Q4 LSB)",
                   (long long)(err * 1e6L), 1000000);
        w->evaluated[i]++;
        if (t->ff != 0U) {
            /* a = alpha / (N Ts) = (4 alpha/Ts) / (4 N); 4 alpha/Ts = a1 / 2^a1_shift */
            a = (long double)cfg->a1 / (long double)(UINT64_C(1) << cfg->a1_shift) / 4.0L
                / (long double)t->n;
            x_ref = 16.0L * d * (fz_poly(s, FZ_TAU_DEG, tau)
                                 + 2.0L * a * fz_poly(s1, FZ_TAU_DEG, tau)
                                 + a * a * fz_poly(s2, FZ_TAU_DEG, tau));
            err = x_ref - (long double)off_ref;
            err = err < 0 ? -err : err;
            if (err > w->traj_err_max) {
                w->traj_err_max = err;
            }
            fz_require(w, i, err < 1.0L + 1e-6L, "theta_ref - exact (x 1e6, Q4 LSB)",
                       (long long)(err * 1e6L), 1000000);
            fz_require(w, i, (long double)(off_ref < 0 ? -off_ref : off_ref) < FZ_TRAJ_OUT_LIMIT,
                       "theta_ref offset", (long long)off_ref, (long long)FZ_TRAJ_OUT_LIMIT);
            fz_require(w, i, (uint32_t)t->n >= cfg->ff_min_ticks, "feedforward below ff_min_ticks",
                       t->n, (long long)cfg->ff_min_ticks);
            w->evaluated_ff[i]++;
        } else {
            fz_require(w, i, ref == des, "theta_ref without feedforward", (long long)ref,
                       (long long)des);
        }
    } else {
        int64_t hold = (t->mode == 1U) ? t->start : t->target;
        int64_t expect = fz_wrap32(hold * 16);
        fz_require(w, i, des == expect && ref == expect, "held reference", (long long)ref,
                   (long long)expect);
    }
}

/* An axis in fault after the tick: latched (the code only gains PLAUSIBILITY, when a closed-loop
 * hold turns open loop, and HOLD_TIMEOUT), and the reaction in effect: HOLD drives the mapped
 * command within the hold limit (the controller restarted, the reference the position of
 * detection, the trajectory frozen), HOLD_OPEN_LOOP the same with the controller and the
 * trajectory frozen, BRAKE command 0 and the bridge braked, COAST command 0 and the bridge off. */
static inline void fz_check_fault(fz_world_t *w, int i, uint8_t code)
{
    const climbgen_axis_t *ax = &w->cg.axis[i];
    const gpi_state_t *g0 = &w->gpi_before[i];
    uint8_t before = w->fault_before[i];
    uint8_t gained = (uint8_t)(code & (uint8_t)~before);
    uint8_t reaction = climbgen_fault_reaction(&w->cg, (uint8_t)i);
    int32_t cmd = ax->cmd_q14;
    int32_t lim = fault_cfg[i].hold_cmd;

    fz_require(w, i, before == 0U || ((code & before) == before && (gained
               & (uint8_t)~(CLIMBGEN_FAULT_PLAUSIBILITY | CLIMBGEN_FAULT_HOLD_TIMEOUT)) == 0U),
               "latched fault code changed", code, before);
    fz_require(w, i, reaction >= (uint8_t)CLIMBGEN_REACT_HOLD
               && reaction <= (uint8_t)CLIMBGEN_REACT_COAST, "reaction in fault", reaction, 4);
    fz_require(w, i, ((code & CLIMBGEN_FAULT_HOLD_TIMEOUT) == 0U)
               || (reaction == (uint8_t)CLIMBGEN_REACT_BRAKE), "reaction after HOLD_TIMEOUT",
               reaction, CLIMBGEN_REACT_BRAKE);
    if ((reaction == (uint8_t)CLIMBGEN_REACT_HOLD)
        || (reaction == (uint8_t)CLIMBGEN_REACT_HOLD_OPEN_LOOP)) {
        fz_require(w, i, cmd >= -lim && cmd <= lim, "command beyond the hold limit", cmd, lim);
        fz_check_output(w, i);
    } else if (reaction == (uint8_t)CLIMBGEN_REACT_COAST) {
        fz_require(w, i, cmd == 0 && host_hal.in1[i] == 0U && host_hal.in2[i] == 0U
                   && host_hal.enable[i] == 0U && host_hal.compare[i] == 0U,
                   "coast in fault (enable)", host_hal.enable[i], 0);
    } else {
        fz_require(w, i, cmd == 0, "command while braked", cmd, 0);
        fz_require(w, i, host_hal.in1[i] == 0U && host_hal.in2[i] == 0U
                   && host_hal.enable[i] == 1U && host_hal.compare[i] == l298n_cfg[i].pwm_top,
                   "brake in fault (compare)", host_hal.compare[i], l298n_cfg[i].pwm_top);
    }
    if (reaction == (uint8_t)CLIMBGEN_REACT_HOLD) {
        /* the reference is the position of detection; the trajectory stays frozen (after the
         * latch tick, in which it stepped) until the clear restarts it */
        int64_t expect = fz_wrap32((int64_t)fault_hold_position(&ax->fault) * 16);

        fz_require(w, i, ax->ref_q4 == expect && ax->desired_q4 == expect, "hold reference",
                   (long long)ax->ref_q4, (long long)expect);
        fz_require(w, i, before == 0U
                   || memcmp(&ax->traj, &w->traj_before[i], sizeof ax->traj) == 0,
                   "trajectory moved in a hold", ax->traj.k, w->traj_before[i].k);
    } else if (before != 0U) {
        /* open loop, brake, coast: the controller and the trajectory stay where they were
         * (a closed-loop hold may have stepped them in an earlier tick) */
        fz_require(w, i, ax->gpi.acc1 == g0->acc1 && ax->gpi.acc2 == g0->acc2
                   && ax->gpi.pos_prev == g0->pos_prev, "controller stepped in fault (acc1)",
                   ax->gpi.acc1, g0->acc1);
        fz_require(w, i, memcmp(&ax->traj, &w->traj_before[i], sizeof ax->traj) == 0
                   && ax->ref_q4 == w->ref_before[i] && ax->desired_q4 == w->desired_before[i],
                   "trajectory moved in fault (ref)", ax->ref_q4, w->ref_before[i]);
    } else {
        fz_check_trajectory(w, i);       /* it stepped in the tick that latched the fault */
    }
    if (before == 0U) {
        w->faults[i]++;
    }
    w->fault_bits_seen[i] = (uint8_t)(w->fault_bits_seen[i] | code);
    w->faulted_ticks[i]++;
}

/* An axis whose power-up check ran in the tick and latched nothing (see the top): pushing, or
 * passed in this tick. */
static inline void fz_check_power_up(fz_world_t *w, int i, uint8_t check)
{
#if CLIMBGEN_FAULT_CHECK
    const climbgen_axis_t *ax = &w->cg.axis[i];
    const traj_state_t *t0 = &w->traj_before[i];

    /* the trajectory's consumer side waits (the main loop may prepare queued moves) */
    fz_require(w, i, ax->traj.mode == t0->mode && ax->traj.k == t0->k && ax->traj.n == t0->n
               && ax->traj.head == t0->head && ax->traj.cur == t0->cur
               && ax->traj.start == t0->start && ax->traj.target == t0->target
               && ax->traj.dwell_left == t0->dwell_left, "trajectory stepped in the power-up "
               "check (k)", ax->traj.k, t0->k);
    fz_require(w, i, ax->ref_q4 == w->ref_before[i] && ax->desired_q4 == w->desired_before[i],
               "reference moved in the power-up check", ax->ref_q4, w->ref_before[i]);
    if (check == (uint8_t)CLIMBGEN_CHECK_RUNNING) {
        fault_check_cfg_t cc;
        fault_check_t ck;

        fault_check_config((uint8_t)i, &cc);
        memcpy(&ck, &ax->gpi, sizeof ck);          /* the check's state, in the gpi bytes */
        fz_require(w, i, (ck.phase == 1U || ck.phase == 2U)
                   && ax->cmd_q14 == fault_check_cmd((uint8_t)i, &ck)
                   && (ax->cmd_q14 == cc.cmd || ax->cmd_q14 == -cc.cmd),
                   "command of the power-up check's push", ax->cmd_q14, cc.cmd);
        w->check_ticks[i]++;
    } else {
        gpi_state_t g;

        memset(&g, 0, sizeof g);
        gpi_axes[i].reset(&g, ax->pos, 0);
        fz_require(w, i, check == (uint8_t)CLIMBGEN_CHECK_PASSED,
                   "power-up check verdict without a fault", check, CLIMBGEN_CHECK_PASSED);
        fz_require(w, i, ax->cmd_q14 == 0 && ax->gpi.acc1 == g.acc1 && ax->gpi.acc2 == g.acc2
                   && ax->gpi.pos_prev == g.pos_prev,
                   "controller restart after the power-up check (acc1)", ax->gpi.acc1, g.acc1);
    }
    fz_check_output(w, i);
#else
    fz_fail(w, i, "power-up check in a tree without CLIMBGEN_FAULT_CHECK", check, 0);
#endif
}

/* A fault latched in a tick of the power-up check: its verdict says which. */
static inline void fz_check_power_up_fault(const fz_world_t *w, int i, uint8_t code,
                                           uint8_t check)
{
    int wiring = (check == (uint8_t)CLIMBGEN_CHECK_REVERSED)
                 || (check == (uint8_t)CLIMBGEN_CHECK_NO_MOTION)
                 || (check == (uint8_t)CLIMBGEN_CHECK_UNDECIDED);

    fz_require(w, i, (code == (uint8_t)CLIMBGEN_FAULT_WIRING) ? wiring
               : (check == (uint8_t)CLIMBGEN_CHECK_ABORTED
                  && (code & (uint8_t)CLIMBGEN_FAULT_WIRING) == 0U),
               "fault code vs power-up check verdict", code, check);
}

/* One control period through the real tick, then every invariant. */
static inline void fz_tick(fz_world_t *w)
{
    int i;
    while (climbgen_service(&w->cg) != 0U) {
        /* the main loop before the tick: prepare the queued moves (axes in fault are skipped) */
    }
    climbgen_tick(&w->cg);
    w->ticks_total++;
    fz_require(w, -1, w->cg.ticks == (uint32_t)(w->ticks_before + 1U), "tick counter",
               w->cg.ticks, (long long)w->ticks_before + 1);
    for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
        uint8_t code = climbgen_fault(&w->cg, (uint8_t)i);
        uint8_t check = climbgen_check(&w->cg, (uint8_t)i);
        int checking = w->check_before[i] == (uint8_t)CLIMBGEN_CHECK_RUNNING;
        fz_check_encoder(w, i);
        if (checking && check != (uint8_t)CLIMBGEN_CHECK_RUNNING) {
            w->check_verdicts[i] |= UINT32_C(1) << (check & 31U);
        }
        if (!checking) {
            fz_require(w, i, check == w->check_before[i], "power-up check outside its ticks",
                       check, w->check_before[i]);
        }
        if (code != 0U) {
            if (checking && w->fault_before[i] == 0U) {
                fz_check_power_up_fault(w, i, code, check);
            }
            fz_check_fault(w, i, code);
        } else if (checking) {
            fz_check_power_up(w, i, check);
        } else {
            fz_require(w, i, w->fault_before[i] == 0U, "fault cleared by the tick",
                       w->fault_before[i], 0);
            fz_check_controller(w, i);
            fz_check_output(w, i);
            fz_check_trajectory(w, i);
        }
    }
    fz_snapshot_read(w);
}

/* Clear every latched fault (climbgen_fault_clear: bumpless restart where the wheel is). */
static inline void fz_clear_faults(fz_world_t *w)
{
    int i;
    for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
        (void)climbgen_fault_clear(&w->cg, (uint8_t)i);
    }
    fz_snapshot(w);
}

/* The peaks as "peak <axis> <signal> <peak> <bound>" lines. */
static inline void fz_print_peaks(const fz_world_t *w, FILE *out)
{
    int i, s;
    for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
        for (s = 0; s < FZ_NSIG; s++) {
            fprintf(out, "peak %s %s %lld %lld\n", fz_axes[i].name, fz_signal_names[s],
                    (long long)w->peak[i][s], (long long)fz_axes[i].bound[s]);
        }
        fprintf(out, "evaluated %s %llu %llu\n", fz_axes[i].name,
                (unsigned long long)w->evaluated[i], (unsigned long long)w->evaluated_ff[i]);
        fprintf(out, "faults %s %llu %llu %u\n", fz_axes[i].name,
                (unsigned long long)w->faults[i], (unsigned long long)w->faulted_ticks[i],
                (unsigned)w->fault_bits_seen[i]);
        fprintf(out, "check %s %llu %lu\n", fz_axes[i].name,
                (unsigned long long)w->check_ticks[i], (unsigned long)w->check_verdicts[i]);
    }
    fprintf(out, "traj_err_max %.9Lf\n", w->traj_err_max);
}

#endif /* FZ_CHECK_H */
