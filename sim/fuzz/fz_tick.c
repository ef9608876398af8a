/*
 * Fuzz harness of the control tick: a byte string is read as a program of operations on the
 * host port (encoder counters, ISR edges, moves, ticks) and every tick is checked by
 * fz_check.h.  Built with -DFZ_LIBFUZZER it is a libFuzzer target; fz_random.c calls
 * fz_tick_input() with random byte strings.
 *
 * Operations (opcode = byte % 8; missing bytes read as 0):
 *   0 tick n          n = 1 + byte ticks, counters unchanged; also queries every getter with
 *                     an axis index that may be out of range
 * Faults latch (stall, runaway, tracking, ...) and stay until an operation 6 clears them.
 *   1 set counter     axis, u16: the 16-bit counter jumps to any value, then one tick
 *   2 nudge           axis, i8: counter += i8, then one tick
 *   3 move            axis (may be out of range), flags, i32 target or delta, u16/u32
 *                     duration, u16 dwell: climbgen_move() (accepted or rejected)
 *   4 ISR edges       axis, n = 1 + byte % 32, n bytes of levels (bit 0 = A, bit 1 = B)
 *   5 constant speed  axis, i16 counts per tick, n = 1 + byte ticks (speeds up to 2^15 - 1)
 *   6 re-init/clear   byte bit 0: climbgen_init() with the current counters (positions restart
 *                     at 0); else climbgen_fault_clear() of axis byte >> 1 (may be out of range)
 *   7 decoder init    axis, levels: enc_quad_init()
 * At most FZ_MAX_TICKS ticks per input, so one input runs in well under a millisecond.
 */
#include "fz_check.h"
#include "fz_reader.h"

#ifndef FZ_MAX_TICKS
#define FZ_MAX_TICKS 20000U
#endif

static fz_world_t fz_tick_world;

/* Run one program from scratch (a fresh world); returns the number of ticks run. */
uint64_t fz_tick_input(const uint8_t *data, size_t size, double bound_scale);
uint64_t fz_tick_input(const uint8_t *data, size_t size, double bound_scale)
{
    fz_world_t *w = &fz_tick_world;
    fz_reader_t r = {data, size, 0};
    int32_t last_target[CLIMBGEN_NUM_AXES] = {0};
    unsigned nax = (unsigned)CLIMBGEN_NUM_AXES;

    fz_new_world(w);
    w->bound_scale = bound_scale;
    while (r.pos < r.size && w->ticks_total < FZ_MAX_TICKS) {
        uint8_t op = (uint8_t)(fz_u8(&r) % 8U);
        uint8_t axis;
        unsigned n, k;
        switch (op) {
        case 0:
            n = 1U + fz_u8(&r);
            for (k = 0; k < n; k++) {
                fz_tick(w);
            }
            axis = fz_u8(&r);
            (void)climbgen_idle(&w->cg, axis);
            (void)climbgen_position(&w->cg, axis);
            (void)climbgen_reference_q4(&w->cg, axis);
            (void)climbgen_desired_q4(&w->cg, axis);
            (void)climbgen_command_q14(&w->cg, axis);
            (void)climbgen_fault(&w->cg, axis);
            break;
        case 1:
            axis = (uint8_t)(fz_u8(&r) % nax);
            host_set_counter(axis, fz_u16(&r));
            fz_tick(w);
            break;
        case 2:
            axis = (uint8_t)(fz_u8(&r) % nax);
            host_set_counter(axis, (uint16_t)(host_counter(axis) + (uint16_t)(int8_t)fz_u8(&r)));
            fz_tick(w);
            break;
        case 3: {
            uint8_t flags;
            int32_t target;
            uint32_t duration, dwell;
            axis = (uint8_t)(fz_u8(&r) % (nax + 1U));        /* nax: out of range */
            flags = fz_u8(&r);
            if (flags & 1U) {
                target = (int32_t)fz_u32(&r);                 /* absolute: anything */
            } else {
                /* relative: mostly within TRAJ_MAX_DELTA = 2^20, sometimes beyond */
                int32_t delta = (int32_t)(int16_t)fz_u16(&r) * (int32_t)(1 + (flags >> 4));
                target = (int32_t)((uint32_t)last_target[axis % nax] + (uint32_t)delta * 4U);
            }
            duration = (flags & 2U) ? fz_u32(&r) : fz_u16(&r);
            dwell = (flags & 4U) ? fz_u32(&r) : fz_u8(&r);
            if (climbgen_move(&w->cg, axis, target, duration, dwell) != 0U) {
                last_target[axis] = target;
            }
            break;
        }
        case 4:
            axis = (uint8_t)(fz_u8(&r) % nax);
            n = 1U + fz_u8(&r) % 32U;
            for (k = 0; k < n; k++) {
                uint8_t lv = fz_u8(&r);
                host_feed_ab(axis, (uint8_t)(lv & 1U), (uint8_t)((lv >> 1) & 1U));
            }
            fz_tick(w);
            break;
        case 5: {
            int16_t vel;
            axis = (uint8_t)(fz_u8(&r) % nax);
            vel = (int16_t)fz_u16(&r);
            if (vel == INT16_MIN) {
                vel = INT16_MAX;                               /* the HAL's 32768 limit */
            }
            n = 1U + fz_u8(&r);
            for (k = 0; k < n && w->ticks_total < FZ_MAX_TICKS; k++) {
                host_set_counter(axis, (uint16_t)(host_counter(axis) + (uint16_t)vel));
                fz_tick(w);
            }
            break;
        }
        case 6:
            n = fz_u8(&r);
            if ((n & 1U) != 0U) {
                climbgen_init(&w->cg);
                fz_snapshot_read(w);
                for (k = 0; k < nax; k++) {
                    last_target[k] = 0;
                }
            } else {
                axis = (uint8_t)(n >> 1);
                if (climbgen_fault_clear(&w->cg, axis) != 0U) {
                    last_target[axis] = w->cg.axis[axis].pos;
                }
                fz_snapshot(w);
            }
            break;
        default:
            axis = (uint8_t)(fz_u8(&r) % nax);
            n = fz_u8(&r);
            host_quad_init(axis, (uint8_t)(n & 1U), (uint8_t)((n >> 1) & 1U));
            /* the counter restarts at 0: to the tick, an ordinary counter step */
            break;
        }
    }
    return w->ticks_total;
}

#ifdef FZ_LIBFUZZER
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    (void)fz_tick_input(data, size, 1.0);
    return 0;
}
#endif
