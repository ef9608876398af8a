/*
 * An ATmega328P on libsimavr (see simavr_board.h).  Test support.
 */
#include "simavr_board.h"

#include <stdarg.h>
#include <string.h>

#include <avr_uart.h>
#include <sim_io.h>

#define SPL_DATA_ADDR 0x5D
#define SPH_DATA_ADDR 0x5E
#define DATA_OFFSET 0x800000UL

static int log_level = LOG_WARNING;

static void quiet_logger(struct avr_t *avr, const int level, const char *format, va_list ap)
{
    (void)avr;
    if (level <= log_level) {
        vfprintf(stderr, format, ap);
    }
}

void board_verbose(void)
{
    log_level = LOG_TRACE;
}

void board_no_poll_sleep(avr_t *avr)
{
    uint32_t flags = 0;

    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)AVR_UART_FLAG_POLL_SLEEP;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
}

avr_t *board_open(const char *prog, const char *elf_path, uint32_t hz, elf_firmware_t *fw)
{
    avr_t *avr;

    avr_global_logger_set(quiet_logger);
    memset(fw, 0, sizeof *fw);
    if (elf_read_firmware(elf_path, fw) != 0) {
        fprintf(stderr, "%s: cannot read %s\n", prog, elf_path);
        return NULL;
    }
    avr = avr_make_mcu_by_name("atmega328p");
    if (avr == NULL) {
        fprintf(stderr, "%s: no atmega328p core in this libsimavr\n", prog);
        return NULL;
    }
    avr_init(avr);
    avr_load_firmware(avr, fw);
    avr->frequency = hz;
    board_no_poll_sleep(avr);
    return avr;
}

static void uart_byte(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    fputc((int)(value & 0xFFU), (FILE *)param);
}

void board_uart_to(avr_t *avr, FILE *out)
{
    uint32_t flags = 0;
    avr_irq_t *irq;

    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    irq = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT);
    avr_irq_register_notify(irq, uart_byte, out);
}

long board_symbol(const elf_firmware_t *fw, const char *name)
{
    uint32_t i;

    for (i = 0; i < fw->symbolcount; ++i) {
        if (strcmp(fw->symbol[i]->symbol, name) == 0) {
            uint32_t a = fw->symbol[i]->addr;
            return (long)(a >= DATA_OFFSET ? a - DATA_OFFSET : a);
        }
    }
    return -1;
}

unsigned board_sp(const avr_t *avr)
{
    return (unsigned)avr->data[SPL_DATA_ADDR] | ((unsigned)avr->data[SPH_DATA_ADDR] << 8);
}

int board_sp_settled(const avr_t *avr, avr_flashaddr_t pc, unsigned *skip)
{
    if (pc + 1U <= avr->flashend
        && ((avr->flash[pc] | (avr->flash[pc + 1U] << 8)) & 0xFE0FU) == 0xBE0EU) {
        *skip = 2U;                        /* out SPH, r (0xBE0E under mask 0xFE0F) */
    }
    if (*skip > 0U) {
        (*skip)--;                         /* the transient SP of a two-byte update */
        return 0;
    }
    return 1;
}
