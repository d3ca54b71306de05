/* hal_host: the hal_*.h seams for a host build of the firmware (firmware/host/can_host.c).
 *
 * No hardware: interrupts are flags (the host build is single-threaded; can_host.c calls the
 * "interrupts" between main-loop passes), the control timer is ticked by the caller, PWM and the
 * encoder are plain variables, the TWI bus has no device (the gyro reports absent), the EEPROM
 * is 1 KB of RAM, and the UART is absent (the CAN build does not use it). The Timer2 period
 * quantisation is the AVR's (8 us steps), so periods and t_ms match the board. */
#include <setjmp.h>
#include <stdint.h>
#include <string.h>

#include "can_host.h"
#include "hal_eeprom.h"
#include "hal_encoder.h"
#include "hal_pwm.h"
#include "hal_system.h"
#include "hal_timer.h"
#include "hal_twi.h"
#include "hal_uart.h"

uint8_t host_reset_cause = 0x01;   /* PORF */
jmp_buf host_hang_jmp;
uint8_t host_timer_masked, host_tick_pending;
float host_period_s;
int16_t host_pwm;
uint8_t host_eeprom[HAL_EEPROM_SIZE];

static uint8_t irq_flag;
static uint32_t stamp;

__attribute__((constructor)) static void eeprom_erased(void) { memset(host_eeprom, 0xFF, sizeof host_eeprom); }

/* hal_system */
void hal_system_init(void) {}
uint8_t hal_reset_cause(void) { return host_reset_cause; }
void hal_watchdog_enable(void) {}
void hal_watchdog_kick(void) {}
void hal_irq_enable(void) { irq_flag = 1; }
void hal_irq_disable(void) { irq_flag = 0; }
uint8_t hal_irq_save(void)
{
    uint8_t s = irq_flag;
    irq_flag = 0;
    return s;
}
void hal_irq_restore(uint8_t state) { irq_flag = state; }
void hal_sleep_until_irq(void) { irq_flag = 1; }
void hal_hang(void) { longjmp(host_hang_jmp, 1); }
void hal_busy_wait_ms(uint8_t ms) { (void)ms; }   /* host time does not pass here */

/* hal_timer: Timer2 CTC at clk/128 with a postscaler, as hal_timer.c computes it */
float hal_control_timer_start(float period_s)
{
    const float tick = 128.0f / 16000000.0f;
    uint16_t total = (uint16_t)(period_s / tick + 0.5f);
    if (total < 2)
        total = 2;
    uint16_t n = (uint16_t)((total + 255u) / 256u);
    while (total % n && total / n > 1)
        n++;
    uint16_t top = (uint16_t)(total / n);
    if (top > 256)
        top = 256;
    host_period_s = (float)(n * top) * tick;
    return host_period_s;
}
void hal_control_irq_mask(uint8_t masked) { host_timer_masked = masked; }
hal_stamp_t hal_stamp_then_mark(uint8_t mark) { (void)mark; return ++stamp; }
hal_stamp_t hal_mark_then_stamp(uint8_t mark) { (void)mark; return ++stamp; }
void hal_stamp_calibrate(uint8_t mark, hal_stamp_t *from, hal_stamp_t *to)
{
    (void)mark;
    *from = ++stamp;
    *to = ++stamp;
}
uint16_t hal_stamp_cycles(hal_stamp_t from, hal_stamp_t to) { return (uint16_t)(to - from); }

/* hal_pwm, hal_encoder, hal_twi */
void hal_pwm_init(void) { host_pwm = 0; }
void hal_pwm_set(int16_t duty) { host_pwm = duty; }
void hal_encoder_init(void) {}
uint8_t hal_encoder_pins(void) { return 0; }
void hal_twi_init(void) {}
uint8_t hal_twi_write(uint8_t addr7, uint8_t reg, const uint8_t *data, uint8_t n)
{
    (void)addr7, (void)reg, (void)data, (void)n;
    return 1;
}
uint8_t hal_twi_read(uint8_t addr7, uint8_t reg, uint8_t *data, uint8_t n)
{
    (void)addr7, (void)reg, (void)data, (void)n;
    return 1;
}

/* hal_eeprom */
void hal_eeprom_read(uint16_t addr, void *dst, uint8_t n) { memcpy(dst, host_eeprom + addr, n); }
void hal_eeprom_update(uint16_t addr, const void *src, uint8_t n) { memcpy(host_eeprom + addr, src, n); }

/* hal_uart: absent */
void hal_uart_init(uint32_t baud) { (void)baud; }
int16_t hal_uart_getc(void) { return -1; }
uint8_t hal_uart_rx_pending(void) { return 0; }
uint8_t hal_uart_tx_free(void) { return HAL_UART_TX_SIZE - 1; }
void hal_uart_write(const uint8_t *data, uint8_t n) { (void)data, (void)n; }
void hal_uart_tx_hold(uint8_t hold) { (void)hold; }
uint16_t hal_uart_errors(void) { return 0; }
