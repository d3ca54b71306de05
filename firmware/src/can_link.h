/* can_link: the kappa byte stream (COBS frames, firmware/PROTOCOL.md) over CAN through the
 * MCP2515, in builds with KAPPA_CAN=1 (`make CAN=1`); app.c then uses it instead of the UART.
 *
 * Mapping (firmware/PROTOCOL_CAN.md; host/can_transport.py is the host side):
 *   host -> board: standard id CAN_LINK_ID_BASE + 2 node, board -> host: that + 1;
 *   data[0] = SOF << 7 | seq (7 bits, per direction, +1 per CAN frame);
 *   data[1..dlc-1] = the next 1..7 bytes of the stream. A chunk never runs past a frame's 0x00
 *   delimiter, so every protocol frame starts a CAN frame, and SOF marks those.
 * A receiver that sees seq jump (lost CAN frames) ends the partial protocol frame with a 0x00
 * (the frame parser counts it as a bad frame) and drops chunks until the next SOF: a loss is
 * always a counted bad frame or a sequence gap, never a spliced frame. */
#ifndef KAPPA_CAN_LINK_H
#define KAPPA_CAN_LINK_H

#include <stdint.h>

#ifndef KAPPA_CAN_NODE
#define KAPPA_CAN_NODE 1
#endif
#define CAN_LINK_ID_BASE 0x500u
#define CAN_LINK_HOST_TO_BOARD_ID (CAN_LINK_ID_BASE + 2u * (KAPPA_CAN_NODE))
#define CAN_LINK_BOARD_TO_HOST_ID (CAN_LINK_HOST_TO_BOARD_ID + 1u)
#define CAN_LINK_SOF 0x80u
#define CAN_LINK_SEQ_MASK 0x7Fu
#define CAN_LINK_CHUNK 7u              /* stream bytes per CAN frame */
#define CAN_LINK_RX_SIZE 64u           /* power of two */
#define CAN_LINK_TX_SIZE 128u          /* power of two */
/* TXB0 busy for this many polls in a row (about 10-30 ms): nobody acknowledges, so the queued
 * bytes are dropped (counted) instead of blocking the main loop into a watchdog reset. */
#define CAN_LINK_TX_STUCK_POLLS 2000u

_Static_assert(KAPPA_CAN_NODE >= 0 && KAPPA_CAN_NODE < 64, "KAPPA_CAN_NODE is 0..63");

typedef struct {
    uint16_t rx_chunks;        /* CAN frames received */
    uint16_t rx_lost;          /* CAN frames missing by seq (mod 128 per gap) */
    uint16_t rx_bad;           /* CAN frames with no header byte (or remote/extended) */
    uint16_t rx_overflow;      /* chunks dropped because the byte ring was full */
    uint16_t chip_overflows;   /* MCP2515 RX0OVR/RX1OVR: frames the chip could not keep */
    uint16_t tx_chunks;        /* CAN frames queued in TXB0 */
    uint16_t tx_aborted;       /* times the queued bytes were dropped (TXB0 stuck) */
} can_link_stats_t;

uint8_t can_link_init(void);            /* MCP2515_OK (mcp2515.h) or the error; never blocks */
/* The INT pin is low: read the chip's receive buffers (from the pin-change interrupt, or from
 * can_link_poll with that interrupt masked). */
void can_link_on_interrupt(void);
/* Main loop: service an INT level the interrupt missed, move queued bytes into TXB0. Returns 1
 * while there is link work (bytes to send, INT low): do not sleep. */
uint8_t can_link_poll(void);
uint8_t can_link_busy(void);

/* The UART-like face app.c uses (hal_uart.h's getc/rx_pending/tx_free/write/errors). */
int16_t can_link_getc(void);
uint8_t can_link_rx_pending(void);
uint8_t can_link_tx_free(void);         /* also moves bytes out, so a wait on it progresses */
void can_link_write(const uint8_t *data, uint8_t n);
uint16_t can_link_errors(void);         /* rx_lost + rx_bad + rx_overflow + tx_aborted */
void can_link_get_stats(can_link_stats_t *out);

#endif
