/* Target-independent scenario: drive every axis through moves that reach the extremes of the
 * proven ranges and hash every reference.  The host test computes the same hash from the
 * Python model; ports print it (cross_print_hex32) and stop. */
#include <stdint.h>
#include "trajectory.h"

void cross_print_hex32(uint32_t x);

static uint32_t cross_hash = UINT32_C(2166136261);

static void cross_mix(int32_t v)
{
    uint32_t x = (uint32_t)v;
    uint8_t i;
    for (i = 0U; i < 4U; i++) {
        cross_hash ^= (x & 0xFFU);
        cross_hash *= UINT32_C(16777619);
        x >>= 8;
    }
}

static const int32_t cross_moves[][3] = {
    /* delta counts, duration ticks, dwell ticks */
    { 1048576L, 10L, 0L }, { -1048576L, 10L, 2L }, { 1048576L, 7L, 0L }, { -1048576L, 6L, 0L },
    { 200L, 800L, 0L }, { -123457L, 33L, 1L }, { 1048576L, 2L, 0L }, { -5L, 1L, 3L },
    { 777777L, 257L, 0L }, { -1048576L, 129L, 0L },
};

uint32_t cross_run(void);

uint32_t cross_run(void)
{
    traj_state_t st;
    uint8_t ax;
    for (ax = 0U; ax < (uint8_t)CLIMBGEN_NUM_AXES; ax++) {
        int32_t des = 0;
        int32_t last = INT32_C(2147483000);     /* the moves wrap the int32 range */
        uint8_t i;
        uint16_t t;
        traj_init(&st, last);
        for (i = 0U; i < (uint8_t)(sizeof cross_moves / sizeof cross_moves[0]); i++) {
            last = (int32_t)((uint32_t)last + (uint32_t)cross_moves[i][0]);
            cross_mix((int32_t)traj_push(&st, last, (uint32_t)cross_moves[i][1],
                                         (uint32_t)cross_moves[i][2]));
            while (traj_prepare(&traj_cfg[ax], &st) != 0U) {
            }
        }
        for (t = 0U; t < 1600U; t++) {
            cross_mix(traj_step(&traj_cfg[ax], &st, &des));
            cross_mix(des);
            cross_mix((int32_t)traj_idle(&st));
            if (t == 700U) {
                cross_mix((int32_t)traj_push(&st, last + 1000, 20U, 0U));
            }
            while (traj_prepare(&traj_cfg[ax], &st) != 0U) {
            }
        }
    }
    return cross_hash;
}
