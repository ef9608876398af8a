/*
 * Deepest stack of a whole AVR image on libsimavr (sim/avr_stack.py).  Test support.
 *
 *   simavr_stack ELF CYCLES A_MASK B_MASK STEP_CYCLES
 *
 * Runs the ATmega328P image ELF at 16 MHz for CYCLES cycles and follows the stack pointer after
 * every instruction (interrupt entries included: the core pushes the return address before the
 * vector's first instruction).  Every STEP_CYCLES cycles the encoder inputs take the next state
 * of a quadrature (Gray) sequence: the PORTD pins of A_MASK carry A, those of B_MASK carry B
 * (hexadecimal masks; 0 0 leaves every pin alone), so the pin-change interrupt runs too.
 * Prints one line
 *   stack <RAMEND - lowest SP> lowest <lowest SP> static_end <first byte after .data/.bss (symbol __heap_start or _end)> cycles <run>
 * and exits 0; 1 when the ELF does not load; 3 when the image stopped (sleep with interrupts
 * off, crash) before CYCLES.
 */
#include <stdio.h>
#include <stdlib.h>

#include <avr_ioport.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_io.h>

#include "simavr_board.h"

#define HZ 16000000UL
#define RAMEND 0x08FFU

int main(int argc, char **argv)
{
    elf_firmware_t fw;
    avr_t *avr;
    unsigned long long cycles;
    unsigned long a_mask;
    unsigned long b_mask;
    unsigned long long step;
    unsigned long long next_step;
    unsigned gray = 0U;
    unsigned lowest = RAMEND;
    long static_end;
    int state = cpu_Running;
    int pin;
    unsigned sp_skip = 0U;                 /* samples of SP still to skip (simavr_board.h) */

    if (argc != 6) {
        fprintf(stderr, "usage: %s ELF CYCLES A_MASK B_MASK STEP_CYCLES\n", argv[0]);
        return 2;
    }
    cycles = strtoull(argv[2], NULL, 10);
    a_mask = strtoul(argv[3], NULL, 16);
    b_mask = strtoul(argv[4], NULL, 16);
    step = strtoull(argv[5], NULL, 10);
    avr = board_open(argv[0], argv[1], HZ, &fw);
    if (avr == NULL) {
        return 1;
    }
    static_end = board_symbol(&fw, "__heap_start");
    if (static_end < 0) {
        static_end = board_symbol(&fw, "_end");
    }
    next_step = step;
    while (avr->cycle < cycles) {
        unsigned sp;
        avr_flashaddr_t pc;

        if (step != 0U && avr->cycle >= next_step) {
            unsigned code = gray ^ (gray >> 1U);       /* 00 01 11 10: one edge per step */

            gray = (gray + 1U) & 3U;
            next_step += step;
            for (pin = 0; pin < 8; pin++) {
                if ((a_mask >> pin) & 1UL) {
                    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), pin),
                                  code & 1U);
                }
                if ((b_mask >> pin) & 1UL) {
                    avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('D'), pin),
                                  (code >> 1U) & 1U);
                }
            }
        }
        pc = avr->pc;
        state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed) {
            break;
        }
        if (board_sp_settled(avr, pc, &sp_skip)) {     /* not inside a frame's SP update */
            sp = board_sp(avr);
            if (sp < lowest) {
                lowest = sp;
            }
        }
    }
    printf("stack %u lowest %u static_end %ld cycles %llu\n", RAMEND - lowest, lowest,
           static_end, (unsigned long long)avr->cycle);
    return (state == cpu_Done || state == cpu_Crashed) ? 3 : 0;
}
