/* hal_twi for the ATmega328P (TWI module, SDA PC4, SCL PC5). */
#include "hal_twi.h"

#include <avr/io.h>
#include <util/twi.h>

#define TWI_SPIN 2000u   /* about 125 us at 16 MHz per bus event, far above a 400 kHz byte */

static uint8_t wait_int(void)
{
    for (uint16_t i = 0; i < TWI_SPIN; i++)
        if (TWCR & _BV(TWINT))
            return 0;
    return 1;
}

static uint8_t command(uint8_t twcr, uint8_t expect)
{
    TWCR = (uint8_t)(twcr | _BV(TWINT) | _BV(TWEN));
    if (wait_int())
        return 1;
    return (uint8_t)((TW_STATUS != expect) ? 1 : 0);
}

static void stop(void) { TWCR = _BV(TWINT) | _BV(TWEN) | _BV(TWSTO); }

static uint8_t start(uint8_t sla, uint8_t repeated)
{
    if (command(_BV(TWSTA), repeated ? TW_REP_START : TW_START))
        return 1;
    TWDR = sla;
    return command(0, (sla & 1) ? TW_MR_SLA_ACK : TW_MT_SLA_ACK);
}

void hal_twi_init(void)
{
    TWSR = 0;                                   /* prescaler 1 */
    TWBR = (uint8_t)((F_CPU / 400000UL - 16) / 2);
    TWCR = _BV(TWEN);
}

uint8_t hal_twi_write(uint8_t addr7, uint8_t reg, const uint8_t *data, uint8_t n)
{
    uint8_t err = start((uint8_t)(addr7 << 1), 0);
    if (!err) {
        TWDR = reg;
        err = command(0, TW_MT_DATA_ACK);
    }
    for (uint8_t i = 0; !err && i < n; i++) {
        TWDR = data[i];
        err = command(0, TW_MT_DATA_ACK);
    }
    stop();
    return err;
}

uint8_t hal_twi_read(uint8_t addr7, uint8_t reg, uint8_t *data, uint8_t n)
{
    uint8_t err = start((uint8_t)(addr7 << 1), 0);
    if (!err) {
        TWDR = reg;
        err = command(0, TW_MT_DATA_ACK);
    }
    if (!err)
        err = start((uint8_t)((addr7 << 1) | 1), 1);
    for (uint8_t i = 0; !err && i < n; i++) {
        uint8_t last = (uint8_t)(i + 1 == n);
        err = command(last ? 0 : _BV(TWEA), last ? TW_MR_DATA_NACK : TW_MR_DATA_ACK);
        if (!err)
            data[i] = TWDR;
    }
    stop();
    return err;
}
