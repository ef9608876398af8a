/*
 * Processor-in-the-loop (PIL) runner interface.  Hand-written test support, NOT generated code
 * and never flashed into a product: it is linked around the generated sources to replay a
 * back-to-back vector on a target and stream the results to the host (see docs/pil.md).
 *
 * Three parts meet here:
 *   runner  pil_runner.c: decodes the vector bytecode, calls the unit under test, prints results;
 *   port    pil_port_<target>.c: output channel, exit, vector memory access, cycle/insn marks;
 *   uut     pil_uut.c (written by sim/pil/uut.py per unit under test): calls the generated C.
 */
#ifndef PIL_H
#define PIL_H

#include <stdint.h>
#include "pil_uut.h"  /* PIL_NIN, PIL_NOUT, PIL_MAX_ARGS, PIL_NPROBES of this unit under test */

/* ---- vector bytecode (encoded by sim/pil/vectors.py) ---------------------------------------
 * END                       end of the vector
 * CASE  id:uvar             start a case: all channel values and deltas restart at 0
 * STEP  d[PIL_NIN]:svar     add the deltas (mod 2^32) to the channels, run one step
 * REPEAT n:uvar             n more steps with the same deltas as the last STEP
 * EVENT kind:u8 n:u8 a[n]:svar   call pil_uut_event(kind, n, a) (resets, commands)
 * uvar: LEB128 unsigned (7 bits per byte, low first); svar: zigzag-mapped uvar.  All 32 bit. */
#define PIL_OP_END 0U
#define PIL_OP_CASE 1U
#define PIL_OP_STEP 2U
#define PIL_OP_REPEAT 3U
#define PIL_OP_EVENT 4U

/* ---- exit statuses (pil_exit.h: shared with the Cortex-M startup of every program) ---- */
#include "pil_exit.h"

/* ---- the vector (pil_vector.c, written by sim/pil/vectors.py) ----
 * PIL_IN_FLASH is empty except on AVR, where it places the array in program memory. */
#ifndef PIL_IN_FLASH
#define PIL_IN_FLASH
#endif
extern const uint8_t pil_vector[] PIL_IN_FLASH;
extern const uint32_t pil_vector_size;

/* ---- port (one per target) ---- */
/** Set up the output channel (UART, semihosting, stdio). */
void pil_port_init(void);
/** Write n bytes to the host. */
void pil_port_write(const char *s, uint16_t n);
/** Byte i of the vector (the vector lives in flash: program memory on AVR). */
uint8_t pil_port_vector_byte(uint32_t i);
/** Cost mark: id odd = probe (id - 1) / 2 begins, even = it ends (ids 1..2 PIL_NPROBES). */
void pil_port_mark(uint8_t id);
/* PIL_MARK(id) is what the unit under test calls: one `out` to GPIOR0 on AVR (exact cycle
 * stamps, no call), a call of the never-inlined pil_port_mark elsewhere (its entry address is
 * the instruction-trace marker on Cortex-M). */
#if defined(__AVR__)
#include <avr/io.h>
#define PIL_MARK(id) (GPIOR0 = (uint8_t)(id))
#else
#define PIL_MARK(id) pil_port_mark((uint8_t)(id))
#endif

/* ---- unit under test ---- */
/** Number of bytes of caller-owned state of the unit under test (reported to the host). */
uint16_t pil_uut_state_bytes(void);
/** Handle an event; returns the value printed to the host, or sets *ok = 0 if unknown. */
int32_t pil_uut_event(uint8_t kind, uint8_t nargs, const int32_t *args, uint8_t *ok);
/** One step: inputs in[PIL_NIN] -> outputs out[PIL_NOUT] (outputs, then internal states).
 *  Calls pil_port_mark(2 p + 1) / pil_port_mark(2 p + 2) around probe p (0 <= p < PIL_NPROBES). */
void pil_uut_step(const int32_t *in, int32_t *out);

#endif /* PIL_H */
