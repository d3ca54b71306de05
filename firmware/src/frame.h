/* frame: the link layer of the kappa protocol (see firmware/PROTOCOL.md).
 *
 *   wire = COBS(msg_id seq payload crc16le) 0x00,  crc over msg_id seq payload CRC_EXTRA
 *
 * frame_rx_feed() takes received bytes one at a time and hands back each valid frame; every
 * other non-empty frame increments exactly one bad-frame counter. Portable C99: the same file
 * runs on the board and under libFuzzer on the host. */
#ifndef KAPPA_FRAME_H
#define KAPPA_FRAME_H

#include <stdint.h>

#include "kappa_protocol.h"

typedef struct {
    uint16_t frames;      /* valid frames */
    uint16_t bad_cobs;
    uint16_t too_short;
    uint16_t too_long;
    uint16_t unknown;
    uint16_t bad_crc;
    uint16_t bad_length;
    uint16_t seq_gaps;
} frame_counters_t;

typedef struct {
    uint8_t buf[KAPPA_MAX_ENCODED];
    uint8_t len;
    uint8_t overflow;       /* the current frame outgrew buf: drop it at the delimiter */
    uint8_t have_seq;
    uint8_t next_seq;
    frame_counters_t counters;
} frame_rx_t;

typedef struct {
    uint8_t id;
    uint8_t seq;
    uint8_t len;
    const uint8_t *payload;   /* points into the receiver's buffer: valid until the next feed */
} frame_t;

/* Longest wire frame: encoded body plus delimiter. */
#define FRAME_WIRE_MAX (KAPPA_MAX_ENCODED + 1)
/* Wire length of a frame with a payload of len bytes: id, seq, payload and crc, one COBS code
 * byte (a body is shorter than 254 bytes) and the delimiter. */
#define FRAME_WIRE_LEN(len) ((uint8_t)((len) + 6u))
#if KAPPA_MAX_BODY >= 254
#error "FRAME_WIRE_LEN counts one COBS code byte: bodies must stay under 254 bytes"
#endif

void frame_rx_init(frame_rx_t *rx);
/* Returns 1 and fills *out when `byte` completes a valid frame, else 0. */
uint8_t frame_rx_feed(frame_rx_t *rx, uint8_t byte, frame_t *out);
/* Builds the wire frame (with delimiter) into wire[FRAME_WIRE_MAX]; returns its length, or 0 if
 * len > KAPPA_MAX_PAYLOAD. crc_extra is the message's CRC_EXTRA. */
uint8_t frame_encode(uint8_t *wire, uint8_t id, uint8_t seq, uint8_t crc_extra,
                     const void *payload, uint8_t len);
/* Acceptance table for received ids (host -> board messages): 1 and the bounds if known. */
uint8_t frame_rx_lookup(uint8_t id, uint8_t *min_len, uint8_t *max_len, uint8_t *crc_extra);
/* CRC_EXTRA of a board -> host message id (0 for an unknown id). */
uint8_t frame_tx_crc_extra(uint8_t id);

#endif
