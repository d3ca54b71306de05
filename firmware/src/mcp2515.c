/* mcp2515: see mcp2515.h. Section numbers refer to the MCP2515 data sheet (DS20001801J). */
#include "mcp2515.h"

#include "hal_spi.h"

/* SPI instructions (section 12, table 12-1) */
#define INS_RESET 0xC0
#define INS_READ 0x03
#define INS_WRITE 0x02
#define INS_BIT_MODIFY 0x05
#define INS_READ_STATUS 0xA0
#define INS_READ_RXB0 0x90     /* READ RX BUFFER from RXB0SIDH; RXB1SIDH is 0x94 */
#define INS_LOAD_TXB0 0x40     /* LOAD TX BUFFER at TXB0SIDH */
#define INS_RTS_TXB0 0x81

/* registers (section 11, table 11-1) */
#define REG_RXF0SIDH 0x00      /* RXF0..RXF2: 0x00..0x0B */
#define REG_RXF3SIDH 0x10      /* RXF3..RXF5: 0x10..0x1B */
#define REG_RXM0SIDH 0x20      /* RXM0, RXM1: 0x20..0x27 */
#define REG_CANSTAT 0x0E
#define REG_CANCTRL 0x0F
#define REG_CNF3 0x28          /* CNF3, CNF2, CNF1, CANINTE, CANINTF, EFLG are consecutive */
#define REG_CANINTF 0x2C
#define REG_EFLG 0x2D
#define REG_TXB0CTRL 0x30
#define REG_RXB0CTRL 0x60
#define REG_RXB1CTRL 0x70

#define MODE_MASK 0xE0         /* CANSTAT.OPMOD, CANCTRL.REQOP */
#define MODE_NORMAL 0x00
#define MODE_CONFIG 0x80
#define CANCTRL_RESET 0x87     /* value after reset: configuration mode, CLKOUT on, /8 */
#define TXREQ 0x08
#define RXB_BUKT 0x04          /* RXB0CTRL: roll over into RXB1 */
#define INT_RX0 0x01
#define INT_RX1 0x02
#define INT_ERR 0x20
#define INT_MERR 0x80
#define EFLG_RX0OVR 0x40
#define EFLG_RX1OVR 0x80
#define SIDL_IDE 0x08          /* RXBnSIDL: extended frame */
#define SIDL_SRR 0x10          /* RXBnSIDL: standard remote frame */
#define STATUS_TXB0_REQ 0x04   /* READ STATUS bit 2: TXB0CTRL.TXREQ */
#define MODE_POLLS 200         /* CANSTAT reads allowed for a mode change (about 1 ms) */

static void end(void) { hal_spi_deselect(); }

static void begin(uint8_t instruction)
{
    hal_spi_select();
    hal_spi_transfer(instruction);
}

static uint8_t read_reg(uint8_t addr)
{
    begin(INS_READ);
    hal_spi_transfer(addr);
    uint8_t v = hal_spi_transfer(0);
    end();
    return v;
}

static void write_regs(uint8_t addr, const uint8_t *v, uint8_t n)
{
    begin(INS_WRITE);
    hal_spi_transfer(addr);
    for (uint8_t i = 0; i < n; i++)
        hal_spi_transfer(v[i]);
    end();
}

static void write_reg(uint8_t addr, uint8_t v) { write_regs(addr, &v, 1); }

static void bit_modify(uint8_t addr, uint8_t mask, uint8_t v)
{
    begin(INS_BIT_MODIFY);
    hal_spi_transfer(addr);
    hal_spi_transfer(mask);
    hal_spi_transfer(v);
    end();
}

/* section 10: a requested mode is entered once the bus is idle; CANSTAT.OPMOD confirms it */
static uint8_t wait_mode(uint8_t mode)
{
    for (uint8_t i = 0; i < MODE_POLLS; i++)
        if ((read_reg(REG_CANSTAT) & MODE_MASK) == mode)
            return 1;
    return 0;
}

/* SIDH, SIDL, EID8, EID0 of a standard identifier (EXIDE 0), section 3/4 register layouts */
static void std_id(uint8_t *out, uint16_t id)
{
    out[0] = (uint8_t)(id >> 3);
    out[1] = (uint8_t)((id & 7u) << 5);
    out[2] = 0;
    out[3] = 0;
}

uint8_t mcp2515_init(uint16_t rx_id)
{
    uint8_t buf[12];
    hal_spi_deselect();
    begin(INS_RESET);                          /* section 12.2: registers to reset values, */
    end();                                     /* configuration mode */
    if (!wait_mode(MODE_CONFIG) || read_reg(REG_CANCTRL) != CANCTRL_RESET)
        return MCP2515_NO_CHIP;
    /* Configuration-mode-only registers (section 10.1): bit timing, masks and filters. */
    buf[0] = MCP2515_CNF3;
    buf[1] = MCP2515_CNF2;
    buf[2] = MCP2515_CNF1;
    buf[3] = INT_RX0 | INT_RX1 | INT_ERR;      /* CANINTE */
    write_regs(REG_CNF3, buf, 4);
    std_id(buf, 0x7FF);                        /* RXM0 and RXM1: every identifier bit counts */
    std_id(buf + 4, 0x7FF);
    write_regs(REG_RXM0SIDH, buf, 8);
    for (uint8_t i = 0; i < 12; i += 4)        /* RXF0..RXF5: only rx_id */
        std_id(buf + i, rx_id);
    write_regs(REG_RXF0SIDH, buf, 12);
    write_regs(REG_RXF3SIDH, buf, 12);
    write_reg(REG_RXB0CTRL, RXB_BUKT);         /* RXM = 00: filters on; roll over into RXB1 */
    write_reg(REG_RXB1CTRL, 0x00);
    buf[0] = 0;                                /* CANINTF, EFLG: clear */
    buf[1] = 0;
    write_regs(REG_CANINTF, buf, 2);
    write_reg(REG_CANCTRL, MODE_NORMAL);       /* normal mode, one-shot off, CLKOUT off */
    return wait_mode(MODE_NORMAL) ? MCP2515_OK : MCP2515_NO_MODE;
}

uint8_t mcp2515_tx_ready(void)
{
    begin(INS_READ_STATUS);
    uint8_t s = hal_spi_transfer(0);
    end();
    return (uint8_t)!(s & STATUS_TXB0_REQ);
}

void mcp2515_send(const mcp2515_frame_t *f)
{
    uint8_t head[4];
    uint8_t dlc = f->dlc > 8 ? 8 : f->dlc;
    std_id(head, f->id);
    begin(INS_LOAD_TXB0);                      /* SIDH SIDL EID8 EID0 DLC D0.. */
    for (uint8_t i = 0; i < 4; i++)
        hal_spi_transfer(head[i]);
    hal_spi_transfer(dlc);
    for (uint8_t i = 0; i < dlc; i++)
        hal_spi_transfer(f->data[i]);
    end();
    begin(INS_RTS_TXB0);
    end();
}

void mcp2515_tx_abort(void) { bit_modify(REG_TXB0CTRL, TXREQ, 0); }

static void read_rx(uint8_t buffer, mcp2515_frame_t *f)
{
    uint8_t h[5];
    begin((uint8_t)(INS_READ_RXB0 | (buffer << 2)));   /* clears RXnIF when CS rises */
    for (uint8_t i = 0; i < 5; i++)
        h[i] = hal_spi_transfer(0);
    f->id = (uint16_t)(((uint16_t)h[0] << 3) | (h[1] >> 5));
    f->dlc = (uint8_t)(h[4] & 0x0F);
    if (f->dlc > 8)
        f->dlc = 8;
    if (h[1] & (SIDL_IDE | SIDL_SRR))
        f->dlc = 0;                                    /* extended or remote: not ours, no data */
    for (uint8_t i = 0; i < f->dlc; i++)
        f->data[i] = hal_spi_transfer(0);
    end();
}

uint8_t mcp2515_service(mcp2515_frame_t out[2], uint8_t *overflows)
{
    uint8_t n = 0;
    uint8_t intf = read_reg(REG_CANINTF);
    *overflows = 0;
    if (intf & INT_RX0)
        read_rx(0, &out[n++]);
    if (intf & INT_RX1)
        read_rx(1, &out[n++]);
    if (intf & (INT_ERR | INT_MERR)) {
        uint8_t eflg = read_reg(REG_EFLG);
        *overflows = (uint8_t)(((eflg & EFLG_RX0OVR) != 0) + ((eflg & EFLG_RX1OVR) != 0));
        if (eflg & (EFLG_RX0OVR | EFLG_RX1OVR))
            bit_modify(REG_EFLG, EFLG_RX0OVR | EFLG_RX1OVR, 0);
        bit_modify(REG_CANINTF, INT_ERR | INT_MERR, 0);
    }
    return n;
}
