/* crc16: CRC-16/XMODEM (poly 0x1021, init 0, not reflected) = Python binascii.crc_hqx(data, 0).
 * On the AVR it is avr-libc's _crc_xmodem_update; elsewhere (host builds, the fuzzer) the
 * identical bitwise form below. */
#ifndef KAPPA_CRC16_H
#define KAPPA_CRC16_H

#include <stdint.h>

#ifdef __AVR__
#include <util/crc16.h>
static inline uint16_t crc16_update(uint16_t crc, uint8_t byte) { return _crc_xmodem_update(crc, byte); }
#else
static inline uint16_t crc16_update(uint16_t crc, uint8_t byte)
{
    crc ^= (uint16_t)((uint16_t)byte << 8);
    for (uint8_t i = 0; i < 8; i++)
        crc = (uint16_t)((crc & 0x8000u) ? (uint16_t)(crc << 1) ^ 0x1021u : (uint16_t)(crc << 1));
    return crc;
}
#endif

static inline uint16_t crc16_block(uint16_t crc, const uint8_t *data, uint8_t n)
{
    for (uint8_t i = 0; i < n; i++)
        crc = crc16_update(crc, data[i]);
    return crc;
}

#endif
