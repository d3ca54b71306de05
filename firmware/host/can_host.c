/* can_host: see can_host.h. The boot sequence is main.c's, minus what the host has no use for
 * (sleep, watchdog); app.c, params.c, control.c, frame.c, cobs.c, can_link.c and mcp2515.c run
 * unchanged. */
#include "can_host.h"

#include <string.h>

#include "app.h"
#include "can_link.h"
#include "control.h"
#include "encoder.h"
#include "hal_encoder.h"
#include "hal_pwm.h"
#include "hal_system.h"
#include "mcp2515.h"
#include "mcp2515_model.h"
#include "params.h"

static int hung;

int kh_boot(uint8_t reset_cause)
{
    host_reset_cause = reset_cause;
    hal_system_init();
    uint8_t reset = hal_reset_cause();
    uint8_t eeprom = params_load();
    hal_pwm_init();
    hal_encoder_init();
    encoder_init(hal_encoder_pins());
    int status = can_link_init();
    control_set_boot_state((uint8_t)((eeprom != KAPPA_EEPROM_LOADED ? KAPPA_STATE_EEPROM_DEFAULTS : 0) |
                                     ((reset & KAPPA_RESET_WATCHDOG) ? KAPPA_STATE_WATCHDOG_RESET : 0)));
    control_init();
    hal_irq_enable();
    app_init(eeprom, reset);
    return status;
}

int kh_poll(void)
{
    if (hung)
        return -1;
    if (setjmp(host_hang_jmp)) {
        hung = 1;
        return -1;
    }
    int busy = app_poll();
    busy |= can_link_poll();
    (void)control_take_alive();
    return busy ? 1 : 0;
}

int kh_tick(void)
{
    if (hung)
        return -1;
    if (host_timer_masked) {
        host_tick_pending = 1;
        return 0;
    }
    host_tick_pending = 0;
    hal_irq_disable();             /* as on entry to the AVR's interrupt */
    control_on_tick();
    hal_irq_enable();
    return 1;
}

int kh_irq(void)
{
    if (hung || !model_irq_enabled() || !model_int_active())
        return 0;
    can_link_on_interrupt();
    return 1;
}

float kh_period_s(void) { return host_period_s; }
int kh_pwm(void) { return host_pwm; }
uint8_t *kh_eeprom(void) { return host_eeprom; }

int kh_can_deliver(uint32_t id, int extended, int remote, int dlc, const uint8_t *data)
{
    return model_deliver(id, extended, remote, dlc, data);
}

int kh_can_take(uint32_t *id, uint8_t *dlc, uint8_t *data) { return model_take(id, dlc, data); }
void kh_can_set_ack(int ack) { model_set_ack(ack); }
int kh_can_int(void) { return model_int_active(); }
uint8_t kh_can_reg(uint8_t addr) { return model_reg(addr); }
int kh_spi_log(uint8_t *out, int size) { return model_log(out, size); }
void kh_spi_log_clear(void) { model_log_clear(); }
int kh_violations(char *msg, int size) { return model_violations(msg, size); }

void kh_link_stats(uint16_t out[7])
{
    can_link_stats_t s;
    can_link_get_stats(&s);
    uint16_t v[7] = { s.rx_chunks, s.rx_lost, s.rx_bad, s.rx_overflow, s.chip_overflows, s.tx_chunks,
                      s.tx_aborted };
    memcpy(out, v, sizeof v);
}

int kh_constants(uint32_t out[8])
{
    uint32_t v[8] = { CAN_LINK_HOST_TO_BOARD_ID, CAN_LINK_BOARD_TO_HOST_ID, KAPPA_CAN_NODE, CAN_LINK_CHUNK,
                      (uint32_t)KAPPA_CAN_OSC_HZ, (uint32_t)KAPPA_CAN_BITRATE,
                      (uint32_t)MCP2515_CNF1 << 16 | (uint32_t)MCP2515_CNF2 << 8 | MCP2515_CNF3,
                      CAN_LINK_TX_STUCK_POLLS };
    memcpy(out, v, sizeof v);
    return 8;
}
