/*
 * Host-side runner for the AVR PIL programs, on libsimavr (test support).
 *
 *   pil_simavr [-u UART_OUT] [-m MARKS_OUT] [-p PROFILE_OUT] [-c MAX_CYCLES] [-f HZ] [-e] [-v] ELF
 *
 * Simulates an ATmega328P (16 MHz unless -f), writes every byte the firmware sends on USART0 to
 * UART_OUT (default stdout) and, for every write to GPIOR0 (data address 0x3E), one line
 * "<value> <cycle>" to MARKS_OUT, with the exact cycle counter at that write.  PROFILE_OUT gets
 * the cycles spent at every program address while a probe is open (an odd value was written to
 * GPIOR0 and the next even one not yet): lines "<probe> <byte address> <cycles> <executions>",
 * so that a probe's cost can be split by function and source line, and lines
 * "stack <probe> <bytes>": the deepest stack below the stack pointer at the probe's opening mark
 * (return addresses, saved registers, frames, libgcc helpers included), and lines
 * "worst <probe> <byte address> <cycles>": the profile of the probe's single most expensive call.
 * avr_run() executes
 * exactly one instruction, so the split is exact and sums to the mark differences.  The exit status
 * is the firmware's exit() status (r24 when it stops in `cli; sleep`), 124 when MAX_CYCLES
 * run out, 125 when the core crashed, 126 on a usage or load error.
 *
 * -e stops (status 0) after the first empty line on USART0 ("\n\n": the end of a log stream
 * from firmware that never exits).  The last stderr line is "pil_simavr: <cycles> cycles".
 * -v logs everything simavr says to stderr.
 * Build: gcc -I/usr/include/simavr simavr_runner.c simavr_board.c -lsimavr
 */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <avr_uart.h>
#include <sim_io.h>

#include "simavr_board.h"

#define GPIOR0_DATA_ADDR 0x3E
#define MAX_PROBES 32
#define FLASH_WORDS 16384   /* ATmega328P: 32 KB */

static FILE *uart_out;
/* -e: the last byte on USART0, and whether an empty line ("\n\n") has been sent */
static uint32_t uart_last;
static int uart_blank_line;
static FILE *marks_out;
static int open_probe = -1;
static uint64_t (*prof_cycles)[FLASH_WORDS];
static uint32_t (*prof_count)[FLASH_WORDS];
static unsigned open_sp;
static unsigned stack_depth[MAX_PROBES];
/* the current call's profile (addresses touched, cycles per word) and each probe's worst call */
static uint32_t cur_cycles[FLASH_WORDS];
static uint16_t touched[FLASH_WORDS];
static unsigned n_touched;
static uint64_t worst_total[MAX_PROBES];
static uint16_t *worst_pc[MAX_PROBES];
static uint32_t *worst_cyc[MAX_PROBES];
static unsigned worst_n[MAX_PROBES];

/* A probe closed: keep its profile if it is the probe's most expensive call so far. */
static void close_call(int probe)
{
    uint64_t total = 0;
    unsigned k;
    for (k = 0; k < n_touched; ++k) {
        total += cur_cycles[touched[k]];
    }
    if (probe >= 0 && (worst_n[probe] == 0U || total > worst_total[probe])) {
        uint16_t *pcs = realloc(worst_pc[probe], (n_touched + 1U) * sizeof *pcs);
        uint32_t *cyc = realloc(worst_cyc[probe], (n_touched + 1U) * sizeof *cyc);
        if (pcs != NULL && cyc != NULL) {
            for (k = 0; k < n_touched; ++k) {
                pcs[k] = touched[k];
                cyc[k] = cur_cycles[touched[k]];
            }
            worst_pc[probe] = pcs;
            worst_cyc[probe] = cyc;
            worst_n[probe] = n_touched;
            worst_total[probe] = total;
        }
    }
    for (k = 0; k < n_touched; ++k) {
        cur_cycles[touched[k]] = 0U;
    }
    n_touched = 0U;
}

static void gpior0_write(struct avr_t *avr, avr_io_addr_t addr, uint8_t v, void *param)
{
    (void)param;
    avr->data[addr] = v;
    if (prof_cycles != NULL && open_probe >= 0) {
        close_call(open_probe);
    }
    if (v != 0U && (v & 1U) != 0U && (v - 1U) / 2U < MAX_PROBES) {
        open_probe = (int)((v - 1U) / 2U);
        open_sp = board_sp(avr);
    } else {
        open_probe = -1;
    }
    if (marks_out != NULL) {
        fprintf(marks_out, "%u %" PRIu64 "\n", (unsigned)v, (uint64_t)avr->cycle);
    }
}

static void uart_watch(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if ((value & 0xFFU) == '\n' && uart_last == '\n') {
        uart_blank_line = 1;
    }
    uart_last = value & 0xFFU;
}

int main(int argc, char **argv)
{
    const char *uart_path = NULL;
    const char *marks_path = NULL;
    const char *profile_path = NULL;
    uint64_t max_cycles = UINT64_C(4000000000);
    uint32_t hz = 16000000U;
    elf_firmware_t fw;
    avr_t *avr;
    int opt;
    int state;
    int status;
    int stop_at_blank_line = 0;

    while ((opt = getopt(argc, argv, "u:m:p:c:f:ev")) != -1) {
        switch (opt) {
        case 'u': uart_path = optarg; break;
        case 'm': marks_path = optarg; break;
        case 'p': profile_path = optarg; break;
        case 'c': max_cycles = strtoull(optarg, NULL, 0); break;
        case 'f': hz = (uint32_t)strtoul(optarg, NULL, 0); break;
        case 'e': stop_at_blank_line = 1; break;
        case 'v': board_verbose(); break;
        default:
            fprintf(stderr, "usage: %s [-u UART_OUT] [-m MARKS_OUT] [-p PROFILE_OUT] [-c MAX_CYCLES] "
                    "[-f HZ] [-e] [-v] ELF\n",
                    argv[0]);
            return 126;
        }
    }
    if (optind != argc - 1) {
        fprintf(stderr, "%s: need exactly one firmware ELF\n", argv[0]);
        return 126;
    }
    uart_out = uart_path ? fopen(uart_path, "wb") : stdout;
    marks_out = marks_path ? fopen(marks_path, "w") : NULL;
    if (uart_out == NULL || (marks_path != NULL && marks_out == NULL)) {
        perror("pil_simavr: open output");
        return 126;
    }
    avr = board_open("pil_simavr", argv[optind], hz, &fw);
    if (avr == NULL) {
        return 126;
    }
    board_uart_to(avr, uart_out);
    if (stop_at_blank_line) {
        avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                                uart_watch, NULL);
    }
    avr_register_io_write(avr, GPIOR0_DATA_ADDR, gpior0_write, NULL);

    if (profile_path != NULL) {
        prof_cycles = calloc(MAX_PROBES, sizeof *prof_cycles);
        prof_count = calloc(MAX_PROBES, sizeof *prof_count);
        if (prof_cycles == NULL || prof_count == NULL) {
            fprintf(stderr, "pil_simavr: out of memory\n");
            return 126;
        }
    }
    unsigned sp_skip = 0U;                  /* samples of SP still to skip */

    do {
        avr_flashaddr_t pc = avr->pc;
        avr_cycle_count_t before = avr->cycle;
        state = avr_run(avr);
        if (prof_cycles != NULL && open_probe >= 0 && pc / 2U < FLASH_WORDS) {
            uint32_t c = (uint32_t)(avr->cycle - before);
            prof_cycles[open_probe][pc / 2U] += c;
            prof_count[open_probe][pc / 2U] += 1U;
            if (cur_cycles[pc / 2U] == 0U) {
                touched[n_touched++] = (uint16_t)(pc / 2U);
            }
            cur_cycles[pc / 2U] += c;
        }
        /* no sample after `out SPH, r` (0xBE0E under mask 0xFE0F) and the instruction after
         * it: a frame set-up writes SPH, then SREG, then SPL, and until SPL SP is off by up to
         * 255 bytes when the frame crosses a 256-byte page (no interrupt can take that SP: the
         * SREG write keeps the I flag clear for one more instruction) */
        if (pc + 1U < (avr_flashaddr_t)(FLASH_WORDS * 2U)
            && ((avr->flash[pc] | (avr->flash[pc + 1U] << 8)) & 0xFE0FU) == 0xBE0EU) {
            sp_skip = 2U;
        }
        if (sp_skip > 0U) {
            sp_skip--;                      /* the transient SP of a two-byte update */
        } else if (open_probe >= 0) {
            unsigned sp = board_sp(avr);
            if (sp < open_sp && open_sp - sp > stack_depth[open_probe]) {
                stack_depth[open_probe] = open_sp - sp;
            }
        }
    } while (state != cpu_Done && state != cpu_Crashed && avr->cycle < max_cycles
             && !uart_blank_line);

    if (uart_blank_line) {
        status = 0;
    } else if (state == cpu_Done) {
        status = avr->data[24];
    } else if (state == cpu_Crashed) {
        fprintf(stderr, "pil_simavr: core crashed at cycle %" PRIu64 "\n", (uint64_t)avr->cycle);
        status = 125;
    } else {
        fprintf(stderr, "pil_simavr: still running after %" PRIu64 " cycles\n",
                (uint64_t)avr->cycle);
        status = 124;
    }
    fprintf(stderr, "pil_simavr: %" PRIu64 " cycles\n", (uint64_t)avr->cycle);
    fflush(uart_out);
    if (marks_out != NULL) {
        fclose(marks_out);
    }
    if (profile_path != NULL) {
        FILE *pf = fopen(profile_path, "w");
        unsigned p;
        unsigned w;
        if (pf == NULL) {
            perror("pil_simavr: open profile");
            return 126;
        }
        for (p = 0; p < MAX_PROBES; ++p) {
            for (w = 0; w < FLASH_WORDS; ++w) {
                if (prof_count[p][w] != 0U) {
                    fprintf(pf, "%u %u %" PRIu64 " %u\n", p, 2U * w, (uint64_t)prof_cycles[p][w],
                            (unsigned)prof_count[p][w]);
                }
            }
            if (stack_depth[p] != 0U) {
                fprintf(pf, "stack %u %u\n", p, stack_depth[p]);
            }
            for (w = 0; w < worst_n[p]; ++w) {
                fprintf(pf, "worst %u %u %u\n", p, 2U * worst_pc[p][w],
                        (unsigned)worst_cyc[p][w]);
            }
        }
        fclose(pf);
    }
    return status;
}
