/*
 * fz_reader.h: the byte-program reader of the fuzz harnesses (fz_tick.c, fz_encoder.c): the
 * input read front to back, little-endian, a missing byte read as 0, so that every byte
 * string is a valid program.
 */
#ifndef FZ_READER_H
#define FZ_READER_H

#include <stddef.h>
#include <stdint.h>

typedef struct {
    const uint8_t *data;
    size_t size;
    size_t pos;
} fz_reader_t;

static inline uint8_t fz_u8(fz_reader_t *r)
{
    return r->pos < r->size ? r->data[r->pos++] : 0U;
}

static inline uint16_t fz_u16(fz_reader_t *r)
{
    uint16_t lo = fz_u8(r);
    return (uint16_t)(lo | (uint16_t)(fz_u8(r) << 8));
}

static inline uint32_t fz_u32(fz_reader_t *r)
{
    uint32_t lo = fz_u16(r);
    return lo | ((uint32_t)fz_u16(r) << 16);
}

#endif /* FZ_READER_H */
