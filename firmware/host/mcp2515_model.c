/* mcp2515_model: see mcp2515_model.h. Provides hal_spi.h on the host. */
#include "mcp2515_model.h"

#include <stdio.h>
#include <string.h>

#include "hal_spi.h"

enum {
    CANSTAT = 0x0E, CANCTRL = 0x0F, TEC = 0x1C, REC = 0x1D, CNF3 = 0x28, CNF2 = 0x29, CNF1 = 0x2A,
    CANINTE = 0x2B, CANINTF = 0x2C, EFLG = 0x2D, TXRTSCTRL = 0x0D, BFPCTRL = 0x0C,
    TXB0CTRL = 0x30, RXB0CTRL = 0x60, RXB1CTRL = 0x70,
};
#define MODE_CONFIG 0x80
#define MODE_NORMAL 0x00
#define TXREQ 0x08
#define TXERR 0x10
#define ABTF 0x40
#define OUT_QUEUE 64
#define LOG_SIZE 65536
#define MODE_DELAY 2                 /* CANSTAT reads before a requested mode is in force */

typedef struct {
    uint32_t id;
    uint8_t dlc, data[8];
} frame_t;

static uint8_t reg[128];
static uint8_t opmod = MODE_CONFIG, reqop = MODE_CONFIG;
static int mode_delay;
static int selected, nbytes, ack = 1;
static uint8_t cmd, addr, bm_mask, bm_addr;
static uint8_t irq_on, irq_masked;
static frame_t out_q[OUT_QUEUE];
static int out_head, out_tail;
static uint8_t log_buf[LOG_SIZE];
static int log_len, log_full;
static uint8_t tr_mosi[256], tr_miso[256];
static int violations;
static char first_violation[200];

static void violation(const char *what, uint8_t a)
{
    if (violations++ == 0)
        snprintf(first_violation, sizeof first_violation, "%s (register 0x%02X, mode 0x%02X)", what, a, opmod);
}

static void chip_reset(void)
{
    memset(reg, 0, sizeof reg);
    for (int a = 0x00; a < 0x28; a++)          /* filters and masks: undefined after reset */
        if ((a & 0x0F) < 0x0C || (a >= 0x20 && a < 0x28))
            reg[a] = 0xA5;
    reg[CANCTRL] = 0x87;
    opmod = reqop = MODE_CONFIG;
    mode_delay = 0;
}

__attribute__((constructor)) static void model_init(void) { chip_reset(); }

static int is_config_only(uint8_t a)
{
    return a == CNF1 || a == CNF2 || a == CNF3 || a == TXRTSCTRL || (a < 0x0C) ||
           (a >= 0x10 && a < 0x1C) || (a >= 0x20 && a < 0x28);
}

static int is_bit_modifiable(uint8_t a)
{
    return a == BFPCTRL || a == TXRTSCTRL || (a & 0x0F) == 0x0F || a == EFLG || a == CNF1 ||
           a == CNF2 || a == CNF3 || a == CANINTE || a == CANINTF || a == 0x30 || a == 0x40 ||
           a == 0x50 || a == RXB0CTRL || a == RXB1CTRL;
}

static uint8_t read_reg(uint8_t a)
{
    a &= 0x7F;
    if ((a & 0x0F) == 0x0E) {                  /* CANSTAT, mirrored in every row */
        if (opmod != reqop && ++mode_delay >= MODE_DELAY) {
            opmod = reqop;
            mode_delay = 0;
        }
        return (uint8_t)(opmod | (reg[CANSTAT] & 0x1F));
    }
    if ((a & 0x0F) == 0x0F)
        return reg[CANCTRL];
    return reg[a];
}

static int tx_buffer_of(uint8_t a)             /* 0..2 for TXBnSIDH..TXBnD7, else -1 */
{
    if (a >= 0x31 && a <= 0x3D)
        return 0;
    if (a >= 0x41 && a <= 0x4D)
        return 1;
    if (a >= 0x51 && a <= 0x5D)
        return 2;
    return -1;
}

static void abort_all(void)
{
    for (int b = 0; b < 3; b++) {
        uint8_t *c = &reg[0x30 + 0x10 * b];
        if (*c & TXREQ)
            *c = (uint8_t)((*c & ~TXREQ) | ABTF);
    }
}

static void write_reg(uint8_t a, uint8_t v)
{
    a &= 0x7F;
    if (is_config_only(a) && opmod != MODE_CONFIG) {
        violation("configuration-only register written outside configuration mode (ignored)", a);
        return;
    }
    int tb = tx_buffer_of(a);
    if (tb >= 0 && (reg[0x30 + 0x10 * tb] & TXREQ)) {
        violation("TX buffer written while its TXREQ is set", a);
        return;
    }
    if ((a & 0x0F) == 0x0E || a == TEC || a == REC) {
        violation("read-only register written", a);
        return;
    }
    if ((a & 0x0F) == 0x0F) {                  /* CANCTRL */
        reg[CANCTRL] = v;
        if (v & 0x10)
            abort_all();
        if ((v & 0xE0) != reqop) {
            reqop = (uint8_t)(v & 0xE0);
            mode_delay = 0;
        }
        return;
    }
    if (a == EFLG) {                           /* only RX1OVR, RX0OVR are writable */
        reg[a] = (uint8_t)((reg[a] & 0x3F) | (v & 0xC0));
        return;
    }
    if (a == 0x30 || a == 0x40 || a == 0x50) { /* TXBnCTRL: TXREQ and TXP writable */
        uint8_t keep = (uint8_t)(reg[a] & 0x70);
        if ((v & TXREQ) && !(reg[a] & TXREQ))
            keep = 0;                          /* a new request clears ABTF, MLOA, TXERR */
        if (!(v & TXREQ) && (reg[a] & TXREQ))
            keep |= ABTF;                      /* cleared by the MCU: aborted */
        reg[a] = (uint8_t)(keep | (v & 0x0B));
        return;
    }
    if (a == RXB0CTRL) {
        reg[a] = (uint8_t)((reg[a] & 0x0B) | (v & 0x64));
        return;
    }
    if (a == RXB1CTRL) {
        reg[a] = (uint8_t)((reg[a] & 0x0F) | (v & 0x60));
        return;
    }
    reg[a] = v;
}

static uint8_t read_status(void)
{
    uint8_t f = reg[CANINTF];
    return (uint8_t)((f & 0x03) | ((reg[0x30] & TXREQ) ? 0x04 : 0) | ((f & 0x04) ? 0x08 : 0) |
                     ((reg[0x40] & TXREQ) ? 0x10 : 0) | ((f & 0x08) ? 0x20 : 0) |
                     ((reg[0x50] & TXREQ) ? 0x40 : 0) | ((f & 0x10) ? 0x80 : 0));
}

/* An instant bus: the highest-priority pending buffer (TXP, then the higher number) is sent. */
static void bus_step(void)
{
    if (opmod != MODE_NORMAL)
        return;
    int best = -1;
    for (int b = 2; b >= 0; b--) {
        uint8_t c = reg[0x30 + 0x10 * b];
        if ((c & TXREQ) && (best < 0 || (c & 3) > (reg[0x30 + 0x10 * best] & 3)))
            best = b;
    }
    if (best < 0)
        return;
    uint8_t *c = &reg[0x30 + 0x10 * best];
    if (!ack) {
        *c |= TXERR;
        if (reg[TEC] < 128)
            reg[TEC] = (uint8_t)(reg[TEC] + 8);
        reg[EFLG] = (uint8_t)((reg[EFLG] & 0xC0) | (reg[TEC] >= 128 ? 0x10 : 0) |
                              (reg[TEC] >= 96 ? 0x05 : 0));
        return;
    }
    if ((out_head + 1) % OUT_QUEUE == out_tail)
        return;                                /* the listener is slow: stays pending */
    const uint8_t *t = &reg[0x31 + 0x10 * best];
    frame_t *f = &out_q[out_head];
    f->id = (uint32_t)(t[0] << 3 | t[1] >> 5);
    if (t[1] & 0x08)
        f->id = (f->id << 18) | (uint32_t)(t[1] & 3) << 16 | (uint32_t)t[2] << 8 | t[3];
    f->dlc = (uint8_t)(t[4] & 0x0F);
    memcpy(f->data, t + 5, 8);
    out_head = (out_head + 1) % OUT_QUEUE;
    *c &= (uint8_t)~(TXREQ | TXERR);
    reg[CANINTF] |= (uint8_t)(0x04 << best);
    if (reg[TEC])
        reg[TEC]--;
}

void hal_spi_init(void) {}

void hal_spi_select(void)
{
    if (selected)
        violation("CS lowered twice", 0);
    selected = 1;
    nbytes = 0;
}

void hal_spi_deselect(void)
{
    if (!selected)
        return;
    selected = 0;
    if (nbytes > 0 && (cmd & 0xF9) == 0x90)    /* READ RX BUFFER: the flag clears at CS high */
        reg[CANINTF] &= (uint8_t)~((cmd & 0x04) ? 0x02 : 0x01);
    if (nbytes > 0 && !log_full) {
        int n = nbytes > 255 ? 255 : nbytes;
        if (log_len + 1 + 2 * n <= LOG_SIZE) {
            log_buf[log_len++] = (uint8_t)n;
            memcpy(log_buf + log_len, tr_mosi, (size_t)n);
            memcpy(log_buf + log_len + n, tr_miso, (size_t)n);
            log_len += 2 * n;
        } else {
            log_full = 1;
        }
    }
    bus_step();
}

static uint8_t transfer(uint8_t in)
{
    int i = nbytes;
    if (i == 0) {
        cmd = in;
        if (in == 0xC0) {
            chip_reset();
        } else if ((in & 0xF8) == 0x80) {      /* RTS */
            for (int b = 0; b < 3; b++)
                if (in & (1 << b))
                    write_reg((uint8_t)(0x30 + 0x10 * b), (uint8_t)(reg[0x30 + 0x10 * b] | TXREQ));
        } else if ((in & 0xF9) == 0x90) {      /* READ RX BUFFER */
            static const uint8_t start[4] = { 0x61, 0x66, 0x71, 0x76 };
            addr = start[(in >> 1) & 3];
        } else if ((in & 0xF8) == 0x40 && (in & 7) <= 5) {   /* LOAD TX BUFFER */
            static const uint8_t start[6] = { 0x31, 0x36, 0x41, 0x46, 0x51, 0x56 };
            addr = start[in & 7];
        } else if (in != 0x03 && in != 0x02 && in != 0x05 && in != 0xA0 && in != 0xB0) {
            violation("unknown SPI instruction", in);
        }
        return 0xFF;
    }
    switch (cmd) {
    case 0x03:                                 /* READ addr, data... */
        if (i == 1) {
            addr = in;
            return 0xFF;
        }
        return read_reg(addr++);
    case 0x02:                                 /* WRITE addr, data... */
        if (i == 1)
            addr = in;
        else
            write_reg(addr++, in);
        return 0xFF;
    case 0x05:                                 /* BIT MODIFY addr, mask, data */
        if (i == 1) {
            bm_addr = in;
        } else if (i == 2) {
            bm_mask = in;
        } else if (i == 3) {
            uint8_t a = (uint8_t)(bm_addr & 0x7F), m = bm_mask;
            if (!is_bit_modifiable(a)) {
                violation("BIT MODIFY on a register that does not support it (mask forced to FF)", a);
                m = 0xFF;
            }
            uint8_t cur = (a & 0x0F) == 0x0F ? reg[CANCTRL] : reg[a];
            write_reg(a, (uint8_t)((cur & ~m) | (in & m)));
        }
        return 0xFF;
    case 0xA0:
        return read_status();
    case 0xB0:
        return (uint8_t)(((reg[CANINTF] & 1) ? 0x40 : 0) | ((reg[CANINTF] & 2) ? 0x80 : 0));
    default:
        if ((cmd & 0xF9) == 0x90)
            return reg[addr++ & 0x7F];
        if ((cmd & 0xF8) == 0x40) {
            write_reg(addr++, in);
            return 0xFF;
        }
        return 0xFF;
    }
}

uint8_t hal_spi_transfer(uint8_t out)
{
    if (!selected) {
        violation("SPI byte with CS high", out);
        return 0xFF;
    }
    uint8_t in = transfer(out);
    if (nbytes < 256) {
        tr_mosi[nbytes] = out;
        tr_miso[nbytes] = in;
    }
    nbytes++;
    return in;
}

uint8_t hal_can_int_active(void) { return (uint8_t)model_int_active(); }

void hal_can_irq_enable(uint8_t on)
{
    irq_on = on;
    irq_masked = 0;
}

void hal_can_irq_mask(uint8_t masked) { irq_masked = masked; }

int model_irq_enabled(void) { return irq_on && !irq_masked; }

int model_int_active(void) { return (reg[CANINTF] & reg[CANINTE]) != 0; }

static int filter_match(uint8_t filter, uint8_t mask, uint32_t id, int extended)
{
    const uint8_t *f = &reg[filter], *m = &reg[mask];
    if (((f[1] & 0x08) != 0) != (extended != 0))
        return 0;                              /* EXIDE selects standard or extended frames */
    uint32_t sid = extended ? id >> 18 : id;
    uint32_t fsid = (uint32_t)(f[0] << 3 | f[1] >> 5), msid = (uint32_t)(m[0] << 3 | m[1] >> 5);
    if ((sid ^ fsid) & msid)
        return 0;
    if (extended) {
        uint32_t eid = id & 0x3FFFF;
        uint32_t feid = (uint32_t)(f[1] & 3) << 16 | (uint32_t)f[2] << 8 | f[3];
        uint32_t meid = (uint32_t)(m[1] & 3) << 16 | (uint32_t)m[2] << 8 | m[3];
        if ((eid ^ feid) & meid)
            return 0;
    }
    return 1;
}

static int accepts(int buffer, uint32_t id, int extended)
{
    uint8_t rxm = (uint8_t)((reg[buffer ? RXB1CTRL : RXB0CTRL] >> 5) & 3);
    if (rxm == 3)
        return 1;
    static const uint8_t filters0[2] = { 0x00, 0x04 }, filters1[4] = { 0x08, 0x10, 0x14, 0x18 };
    const uint8_t *fs = buffer ? filters1 : filters0;
    int n = buffer ? 4 : 2;
    for (int k = 0; k < n; k++)
        if (filter_match(fs[k], buffer ? 0x24 : 0x20, id, extended))
            return 1;
    return 0;
}

static void store(int buffer, uint32_t id, int extended, int remote, int dlc, const uint8_t *data)
{
    uint8_t *r = &reg[buffer ? 0x71 : 0x61];
    memset(r, 0, 13);
    if (extended) {
        r[0] = (uint8_t)(id >> 21);
        r[1] = (uint8_t)(((id >> 18) & 7) << 5 | 0x08 | ((id >> 16) & 3));
        r[2] = (uint8_t)(id >> 8);
        r[3] = (uint8_t)id;
        r[4] = (uint8_t)((remote ? 0x40 : 0) | (dlc & 0x0F));
    } else {
        r[0] = (uint8_t)(id >> 3);
        r[1] = (uint8_t)((id & 7) << 5 | (remote ? 0x10 : 0));
        r[4] = (uint8_t)(dlc & 0x0F);
    }
    if (!remote)
        memcpy(r + 5, data, (size_t)(dlc > 8 ? 8 : dlc));
    reg[CANINTF] |= (uint8_t)(buffer ? 0x02 : 0x01);
}

int model_deliver(uint32_t id, int extended, int remote, int dlc, const uint8_t *data)
{
    if (opmod != MODE_NORMAL)
        return 0;
    int full0 = reg[CANINTF] & 1, full1 = (reg[CANINTF] & 2) != 0;
    if (accepts(0, id, extended)) {
        if (!full0) {
            store(0, id, extended, remote, dlc, data);
            return 1;
        }
        if ((reg[RXB0CTRL] & 0x04) && !full1) {   /* BUKT: roll over into RXB1 */
            store(1, id, extended, remote, dlc, data);
            return 1;
        }
        reg[EFLG] |= (reg[RXB0CTRL] & 0x04) ? 0x80 : 0x40;
    } else if (accepts(1, id, extended)) {
        if (!full1) {
            store(1, id, extended, remote, dlc, data);
            return 1;
        }
        reg[EFLG] |= 0x80;
    } else {
        return 0;
    }
    reg[CANINTF] |= 0x20;                      /* ERRIF */
    return -1;
}

int model_take(uint32_t *id, uint8_t *dlc, uint8_t *data)
{
    bus_step();
    if (out_tail == out_head)
        return 0;
    frame_t *f = &out_q[out_tail];
    *id = f->id;
    *dlc = f->dlc;
    memcpy(data, f->data, 8);
    out_tail = (out_tail + 1) % OUT_QUEUE;
    return 1;
}

void model_set_ack(int on) { ack = on; }

uint8_t model_reg(uint8_t a) { return reg[a & 0x7F]; }

int model_log(uint8_t *out, int size)
{
    int n = log_len < size ? log_len : size;
    memcpy(out, log_buf, (size_t)n);
    return n;
}

void model_log_clear(void)
{
    log_len = 0;
    log_full = 0;
}

int model_violations(char *msg, int size)
{
    if (msg && size > 0)
        snprintf(msg, (size_t)size, "%s", violations ? first_violation : "");
    return violations;
}
