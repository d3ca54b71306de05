/* app: see app.h. Runs in the main loop only (never in an interrupt).
 *
 * Nothing here waits for the link. One pass (app_poll) parses at most APP_RX_BYTES_PER_PASS
 * received bytes and dispatches at most APP_FRAMES_PER_PASS frames; every frame it writes goes
 * into the transmit ring only if it fits there at once (so a pass writes at most a ring's worth).
 * An answer that does not fit is held, one at a time, and goes out first when the ring drains;
 * a newer answer replaces a held one, which is dropped and counted (COUNTERS.tx_replies_dropped),
 * as is a TELEMETRY frame without room (COUNTERS.tx_dropped). So a host flooding the link at line
 * rate with any request costs answers, never the watchdog (main.c kicks it after every pass),
 * the control period (a timer interrupt) or the heartbeat failsafe. */
#include "app.h"

#include <stddef.h>
#include <string.h>

#include "control.h"
#include "encoder.h"
#include "frame.h"
#include "hal_system.h"
#include "hal_uart.h"
#include "controller.h"
#include "kappa_config.h"
#include "params.h"
#include "telemetry.h"

/* The protocol's byte link: the UART, or CAN through the MCP2515 with KAPPA_CAN=1
 * (can_link.h, firmware/PROTOCOL_CAN.md). COUNTERS.uart_errors then counts CAN link errors. */
#if KAPPA_CAN
#include "can_link.h"
#define link_getc can_link_getc
#define link_rx_pending can_link_rx_pending
#define link_tx_free can_link_tx_free
#define link_write can_link_write
#define link_errors can_link_errors
#define LINK_TX_SIZE CAN_LINK_TX_SIZE
#else
#define link_getc hal_uart_getc
#define link_rx_pending hal_uart_rx_pending
#define link_tx_free hal_uart_tx_free
#define link_write hal_uart_write
#define link_errors hal_uart_errors
#define LINK_TX_SIZE HAL_UART_TX_SIZE
#endif

#define APP_FRAMES_PER_PASS 2u      /* valid frames dispatched per pass of the main loop */
#define APP_RX_BYTES_PER_PASS 64u   /* received bytes parsed per pass (a receive ring's worth) */

static frame_rx_t rx;
static uint8_t tx_seq;
static uint16_t tx_dropped;        /* TELEMETRY frames without room */
static uint16_t replies_dropped;   /* answers without room while another was held */
static uint8_t eeprom_status, reset_cause;
static uint16_t param_hash;        /* of the flash table: computed once, HELLO answers at line rate */
static uint8_t list_next = 0xFF;   /* next PARAM_INFO index to send, 0xFF: none */

static struct {                    /* the answer waiting for transmit room */
    uint8_t id;                    /* its message id; 0: none held */
    uint8_t len;
    uint8_t payload[KAPPA_MAX_PAYLOAD];
} held;

/* Write a frame if the transmit ring has room for all of it now; 1 if written. The sequence
 * number is taken here, so frames leave numbered in the order they are written. */
static uint8_t try_send(uint8_t id, const void *payload, uint8_t len)
{
    if (link_tx_free() < FRAME_WIRE_LEN(len))
        return 0;
    uint8_t wire[FRAME_WIRE_MAX];
    uint8_t n = frame_encode(wire, id, tx_seq, frame_tx_crc_extra(id), payload, len);
    tx_seq++;
    link_write(wire, n);
    return 1;
}

/* Send the held answer if it fits now; 1 if none is held (any more). */
static uint8_t flush_held(void)
{
    if (held.id && try_send(held.id, held.payload, held.len))
        held.id = 0;
    return (uint8_t)(held.id == 0);
}

/* An answer to a request: sent now if it fits and none is held, else held until it fits. An
 * answer already held gives way to the newer one (dropped and counted): answers leave in the
 * order of their requests, and the last request's answer, the one that tells how things stand
 * now, always leaves. */
static void send(uint8_t id, const void *payload, uint8_t len)
{
    if (!held.id && try_send(id, payload, len))
        return;
    if (held.id)
        replies_dropped++;
    held.id = id;
    held.len = len;
    memcpy(held.payload, payload, len);
}

static void send_ack(const frame_t *f, uint8_t status)
{
    kappa_msg_ack_t a = { f->id, f->seq, status };
    send(KAPPA_MSG_ACK, &a, sizeof a);
}

/* bytes of a string literal that go into a NUL-padded field (cut to the field, as strncpy) */
#define TEXT_FIELD(text, field) (sizeof(text) - 1 < sizeof(field) ? sizeof(text) - 1 : sizeof(field))

static void send_hello(uint16_t request_seq)
{
    kappa_msg_hello_t h;
    memset(&h, 0, sizeof h);
    h.request_seq = request_seq;
    h.protocol_hash = KAPPA_PROTOCOL_HASH;
    h.spec_hash = (uint32_t)KAPPA_SPEC_HASH;
    h.param_hash = param_hash;
    h.firmware_version = KAPPA_FIRMWARE_VERSION;
    h.param_count = PARAMS_COUNT;
    h.telemetry_count = TELEMETRY_FIELD_COUNT;
    h.telemetry_hash = KAPPA_TELEMETRY_HASH;
    h.state = control_state();
    h.eeprom = eeprom_status;
    h.reset_cause = reset_cause;
    memcpy(h.spec_name, KAPPA_SPEC_NAME, TEXT_FIELD(KAPPA_SPEC_NAME, h.spec_name));
    memcpy(h.eso, KAPPA_DISCRETISATION, TEXT_FIELD(KAPPA_DISCRETISATION, h.eso));
    h.model_assisted = KAPPA_MODEL_ASSISTED;
    h.velocity_gyro = KAPPA_VELOCITY_FROM_GYRO;
    h.innovation_limit = KAPPA_INNOVATION_LIMIT;
    h.generator_version = KAPPA_GENERATOR_VERSION_CODE;
    h.numeric = KAPPA_NUMERIC_CODE;
    send(KAPPA_MSG_HELLO, &h, sizeof h);
}

static void send_param_value(uint8_t id, uint8_t status)
{
    float value = 0.0f;
    params_get(id, &value);
    kappa_msg_param_value_t v = { id, status, value };
    send(KAPPA_MSG_PARAM_VALUE, &v, sizeof v);
}

/* COUNTERS opens with the receiver's counters in frame_counters_t's order: one copy */
typedef char counters_open_with_the_receivers[
    (offsetof(kappa_msg_counters_t, rx_seq_gaps) == offsetof(frame_counters_t, seq_gaps) &&
     offsetof(kappa_msg_counters_t, rx_bad_crc) == offsetof(frame_counters_t, bad_crc) &&
     sizeof(frame_counters_t) == offsetof(kappa_msg_counters_t, uart_errors)) ? 1 : -1];

static void send_counters(void)
{
    kappa_msg_counters_t m;
    memcpy(&m, &rx.counters, sizeof rx.counters);
    m.uart_errors = link_errors();
    m.tx_dropped = tx_dropped;
    m.tx_replies_dropped = replies_dropped;
    m.overruns = control_overruns();
    m.cycles_max = control_cycles_max();
    m.period_cycles_max = control_period_cycles_max();
    m.uptime_ms = control_uptime_ms();
    m.state = control_state();
    m.saturated_periods = control_saturated_periods();
    send(KAPPA_MSG_COUNTERS, &m, sizeof m);
}

/* EEPROM commands: refused while armed (a save blocks for ~3 ms per changed byte). */
static uint8_t eeprom_command(uint8_t id)
{
    if (control_armed())
        return KAPPA_STATUS_ARMED;
    if (id == KAPPA_MSG_PARAM_SAVE) {
        params_save();
        return KAPPA_STATUS_OK;
    }
    uint8_t status = KAPPA_STATUS_OK;
    if (id == KAPPA_MSG_PARAM_LOAD) {
        if (params_load() != KAPPA_EEPROM_LOADED)
            status = KAPPA_STATUS_EEPROM_INVALID;   /* and the defaults are in force */
    } else {
        params_defaults();
    }
    control_apply_params();
    return status;
}

static void dispatch(const frame_t *f)
{
    const uint8_t *p = f->payload;
    switch (f->id) {
    case KAPPA_MSG_HELLO_REQUEST:
        send_hello(f->seq);
        break;
    case KAPPA_MSG_PARAM_LIST:
        if (list_next < PARAMS_COUNT)               /* a listing restarted: what it had left */
            replies_dropped = (uint16_t)(replies_dropped + (PARAMS_COUNT - list_next));
        list_next = p[0];
        break;
    case KAPPA_MSG_PARAM_GET: {
        float v;
        send_param_value(p[0], params_get(p[0], &v));
        break;
    }
    case KAPPA_MSG_PARAM_SET: {
        kappa_msg_param_set_t m;
        memcpy(&m, p, sizeof m);
        send_param_value(m.id, control_set_param(m.id, m.value));
        break;
    }
    case KAPPA_MSG_PARAM_SAVE:
    case KAPPA_MSG_PARAM_LOAD:
    case KAPPA_MSG_PARAM_RESET:
        send_ack(f, eeprom_command(f->id));
        break;
    case KAPPA_MSG_ARM:
        send_ack(f, control_arm());
        break;
    case KAPPA_MSG_DISARM:
        control_disarm();
        send_ack(f, KAPPA_STATUS_OK);
        break;
    case KAPPA_MSG_HEARTBEAT:
        break;
    case KAPPA_MSG_REFERENCE: {
        kappa_msg_reference_t m;
        memcpy(&m, p, sizeof m);
        control_stream_reference(m.r, m.rd, m.rdd);
        break;
    }
    case KAPPA_MSG_PIL_STEP: {
        kappa_msg_pil_step_t m;
        kappa_msg_pil_result_t r;
        memcpy(&m, p, sizeof m);
        control_pil_step(&m, &r);
        send(KAPPA_MSG_PIL_RESULT, &r, sizeof r);
        break;
    }
    case KAPPA_MSG_COUNTERS_REQUEST:
        send_counters();
        break;
    case KAPPA_MSG_DEBUG: {
        kappa_msg_debug_t m;
        memcpy(&m, p, sizeof m);
        if (m.magic != KAPPA_DEBUG_MAGIC) {
            send_ack(f, KAPPA_STATUS_BAD_REQUEST);
        } else if (m.action == KAPPA_DEBUG_HANG) {
            send_ack(f, KAPPA_STATUS_OK);
            while (!flush_held() || link_tx_free() < LINK_TX_SIZE - 1) {
            }                                          /* let the ACK out first (two rings' time) */
            hal_hang();
        } else if (m.action == KAPPA_DEBUG_POISON) {
            control_poison_next();
            send_ack(f, KAPPA_STATUS_OK);
        } else if (m.action == KAPPA_DEBUG_STALL) {
            control_stall_next();
            send_ack(f, KAPPA_STATUS_OK);
        } else {
            send_ack(f, KAPPA_STATUS_BAD_REQUEST);
        }
        break;
    }
    default:
        break;                                         /* frame_rx_lookup knows no other id */
    }
}

void app_init(uint8_t eeprom, uint8_t reset)
{
    frame_rx_init(&rx);
    eeprom_status = eeprom;
    reset_cause = reset;
    param_hash = params_hash();
    send_hello(0xFFFFu);                               /* unsolicited: the host sees every boot */
}

uint8_t app_poll(void)
{
    int16_t c;
    frame_t f;
    uint8_t frames = 0, bytes = 0;
    uint8_t free_to_send = flush_held();
    while (frames < APP_FRAMES_PER_PASS && bytes < APP_RX_BYTES_PER_PASS && (c = link_getc()) >= 0) {
        bytes++;
        if (frame_rx_feed(&rx, (uint8_t)c, &f)) {
            frames++;
            control_heard_host();
            hal_mark(HAL_MARK_FRAME);
            dispatch(&f);
        }
    }
    telemetry_record_t rec;
    if (control_take_telemetry(&rec)) {
        uint8_t payload[1 + sizeof rec];
        payload[0] = control_state();
        memcpy(payload + 1, &rec, sizeof rec);
        if (held.id || !try_send(KAPPA_MSG_TELEMETRY, payload, sizeof payload))
            tx_dropped++;                              /* answers first */
    }
    if (list_next != 0xFF && free_to_send && !held.id) {
        kappa_msg_param_info_t info;
        if (!params_info(list_next, &info))
            list_next = 0xFF;
        else if (try_send(KAPPA_MSG_PARAM_INFO, &info, sizeof info))
            list_next++;                               /* else the same entry next pass */
    }
    return (uint8_t)(list_next != 0xFF || link_rx_pending());
}
