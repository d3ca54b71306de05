/* cobs: Consistent Overhead Byte Stuffing (Cheshire and Baker 1999), without the delimiter. */
#ifndef KAPPA_COBS_H
#define KAPPA_COBS_H

#include <stdint.h>

#define COBS_ERROR 0xFFu

/* Encode n bytes of src into dst (room for n + n / 254 + 1 bytes); returns the length. */
uint8_t cobs_encode(const uint8_t *src, uint8_t n, uint8_t *dst);
/* Decode n bytes (no 0x00 among them) into dst, which may be src itself; returns the decoded
 * length, or COBS_ERROR for a 0x00 in the input or a block that runs past the end. */
uint8_t cobs_decode(const uint8_t *src, uint8_t n, uint8_t *dst);

#endif
