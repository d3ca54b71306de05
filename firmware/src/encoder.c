/* encoder: see encoder.h. Forward is A leading B: 00 -> 01 -> 11 -> 10 (B:A). */
#include "encoder.h"

#include "hal_system.h"

static volatile int32_t count;
static volatile uint16_t errors;
static uint8_t last;

void encoder_init(uint8_t pins)
{
    uint8_t s = hal_irq_save();
    count = 0;
    errors = 0;
    last = (uint8_t)(pins & 3u);
    hal_irq_restore(s);
}

void encoder_on_edge(uint8_t pins)
{
    /* index last << 2 | now: +1 forward, -1 reverse, 0 no change; 2 = both changed */
    static const int8_t table[16] = { 0, 1, -1, 2, -1, 0, 2, 1, 1, 2, 0, -1, 2, -1, 1, 0 };
    pins &= 3u;
    int8_t d = table[(uint8_t)(last << 2) | pins];
    last = pins;
    if (d == 2)
        errors++;
    else
        count += d;
}

int32_t encoder_count(void)
{
    uint8_t s = hal_irq_save();
    int32_t c = count;
    hal_irq_restore(s);
    return c;
}

uint16_t encoder_errors(void)
{
    uint8_t s = hal_irq_save();
    uint16_t e = errors;
    hal_irq_restore(s);
    return e;
}
