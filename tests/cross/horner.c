/*
 * traj_eval2 on the ATmega, traj_eval elsewhere (trajectory.c, included for its static
 * functions: theta* and theta_ref of one sample) on pseudo-random coefficient sets at the
 * extremes of every operand, for tests/test_trajectory.py, which computes the same cases (xorshift32, below) with the model's
 * horner() and compares line by line.  On the ATmega328P this is the assembly loop
 * (TRAJ_HORNER_AVR_ASM, the first product shared by both polynomials), elsewhere the C.
 * Case i: coefficient j has a random sign and 1 .. 35 random magnitude bits for theta*, 1 .. 43
 * for theta_ref (all of them in every eighth case), the top coefficient is the same in both (as
 * for every move: c_ref[deg] = c_des[deg]), so |b| < 11 2^35 < 2^39 (theta*: the ATmega's 40
 * bits) and < 11 2^43 < 2^47 at every Horner step for any |v| < 2^16; v is one of the extremes 0, +-1, +-255, +-256, +-32768, +-65535 or random.
 */
#include <stdio.h>
#include "trajectory.c"

#define HORNER_CASES 320U

static uint32_t horner_rng = 2463534242UL;

static uint32_t horner_next(void)
{
    horner_rng ^= horner_rng << 13;
    horner_rng ^= horner_rng >> 17;
    horner_rng ^= horner_rng << 5;
    return horner_rng;
}

int main(void)
{
    static const int32_t extremes[12] = { 0, 1, -1, 255, -256, 256, 32768, -32768, 65535,
                                          -65535, 65534, -65534 };
    static traj_poly_t poly;
    uint16_t i;
    uint8_t j;
    uint8_t w;

    for (i = 0U; i < HORNER_CASES; i++) {
        int32_t v;
        int32_t des;
        int32_t ref;
        uint32_t pick;
        for (w = 0U; w < 2U; w++) {
            for (j = 0U; j <= (uint8_t)TRAJ_DEGREE; j++) {
                uint32_t r_hi = horner_next();
                uint32_t r_lo = horner_next();
                uint8_t top = (w == 0U) ? 35U : 43U;     /* theta*: |b| < 11 2^35 < 2^39 */
                uint8_t bits = top;
                /* magnitude: the low `bits` bits of r_hi 2^16 + (r_lo mod 2^16) */
                uint32_t mhi = r_hi;
                uint16_t mlo = (uint16_t)(r_lo & 0xFFFFU);
                if ((i % 8U) != 0U) {
                    bits = (uint8_t)(1U + (horner_next() % (uint32_t)top));
                }
                if (bits <= 16U) {
                    mhi = 0U;
                    mlo = (uint16_t)(mlo & (uint16_t)((1UL << bits) - 1UL));
                } else {
                    mhi &= (uint32_t)((1UL << (bits - 16U)) - 1UL);
                }
                if ((r_lo & 0x10000UL) != 0U) {          /* negative: -(mhi 2^16 + mlo) */
                    if (mlo != 0U) {
                        mlo = (uint16_t)(0U - mlo);
                        mhi = ~mhi;
                    } else {
                        mhi = 0U - mhi;
                    }
                }
                traj_put(&poly, w, j, (int64_t)climbgen_to_int32(mhi) * 65536 + (int64_t)mlo);
            }
        }
        traj_copy_des(&poly, (uint8_t)TRAJ_DEGREE);   /* c_ref[deg] = c_des[deg] */
        pick = horner_next();
        if ((pick & 1U) != 0U) {
            v = extremes[(pick >> 1) % 12U];
        } else {
            v = (int32_t)((pick >> 1) % 131071UL) - 65535;
        }
#if TRAJ_HORNER_AVR_ASM
        {
            traj_pair_t o = traj_eval2(&poly, v, 1U, 0);
            des = o.des;
            ref = o.ref;
        }
#else
        des = traj_eval(&poly, 0U, v);
        ref = traj_eval(&poly, 1U, v);
#endif
        printf("%08lx %08lx\n", (unsigned long)(uint32_t)des, (unsigned long)(uint32_t)ref);
    }
    printf("END\n");
    return 0;
}
