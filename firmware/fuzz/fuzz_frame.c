/* libFuzzer target for the frame parser (firmware/src/frame.c, cobs.c, crc16.h), built for the
 * host with ASan and UBSan:  make -C firmware/fuzz  (see the Makefile).
 *
 * Two properties per input:
 * 1. feeding the bytes to frame_rx_feed never misbehaves, and every non-empty 0x00-terminated
 *    chunk ends up as exactly one valid frame or exactly one bad-frame count;
 * 2. the input taken as a payload (id and seq from its first bytes) survives frame_encode ->
 *    frame_rx_feed unchanged, and its wire frame is FRAME_WIRE_LEN(len) bytes long (what the
 *    firmware checks transmit room with). */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "frame.h"

static uint32_t bad_total(const frame_counters_t *c)
{
    return (uint32_t)c->bad_cobs + c->too_short + c->too_long + c->unknown + c->bad_crc + c->bad_length;
}

static void parse_stream(const uint8_t *data, size_t size)
{
    frame_rx_t rx;
    frame_t f;
    uint32_t chunks = 0, valid = 0, chunk_len = 0;
    frame_rx_init(&rx);
    for (size_t i = 0; i < size; i++) {
        if (frame_rx_feed(&rx, data[i], &f)) {
            uint8_t lo, hi, extra;
            valid++;
            if (!frame_rx_lookup(f.id, &lo, &hi, &extra) || f.len < lo || f.len > hi)
                abort();
            if (f.payload < rx.buf || f.payload + f.len > rx.buf + sizeof rx.buf)
                abort();
        }
        if (data[i] == 0) {
            if (chunk_len)
                chunks++;
            chunk_len = 0;
        } else {
            chunk_len++;
        }
    }
    if (valid != rx.counters.frames || chunks != valid + bad_total(&rx.counters))
        abort();
}

static void round_trip(const uint8_t *data, size_t size)
{
    static const uint8_t ids[] = {
#define ID(name, msg_id, lo, hi, extra) msg_id,
        KAPPA_HOST_MESSAGES(ID)
#undef ID
    };
    uint8_t wire[FRAME_WIRE_MAX];
    uint8_t lo, hi, extra;
    frame_rx_t rx;
    frame_t f;
    if (size < 2)
        return;
    uint8_t id = ids[data[0] % sizeof ids], seq = data[1];
    frame_rx_lookup(id, &lo, &hi, &extra);
    size_t len = size - 2;
    if (len > hi)
        len = hi;
    if (len < lo)
        return;
    uint8_t n = frame_encode(wire, id, seq, extra, data + 2, (uint8_t)len);
    if (n == 0 || n != FRAME_WIRE_LEN(len) || n > FRAME_WIRE_MAX || wire[n - 1] != 0 || memchr(wire, 0, n - 1))
        abort();
    frame_rx_init(&rx);
    for (uint8_t i = 0; i < n; i++) {
        uint8_t done = frame_rx_feed(&rx, wire[i], &f);
        if (done != (i == n - 1))
            abort();
    }
    if (f.id != id || f.seq != seq || f.len != len || memcmp(f.payload, data + 2, len))
        abort();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    parse_stream(data, size);
    round_trip(data, size);
    return 0;
}
