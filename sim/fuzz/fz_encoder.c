/*
 * Fuzz harness of the encoder module: the 4x ISR decoder (enc_isr_feed) and the 16-bit counter
 * extension (enc_update), each against an independent reference model.  Built with
 * -DFZ_LIBFUZZER it is a libFuzzer target; fz_random.c calls fz_encoder_input().
 *
 * Reference decoder: the phase of the levels along the forward sequence 00 -> 10 -> 11 -> 01
 * (A leads B) is 0, 1, 2, 3; a phase step of +1 counts up, -1 counts down, 2 (both channels
 * changed) is an error (saturating at 65535), 0 nothing.  Reference extension: a 64-bit position
 * that adds the signed 16-bit counter step (negated with invert); enc_update() must return it
 * modulo 2^32.
 *
 * Operations (opcode = byte % 8; missing bytes read as 0):
 *   0 edges       n = 1 + byte % 64 bytes; byte & 0x0F is A, byte & 0xF0 is B (nonzero = high)
 *   1 update      enc_update() with the decoder's count (ISR mode)
 *   2 raw update  enc_update() with any u16 (counter mode; any step, including -32768)
 *   3 init        enc_init(raw u16, pos i32)
 *   4 quad init   enc_quad_init(levels)
 *   5 invert      toggle the configuration's invert flag
 *   6 bad burst   (1 + byte % 80) * 1024 invalid transitions (errors saturate at 65535)
 *   7 walk        i16 counts of valid forward/backward edges, then an update
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include "encoder.h"
#include "fz_reader.h"

typedef struct {
    uint16_t count;
    uint16_t errors;
    unsigned phase;
    int64_t pos;          /* reference position, not reduced */
    uint16_t last_raw;
} fz_enc_model_t;

static unsigned fz_phase(uint8_t a, uint8_t b)
{
    static const unsigned phase_of[4] = {0U, 3U, 1U, 2U};   /* index (A << 1) | B */
    return phase_of[((a != 0U) ? 2U : 0U) | ((b != 0U) ? 1U : 0U)];
}

static void fz_enc_fail(const char *what, long long got, long long want)
{
    fprintf(stderr, "fz: VIOLATION in encoder: %s = %lld (expected %lld)\n", what, got, want);
    abort();
}

static void fz_feed(volatile enc_quad_t *q, fz_enc_model_t *m, uint8_t a, uint8_t b)
{
    unsigned ph = fz_phase(a, b);
    unsigned step = (ph - m->phase) & 3U;
    enc_isr_feed(q, a, b);
    if (step == 1U) {
        m->count = (uint16_t)(m->count + 1U);
    } else if (step == 3U) {
        m->count = (uint16_t)(m->count - 1U);
    } else if (step == 2U && m->errors != 0xFFFFU) {
        m->errors++;
    }
    m->phase = ph;
    if (q->count != m->count) {
        fz_enc_fail("decoder count", q->count, m->count);
    }
    if (q->errors != m->errors) {
        fz_enc_fail("decoder errors", q->errors, m->errors);
    }
}

static int64_t fz_enc_wrap32(int64_t x)
{
    uint32_t u = (uint32_t)(uint64_t)x;
    return u >= UINT32_C(0x80000000) ? (int64_t)u - (INT64_C(1) << 32) : (int64_t)u;
}

static void fz_update(const enc_cfg_t *cfg, enc_state_t *st, fz_enc_model_t *m, uint16_t raw)
{
    /* the counter step (negated with invert) modulo 2^16, read as -32768 .. 32767 */
    uint16_t step16 = (uint16_t)(raw - m->last_raw);
    int32_t got = enc_update(cfg, st, raw);
    if (cfg->invert != 0U) {
        step16 = (uint16_t)(0U - step16);
    }
    m->pos += (int16_t)step16;
    m->last_raw = raw;
    if ((int64_t)got != fz_enc_wrap32(m->pos)) {
        fz_enc_fail("extended position", got, (long long)fz_enc_wrap32(m->pos));
    }
    if (enc_position(st) != got) {
        fz_enc_fail("enc_position", enc_position(st), got);
    }
}

/* Run one program from scratch; returns the number of decoder edges fed. */
uint64_t fz_encoder_input(const uint8_t *data, size_t size);
uint64_t fz_encoder_input(const uint8_t *data, size_t size)
{
    fz_reader_t r = {data, size, 0};
    volatile enc_quad_t q;
    enc_state_t st;
    enc_cfg_t cfg = {1200, 0U};
    fz_enc_model_t m = {0U, 0U, 0U, 0, 0U};
    uint64_t edges = 0;
    unsigned n, k;

    enc_quad_init(&q, 0U, 0U);
    enc_init(&st, 0U, 0);
    while (r.pos < r.size) {
        uint8_t op = (uint8_t)(fz_u8(&r) % 8U);
        switch (op) {
        case 0:
            n = 1U + fz_u8(&r) % 64U;
            for (k = 0; k < n; k++) {
                uint8_t lv = fz_u8(&r);
                fz_feed(&q, &m, (uint8_t)(lv & 0x0FU), (uint8_t)(lv & 0xF0U));
                edges++;
            }
            break;
        case 1:
            fz_update(&cfg, &st, &m, q.count);
            break;
        case 2:
            fz_update(&cfg, &st, &m, fz_u16(&r));
            break;
        case 3: {
            uint16_t raw = fz_u16(&r);
            int32_t pos = (int32_t)((uint32_t)fz_u16(&r) | ((uint32_t)fz_u16(&r) << 16));
            enc_init(&st, raw, pos);
            m.pos = pos;
            m.last_raw = raw;
            if (enc_position(&st) != pos) {
                fz_enc_fail("enc_position after enc_init", enc_position(&st), pos);
            }
            break;
        }
        case 4: {
            uint8_t lv = fz_u8(&r);
            enc_quad_init(&q, (uint8_t)(lv & 1U), (uint8_t)(lv & 2U));
            m.count = 0U;
            m.errors = 0U;
            m.phase = fz_phase((uint8_t)(lv & 1U), (uint8_t)(lv & 2U));
            if (q.count != 0U || q.errors != 0U) {
                fz_enc_fail("enc_quad_init", q.count, 0);
            }
            break;
        }
        case 5:
            cfg.invert = (uint8_t)(cfg.invert == 0U);
            break;
        case 6:
            n = (1U + fz_u8(&r) % 80U) * 1024U;
            for (k = 0; k < n; k++) {
                unsigned ph = (m.phase + 2U) & 3U;                 /* the opposite levels */
                static const uint8_t a_of[4] = {0U, 1U, 1U, 0U};
                static const uint8_t b_of[4] = {0U, 0U, 1U, 1U};
                fz_feed(&q, &m, a_of[ph], b_of[ph]);
            }
            edges += n;
            break;
        default: {
            int16_t walk = (int16_t)fz_u16(&r);
            unsigned steps = (unsigned)(walk < 0 ? -(int32_t)walk : walk) % 4096U;
            static const uint8_t a_of[4] = {0U, 1U, 1U, 0U};
            static const uint8_t b_of[4] = {0U, 0U, 1U, 1U};
            for (k = 0; k < steps; k++) {
                unsigned ph = (m.phase + (walk < 0 ? 3U : 1U)) & 3U;
                fz_feed(&q, &m, a_of[ph], b_of[ph]);
            }
            edges += steps;
            fz_update(&cfg, &st, &m, q.count);
            break;
        }
        }
    }
    return edges;
}

#ifdef FZ_LIBFUZZER
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    (void)fz_encoder_input(data, size);
    return 0;
}
#endif
