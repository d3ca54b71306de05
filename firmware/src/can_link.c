/* can_link: see can_link.h. The receive side runs in the INT pin's interrupt (or in the main
 * loop with that interrupt masked), the transmit side in the main loop only.
 *
 * Compiled only with KAPPA_CAN=1: its volatile rings would otherwise stay in the default
 * build's RAM although nothing references them. */
#if KAPPA_CAN
#include "can_link.h"

#include <string.h>

#include "hal_spi.h"
#include "mcp2515.h"

#define RX_MASK (CAN_LINK_RX_SIZE - 1u)
#define TX_MASK (CAN_LINK_TX_SIZE - 1u)

static volatile uint8_t rx_buf[CAN_LINK_RX_SIZE];
static volatile uint8_t rx_head, rx_tail;     /* interrupt side writes head, main reads tail */
static uint8_t rx_expect, rx_have_seq, rx_skip, rx_abort;
static uint8_t tx_buf[CAN_LINK_TX_SIZE];
static uint8_t tx_head, tx_tail, tx_seq, tx_sof;
static uint16_t tx_stuck;
static uint8_t ready;
static can_link_stats_t stats;                /* rx_* written by the interrupt side */

uint8_t can_link_init(void)
{
    rx_head = rx_tail = 0;
    rx_have_seq = 0;
    rx_skip = 1;                               /* joined mid-stream: wait for a frame start */
    rx_abort = 0;
    tx_head = tx_tail = tx_seq = 0;
    tx_sof = 1;
    tx_stuck = 0;
    memset(&stats, 0, sizeof stats);
    hal_spi_init();
    uint8_t status = mcp2515_init(CAN_LINK_HOST_TO_BOARD_ID);
    ready = (uint8_t)(status == MCP2515_OK);
    hal_can_irq_enable(ready);
    return status;
}

static uint8_t rx_room(void)
{
    return (uint8_t)(CAN_LINK_RX_SIZE - 1u - ((uint8_t)(rx_head - rx_tail) & RX_MASK));
}

static void rx_put(uint8_t b)
{
    rx_buf[rx_head] = b;
    rx_head = (uint8_t)((rx_head + 1u) & RX_MASK);
}

static void rx_chunk(const mcp2515_frame_t *f)
{
    if (f->dlc < 1) {
        stats.rx_bad++;
        return;
    }
    stats.rx_chunks++;
    uint8_t head = f->data[0], seq = (uint8_t)(head & CAN_LINK_SEQ_MASK);
    if (rx_have_seq && seq != rx_expect) {
        stats.rx_lost = (uint16_t)(stats.rx_lost + ((uint8_t)(seq - rx_expect) & CAN_LINK_SEQ_MASK));
        rx_abort = 1;                          /* end the damaged frame ... */
        rx_skip = 1;                           /* ... and drop the rest of it */
    }
    rx_have_seq = 1;
    rx_expect = (uint8_t)((seq + 1u) & CAN_LINK_SEQ_MASK);
    if (head & CAN_LINK_SOF)
        rx_skip = 0;
    if (rx_skip)
        return;
    uint8_t n = (uint8_t)(f->dlc - 1u);
    if (rx_room() < (uint8_t)(n + rx_abort)) {
        stats.rx_overflow++;
        rx_abort = 1;
        rx_skip = 1;
        return;
    }
    if (rx_abort) {
        rx_put(0);                             /* the parser counts the partial frame as bad */
        rx_abort = 0;
    }
    for (uint8_t i = 1; i <= n; i++)
        rx_put(f->data[i]);
}

void can_link_on_interrupt(void)
{
    mcp2515_frame_t f[2];
    uint8_t overflows;
    uint8_t n = mcp2515_service(f, &overflows);
    stats.chip_overflows = (uint16_t)(stats.chip_overflows + overflows);
    /* With roll-over, RXB1 can hold the older frame (RXB0 was read while RXB1 filled): take
     * the one whose seq comes next first. */
    uint8_t first = 0;
    if (n == 2 && rx_have_seq &&
        ((uint8_t)((f[1].data[0] & CAN_LINK_SEQ_MASK) - rx_expect) & CAN_LINK_SEQ_MASK) <
            ((uint8_t)((f[0].data[0] & CAN_LINK_SEQ_MASK) - rx_expect) & CAN_LINK_SEQ_MASK))
        first = 1;
    for (uint8_t i = 0; i < n; i++)
        rx_chunk(&f[i ^ first]);
}

static void tx_pump(void)
{
    if (!ready) {
        tx_tail = tx_head;                     /* no controller: the bytes go nowhere */
        return;
    }
    if (tx_tail == tx_head) {
        tx_stuck = 0;
        return;
    }
    hal_can_irq_mask(1);
    if (!mcp2515_tx_ready()) {
        if (++tx_stuck >= CAN_LINK_TX_STUCK_POLLS) {
            mcp2515_tx_abort();
            tx_tail = tx_head;
            tx_sof = 1;                        /* the host sees the seq gap and drops the rest */
            tx_stuck = 0;
            stats.tx_aborted++;
        }
    } else {
        mcp2515_frame_t f;
        uint8_t n = 0, b = 0;
        tx_stuck = 0;
        f.id = CAN_LINK_BOARD_TO_HOST_ID;
        f.data[0] = (uint8_t)(tx_seq | (tx_sof ? CAN_LINK_SOF : 0u));
        while (n < CAN_LINK_CHUNK && tx_tail != tx_head) {
            b = tx_buf[tx_tail];
            tx_tail = (uint8_t)((tx_tail + 1u) & TX_MASK);
            f.data[++n] = b;
            if (b == 0)
                break;                         /* a frame ends: the next chunk starts one */
        }
        tx_sof = (uint8_t)(b == 0);
        f.dlc = (uint8_t)(n + 1u);
        mcp2515_send(&f);
        tx_seq = (uint8_t)((tx_seq + 1u) & CAN_LINK_SEQ_MASK);
        stats.tx_chunks++;
    }
    hal_can_irq_mask(0);
}

uint8_t can_link_poll(void)
{
    if (ready && hal_can_int_active()) {
        hal_can_irq_mask(1);
        can_link_on_interrupt();
        hal_can_irq_mask(0);
    }
    tx_pump();
    return can_link_busy();
}

uint8_t can_link_busy(void)
{
    return (uint8_t)(tx_tail != tx_head || (ready && hal_can_int_active()));
}

int16_t can_link_getc(void)
{
    if (rx_tail == rx_head)
        return -1;
    uint8_t c = rx_buf[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1u) & RX_MASK);
    return c;
}

uint8_t can_link_rx_pending(void) { return (uint8_t)((uint8_t)(rx_head - rx_tail) & RX_MASK); }

uint8_t can_link_tx_free(void)
{
    can_link_poll();                           /* a wait on tx_free keeps receiving too */
    return (uint8_t)(CAN_LINK_TX_SIZE - 1u - ((uint8_t)(tx_head - tx_tail) & TX_MASK));
}

void can_link_write(const uint8_t *data, uint8_t n)
{
    for (uint8_t i = 0; i < n; i++) {
        tx_buf[tx_head] = data[i];
        tx_head = (uint8_t)((tx_head + 1u) & TX_MASK);
    }
    tx_pump();
}

void can_link_get_stats(can_link_stats_t *out)
{
    hal_can_irq_mask(1);
    *out = stats;
    hal_can_irq_mask(0);
}

uint16_t can_link_errors(void)
{
    can_link_stats_t s;
    can_link_get_stats(&s);
    return (uint16_t)(s.rx_lost + s.rx_bad + s.rx_overflow + s.tx_aborted);
}

#else
typedef int can_link_disabled_t;   /* ISO C wants a non-empty file */
#endif
