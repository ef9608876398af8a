/*
 * PIL runner: replay the back-to-back vector through the unit under test and stream every
 * output to the host as text, one line per step (hand-written test support; see pil.h).
 *
 * Output lines (tag lines: lower-case hex, 32-bit two's complement, 8 digits):
 *   Z <state bytes>               once, first
 *   C <case id>                   at every CASE
 *   <out[0]> <out[1]> ...         after every step, PIL_NOUT fields, each signed lower-case hex
 *                                 without leading zeros ("0", "3f", "-4000"), or "." when it
 *                                 equals the same field of the previous line, if that line was
 *                                 a step line too
 *   R <n>                         the previous step line n more times (idle costs one line)
 *                                 With PIL_UNBUFFERED (the ATmega328P: no RAM for the previous
 *                                 line's PIL_NOUT words) there is neither "." nor "R": every
 *                                 step line is printed in full.
 *   E <value>                     after every event
 *   H <fnv1a32>                   last: FNV-1a over every output and event value (LSB first)
 *   ! <byte offset>               bad vector (then exit status PIL_EXIT_BAD_VECTOR/_EVENT)
 * With PIL_QUIET (cost builds) only the Z and H lines are printed, so that the instruction
 * trace is not dominated by text formatting; H still proves the run computed the same numbers.
 */
#include "pil.h"

#include <stdlib.h>

static uint32_t pil_pos;
static uint32_t pil_hash = UINT32_C(2166136261);
#ifndef PIL_UNBUFFERED
static char pil_line[10U * (PIL_NOUT + 1U) + 2U];
#endif
static uint16_t pil_len;   /* characters of the current line so far */
#if !defined PIL_QUIET && !defined PIL_UNBUFFERED
#define PIL_KEEP_PREV 1     /* the previous step line is kept for "." and "R n" */
static int32_t pil_prev[PIL_NOUT];
static uint8_t pil_have_prev;
static uint32_t pil_repeat;
#endif

#ifdef PIL_UNBUFFERED
/* Small-RAM targets (the ATmega328P): every character goes straight to the port. */
static void pil_flush(void)
{
    const char nl = '\n';
    pil_port_write(&nl, 1U);
    pil_len = 0U;
}
#else
static void pil_flush(void)
{
    pil_line[pil_len++] = '\n';
    pil_port_write(pil_line, pil_len);
    pil_len = 0U;
}
#endif

static void pil_put_char(char c)
{
#ifdef PIL_UNBUFFERED
    pil_port_write(&c, 1U);
    pil_len++;
#else
    pil_line[pil_len++] = c;
#endif
}

/* one lower-case hex digit (no table: it would take RAM on the ATmega328P) */
static char pil_digit(uint32_t d)
{
    return (char)(d < 10U ? (uint32_t)'0' + d : (uint32_t)'a' + (d - 10U));
}

static void pil_put_hex(uint32_t v)
{
    uint8_t shift = 32U;
    if (pil_len != 0U) {
        pil_put_char(' ');
    }
    do {
        shift = (uint8_t)(shift - 4U);
        pil_put_char(pil_digit((v >> shift) & 0xFU));
    } while (shift != 0U);
}

#ifdef PIL_KEEP_PREV
/* Emit the pending "R n" line of repeated step lines, if any. */
static void pil_end_run(void)
{
    if (pil_repeat != 0U) {
        pil_put_char('R');
        pil_put_hex(pil_repeat);
        pil_flush();
        pil_repeat = 0U;
    }
}
#endif

#ifndef PIL_QUIET
/* One step field: signed hex without leading zeros (the magnitude in unsigned arithmetic, so
 * INT32_MIN is fine), after a separating space. */
static void pil_put_num(int32_t value)
{
    char buf[8];
    uint8_t n = 0U;
    uint32_t mag = (uint32_t)value;
    if (pil_len != 0U) {
        pil_put_char(' ');
    }
    if (value < 0) {
        pil_put_char('-');
        mag = 0U - mag;
    }
    do {
        buf[n++] = pil_digit(mag & 0xFU);
        mag >>= 4;
    } while (mag != 0U);
    while (n != 0U) {
        pil_put_char(buf[--n]);
    }
}
#endif

/* A one-field line "<tag> <hex>"; ends a run of repeated step lines first. */
static void pil_tag_line(char tag, uint32_t v)
{
#ifdef PIL_KEEP_PREV
    pil_end_run();
    pil_have_prev = 0U;
#endif
    pil_put_char(tag);
    pil_put_hex(v);
    pil_flush();
}

static void pil_mix(int32_t value)
{
    uint32_t v = (uint32_t)value;
    uint8_t k;
    for (k = 0U; k < 4U; ++k) {
        pil_hash ^= v & 0xFFU;
        pil_hash *= UINT32_C(16777619);
        v >>= 8;
    }
}

static void pil_fail(int status)
{
    pil_tag_line('!', pil_pos);
    exit(status);
}

static uint8_t pil_byte(void)
{
    if (pil_pos >= pil_vector_size) {
        pil_fail(PIL_EXIT_BAD_VECTOR);
    }
    return pil_port_vector_byte(pil_pos++);
}

static uint32_t pil_uvar(void)
{
    uint32_t v = 0U;
    uint8_t shift = 0U;
    uint8_t b;
    do {
        if (shift > 28U) {
            pil_fail(PIL_EXIT_BAD_VECTOR);
        }
        b = pil_byte();
        v |= (uint32_t)(b & 0x7FU) << shift;
        shift = (uint8_t)(shift + 7U);
    } while ((b & 0x80U) != 0U);
    return v;
}

/* zigzag 0, 1, 2, 3, ... -> 0, -1, 1, -2, ..., as the 32-bit two's complement pattern */
static uint32_t pil_svar(void)
{
    uint32_t z = pil_uvar();
    return (z >> 1) ^ (0U - (z & 1U));
}

/* the int32 whose two's complement pattern is v (no implementation-defined conversion) */
static int32_t pil_int32(uint32_t v)
{
    return v <= UINT32_C(0x7FFFFFFF) ? (int32_t)v : -(int32_t)(~v) - 1;
}

static void pil_report(const int32_t *out)
{
#if defined PIL_QUIET
    (void)out;
#elif !defined PIL_KEEP_PREV
    uint8_t k;
    for (k = 0U; k < PIL_NOUT; ++k) {
        pil_put_num(out[k]);
    }
    pil_flush();
#else
    uint8_t k;
    uint8_t same = pil_have_prev;
    for (k = 0U; k < PIL_NOUT && same != 0U; ++k) {
        same = (uint8_t)(out[k] == pil_prev[k]);
    }
    if (same != 0U) {
        ++pil_repeat;
        return;
    }
    pil_end_run();
    for (k = 0U; k < PIL_NOUT; ++k) {
        if (pil_have_prev != 0U && out[k] == pil_prev[k]) {
            if (pil_len != 0U) {
                pil_put_char(' ');
            }
            pil_put_char('.');
        } else {
            pil_put_num(out[k]);
        }
        pil_prev[k] = out[k];
    }
    pil_flush();
    pil_have_prev = 1U;
#endif
}

static void pil_step(int32_t *in, const uint32_t *delta)
{
    int32_t out[PIL_NOUT];
    uint8_t k;
    for (k = 0U; k < PIL_NIN; ++k) {
        in[k] = pil_int32((uint32_t)in[k] + delta[k]);
    }
    pil_uut_step(in, out);
    for (k = 0U; k < PIL_NOUT; ++k) {
        pil_mix(out[k]);
    }
    pil_report(out);
}

static void pil_event(void)
{
    int32_t args[PIL_MAX_ARGS];
    uint8_t kind = pil_byte();
    uint8_t n = pil_byte();
    uint8_t ok = 1U;
    uint8_t k;
    int32_t ret;
    if (n > PIL_MAX_ARGS) {
        pil_fail(PIL_EXIT_BAD_VECTOR);
    }
    for (k = 0U; k < n; ++k) {
        args[k] = pil_int32(pil_svar());
    }
    ret = pil_uut_event(kind, n, args, &ok);
    if (ok == 0U) {
        pil_fail(PIL_EXIT_BAD_EVENT);
    }
    pil_mix(ret);
#ifndef PIL_QUIET
    pil_tag_line('E', (uint32_t)ret);
#endif
}

int main(void)
{
    int32_t in[PIL_NIN];
    uint32_t delta[PIL_NIN];
    uint8_t k;
    uint8_t op;

    pil_port_init();
    pil_tag_line('Z', pil_uut_state_bytes());
    for (;;) {
        op = pil_byte();
        if (op == PIL_OP_END) {
            break;
        }
        if (op == PIL_OP_CASE) {
            uint32_t id = pil_uvar();
            for (k = 0U; k < PIL_NIN; ++k) {
                in[k] = 0;
                delta[k] = 0U;
            }
#ifndef PIL_QUIET
            pil_tag_line('C', id);
#else
            (void)id;
#endif
        } else if (op == PIL_OP_STEP) {
            for (k = 0U; k < PIL_NIN; ++k) {
                delta[k] = pil_svar();
            }
            pil_step(in, delta);
        } else if (op == PIL_OP_REPEAT) {
            uint32_t n = pil_uvar();
            while (n-- != 0U) {
                pil_step(in, delta);
            }
        } else if (op == PIL_OP_EVENT) {
            pil_event();
        } else {
            pil_fail(PIL_EXIT_BAD_VECTOR);
        }
    }
    pil_tag_line('H', pil_hash);
    return PIL_EXIT_OK;
}
