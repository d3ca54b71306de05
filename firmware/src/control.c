/* control: see control.h. */
#include "control.h"

#include <math.h>
#include <string.h>

#include "encoder.h"
#include "float_bits.h"
#include "gyro.h"
#include "hal_pwm.h"
#include "hal_system.h"
#include "hal_timer.h"
#include "hal_uart.h"
#include "controller.h"
#include "motor.h"
#include "params.h"
#include "reference.h"

#define TWO_PI 6.2831853f
/* a law that uses the gyro rate (KAPPA_VELOCITY_FROM_GYRO) has no damping without it: a gyro
 * that stops answering disarms it, and the fault stays until DISARM */
#define LATCHED_FAULTS (KAPPA_STATE_FAULT_NAN | KAPPA_STATE_FAULT_HEARTBEAT | KAPPA_STATE_FAULT_RANGE | \
                        (KAPPA_VELOCITY_FROM_GYRO ? KAPPA_STATE_FAULT_GYRO : 0))

static volatile uint8_t busy, armed, alive, faults, boot_bits, poison, stall, telemetry_ready;
static volatile uint16_t tick16, last_heard, overruns, cycles_max, cycles_last, period_cycles_max;
static volatile uint32_t uptime_ms;
static uint16_t us_acc, period_us, heartbeat_ticks, stamp_overhead;
static uint8_t decimation, decim_count, gyro_on, gyro_ok;
static float period_s, applied_ts, rad_per_count;
static motor_model_t motor;
static float rate_hat;               /* the ESO's rate estimate of the previous period [rad/s] */
static volatile uint8_t duty_saturated;   /* this period the motor limited the torque */
static volatile uint16_t saturated_periods;
static float torque_delivered;       /* the motor's torque at this period's duty and rate_hat [N m] */
#if defined(KAPPA_USE_FIXED) && KAPPA_USE_FIXED
static kappa_q_t step_q;             /* the ESO state with one sample's Q inputs and outputs */
static kappa_state_t *const state = &step_q.s;
#else
static kappa_state_t state_storage;
static kappa_state_t *const state = &state_storage;
#endif
static reference_t ref;
static telemetry_record_t snap;      /* kappa: filled in by control_take_telemetry */
static uint8_t snap_reduced;

/* The stamps and their markers are taken with interrupts off, so an interrupt is either inside
 * both intervals (stamps and simavr markers) or outside both. */
static inline hal_stamp_t stamp_begin(void)
{
    return hal_stamp_then_mark(HAL_MARK_STEP_BEGIN);
}

static inline hal_stamp_t stamp_end(void)
{
    return hal_mark_then_stamp(HAL_MARK_STEP_END);
}

/* Cycles the two stamps add to the cycles between their markers: subtracted, so a step reports
 * the cycles between its two markers (checked against simavr's marker log by
 * tests/test_firmware_loop.py). The calibration's markers are 1 cycle apart. */
static void calibrate(void)
{
    hal_stamp_t a, b;
    hal_stamp_calibrate(HAL_MARK_CALIBRATE, &a, &b);
    stamp_overhead = (uint16_t)(hal_stamp_cycles(a, b) - 1u);
}

static uint16_t stamped_cycles(hal_stamp_t a, hal_stamp_t b)
{
    return (uint16_t)(hal_stamp_cycles(a, b) - stamp_overhead);
}

static void record_cycles(hal_stamp_t a, hal_stamp_t b)
{
    uint16_t c = stamped_cycles(a, b);
    cycles_last = c;
    if (c > cycles_max)
        cycles_max = c;
}

#if defined(KAPPA_USE_FIXED) && KAPPA_USE_FIXED
/* The timed step of the fixed-point build: kappa_step_q alone, as `kappa bench` times it. The
 * inputs are rounded to their Q formats before the first stamp and the outputs scaled back to
 * float after the second. A non-finite input goes through kappa_step untimed (u = 0, no ESO
 * update) and reports 0 cycles. */
static float timed_step(const kappa_input_t *in, kappa_output_t *out, const kappa_derived_t *derived)
{
    if (!kappa_input_to_q(in, &step_q.in)) {
        cycles_last = 0;
        return kappa_step(state, derived, in, out);
    }
    hal_uart_tx_hold(1);
    hal_stamp_t a = stamp_begin();
    kappa_step_q(&step_q, derived);
    hal_stamp_t b = stamp_end();
    hal_uart_tx_hold(0);
    record_cycles(a, b);
    return kappa_output_from_q(&step_q.out, out);
}
#else
/* The timed step; interrupts stay on, transmission waits. Returns the clamped torque. */
static float timed_step(const kappa_input_t *in, kappa_output_t *out, const kappa_derived_t *derived)
{
    hal_uart_tx_hold(1);
    hal_stamp_t a = stamp_begin();
    float u = kappa_step(state, derived, in, out);
    hal_stamp_t b = stamp_end();
    hal_uart_tx_hold(0);
    record_cycles(a, b);
    return u;
}
#endif

/* The declared torque bounds [N m] of eq. 21 in float: max(U_min, -limit), min(U_max, limit)
 * (the float build's derived constants hold them as they are; the fixed-point build's hold Q ones) */
static void declared_bounds(float *lo, float *hi)
{
#if defined(KAPPA_USE_FIXED) && KAPPA_USE_FIXED
    float limit = params.spec.values[KAPPA_PARAM_TORQUE_LIMIT];
    *lo = fmaxf(-limit, KAPPA_U_MIN);
    *hi = fminf(limit, KAPPA_U_MAX);
#else
    *lo = params.derived.u_lo;
    *hi = params.derived.u_hi;
#endif
}

/* One armed step with the bounds of eq. 21 for this period: the tighter of the declared ones and
 * the torque the motor can deliver at rate_hat, always inside the declared ones (where they do not
 * overlap, both at the declared bound nearest the motor's range: sim/motor.py tightened_bounds).
 * The float build runs the law with them (the ESO predicts with the torque asked for); the
 * fixed-point build's bounds are Q constants of its derived set, so it clamps the law's torque
 * after the step (its ESO then predicts with the declared clamp's torque).
 * *limited: a motor bound was the active one. */
static __attribute__((noinline)) float bounded_step(const kappa_input_t *in, kappa_output_t *out, uint8_t *limited)
{
    float dlo, dhi, lo, hi;
    declared_bounds(&dlo, &dhi);
    motor_torque_range(&motor, rate_hat, &lo, &hi);
    lo = fminf(fmaxf(lo, dlo), dhi);
    hi = fmaxf(fminf(hi, dhi), lo);
#if defined(KAPPA_USE_FIXED) && KAPPA_USE_FIXED
    float u = timed_step(in, out, &params.derived);
    if (u > hi)                      /* comparisons, not fminf: a NaN stays NaN for the fault check */
        u = hi;
    else if (u < lo)
        u = lo;
    out->u = u;
#else
    static kappa_derived_t period_derived;
    period_derived = params.derived;
    period_derived.u_lo = lo;
    period_derived.u_hi = hi;
    float u = timed_step(in, out, &period_derived);
#endif
    *limited = (uint8_t)((u >= hi && hi < dhi) || (u <= lo && lo > dlo));
    return u;
}

static uint8_t all_finite(const kappa_input_t *in, const kappa_output_t *out, float u)
{
    return (uint8_t)(finite_f32(in->y) && finite_f32(in->gyro) && finite_f32(in->r) && finite_f32(in->rd) &&
                     finite_f32(in->rdd) && finite_f32(u) && finite_f32(out->u_unc) &&
                     finite_f32(out->xh[0]) && finite_f32(out->xh[1]) && finite_f32(out->xh[2]));
}

/* the spec's declared position range is the premise of the law and of the fixed-point proof; a
 * finite angle outside it (an inverted encoder, a slipping coupling) stops the motor. NaN is not
 * outside: the step's own check reports it as fault_nan. */
static __attribute__((noinline)) uint8_t outside_position_range(float y)   /* one copy for tick and ARM */
{
    int32_t o = order_f32(y);
    return (uint8_t)(finite_f32(y) &&
                     (o < order_f32(KAPPA_RANGE_POSITION_MIN) || o > order_f32(KAPPA_RANGE_POSITION_MAX)));
}

/* torque 0 first, then the flag: called from the tick or with the tick masked */
static void disarm_now(void)
{
    hal_pwm_set(0);
    armed = 0;
    hal_mark(HAL_MARK_DISARM);
}

void control_init(void)
{
    hal_pwm_set(0);
    applied_ts = -1.0f;
    control_apply_params();
    calibrate();
}

void control_apply_params(void)
{
    hal_control_irq_mask(1);
    float ts = params.spec.values[KAPPA_PARAM_SAMPLE_TIME];
    if (ts != applied_ts) {
        period_s = hal_control_timer_start(ts);   /* restarts the period: only on a change */
        applied_ts = ts;
        period_us = (uint16_t)lroundf(period_s * 1e6f);
    }
    float hb = PARAM_BOARD(KAPPA_BOARD_PARAM_HEARTBEAT_TIMEOUT) / period_s;
    heartbeat_ticks = hb < 1.0f ? 1u : (uint16_t)lroundf(hb);
    decimation = (uint8_t)PARAM_BOARD(KAPPA_BOARD_PARAM_TELEMETRY_DECIMATION);
    float counts = 4.0f * PARAM_BOARD(KAPPA_BOARD_PARAM_ENCODER_PPR);
    rad_per_count = (PARAM_BOARD(KAPPA_BOARD_PARAM_ENCODER_INVERT) != 0.0f ? -TWO_PI : TWO_PI) / counts;
    motor_configure(&motor, PARAM_BOARD(KAPPA_BOARD_PARAM_MOTOR_TORQUE_CONSTANT),
                    PARAM_BOARD(KAPPA_BOARD_PARAM_MOTOR_RESISTANCE),
                    PARAM_BOARD(KAPPA_BOARD_PARAM_MOTOR_SUPPLY_VOLTAGE),
                    PARAM_BOARD(KAPPA_BOARD_PARAM_MOTOR_GEAR_RATIO),
                    PARAM_BOARD(KAPPA_BOARD_PARAM_MOTOR_BACKEMF) != 0.0f,
                    (int16_t)HAL_PWM_PERIOD, (int16_t)(HAL_PWM_PERIOD - 1));
    reference_configure(&ref, (uint8_t)params.spec.values[KAPPA_PARAM_REFERENCE_MODE],
                        params.spec.values[KAPPA_PARAM_REFERENCE_AMPLITUDE],
                        params.spec.values[KAPPA_PARAM_REFERENCE_FREQUENCY], period_s);
    uint8_t want_gyro = PARAM_BOARD(KAPPA_BOARD_PARAM_GYRO_ENABLE) != 0.0f;
    if (want_gyro && !gyro_on)
        gyro_ok = (uint8_t)(gyro_init() == 0);
    gyro_on = want_gyro;
    hal_mark(HAL_MARK_PARAMS_APPLIED);
    hal_control_irq_mask(0);
}

uint8_t control_set_param(uint8_t id, float value)
{
    /* only the main loop arms, so `armed` holds until the set is done; params_set publishes the
     * derived constants with the tick held back for their copy alone */
    uint8_t status = params_set(id, value, armed);
    /* control_apply_params reads the board parameters, the sample time and the reference's;
     * the gains and the torque limit reach the step through the derived constants alone */
    if (status == KAPPA_STATUS_OK &&
        (id >= KAPPA_BOARD_PARAM_BASE || id == KAPPA_PARAM_SAMPLE_TIME || id == KAPPA_PARAM_REFERENCE_MODE ||
         id == KAPPA_PARAM_REFERENCE_AMPLITUDE || id == KAPPA_PARAM_REFERENCE_FREQUENCY))
        control_apply_params();
    return status;
}

void control_on_tick(void)
{
    if (busy) {
        overruns++;
        return;
    }
    busy = 1;
    const uint16_t overruns_before = overruns;
    hal_stamp_t tick_begin = hal_stamp_then_mark(HAL_MARK_TICK_BEGIN);
    hal_irq_enable();                /* nested: UART and encoder interrupts run during the step */
    if (stall) {                     /* DEBUG stall: this period's work outlasts the next ones */
        stall = 0;
        hal_busy_wait_ms(KAPPA_DEBUG_STALL_MS);
    }

    tick16++;
    us_acc += period_us;
    while (us_acc >= 1000u) {
        us_acc -= 1000u;
        uptime_ms++;
    }
    alive = 1;

    kappa_input_t in;
    in.y = (float)encoder_count() * rad_per_count;
    if (poison) {
        poison = 0;
        in.y = NAN;
    }
    if (armed && outside_position_range(in.y)) {
        faults |= KAPPA_STATE_FAULT_RANGE;
        disarm_now();                /* before this period's step: no torque from outside the range */
        hal_mark(HAL_MARK_FAULT_RANGE);
    }
    in.gyro = 0.0f;
    if (gyro_on) {
        gyro_ok = (uint8_t)(gyro_ok ? gyro_read(2, &in.gyro) == 0 : gyro_init() == 0);
        if (!gyro_ok)
            in.gyro = 0.0f;
    }
    if (KAPPA_VELOCITY_FROM_GYRO && armed && !(gyro_on && gyro_ok)) {
        faults |= KAPPA_STATE_FAULT_GYRO;
        disarm_now();
        hal_mark(HAL_MARK_FAULT_GYRO);
    }
    in.r = in.rd = in.rdd = 0.0f;

    if (armed && (uint16_t)(tick16 - last_heard) > heartbeat_ticks) {
        faults |= KAPPA_STATE_FAULT_HEARTBEAT;
        disarm_now();
        hal_mark(HAL_MARK_HEARTBEAT_LOST);
    }

    kappa_output_t out = { 0.0f, 0.0f, { in.y, 0.0f, 0.0f } };
    float u = 0.0f;
    uint8_t reduced = 0;             /* kappa = u / u_unc is due (else 1) */
    if (armed) {
        reference_sample_t rs;
        reference_next(&ref, &rs);
        in.r = rs.r;
        in.rd = rs.rd;
        in.rdd = rs.rdd;
        uint8_t limited, clipped;
        u = bounded_step(&in, &out, &limited);
        if (!all_finite(&in, &out, u)) {
            faults |= KAPPA_STATE_FAULT_NAN;
            disarm_now();
            hal_mark(HAL_MARK_FAULT_NAN);
            u = 0.0f;
            torque_delivered = 0.0f;
            duty_saturated = 0;
        } else {
            int16_t counts = motor_duty(&motor, u, rate_hat, &clipped);
            hal_pwm_set(counts);
            torque_delivered = motor_delivered(&motor, counts, rate_hat);
            duty_saturated = (uint8_t)(limited | clipped);
            if (duty_saturated)
                saturated_periods++;
            rate_hat = out.xh[1];
            reduced = 1;
        }
    } else {
        torque_delivered = 0.0f;
        duty_saturated = 0;
    }

    if (decimation && ++decim_count >= decimation) {
        decim_count = 0;
        snap.t_ms = uptime_ms;
        snap.y = in.y;
        snap.gyro = in.gyro;
        snap.r = in.r;
        snap.u = u;
        snap.u_unc = out.u_unc;
        snap_reduced = reduced;
        snap.xh1 = out.xh[0];
        snap.xh2 = out.xh[1];
        snap.xh3 = out.xh[2];
        snap.step_cycles = cycles_last;
        snap.overruns = overruns;
        snap.torque_delivered = torque_delivered;
        snap.duty_saturated = duty_saturated;
        telemetry_ready = 1;
    }

    hal_irq_disable();
    uint16_t work = stamped_cycles(tick_begin, hal_mark_then_stamp(HAL_MARK_TICK_END));
    if (overruns != overruns_before)
        work = UINT16_MAX;           /* longer than a period: beyond the stamps' exact range */
    if (work > period_cycles_max)
        period_cycles_max = work;
    busy = 0;
}

uint8_t control_arm(void)
{
    if (faults & LATCHED_FAULTS)
        return KAPPA_STATUS_FAULT;
    if (KAPPA_VELOCITY_FROM_GYRO && !(gyro_on && gyro_ok))
        return KAPPA_STATUS_NO_GYRO;
    hal_control_irq_mask(1);
    float y0 = (float)encoder_count() * rad_per_count;
    if (!armed && outside_position_range(y0)) {
        hal_control_irq_mask(0);
        return KAPPA_STATUS_POSITION_OUT_OF_RANGE;
    }
    if (!armed) {
        kappa_state_init(state, y0);
        rate_hat = 0.0f;
        reference_start(&ref);
        last_heard = tick16;
        armed = 1;
        hal_mark(HAL_MARK_ARM);
    }
    hal_control_irq_mask(0);
    return KAPPA_STATUS_OK;
}

void control_disarm(void)
{
    hal_control_irq_mask(1);
    disarm_now();
    faults = 0;
    hal_control_irq_mask(0);
}

uint8_t control_armed(void) { return armed; }

uint8_t control_state(void)
{
    uint8_t bits = (uint8_t)(faults | boot_bits);
    if (armed)
        bits |= KAPPA_STATE_ARMED;
    if (gyro_on && !gyro_ok)
        bits |= KAPPA_STATE_FAULT_GYRO;
    if (overruns)
        bits |= KAPPA_STATE_OVERRUN;
    return bits;
}

void control_set_boot_state(uint8_t bits) { boot_bits = bits; }

void control_heard_host(void)
{
    uint8_t s = hal_irq_save();
    last_heard = tick16;
    hal_irq_restore(s);
}

uint8_t control_take_alive(void)
{
    uint8_t s = hal_irq_save();
    uint8_t a = alive;
    alive = 0;
    hal_irq_restore(s);
    return a;
}

uint8_t control_take_telemetry(telemetry_record_t *rec)
{
    uint8_t s = hal_irq_save();
    uint8_t ready = telemetry_ready;
    uint8_t reduced = snap_reduced;
    if (ready) {
        memcpy(rec, &snap, sizeof snap);
        telemetry_ready = 0;
    }
    hal_irq_restore(s);
    /* eq. 22 here, outside the control period: only telemetry reports kappa */
    if (ready)
        rec->kappa = reduced ? kappa_reduction_factor(rec->u, rec->u_unc, &params.derived) : 1.0f;
    return ready;
}

void control_stream_reference(float r, float rd, float rdd)
{
    uint8_t s = hal_irq_save();
    ref.streamed.r = r;
    ref.streamed.rd = rd;
    ref.streamed.rdd = rdd;
    hal_irq_restore(s);
}

void control_pil_step(const kappa_msg_pil_step_t *req, kappa_msg_pil_result_t *res)
{
    memset(res, 0, sizeof *res);
    if (armed) {
        res->status = KAPPA_STATUS_ARMED;
        res->state = control_state();
        return;
    }
    kappa_input_t in = { req->y, req->gyro, req->r, req->rd, req->rdd };
    kappa_output_t out;
    hal_control_irq_mask(1);         /* the step is timed alone: no tick in between */
    if (req->flags & KAPPA_PIL_RESET)
        kappa_state_init(state, req->y);
    float u = timed_step(&in, &out, &params.derived);
    hal_control_irq_mask(0);
    if (!all_finite(&in, &out, u)) {
        faults |= KAPPA_STATE_FAULT_NAN;
        hal_mark(HAL_MARK_FAULT_NAN);
        u = 0.0f;
        res->kappa = 1.0f;
    } else {
        res->kappa = kappa_reduction_factor(u, out.u_unc, &params.derived);
    }
    res->status = KAPPA_STATUS_OK;
    res->state = control_state();
    res->cycles = cycles_last;
    res->u = u;
    res->u_unc = out.u_unc;
    res->xh[0] = out.xh[0];
    res->xh[1] = out.xh[1];
    res->xh[2] = out.xh[2];
}

void control_poison_next(void) { poison = 1; }

void control_stall_next(void) { stall = 1; }

uint16_t control_saturated_periods(void)
{
    uint8_t s = hal_irq_save();
    uint16_t v = saturated_periods;
    hal_irq_restore(s);
    return v;
}

uint8_t control_duty_saturated(void) { return duty_saturated; }

uint16_t control_overruns(void)
{
    uint8_t s = hal_irq_save();
    uint16_t v = overruns;
    hal_irq_restore(s);
    return v;
}

uint16_t control_cycles_max(void)
{
    uint8_t s = hal_irq_save();
    uint16_t v = cycles_max;
    hal_irq_restore(s);
    return v;
}

uint16_t control_period_cycles_max(void)
{
    uint8_t s = hal_irq_save();
    uint16_t v = period_cycles_max;
    hal_irq_restore(s);
    return v;
}

uint32_t control_uptime_ms(void)
{
    uint8_t s = hal_irq_save();
    uint32_t v = uptime_ms;
    hal_irq_restore(s);
    return v;
}
