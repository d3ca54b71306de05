/* cobs: see cobs.h. Both directions are single passes with 8-bit indices (frames <= 254). */
#include "cobs.h"

uint8_t cobs_encode(const uint8_t *src, uint8_t n, uint8_t *dst)
{
    uint8_t code_at = 0, out = 1, code = 1;
    for (uint8_t i = 0; i < n; i++) {
        if (src[i] == 0) {
            dst[code_at] = code;
            code_at = out++;
            code = 1;
        } else {
            dst[out++] = src[i];
            if (++code == 0xFF) {
                dst[code_at] = code;
                code_at = out++;
                code = 1;
            }
        }
    }
    dst[code_at] = code;
    return out;
}

uint8_t cobs_decode(const uint8_t *src, uint8_t n, uint8_t *dst)
{
    uint8_t in = 0, out = 0;
    while (in < n) {
        uint8_t code = src[in++];
        if (code == 0)
            return COBS_ERROR;
        for (uint8_t k = 1; k < code; k++) {
            if (in >= n || src[in] == 0)
                return COBS_ERROR;
            dst[out++] = src[in++];
        }
        if (code != 0xFF && in < n)
            dst[out++] = 0;
    }
    return out;
}
