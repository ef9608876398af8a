/*
 * Seeded random driver of the control tick (built with UBSan + ASan, -fno-sanitize-recover=all):
 *
 *     fz_random [--seed S] [--ticks N] [--bytes K] [--scale X]
 *
 * runs N ticks (default 10^6) of random segments through the host port and climbgen_tick(),
 * every tick checked by fz_check.h, then K random byte programs through each fuzz harness
 * (fz_tick_input, fz_encoder_input).  Segments (random lengths, random order):
 *   track     closed loop with a first-order speed plant (top speed 0.3 .. 1.5 dy_max per tick,
 *             so the dy clamp is hit too), random moves (short and long, valid and rejected);
 *             in one segment of ten the wheel is blocked (a stall), in one of ten the encoder
 *             counts backwards (a runaway);
 *   bangbang  the worst case of the overflow proof, randomized: the counter moves by exactly
 *             +-dy_max per tick and the reference is a step 2^20 counts away, both flipping sign
 *             at random periods, so u is saturated and every state is pushed to its l1 bound;
 *   faults    counter jumps to any value, nudges, re-inits, decoder restarts;
 *   isr       the closed loop fed through the 4x ISR decoder, edge by edge, with bad edges and
 *             now and then a burst of them (a shorted encoder);
 *   wrap      the counter runs at up to 32767 counts per tick: the 32-bit position wraps;
 *   power-up  (a tree with the power-up check, CLIMBGEN_FAULT_CHECK = 1: three segments in ten)
 *             re-inits, so that every axis runs its check, with a healthy wheel, a reversed
 *             encoder, a blocked wheel, a wheel pulled one way (a load), or counter noise,
 *             until the checks end (passed, or a verdict that latches WIRING and is cleared,
 *             which restarts the check), with moves queued meanwhile.
 * An axis whose fault detection latches (stall, runaway, tracking, ... in most segments but the
 * first) is cleared with climbgen_fault_clear() after a random 0 .. 10 (80 %) or 11 .. 300 ticks.
 * --scale X < 1 shrinks every bound to X times its value (only to show that the checker fails).
 * Prints the peak of every signal with its bound ("peak <axis> <signal> <peak> <bound>"), the
 * tick count and the throughput; exit status 0 only if nothing was violated.
 */
#include <time.h>
#include "fz_check.h"

uint64_t fz_tick_input(const uint8_t *data, size_t size, double bound_scale);
uint64_t fz_encoder_input(const uint8_t *data, size_t size);

static uint64_t rng_state = 0x9E3779B97F4A7C15ULL;

static uint64_t rnd(void)
{
    uint64_t x = rng_state;     /* xorshift64* */
    x ^= x >> 12;
    x ^= x << 25;
    x ^= x >> 27;
    rng_state = x;
    return x * 0x2545F4914F6CDD1DULL;
}

/* Uniform in [lo, hi]. */
static int64_t rint_in(int64_t lo, int64_t hi)
{
    return lo + (int64_t)(rnd() % (uint64_t)(hi - lo + 1));
}

static double runi(void)
{
    return (double)(rnd() >> 11) / 9007199254740992.0;
}

/* moves in an axis' queue: (tail - head) modulo 2 TRAJ_QUEUE_LENGTH (trajectory.h) */
static uint8_t queued_moves(const traj_state_t *t)
{
    uint8_t ring = (uint8_t)(2U * TRAJ_QUEUE_LENGTH);
    uint8_t h = t->head;
    uint8_t tl = t->tail;
    return (tl >= h) ? (uint8_t)(tl - h) : (uint8_t)((tl + ring) - h);
}

/* First-order speed plant of one axis: counts, counts per tick. */
typedef struct {
    double pos, vel, vmax, tau;
    int64_t counter;           /* what the encoder counts (not reduced) */
    int32_t last_target;
} plant_t;

static fz_world_t world;
static plant_t plant[CLIMBGEN_NUM_AXES];
static uint64_t seg_count[6];
static uint64_t clear_at[CLIMBGEN_NUM_AXES];   /* 0: no clear scheduled */

static void plant_reset(int i)
{
    plant[i].pos = 0.0;
    plant[i].vel = 0.0;
    plant[i].vmax = (0.3 + 1.2 * runi()) * (double)fz_axes[i].dy_max;
    plant[i].tau = 5.0 + 200.0 * runi();
    plant[i].counter = host_hal.quad[i].count;
    plant[i].last_target = 0;
}

static void world_init(void)
{
    int i;
    climbgen_init(&world.cg);
    fz_snapshot_read(&world);
    for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
        plant_reset(i);
        clear_at[i] = 0;
    }
}

/* One checked tick; then clear faults that have been latched for their random while. */
static void tick(void)
{
    int i;
    fz_tick(&world);
    for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
        if (climbgen_fault(&world.cg, (uint8_t)i) == 0U) {
            continue;
        }
        if (clear_at[i] == 0) {
            /* mostly at once (to keep the controller busy), sometimes after a while */
            clear_at[i] = world.ticks_total + (uint64_t)(runi() < 0.8 ? rint_in(0, 10)
                                                                      : rint_in(11, 300));
        }
        if (world.ticks_total >= clear_at[i]) {
            (void)climbgen_fault_clear(&world.cg, (uint8_t)i);
            fz_snapshot(&world);
            plant[i].last_target = world.cg.axis[i].pos;   /* the trajectory restarts there */
            clear_at[i] = 0;
        }
    }
}

/* Advance the plant one tick with the firmware's last command; returns the count step. */
static int64_t plant_step(int i)
{
    double u = (double)world.cg.axis[i].cmd_q14 / (double)GPI_CMD_ONE;
    int64_t before = (int64_t)(plant[i].pos >= 0 ? plant[i].pos : plant[i].pos - 1.0);
    int64_t after;
    plant[i].vel += (plant[i].vmax * u - plant[i].vel) / plant[i].tau;
    plant[i].pos += plant[i].vel;
    if (plant[i].pos > 1e15 || plant[i].pos < -1e15) {
        plant[i].pos = 0.0;
    }
    after = (int64_t)(plant[i].pos >= 0 ? plant[i].pos : plant[i].pos - 1.0);
    return enc_cfg[i].invert != 0U ? before - after : after - before;
}

static void counter_add(int i, int64_t step)
{
    plant[i].counter += step;
    host_set_counter((uint8_t)i, (uint16_t)(uint64_t)plant[i].counter);
}

/* A random move for axis i: mostly valid, sometimes rejected on purpose. */
static void random_move(int i)
{
    int64_t delta;
    uint32_t duration, dwell;
    int32_t target;
    double r = runi();
    if (r < 0.5) {
        delta = rint_in(-2000, 2000);
    } else if (r < 0.9) {
        delta = rint_in(-(1 << 20), 1 << 20);
    } else {
        delta = rint_in(-(1 << 22), 1 << 22);          /* may exceed TRAJ_MAX_DELTA */
    }
    r = runi();
    if (r < 0.3) {
        duration = (uint32_t)rint_in(1, 12);
    } else if (r < 0.9) {
        duration = (uint32_t)rint_in(13, 3000);
    } else if (r < 0.97) {
        duration = (uint32_t)rint_in(3000, 70000);     /* > TRAJ_MAX_TICKS is rejected */
    } else {
        duration = (uint32_t)rnd();                    /* 0 and huge: rejected */
    }
    dwell = runi() < 0.9 ? (uint32_t)rint_in(0, 300) : (uint32_t)rnd() % 100000U;
    target = (int32_t)(uint32_t)((uint64_t)(int64_t)plant[i].last_target + (uint64_t)delta);
    if (climbgen_move(&world.cg, (uint8_t)i, target, duration, dwell) != 0U) {
        plant[i].last_target = target;
    }
}

static void seg_track(uint64_t len, int isr)
{
    uint64_t k;
    int i;
    double r = runi();
    int blocked = r < 0.1, reversed = r >= 0.1 && r < 0.2;
    for (k = 0; k < len; k++) {
        for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
            int64_t step = plant_step(i);
            if (blocked) {
                step = 0;                       /* the wheel does not turn */
            } else if (reversed) {
                step = -step;                   /* miswired encoder */
            }
            if (isr) {
                /* the same motion as edges of the 4x decoder, sometimes with a bad edge */
                int64_t n = step < 0 ? -step : step, e;
                for (e = 0; e < n; e++) {
                    static const uint8_t a_of[4] = {0U, 1U, 1U, 0U};
                    static const uint8_t b_of[4] = {0U, 0U, 1U, 1U};
                    static unsigned phase[CLIMBGEN_NUM_AXES];
                    phase[i] = (phase[i] + (step > 0 ? 1U : 3U)) & 3U;
                    if (runi() < 0.001) {
                        phase[i] = (phase[i] + 2U) & 3U;          /* both channels changed */
                    }
                    host_feed_ab((uint8_t)i, a_of[phase[i]], b_of[phase[i]]);
                }
                if (runi() < 0.0002) {                            /* a burst of bad edges */
                    static const uint8_t a_of2[4] = {0U, 1U, 1U, 0U};
                    static const uint8_t b_of2[4] = {0U, 0U, 1U, 1U};
                    static unsigned bad_phase[CLIMBGEN_NUM_AXES];
                    int64_t b;
                    for (b = 0; b < 24; b++) {
                        bad_phase[i] = (bad_phase[i] + 2U) & 3U;
                        host_feed_ab((uint8_t)i, a_of2[bad_phase[i]], b_of2[bad_phase[i]]);
                    }
                }
            } else {
                counter_add(i, step + (runi() < 0.01 ? rint_in(-2, 2) : 0));
            }
            if (climbgen_idle(&world.cg, (uint8_t)i) && runi() < 0.01) {
                random_move(i);
            } else if (runi() < 0.0005) {
                random_move(i);
            }
        }
        tick();
    }
}

static void seg_bangbang(uint64_t len)
{
    int64_t period[CLIMBGEN_NUM_AXES], dir_y[CLIMBGEN_NUM_AXES], dir_u[CLIMBGEN_NUM_AXES];
    uint64_t k;
    int i;
    for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
        period[i] = rint_in(3, 400);
        dir_y[i] = runi() < 0.5 ? -1 : 1;
        dir_u[i] = runi() < 0.5 ? -1 : 1;
    }
    for (k = 0; k < len; k++) {
        for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
            if (rint_in(0, period[i]) == 0) {
                dir_y[i] = -dir_y[i];
            }
            if (rint_in(0, period[i]) == 0) {
                dir_u[i] = -dir_u[i];
            }
            counter_add(i, dir_y[i] * (fz_axes[i].dy_max + (runi() < 0.05 ? rint_in(0, 50) : 0)));
            if (queued_moves(&world.cg.axis[i].traj) < 2U) {
                /* a step 2^20 counts away from where the wheel is: e is clamped, u saturated */
                int32_t target = (int32_t)(uint32_t)((uint64_t)(int64_t)world.cg.axis[i].pos
                                                     + (uint64_t)(dir_u[i] * (INT64_C(1) << 20)));
                int32_t d = (int32_t)(uint32_t)((uint64_t)(int64_t)target
                                                - (uint64_t)(int64_t)plant[i].last_target);
                if (d > (1 << 20) || d < -(1 << 20)) {
                    target = (int32_t)(uint32_t)((uint64_t)(int64_t)plant[i].last_target
                                                 + (uint64_t)(dir_u[i] * (INT64_C(1) << 20)));
                }
                if (climbgen_move(&world.cg, (uint8_t)i, target, 1U, 0U) != 0U) {
                    plant[i].last_target = target;
                }
            }
        }
        tick();
    }
    for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
        plant[i].pos = 0.0;
        plant[i].vel = 0.0;
    }
}

static void seg_faults(uint64_t len)
{
    uint64_t k;
    int i;
    for (k = 0; k < len; k++) {
        for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
            double r = runi();
            if (r < 0.02) {
                plant[i].counter = (int64_t)(rnd() & 0xFFFFU);       /* any jump */
                counter_add(i, 0);
            } else if (r < 0.3) {
                counter_add(i, rint_in(-40, 40));
            } else if (r < 0.301) {
                host_quad_init((uint8_t)i, (uint8_t)(rnd() & 1U), (uint8_t)(rnd() & 1U));
                plant[i].counter = 0;
            }
            if (runi() < 0.005) {
                random_move(i);
            }
        }
        if (runi() < 0.0005) {
            world_init();
        }
        tick();
    }
}

static void seg_wrap(uint64_t len)
{
    int64_t vel[CLIMBGEN_NUM_AXES];
    uint64_t k;
    int i;
    for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
        vel[i] = (runi() < 0.5 ? -1 : 1) * rint_in(20000, 32767);
    }
    for (k = 0; k < len; k++) {
        for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
            counter_add(i, vel[i]);
            if (runi() < 0.001) {
                random_move(i);
            }
        }
        tick();
    }
}

#if CLIMBGEN_FAULT_CHECK
static void seg_power_up(uint64_t len)
{
    uint64_t k;
    int i, wiring[CLIMBGEN_NUM_AXES];
    int64_t pull[CLIMBGEN_NUM_AXES];
    world_init();
    for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
        wiring[i] = (int)rint_in(0, 4);     /* healthy, reversed, blocked, pulled, noise */
        pull[i] = rint_in(-3, 3);
    }
    for (k = 0; k < len; k++) {
        int running = 0;
        for (i = 0; i < CLIMBGEN_NUM_AXES; i++) {
            int64_t step = plant_step(i);
            switch (wiring[i]) {
            case 1: step = -step; break;
            case 2: step = 0; break;
            case 3: step += (rint_in(0, 3) == 0) ? pull[i] : 0; break;
            case 4: step += rint_in(-2, 2); break;
            default: break;
            }
            counter_add(i, step);
            if (runi() < 0.002) {
                random_move(i);
            }
            running |= climbgen_check(&world.cg, (uint8_t)i) == (uint8_t)CLIMBGEN_CHECK_RUNNING;
        }
        tick();
        if (!running && runi() < 0.05) {
            break;                          /* a few ticks after the checks ended */
        }
    }
}
#endif

int main(int argc, char **argv)
{
    uint64_t seed = 1, ticks = 1000000, bytes_runs = 300, total_bytes_ticks = 0, edges = 0;
    double scale = 1.0, t0, t1, t2;
    int a, wrapped = 0;
    uint8_t buf[1024];

    for (a = 1; a + 1 < argc; a += 2) {
        if (strcmp(argv[a], "--seed") == 0) {
            seed = strtoull(argv[a + 1], NULL, 0);
        } else if (strcmp(argv[a], "--ticks") == 0) {
            ticks = strtoull(argv[a + 1], NULL, 0);
        } else if (strcmp(argv[a], "--bytes") == 0) {
            bytes_runs = strtoull(argv[a + 1], NULL, 0);
        } else if (strcmp(argv[a], "--scale") == 0) {
            scale = strtod(argv[a + 1], NULL);
        } else {
            fprintf(stderr, "usage: fz_random [--seed S] [--ticks N] [--bytes K] [--scale X]\n");
            return 2;
        }
    }
    rng_state ^= seed * 0xD1B54A32D192ED03ULL;
    (void)rnd();
    memset(&world, 0, sizeof world);
    world.bound_scale = scale;
    host_hal_reset();
    world_init();

    t0 = (double)clock() / CLOCKS_PER_SEC;
    while (world.ticks_total < ticks) {
        uint64_t left = ticks - world.ticks_total;
        uint64_t len = (uint64_t)rint_in(200, 20000);
        int kind = (int)rint_in(0, 9);
#if CLIMBGEN_FAULT_CHECK
        if (runi() < 0.3) {
            kind = 10;
        }
#endif
        if (!wrapped && world.ticks_total > 0 && ticks >= 400000) {
            kind = 9;
            wrapped = 1;
            len = 150000;                 /* > 2^31 / 20000: passes the int32 wrap */
        }
        len = len < left ? len : left;
        if (kind <= 3) {
            seg_track(len, 0);
            seg_count[0]++;
        } else if (kind <= 5) {
            seg_bangbang(len);
            seg_count[1]++;
        } else if (kind == 6) {
            seg_faults(len);
            seg_count[2]++;
        } else if (kind <= 8) {
            seg_track(len, 1);
            seg_count[3]++;
        } else if (kind == 9) {
            seg_wrap(len);
            seg_count[4]++;
        } else {
#if CLIMBGEN_FAULT_CHECK
            seg_power_up(len);
            seg_count[5]++;
#endif
        }
    }
    t1 = (double)clock() / CLOCKS_PER_SEC;
    for (a = 0; (uint64_t)a < bytes_runs; a++) {
        size_t n = (size_t)rint_in(1, (int64_t)sizeof buf), j;
        for (j = 0; j < n; j++) {
            buf[j] = (uint8_t)rnd();
        }
        total_bytes_ticks += fz_tick_input(buf, n, scale);
        edges += fz_encoder_input(buf, n);
    }
    t2 = (double)clock() / CLOCKS_PER_SEC;

    fz_print_peaks(&world, stdout);
    printf("segments track=%llu bangbang=%llu faults=%llu isr=%llu wrap=%llu power_up=%llu\n",
           (unsigned long long)seg_count[0], (unsigned long long)seg_count[1],
           (unsigned long long)seg_count[2], (unsigned long long)seg_count[3],
           (unsigned long long)seg_count[4], (unsigned long long)seg_count[5]);
    printf("ticks %llu seconds %.3f ticks_per_s %.0f\n", (unsigned long long)world.ticks_total,
           t1 - t0, (double)world.ticks_total / (t1 - t0 > 1e-9 ? t1 - t0 : 1e-9));
    printf("bytes_programs %llu tick_programs_ticks %llu encoder_edges %llu seconds %.3f\n",
           (unsigned long long)bytes_runs, (unsigned long long)total_bytes_ticks,
           (unsigned long long)edges, t2 - t1);
    return 0;
}
