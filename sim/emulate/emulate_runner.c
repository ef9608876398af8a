/*
 * The whole AVR image in the loop: the climbgen.elf that `make avr` builds runs on an emulated
 * ATmega328P (libsimavr, 16 MHz) against a plant model of each wheel, through its own pins.
 *
 *   climbgen_emulate -p PARAMS -o TRACE [-u UART_OUT] [-r REPORT] [-b AXIS:CYCLE:N:SPACING]
 *                    [-B BOOTLOADER.hex -P PTY_FILE] [-v] ELF
 *
 * Built against the generated tree (its climbgen.h gives the layout of climbgen_t, read from
 * the emulated SRAM under #pragma pack(1), which is avr-gcc's layout: everything is aligned to
 * 1 byte there); see sim/emulate/build.py.
 *
 * The wheels are held still until the first climbgen_tick() has returned (the bridges are then
 * braked and the controller holds), as in the co-simulation, whose plant starts at rest with the
 * first tick.  From then on, every PWM period (Timer1 TOP + 1 cycles of the prescaled clock) the runner reads what the
 * L298N sees: per axis the compare register OCR1A/OCR1B and its COM1x1 bit (EN = OC1x), and
 * IN1/IN2 on PORTC.  It then integrates each wheel over the period, in `substeps` RK4 steps, as
 *     theta'' = cu * u - g - F(theta') - b theta'
 * (u = +-duty or 0, b = b_on while the bridge drives or brakes, b_off when EN is low; F: static,
 * Coulomb and Stribeck friction with a Karnopp stick phase; g: gravity, a constant load; the
 * same equations and constants as sim/plant.py, passed in PARAMS), and drives the encoder pins
 * D2..D5 with the A/B levels of every count the wheel passes, at the cycle it passes it.
 *
 * Evidence counted from the emulated CPU (symbols of the ELF):
 *   ticks          entries of the tick ISR (TIMER2_COMPA_vect)
 *   late           tick ISR entries while climbgen_tick() of the previous tick still ran
 *   lost           compare matches with no ISR entry (a gap of more than 1.5 periods)
 *   tick cycles    climbgen_tick() from entry to return, preempting ISRs included
 *   edges lost     counts the PCINT2 ISR could not follow: when it reads PIND (the instruction
 *                  `in r, PIND` in PCINT2_vect) and the axis moved n >= 2 counts since its
 *                  previous read, n - 1 edges were lost (the decoder sees an invalid transition
 *                  or a wrong direction).  A pair that cancels (one count and back, a reversal
 *                  at a count boundary) before the read leaves the count right: not lost.
 * -b: N extra encoder counts up on AXIS, SPACING cycles apart from CYCLE on (the lost-edge test).
 * -B: start like an Uno from its bootloader instead: the flash holds only BOOTLOADER.hex (the
 * application area erased), the reset vector is the boot section (BOOTRST), MCUSR says
 * "external reset", and USART0 is bridged to a pseudo-terminal whose path is written to
 * PTY_FILE; the CPU starts when the first byte arrives there (avrdude -c arduino -P <pty>).
 * The ELF then only gives the symbols; REPORT says whether the flash ended up equal to it.
 * TRACE gets one line per climbgen_tick() return (see emulate_trace_header below); REPORT the
 * counters as "key value" lines.  Exit status 0, 2 on bad PARAMS, 125 when the core crashed,
 * 126 on a usage or load error.
 */
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <avr_ioport.h>
#include <sim_io.h>
#include <parts/uart_pty.h>

#include "simavr_board.h"

#pragma pack(push, 1)
#include "climbgen.h"
#pragma pack(pop)

#define PROG "climbgen_emulate"
#define MAX_AXES 2
#define EDGE_QUEUE 4096U
/* ATmega328P data addresses (<avr/iom328p.h> + 0x20) */
#define ADDR_PORTC 0x28
#define ADDR_MCUSR 0x54
#define MCUSR_EXTRF 0x02U
#define BOOT_START 0x7E00U      /* optiboot: the 512-byte boot section (BOOTSZ = 11) */
#define ADDR_TCCR1A 0x80
#define ADDR_ICR1L 0x86
#define ADDR_OCR1AL 0x88
#define ADDR_OCR1BL 0x8A
#define COM1A1_BIT 7
#define COM1B1_BIT 5
#define IN_OPCODE_MASK 0xFE0FU
#define IN_PIND_OPCODE 0xB009U  /* in rd, 0x09 (PIND) */

/* the AVR port's wiring (ports/avr/avr_port.h), from PARAMS "pins" */
static int enc_pin_a[MAX_AXES];   /* PORTD bits */
static int enc_pin_b[MAX_AXES];
static int in1_bit[MAX_AXES];     /* PORTC bits */
static int in2_bit[MAX_AXES];
static int oc_b[MAX_AXES];        /* 0: OC1A, 1: OC1B */
static int pins_given[MAX_AXES];
static const uint8_t gray_a[4] = { 0, 1, 1, 0 };  /* forward: 00 10 11 01 (A leads B) */
static const uint8_t gray_b[4] = { 0, 0, 1, 1 };

typedef struct {
    /* constants, accelerations at the wheel (rad/s^2, 1/s, rad/s), from sim/plant.py */
    double cu, g, kin, dS, stat, ivs, cut, b_on, b_off, cnt_k;
    long cnt_off;
    int has_fric;
    /* state */
    double theta, w;
    int stuck;
    long count;            /* encoder count whose levels are on the pins */
    double u;              /* signed duty of the current PWM period */
    long read_count;       /* the count whose levels the PCINT ISR read last */
    uint64_t edges, edges_lost;
} axis_t;

typedef struct {
    uint64_t cycle;
    int axis;
    int d;                 /* +1: one count up, -1: one count down */
} edge_t;

static axis_t ax[MAX_AXES];
static int n_axes;
static double veps;
static unsigned substeps = 1U;
static edge_t queue[EDGE_QUEUE];
static unsigned q_head, q_len;
static avr_irq_t *pin_irq[8];
static avr_t *avr;

static int param_error(const char *key, const char *why)
{
    fprintf(stderr, PROG ": error: params %s: %s\n", key, why);
    return 2;
}

/* ------------------------------------------------------------------ the wheel */

typedef struct {
    double fs, b, sd, ivs, s;
} rhs_t;

static double accel(const rhs_t *r, double w)
{
    double x = r->s * w;
    return r->fs - r->b * w - r->sd * exp(-(x > 0.0 ? x : 0.0) * r->ivs);
}

static void rk4(double *theta, double *w, double h, const rhs_t *r)
{
    double w0 = *w;
    double k1 = accel(r, w0);
    double w2 = w0 + 0.5 * h * k1;
    double k2 = accel(r, w2);
    double w3 = w0 + 0.5 * h * k2;
    double k3 = accel(r, w3);
    double w4 = w0 + h * k3;
    double k4 = accel(r, w4);
    *theta += h / 6.0 * (w0 + 2.0 * w2 + 2.0 * w3 + w4);
    *w = w0 + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
}

/* Step length tau in (0, h] at which the RK4 step from (theta, w0) ends at w = 0 (Illinois
 * regula falsi, as Plant._crossing); *theta_t gets theta(tau). */
static double crossing(double theta, double w0, double w1, double h, const rhs_t *r,
                       double *theta_t)
{
    double a = 0.0, fa = r->s * w0, c = h, fc = r->s * w1, t = h, tol = 1e-13 * fa;
    int side = 0, i;
    double th = theta, wt = w0;

    if (fc == 0.0) {
        rk4(&th, &wt, h, r);
        *theta_t = th;
        return h;
    }
    for (i = 0; i < 60; ++i) {
        double ft;
        t = c - fc * (c - a) / (fc - fa);
        th = theta;
        wt = w0;
        rk4(&th, &wt, t, r);
        ft = r->s * wt;
        if (fabs(ft) <= tol) {
            break;
        }
        if (ft > 0.0) {
            a = t;
            fa = ft;
            if (side == -1) {
                fc *= 0.5;
            }
            side = -1;
        } else {
            c = t;
            fc = ft;
            if (side == 1) {
                fa *= 0.5;
            }
            side = 1;
        }
        if (c - a <= 1e-15 * h) {
            break;
        }
    }
    *theta_t = th;
    return t;
}

static long count_of(const axis_t *a, double theta)
{
    return a->cnt_off + (long)floor(theta * a->cnt_k);
}

/* Queue the edges of the counts passed between theta0 (at t0) and theta1 (at t1), s after the
 * substep start at cycle c0 (cycles per second: hz). */
static void queue_edges(int i, double theta0, double t0, double theta1, double t1, uint64_t c0,
                        double hz)
{
    axis_t *a = &ax[i];
    long c = count_of(a, theta0);
    long c1 = count_of(a, theta1);
    while (c != c1) {
        int d = c1 > c ? 1 : -1;
        double boundary = (double)((d > 0 ? c + 1 : c) - a->cnt_off) / a->cnt_k;
        double frac = (theta1 != theta0) ? (boundary - theta0) / (theta1 - theta0) : 1.0;
        double t = t0 + (frac < 0.0 ? 0.0 : frac > 1.0 ? 1.0 : frac) * (t1 - t0);
        edge_t e;
        unsigned k;
        c += d;
        e.cycle = c0 + (uint64_t)llround(t * hz);
        e.axis = i;
        e.d = d;
        if (q_len == EDGE_QUEUE) {
            fprintf(stderr, PROG ": edge queue full (the wheel passes > %u counts per PWM period)\n",
                    EDGE_QUEUE);
            exit(125);
        }
        /* insertion by time (both axes' edges of one period interleave) */
        k = q_len++;
        while (k > 0U && queue[(q_head + k - 1U) % EDGE_QUEUE].cycle > e.cycle) {
            queue[(q_head + k) % EDGE_QUEUE] = queue[(q_head + k - 1U) % EDGE_QUEUE];
            --k;
        }
        queue[(q_head + k) % EDGE_QUEUE] = e;
    }
}

/* One RK4 substep of length h (s) with the drive held: friction, stick/slip and zero crossings
 * as Plant._advance/_slow; the counts passed are queued as edges. */
static void wheel_substep(int i, double h, int on, uint64_t c0, double hz)
{
    axis_t *a = &ax[i];
    double fd = a->cu * a->u - a->g;
    double b = on ? a->b_on : a->b_off;
    double theta0 = a->theta, w = a->w, s, wn, th;
    int sticks = (-a->stat <= fd) && (fd <= a->stat);
    rhs_t r;

    if (a->stuck) {
        if (sticks) {
            return;
        }
        a->stuck = 0;
        s = fd > 0.0 ? 1.0 : -1.0;
        w = 0.0;
    } else if (a->has_fric && -veps <= w && w <= veps) {
        if (sticks) {
            a->stuck = 1;
            a->w = 0.0;
            return;
        }
        s = (w != 0.0) ? (w > 0.0 ? 1.0 : -1.0) : (fd > 0.0 ? 1.0 : -1.0);
    } else {
        s = w >= 0.0 ? 1.0 : -1.0;
    }
    r.fs = fd - s * a->kin;
    r.b = b;
    r.sd = s * a->dS;
    r.ivs = a->ivs;
    r.s = s;
    th = theta0;
    wn = w;
    rk4(&th, &wn, h, &r);
    if (s * wn <= 0.0 && w != 0.0) {
        double tc;
        double tau = crossing(theta0, w, wn, h, &r, &tc);
        queue_edges(i, theta0, 0.0, tc, tau, c0, hz);
        if (a->has_fric ? sticks : (fd == 0.0)) {
            a->theta = tc;
            a->w = 0.0;
            a->stuck = a->has_fric;
            return;
        }
        s = fd > 0.0 ? 1.0 : -1.0;
        r.fs = fd - s * a->kin;
        r.sd = s * a->dS;
        r.s = s;
        th = tc;
        wn = 0.0;
        if (h - tau > 0.0) {
            rk4(&th, &wn, h - tau, &r);
            if (s * wn < 0.0) {
                wn = 0.0;
            }
        }
        queue_edges(i, tc, tau, th, h, c0, hz);
    } else {
        queue_edges(i, theta0, 0.0, th, h, c0, hz);
        if (a->has_fric && s * wn < veps && sticks) {
            a->theta = th;
            a->w = 0.0;
            a->stuck = 1;
            return;
        }
    }
    a->theta = th;
    a->w = wn;
}

/* ------------------------------------------------------------------ pins */

static void set_levels(int i, long count, int raise)
{
    axis_t *a = &ax[i];
    unsigned g0 = (unsigned)(a->count & 3L), g1 = (unsigned)(count & 3L);
    avr_ioport_external_t ext;
    unsigned k;
    uint8_t value = 0, enc_mask = 0;

    a->count = count;
    /* keep the port's "external" input levels in step, so that a PORTD write (pull-ups) does
     * not override what the encoder drives */
    for (k = 0; k < (unsigned)n_axes; ++k) {
        unsigned g = (unsigned)(ax[k].count & 3L);
        value = (uint8_t)(value | (gray_a[g] << enc_pin_a[k]) | (gray_b[g] << enc_pin_b[k]));
        enc_mask = (uint8_t)(enc_mask | (1U << enc_pin_a[k]) | (1U << enc_pin_b[k]));
    }
    ext.name = 'D';
    ext.mask = enc_mask;
    ext.value = value;
    avr_ioctl(avr, AVR_IOCTL_IOPORT_SET_EXTERNAL('D'), &ext);
    if (raise) {
        if (gray_a[g0] != gray_a[g1]) {
            avr_raise_irq(pin_irq[enc_pin_a[i]], gray_a[g1]);
        }
        if (gray_b[g0] != gray_b[g1]) {
            avr_raise_irq(pin_irq[enc_pin_b[i]], gray_b[g1]);
        }
    }
}

static void apply_edge(const edge_t *e)
{
    ax[e->axis].edges++;
    set_levels(e->axis, ax[e->axis].count + e->d, 1);
}

static unsigned reg16(unsigned addr)
{
    return (unsigned)avr->data[addr] | ((unsigned)avr->data[addr + 1U] << 8);
}

/* The L298N inputs of axis i now: signed duty u (hardware duty of OC1x: set at BOTTOM, cleared
 * at the compare match: (c + 1) / (TOP + 1), constant high at c >= TOP); *on = EN high. */
static double bridge(int i, int *on)
{
    unsigned top = reg16(ADDR_ICR1L);
    unsigned c = reg16(oc_b[i] ? ADDR_OCR1BL : ADDR_OCR1AL);
    int com = (avr->data[ADDR_TCCR1A] >> (oc_b[i] ? COM1B1_BIT : COM1A1_BIT)) & 1;
    int in1 = (avr->data[ADDR_PORTC] >> in1_bit[i]) & 1;
    int in2 = (avr->data[ADDR_PORTC] >> in2_bit[i]) & 1;
    double duty;

    *on = com;
    if (!com) {
        return 0.0;
    }
    duty = (c >= top) ? 1.0 : (double)(c + 1U) / (double)(top + 1U);
    if (in1 == in2) {
        return 0.0;  /* brake: both terminals to the same rail */
    }
    return in1 ? duty : -duty;
}

/* ------------------------------------------------------------------ main */

static long need_symbol(const elf_firmware_t *fw, const char *name)
{
    long a = board_symbol(fw, name);
    if (a < 0) {
        fprintf(stderr, PROG ": %s has no symbol %s (not a climbgen AVR image?)\n", "ELF", name);
        exit(126);
    }
    return a;
}

static unsigned flash_word(const avr_t *a, unsigned byte_addr)
{
    return (unsigned)a->flash[byte_addr] | ((unsigned)a->flash[byte_addr + 1U] << 8);
}

/* -B: the flash holds only the bootloader, the CPU starts there after an "external reset",
 * USART0 is bridged to a pty (path into pty_path); returns once the first byte came in. */
/* Intel HEX into the flash: data (00), end (01), segment (02) and linear (04) base records;
 * start addresses (03, 05) do not matter here.  -1 on a malformed line or outside the flash. */
static int load_ihex(const char *path)
{
    FILE *f = fopen(path, "r");
    char line[600];
    unsigned long base = 0;
    int ok = 0;

    if (f == NULL) {
        return -1;
    }
    while (fgets(line, sizeof line, f) != NULL) {
        unsigned n, addr, type, k, b, sum;
        if (line[0] != ':' || sscanf(line + 1, "%2x%4x%2x", &n, &addr, &type) != 3 ||
            strlen(line) < 11U + 2U * n) {
            break;
        }
        sum = n + (addr >> 8) + (addr & 0xFFU) + type;
        for (k = 0; k <= n; ++k) {
            if (sscanf(line + 9 + 2 * k, "%2x", &b) != 1) {
                fclose(f);
                return -1;
            }
            sum += b;
            if (k < n && type == 0U) {
                if (base + addr + k > avr->flashend) {
                    fclose(f);
                    return -1;
                }
                avr->flash[base + addr + k] = (uint8_t)b;
            } else if (k < n && (type == 2U || type == 4U)) {
                base = (k == 0U) ? 0UL : base;
                base = (base << 8) | b;
            }
        }
        if ((sum & 0xFFU) != 0U) {
            break;                                      /* checksum */
        }
        if (type == 2U) {
            base <<= 4;
        } else if (type == 4U) {
            base <<= 16;
        } else if (type == 1U) {
            ok = 1;
            break;
        }
    }
    fclose(f);
    return ok ? 0 : -1;
}

static int start_from_bootloader(const char *boot_path, const char *pty_path, uart_pty_t *pty)
{
    FILE *f;
    char tmp[4096];
    unsigned waited = 0;

    memset(avr->flash, 0xFF, avr->flashend + 1U);      /* an erased chip */
    if (load_ihex(boot_path) != 0) {
        fprintf(stderr, PROG ": cannot load the bootloader %s (Intel HEX within the flash)\n",
                boot_path);
        return -1;
    }
    avr->reset_pc = BOOT_START;
    avr->pc = BOOT_START;
    avr->data[ADDR_MCUSR] = MCUSR_EXTRF;
    uart_pty_init(avr, pty);
    uart_pty_connect(pty, '0');
    snprintf(tmp, sizeof tmp, "%s.tmp", pty_path);
    f = fopen(tmp, "w");
    if (f == NULL || fprintf(f, "%s\n", pty->pty.slavename) < 0 || fclose(f) != 0 ||
        rename(tmp, pty_path) != 0) {
        perror(PROG ": write the pty file");
        return -1;
    }
    while (pty->pty.out.read == pty->pty.out.write) {   /* nothing came from the pty yet */
        usleep(10000);
        if (++waited > 12000U) {
            fprintf(stderr, PROG ": nothing arrived on %s in 120 s\n", pty->pty.slavename);
            return -1;
        }
    }
    return 0;
}

int main(int argc, char **argv)
{
    const char *params_path = NULL, *trace_path = NULL, *uart_path = NULL, *report_path = NULL;
    const char *burst = NULL, *boot_path = NULL, *pty_path = NULL;
    static uart_pty_t pty;
    FILE *pf, *tf, *uf = NULL, *rf;
    elf_firmware_t fw;
    char key[64];
    uint32_t hz = 16000000U;
    uint64_t max_cycles = 0, pwm_cycles = 0, tick_period = 0, rows_wanted = 0;
    int opt, i, state;
    long a_tick, a_isr_tick, a_isr_enc, pind_pc = -1;
    long a_overruns;
    int burst_axis = -1;
    uint64_t burst_at = 0, burst_n = 0, burst_spacing = 0, burst_done = 0;
    /* counters */
    uint64_t ticks = 0, late = 0, lost = 0, runs = 0, cyc_sum = 0, cyc_max = 0, last_isr = 0;
    uint64_t next_period = 0, tick_start = 0, enc_isr = 0, max_latency = 0;
    uint64_t app_base = 0;                       /* UINT64_MAX: still in the bootloader */
    uint64_t boot_max_cycles = 0, next_pace = 0;
    double wall0 = 0.0;
    unsigned tick_sp = 0, tick_ret = 0, cg_addr = 0;
    int in_tick = 0;
    uint64_t tick_isr_index = 0;
    double *theta_at_isr[MAX_AXES] = { NULL, NULL };
    size_t isr_cap = 0;

    while ((opt = getopt(argc, argv, "p:o:u:r:b:B:P:v")) != -1) {
        switch (opt) {
        case 'p': params_path = optarg; break;
        case 'o': trace_path = optarg; break;
        case 'u': uart_path = optarg; break;
        case 'r': report_path = optarg; break;
        case 'b': burst = optarg; break;
        case 'B': boot_path = optarg; break;
        case 'P': pty_path = optarg; break;
        case 'v': board_verbose(); break;
        default:
            fprintf(stderr, "usage: " PROG " -p PARAMS -o TRACE [-u UART_OUT] [-r REPORT] "
                    "[-b AXIS:CYCLE:N:SPACING] [-B BOOTLOADER.hex -P PTY_FILE] [-v] ELF\n");
            return 126;
        }
    }
    if (optind != argc - 1 || params_path == NULL || trace_path == NULL ||
        (boot_path == NULL) != (pty_path == NULL)) {
        fprintf(stderr, PROG ": need -p PARAMS, -o TRACE, exactly one firmware ELF, and -B with -P\n");
        return 126;
    }
    if (burst != NULL) {
        unsigned long long at, n, sp;
        if (sscanf(burst, "%d:%llu:%llu:%llu", &burst_axis, &at, &n, &sp) != 4 || sp == 0 ||
            burst_axis < 0 || burst_axis >= MAX_AXES) {
            fprintf(stderr, PROG ": -b %s: need AXIS:CYCLE:N:SPACING (SPACING > 0)\n", burst);
            return 126;
        }
        burst_at = at;
        burst_n = n;
        burst_spacing = sp;
    }

    /* PARAMS: "key values..." lines, written by sim/emulate/run.py */
    pf = fopen(params_path, "r");
    if (pf == NULL) {
        perror(PROG ": open params");
        return 126;
    }
    n_axes = 0;
    while (fscanf(pf, "%63s", key) == 1) {
        if (strcmp(key, "hz") == 0) {
            if (fscanf(pf, "%" SCNu32, &hz) != 1 || hz == 0) return param_error(key, "need Hz > 0");
        } else if (strcmp(key, "max_cycles") == 0) {
            if (fscanf(pf, "%" SCNu64, &max_cycles) != 1) return param_error(key, "need cycles");
        } else if (strcmp(key, "rows") == 0) {
            if (fscanf(pf, "%" SCNu64, &rows_wanted) != 1) return param_error(key, "need a count");
        } else if (strcmp(key, "pwm_cycles") == 0) {
            if (fscanf(pf, "%" SCNu64, &pwm_cycles) != 1 || pwm_cycles == 0)
                return param_error(key, "need cycles > 0");
        } else if (strcmp(key, "tick_cycles") == 0) {
            if (fscanf(pf, "%" SCNu64, &tick_period) != 1 || tick_period == 0)
                return param_error(key, "need cycles > 0");
        } else if (strcmp(key, "substeps") == 0) {
            if (fscanf(pf, "%u", &substeps) != 1 || substeps == 0)
                return param_error(key, "need a count > 0");
        } else if (strcmp(key, "stick_velocity") == 0) {
            if (fscanf(pf, "%lf", &veps) != 1 || !(veps >= 0.0))
                return param_error(key, "need rad/s >= 0");
        } else if (strcmp(key, "pins") == 0) {
            int k;
            char oc;
            if (fscanf(pf, "%d", &k) != 1 || k < 0 || k >= MAX_AXES ||
                fscanf(pf, "%d %d %d %d %c", &enc_pin_a[k], &enc_pin_b[k], &in1_bit[k],
                       &in2_bit[k], &oc) != 5 || (oc != 'A' && oc != 'B'))
                return param_error(key, "need AXIS ENC_A ENC_B IN1 IN2 A|B");
            if (enc_pin_a[k] < 0 || enc_pin_a[k] > 7 || enc_pin_b[k] < 0 || enc_pin_b[k] > 7 ||
                in1_bit[k] < 0 || in1_bit[k] > 7 || in2_bit[k] < 0 || in2_bit[k] > 7)
                return param_error(key, "pin bits must be 0..7");
            oc_b[k] = oc == 'B';
            pins_given[k] = 1;
        } else if (strcmp(key, "axis") == 0) {
            axis_t *a;
            if (n_axes == MAX_AXES) return param_error(key, "at most 2 axes on the AVR port");
            a = &ax[n_axes++];
            memset(a, 0, sizeof *a);
            if (fscanf(pf, "%lf %lf %lf %lf %lf %lf %lf %lf %lf %lf %ld", &a->cu, &a->g, &a->kin,
                       &a->dS, &a->stat, &a->ivs, &a->cut, &a->b_on, &a->b_off, &a->cnt_k,
                       &a->cnt_off) != 11)
                return param_error(key, "need cu g kin dS stat ivs cut b_on b_off cnt_k cnt_off");
            a->has_fric = a->stat > 0.0 || a->kin > 0.0 || a->dS != 0.0;
        } else {
            return param_error(key, "unknown key");
        }
    }
    fclose(pf);
    if (n_axes != CLIMBGEN_NUM_AXES) return param_error("axis", "count differs from climbgen.h");
    for (i = 0; i < n_axes; ++i) {
        if (!pins_given[i]) return param_error("pins", "missing for an axis");
    }
    if (burst_axis >= n_axes) {
        fprintf(stderr, PROG ": -b: axis %d out of range\n", burst_axis);
        return 126;
    }
    if (pwm_cycles == 0 || tick_period == 0 || max_cycles == 0)
        return param_error("pwm_cycles/tick_cycles/max_cycles", "required");

    avr = board_open(PROG, argv[optind], hz, &fw);
    if (avr == NULL) {
        return 126;
    }
    if (uart_path != NULL) {
        uf = fopen(uart_path, "wb");
        if (uf == NULL) {
            perror(PROG ": open uart output");
            return 126;
        }
        board_uart_to(avr, uf);
    }
    a_tick = need_symbol(&fw, "climbgen_tick");
    a_isr_tick = need_symbol(&fw, "__vector_7");   /* TIMER2_COMPA_vect */
    a_isr_enc = need_symbol(&fw, "__vector_5");    /* PCINT2_vect */
    a_overruns = board_symbol(&fw, "avr_overruns");
    for (i = 0; i < 64; ++i) {
        if ((flash_word(avr, (unsigned)a_isr_enc + 2U * (unsigned)i) & IN_OPCODE_MASK) == IN_PIND_OPCODE) {
            pind_pc = a_isr_enc + 2L * i;
            break;
        }
    }
    if (pind_pc < 0) {
        fprintf(stderr, PROG ": PCINT2_vect does not read PIND with `in`: cannot tell read edges\n");
        return 126;
    }
    if (boot_path != NULL) {
        if (start_from_bootloader(boot_path, pty_path, &pty) != 0) {
            return 126;
        }
        app_base = UINT64_MAX;
        boot_max_cycles = (uint64_t)hz * 600U;  /* 10 emulated minutes to be programmed */
        {
            struct timespec ts;
            clock_gettime(CLOCK_MONOTONIC, &ts);
            wall0 = (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec - (double)avr->cycle / hz;
        }
    }
    for (i = 0; i < 8; ++i) {
        pin_irq[i] = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), i);
    }
    for (i = 0; i < n_axes; ++i) {
        long c0 = count_of(&ax[i], 0.0);
        ax[i].count = c0;
        ax[i].read_count = c0;
        set_levels(i, c0, 0);
        avr_raise_irq(pin_irq[enc_pin_a[i]], gray_a[c0 & 3L]);
        avr_raise_irq(pin_irq[enc_pin_b[i]], gray_b[c0 & 3L]);
    }

    tf = fopen(trace_path, "w");
    if (tf == NULL) {
        perror(PROG ": open trace");
        return 126;
    }
    /* emulate_trace_header */
    fprintf(tf, "tick isr cycle");
    for (i = 0; i < n_axes; ++i) {
        fprintf(tf, " pos%d ref%d des%d cmd%d fault%d encerr%d u%d", i, i, i, i, i, i, i);
    }
    fprintf(tf, "\n");

    do {
        avr_flashaddr_t pc = avr->pc;
        uint64_t now = avr->cycle;

        /* the plant: one PWM period at a time, with the bridge state at its start */
        while (now >= next_period) {
            unsigned k;
            for (i = 0; i < n_axes && runs > 0; ++i) {
                int on;
                ax[i].u = bridge(i, &on);
                for (k = 0; k < substeps; ++k) {
                    uint64_t c0 = next_period + (pwm_cycles * k) / substeps;
                    wheel_substep(i, (double)pwm_cycles / substeps / hz, on, c0, (double)hz);
                }
            }
            next_period += pwm_cycles;
        }
        while (burst_done < burst_n && now >= burst_at + burst_done * burst_spacing) {
            edge_t e = { now, burst_axis, 1 };
            apply_edge(&e);               /* extra counts on top of the wheel's */
            burst_done++;
        }
        while (q_len > 0U && queue[q_head].cycle <= now) {
            edge_t e = queue[q_head];
            q_head = (q_head + 1U) % EDGE_QUEUE;
            q_len--;
            apply_edge(&e);
        }

        if (pc == (avr_flashaddr_t)a_isr_tick) {
            if (ticks > 0 && now - last_isr > tick_period + tick_period / 2U) {
                lost += (now - last_isr + tick_period / 2U) / tick_period - 1U;
            }
            if (in_tick) {
                late++;
            }
            last_isr = now;
            if (ticks >= isr_cap) {
                isr_cap = isr_cap ? 2 * isr_cap : 16384;
                for (i = 0; i < n_axes; ++i) {
                    theta_at_isr[i] = realloc(theta_at_isr[i], isr_cap * sizeof(double));
                    if (theta_at_isr[i] == NULL) {
                        fprintf(stderr, PROG ": out of memory\n");
                        return 126;
                    }
                }
            }
            for (i = 0; i < n_axes; ++i) {
                theta_at_isr[i][ticks] = ax[i].theta;
            }
            ticks++;
        } else if (pc == (avr_flashaddr_t)pind_pc) {
            enc_isr++;
            for (i = 0; i < n_axes; ++i) {
                /* the decoder follows one count per read: more were lost (both lines changed:
                 * an invalid transition; three: a count the wrong way) */
                long d = labs(ax[i].count - ax[i].read_count);
                if (d >= 2) {
                    ax[i].edges_lost += (uint64_t)(d - 1);
                }
                ax[i].read_count = ax[i].count;
            }
        } else if (pc == (avr_flashaddr_t)a_tick && !in_tick) {
            in_tick = 1;
            tick_start = now;
            tick_sp = board_sp(avr);
            /* the call pushed the return address (words), low byte first: high at SP + 1 */
            tick_ret = 2U * (((unsigned)avr->data[tick_sp + 1U] << 8) | avr->data[tick_sp + 2U]);
            cg_addr = (unsigned)avr->data[24] | ((unsigned)avr->data[25] << 8);
            tick_isr_index = ticks;       /* tick ISR entries so far: the next one ends this period */
            if (ticks > 0 && now - last_isr > max_latency) {
                max_latency = now - last_isr;
            }
        }

        state = avr_run(avr);

        /* returned: back at the return address with the stack as before the call (SP is
         * written byte by byte in epilogues, so SP alone does not tell) */
        if (in_tick && avr->pc == tick_ret && board_sp(avr) == tick_sp + 2U) {
            climbgen_t cg;
            uint64_t d = avr->cycle - tick_start;
            in_tick = 0;
            runs++;
            cyc_sum += d;
            if (d > cyc_max) {
                cyc_max = d;
            }
            if ((size_t)cg_addr + sizeof cg > (size_t)avr->ramend + 1U) {
                fprintf(stderr, PROG ": climbgen_tick() argument %#x is not in SRAM\n", cg_addr);
                return 125;
            }
            memcpy(&cg, &avr->data[cg_addr], sizeof cg);
            if (cg.ticks != (uint32_t)runs) {
                fprintf(stderr, PROG ": climbgen_t.ticks = %" PRIu32 " after %" PRIu64 " ticks: "
                        "the layout of climbgen_t differs from climbgen.h\n", cg.ticks, runs);
                return 125;
            }
            fprintf(tf, "%" PRIu64 " %" PRIu64 " %" PRIu64, runs, tick_isr_index, tick_start);
            for (i = 0; i < n_axes; ++i) {
                const climbgen_axis_t *c = &cg.axis[i];
                int on;
                double u = bridge(i, &on);
                fprintf(tf, " %" PRId32 " %" PRId32 " %" PRId32 " %d %u %u %.9g", c->pos, c->ref_q4,
                        c->desired_q4, (int)c->cmd_q14, (unsigned)c->fault.code,
                        (unsigned)c->enc_errors, u);
            }
            fprintf(tf, "\n");
        }
        /* done once the period of the last row has ended (its closing tick ISR entry) */
        if (rows_wanted != 0 && runs >= rows_wanted && ticks > tick_isr_index) {
            break;
        }
        /* in the bootloader, never faster than the real chip: avrdude's pauses and optiboot's
         * 1 s watchdog then relate as on a real Uno */
        if (app_base == UINT64_MAX && avr->cycle >= next_pace) {
            struct timespec ts;
            double ahead;
            clock_gettime(CLOCK_MONOTONIC, &ts);
            ahead = (double)avr->cycle / hz - ((double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec - wall0);
            if (ahead > 0.0) {
                usleep((useconds_t)(ahead * 1e6));
            }
            next_pace += hz / 1000U;
        }
        /* from the bootloader: the budget starts when the application does (reset vector) */
        if (boot_path != NULL && app_base == UINT64_MAX && avr->pc == 0U) {
            app_base = avr->cycle;
        }
    } while (state != cpu_Done && state != cpu_Crashed &&
             (app_base == UINT64_MAX ? avr->cycle < boot_max_cycles
                                     : avr->cycle - app_base < max_cycles));

    fclose(tf);
    if (uf != NULL) {
        fclose(uf);
    }
    if (state == cpu_Crashed) {
        fprintf(stderr, PROG ": core crashed at cycle %" PRIu64 "\n", (uint64_t)avr->cycle);
        return 125;
    }
    {
        /* the plant angle at every tick ISR entry, for the trace's "period" column */
        char path[4096];
        FILE *af;
        uint64_t k;
        snprintf(path, sizeof path, "%s.theta", trace_path);
        af = fopen(path, "w");
        if (af == NULL) {
            perror(PROG ": open theta output");
            return 126;
        }
        for (k = 0; k < ticks; ++k) {
            for (i = 0; i < n_axes; ++i) {
                fprintf(af, i ? " %.17g" : "%.17g", theta_at_isr[i][k]);
            }
            fprintf(af, "\n");
        }
        fclose(af);
    }
    rf = report_path ? fopen(report_path, "w") : stdout;
    if (rf == NULL) {
        perror(PROG ": open report");
        return 126;
    }
    fprintf(rf, "cycles %" PRIu64 "\n", (uint64_t)avr->cycle);
    fprintf(rf, "ticks %" PRIu64 "\nticks_run %" PRIu64 "\nticks_late %" PRIu64 "\nticks_lost %"
            PRIu64 "\n", ticks, runs, late, lost);
    fprintf(rf, "tick_cycles_max %" PRIu64 "\ntick_cycles_mean %.1f\ntick_latency_max %" PRIu64
            "\n", cyc_max, runs ? (double)cyc_sum / (double)runs : 0.0, max_latency);
    fprintf(rf, "encoder_isr_reads %" PRIu64 "\n", enc_isr);
    for (i = 0; i < n_axes; ++i) {
        fprintf(rf, "edges%d %" PRIu64 "\nedges_lost%d %" PRIu64 "\n", i, ax[i].edges, i,
                ax[i].edges_lost);
    }
    if (boot_path != NULL) {
        /* what the bootloader wrote, against the image the ELF holds */
        fprintf(rf, "flash_matches_elf %d\n", fw.flashsize > 0U &&
                memcmp(avr->flash + fw.flashbase, fw.flash, fw.flashsize) == 0);
        fprintf(rf, "app_started %d\n", runs > 0U);
    }
    if (a_overruns >= 0) {
        fprintf(rf, "firmware_overruns %u\n", reg16((unsigned)a_overruns));
    }
    if (rf != stdout) {
        fclose(rf);
    }
    return 0;
}
