/* can_host: the CAN firmware built for the host as a shared library, driven from Python
 * (host/can_sim.py): kh_boot() is main()'s start-up, kh_poll() one pass of its main loop,
 * kh_tick() the control-timer interrupt, kh_irq() the MCP2515 INT-pin interrupt; the kh_can_*
 * calls are the CAN bus side of the MCP2515 model (mcp2515_model.h). */
#ifndef KAPPA_CAN_HOST_H
#define KAPPA_CAN_HOST_H

#include <setjmp.h>
#include <stdint.h>

extern uint8_t host_reset_cause;
extern jmp_buf host_hang_jmp;
extern uint8_t host_timer_masked, host_tick_pending;
extern float host_period_s;
extern int16_t host_pwm;
extern uint8_t host_eeprom[];

int kh_boot(uint8_t reset_cause);   /* returns can_link_init()'s MCP2515_* result */
int kh_poll(void);                  /* 1 work pending, 0 idle, -1 the firmware hung (DEBUG HANG) */
int kh_tick(void);                  /* 1 ran, 0 held back (timer masked), -1 hung */
int kh_irq(void);                   /* 1 if the INT-pin interrupt ran */
float kh_period_s(void);
int kh_pwm(void);
uint8_t *kh_eeprom(void);           /* HAL_EEPROM_SIZE bytes */
int kh_can_deliver(uint32_t id, int extended, int remote, int dlc, const uint8_t *data);
int kh_can_take(uint32_t *id, uint8_t *dlc, uint8_t *data);
void kh_can_set_ack(int ack);
int kh_can_int(void);
uint8_t kh_can_reg(uint8_t addr);
int kh_spi_log(uint8_t *out, int size);
void kh_spi_log_clear(void);
int kh_violations(char *msg, int size);
void kh_link_stats(uint16_t out[7]);   /* can_link_stats_t in field order */
int kh_constants(uint32_t out[8]);     /* ids, node, chunk, osc, bitrate, CNF1..3 */

#endif
