/* control: the control period (measure -> kappa_step -> actuate), arming, failsafes, PIL.
 *
 * control_on_tick() runs from the timer interrupt every sample_time. It re-enables interrupts
 * at once (the UART and encoder must not wait behind a 5000-cycle step); a tick that arrives
 * while the previous one still runs is counted as an overrun and skipped. Output is zero unless
 * armed; armed, it disarms (torque 0) when the host has been silent for heartbeat_timeout, and
 * on any non-finite input or output of the step (STATE_FAULT_NAN, latched until DISARM). */
#ifndef KAPPA_CONTROL_H
#define KAPPA_CONTROL_H

#include <stdint.h>

#include "kappa_protocol.h"
#include "telemetry.h"

void control_init(void);             /* after the parameters are loaded */
void control_on_tick(void);          /* from the timer interrupt, interrupts disabled */
/* Re-read the parameters (timer period, motor model, ...): call after any change. */
void control_apply_params(void);
/* PARAM_SET with the tick held back while the table changes; while armed, a parameter classed
 * disarmed_only is refused (STATUS_ARMED) and a lower_only one above its value in force
 * (STATUS_ARMED_RAISE), the value kept. Returns KAPPA_STATUS_*. */
uint8_t control_set_param(uint8_t id, float value);
uint8_t control_arm(void);           /* KAPPA_STATUS_* */
void control_disarm(void);           /* also clears latched faults */
uint8_t control_armed(void);
uint8_t control_state(void);         /* KAPPA_STATE_* bits */
void control_set_boot_state(uint8_t bits);
void control_heard_host(void);       /* a valid frame arrived: the heartbeat */
uint8_t control_take_alive(void);    /* 1 if the loop ran since the last call (watchdog) */
uint8_t control_take_telemetry(telemetry_record_t *rec);   /* 1 if a new record was copied */
void control_stream_reference(float r, float rd, float rdd);
/* One step on host-supplied measurements (disarmed only): fills the PIL_RESULT payload. */
void control_pil_step(const kappa_msg_pil_step_t *req, kappa_msg_pil_result_t *res);
void control_poison_next(void);      /* DEBUG: next measurement is NaN */
void control_stall_next(void);       /* DEBUG: next period's work KAPPA_DEBUG_STALL_MS longer */
uint16_t control_overruns(void);
uint16_t control_saturated_periods(void);   /* armed periods in which the motor limited the torque */
uint8_t control_duty_saturated(void);       /* the last period's */
uint16_t control_cycles_max(void);
uint16_t control_period_cycles_max(void);   /* the longest tick (exact below 16384 cycles) */
uint32_t control_uptime_ms(void);

#endif
