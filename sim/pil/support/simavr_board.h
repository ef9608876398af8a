/*
 * An ATmega328P on libsimavr, shared by the PIL runner (simavr_runner.c) and the whole-image
 * emulation (sim/emulate/emulate_runner.c): load an ELF, quiet logging, USART0 capture.
 * Test support.
 */
#ifndef SIMAVR_BOARD_H
#define SIMAVR_BOARD_H

#include <stdint.h>
#include <stdio.h>

#include <sim_avr.h>
#include <sim_elf.h>

/* Log everything simavr says (LOG_TRACE) instead of warnings only. */
void board_verbose(void);

/* USART0 without simavr's poll sleep: by default simavr usleep()s whenever the firmware reads
 * UCSR0A with nothing to receive and nothing sent (a sketch polling Serial), which cost the
 * experiment sketch's 3 s stack run 13 s of idle wall time.  The simulated state is the same
 * without it; a runner that must keep pace with the wall clock does so itself
 * (emulate_runner.c's bootloader pacing).  board_open() calls it. */
void board_no_poll_sleep(avr_t *avr);

/* Read the ELF into *fw, make an ATmega328P at hz, load the firmware (USART0 without the poll
 * sleep).  NULL (after one line on stderr prefixed with prog) when the file or the core is
 * missing. */
avr_t *board_open(const char *prog, const char *elf_path, uint32_t hz, elf_firmware_t *fw);

/* Every byte the firmware sends on USART0 goes to out (simavr's own stdio echo is off). */
void board_uart_to(avr_t *avr, FILE *out);

/* The address of an ELF symbol (flash: byte address; data: SRAM address without the
 * 0x800000 offset), or -1 when the ELF has no such symbol. */
long board_symbol(const elf_firmware_t *fw, const char *name);

/* The stack pointer SPH:SPL. */
unsigned board_sp(const avr_t *avr);

/* Whether SP may be sampled after the instruction at byte address pc ran, given the count
 * *skip carried from the previous calls (start at 0).  A frame set-up writes SPH, then SREG,
 * then SPL; until SPL, SP is off by up to 255 bytes when the frame crosses a 256-byte page (no
 * interrupt can take that SP: the SREG write keeps the I flag clear for one more instruction),
 * so there is no sample after `out SPH, r` and after the instruction that follows it. */
int board_sp_settled(const avr_t *avr, avr_flashaddr_t pc, unsigned *skip);

#endif
