/* frame: see frame.h. */
#include "frame.h"

#include <string.h>

#include "cobs.h"
#include "crc16.h"

void frame_rx_init(frame_rx_t *rx) { memset(rx, 0, sizeof *rx); }

uint8_t frame_rx_lookup(uint8_t id, uint8_t *min_len, uint8_t *max_len, uint8_t *crc_extra)
{
    switch (id) {
#define KAPPA_RX_CASE(name, msg_id, lo, hi, extra) \
    case msg_id: *min_len = lo; *max_len = hi; *crc_extra = extra; return 1;
        KAPPA_HOST_MESSAGES(KAPPA_RX_CASE)
#undef KAPPA_RX_CASE
    default:
        return 0;
    }
}

uint8_t frame_tx_crc_extra(uint8_t id)
{
    switch (id) {
#define KAPPA_TX_CASE(name, msg_id, lo, hi, extra) \
    case msg_id: return extra;
        KAPPA_BOARD_MESSAGES(KAPPA_TX_CASE)
#undef KAPPA_TX_CASE
    default:
        return 0;
    }
}

/* Validate the decoded body in rx->buf[0..n): count what is wrong, or fill *out. */
static uint8_t accept(frame_rx_t *rx, uint8_t n, frame_t *out)
{
    frame_counters_t *c = &rx->counters;
    uint8_t min_len, max_len, extra;
    if (n < 4) {
        c->too_short++;
        return 0;
    }
    if (!frame_rx_lookup(rx->buf[0], &min_len, &max_len, &extra)) {
        c->unknown++;
        return 0;
    }
    uint8_t len = (uint8_t)(n - 4);
    uint16_t crc = crc16_block(0, rx->buf, (uint8_t)(n - 2));
    crc = crc16_update(crc, extra);
    if (crc != (uint16_t)(rx->buf[n - 2] | ((uint16_t)rx->buf[n - 1] << 8))) {
        c->bad_crc++;
        return 0;
    }
    if (len < min_len || len > max_len) {
        c->bad_length++;
        return 0;
    }
    uint8_t seq = rx->buf[1];
    if (rx->have_seq && seq != rx->next_seq)
        c->seq_gaps = (uint16_t)(c->seq_gaps + (uint8_t)(seq - rx->next_seq));
    rx->have_seq = 1;
    rx->next_seq = (uint8_t)(seq + 1);
    c->frames++;
    out->id = rx->buf[0];
    out->seq = seq;
    out->len = len;
    out->payload = rx->buf + 2;
    return 1;
}

uint8_t frame_rx_feed(frame_rx_t *rx, uint8_t byte, frame_t *out)
{
    if (byte != 0) {
        if (rx->len < sizeof rx->buf)
            rx->buf[rx->len++] = byte;
        else
            rx->overflow = 1;
        return 0;
    }
    uint8_t n = rx->len, overflow = rx->overflow;
    rx->len = 0;
    rx->overflow = 0;
    if (overflow) {
        rx->counters.too_long++;
        return 0;
    }
    if (n == 0)
        return 0;                       /* empty frame: a resynchronisation, not an error */
    uint8_t decoded = cobs_decode(rx->buf, n, rx->buf);
    if (decoded == COBS_ERROR) {
        rx->counters.bad_cobs++;
        return 0;
    }
    return accept(rx, decoded, out);
}

uint8_t frame_encode(uint8_t *wire, uint8_t id, uint8_t seq, uint8_t crc_extra,
                     const void *payload, uint8_t len)
{
    uint8_t body[KAPPA_MAX_BODY];
    if (len > KAPPA_MAX_PAYLOAD)
        return 0;
    body[0] = id;
    body[1] = seq;
    if (len)
        memcpy(body + 2, payload, len);
    uint16_t crc = crc16_block(0, body, (uint8_t)(len + 2));
    crc = crc16_update(crc, crc_extra);
    body[len + 2] = (uint8_t)crc;
    body[len + 3] = (uint8_t)(crc >> 8);
    uint8_t n = cobs_encode(body, (uint8_t)(len + 4), wire);
    wire[n] = 0;
    return (uint8_t)(n + 1);
}
