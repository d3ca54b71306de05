/* mcp2515: driver for the Microchip MCP2515 stand-alone CAN controller over hal_spi
 * (register numbers and instructions from the MCP2515 data sheet, DS20001801J).
 *
 * Standard 11-bit frames only. Transmission uses TXB0 alone, so frames leave in the order they
 * were queued; reception uses RXB0 with roll-over into RXB1, both filtered to one id, with the
 * RX0/RX1/ERR interrupts on the INT pin. Portable C99 (no AVR registers): it also runs on the
 * host against firmware/host/mcp2515_model.c.
 *
 * Bit timing: KAPPA_CAN_OSC_HZ (crystal on the module: 16000000 or 8000000) and
 * KAPPA_CAN_BITRATE (default 500000). One time quantum is 2 (BRP + 1) / OSC; a bit has 16 quanta
 * when OSC / bitrate is a multiple of 32 (sync 1, propagation 5, phase 1 8, phase 2 2: sample
 * point 87.5 %), else 8 when a multiple of 16 (sync 1, prop 2, PS1 3, PS2 2: 75 %); SJW 1. */
#ifndef KAPPA_MCP2515_H
#define KAPPA_MCP2515_H

#include <stdint.h>

#ifndef KAPPA_CAN_OSC_HZ
#define KAPPA_CAN_OSC_HZ 16000000UL
#endif
#ifndef KAPPA_CAN_BITRATE
#define KAPPA_CAN_BITRATE 500000UL
#endif

#if KAPPA_CAN_OSC_HZ % KAPPA_CAN_BITRATE != 0
#error "KAPPA_CAN_OSC_HZ must be a whole multiple of KAPPA_CAN_BITRATE"
#elif (KAPPA_CAN_OSC_HZ / KAPPA_CAN_BITRATE) % 32 == 0
#define MCP2515_BRP ((KAPPA_CAN_OSC_HZ / KAPPA_CAN_BITRATE) / 32 - 1)
#define MCP2515_PROP 5
#define MCP2515_PS1 8
#define MCP2515_PS2 2
#elif (KAPPA_CAN_OSC_HZ / KAPPA_CAN_BITRATE) % 16 == 0
#define MCP2515_BRP ((KAPPA_CAN_OSC_HZ / KAPPA_CAN_BITRATE) / 16 - 1)
#define MCP2515_PROP 2
#define MCP2515_PS1 3
#define MCP2515_PS2 2
#else
#error "no 8- or 16-quantum bit timing for this KAPPA_CAN_OSC_HZ / KAPPA_CAN_BITRATE"
#endif
#define MCP2515_SJW 1
#if MCP2515_BRP > 63
#error "bit rate too low for the MCP2515's prescaler"
#endif

/* CNF1: SJW-1 in bits 7:6, BRP in 5:0. CNF2: BTLMODE (PS2 from CNF3), PS1-1 in 5:3, PROP-1 in
 * 2:0. CNF3: PS2-1 in 2:0 (SOF and WAKFIL off). */
#define MCP2515_CNF1 ((uint8_t)(((MCP2515_SJW - 1) << 6) | MCP2515_BRP))
#define MCP2515_CNF2 ((uint8_t)(0x80 | ((MCP2515_PS1 - 1) << 3) | (MCP2515_PROP - 1)))
#define MCP2515_CNF3 ((uint8_t)(MCP2515_PS2 - 1))

/* mcp2515_init results */
#define MCP2515_OK 0
#define MCP2515_NO_CHIP 1   /* no configuration mode after RESET: chip absent or not answering */
#define MCP2515_NO_MODE 2   /* normal mode was requested but not entered */

typedef struct {
    uint16_t id;        /* standard identifier */
    uint8_t dlc;        /* 0..8 */
    uint8_t data[8];
} mcp2515_frame_t;

/* RESET, bit timing, RXB0/RXB1 filtered to exactly `rx_id` (standard frames), interrupts
 * RX0/RX1/ERR, normal mode. Returns MCP2515_*. */
uint8_t mcp2515_init(uint16_t rx_id);
uint8_t mcp2515_tx_ready(void);           /* 1 when TXB0 is free */
void mcp2515_send(const mcp2515_frame_t *f);   /* load TXB0 and request it (TXB0 was free) */
void mcp2515_tx_abort(void);              /* withdraw the request of TXB0 */
/* Read the receive buffers that hold a frame into out[0..], in buffer order (RXB0 first), and
 * clear error interrupts; *overflows counts the EFLG RX0OVR/RX1OVR bits found (frames the chip
 * lost because both buffers were full). Returns the number of frames read (0..2). */
uint8_t mcp2515_service(mcp2515_frame_t out[2], uint8_t *overflows);

#endif
