/*
 * kappa_protocol.h: message ids, layouts and codes of the kappa serial protocol.
 *
 * Generated from codegen/protocol.py (protocol version 1, hash 0x6B2B62F7).
 * DO NOT EDIT: change codegen/protocol.py and run `python -m kappa.codegen.protocol`.
 *
 * Frame: COBS(msg_id:u8 seq:u8 payload crc:u16le) 0x00; crc = CRC-16/XMODEM over
 * msg_id, seq, payload and the message's CRC_EXTRA byte. All fields little-endian.
 */
#ifndef KAPPA_PROTOCOL_H
#define KAPPA_PROTOCOL_H

#include <stdint.h>

#define KAPPA_PROTOCOL_HASH    0x6B2B62F7UL
#define KAPPA_PROTOCOL_VERSION 1
#define KAPPA_FIRMWARE_VERSION 0x0100
#define KAPPA_MAX_PAYLOAD      60   /* bytes */
#define KAPPA_MAX_BODY         64   /* id + seq + payload + crc */
#define KAPPA_MAX_ENCODED      65   /* COBS-encoded body, without the 0x00 */
#define KAPPA_DEBUG_MAGIC      0xD1E5
#define KAPPA_DEBUG_STALL_MS   5   /* ms added to one period's work by DEBUG stall */
#define KAPPA_BOARD_PARAM_BASE 0x80
#define KAPPA_BOARD_PARAM_COUNT 10

/* Result of a request (PARAM_VALUE.status, ACK.status, PIL_RESULT.status). */
#define KAPPA_STATUS_OK 0   /* done */
#define KAPPA_STATUS_UNKNOWN_PARAM 1   /* no parameter with that id (same value as KAPPA_ERR_UNKNOWN_PARAM) */
#define KAPPA_STATUS_OUT_OF_RANGE 2   /* value outside [min, max] */
#define KAPPA_STATUS_NOT_FINITE 3   /* value is NaN or infinite */
#define KAPPA_STATUS_ARMED 4   /* refused while armed (save, load, reset, PIL_STEP, and setting a parameter classed disarmed_only: encoder, motor constants, sample_time); disarm first */
#define KAPPA_STATUS_FAULT 5   /* refused while a fault is latched (DISARM clears it) */
#define KAPPA_STATUS_EEPROM_INVALID 6   /* no valid image in EEPROM (LOAD) */
#define KAPPA_STATUS_BAD_REQUEST 7   /* malformed request (wrong magic, unknown action) */
#define KAPPA_STATUS_NO_GYRO 8   /* ARM refused: the law uses the gyro rate, and gyro_enable is 0 or the MPU6050 does not answer */
#define KAPPA_STATUS_POSITION_OUT_OF_RANGE 9   /* ARM refused: the measured angle is outside the spec's position range */
#define KAPPA_STATUS_ARMED_RAISE 10   /* refused while armed: this limit may be lowered while armed, not raised above the value in force; disarm first */
#define KAPPA_STATUS_NOT_WHOLE 11   /* must be a whole number (an int parameter) */

/* Board state bits (HELLO.state, TELEMETRY.state, PIL_RESULT.state, COUNTERS.state). */
#define KAPPA_STATE_ARMED 0x01   /* the control loop drives the motor */
#define KAPPA_STATE_FAULT_NAN 0x02   /* a step produced NaN/Inf: torque 0, disarmed (latched) */
#define KAPPA_STATE_FAULT_HEARTBEAT 0x04   /* disarmed because the host went silent (latched) */
#define KAPPA_STATE_FAULT_GYRO 0x08   /* the MPU6050 did not answer; rate taken as 0 (a law that uses the rate is disarmed, latched) */
#define KAPPA_STATE_EEPROM_DEFAULTS 0x10   /* booted with defaults: the EEPROM image was missing or invalid */
#define KAPPA_STATE_WATCHDOG_RESET 0x20   /* the last reset was by the watchdog */
#define KAPPA_STATE_OVERRUN 0x40   /* a control period was missed since boot */
#define KAPPA_STATE_FAULT_RANGE 0x80   /* armed, the measured angle left the spec's position range (the premise of the controller and of the fixed-point proof; an inverted encoder runs away so): torque 0, disarmed (latched) */

/* What the boot-time EEPROM load found (HELLO.eeprom). */
#define KAPPA_EEPROM_LOADED 0   /* a valid image was loaded */
#define KAPPA_EEPROM_BLANK 1   /* erased EEPROM (no image): defaults */
#define KAPPA_EEPROM_BAD_MAGIC 2   /* not a kappa image: defaults */
#define KAPPA_EEPROM_BAD_VERSION 3   /* image of another layout version: defaults */
#define KAPPA_EEPROM_OTHER_SPEC 4   /* image saved by firmware for another spec hash: defaults */
#define KAPPA_EEPROM_BAD_CRC 5   /* image corrupt (CRC mismatch): defaults */
#define KAPPA_EEPROM_BAD_VALUE 6   /* image holds a value the parameter table refuses: defaults */

/* MCUSR at boot (HELLO.reset_cause). */
#define KAPPA_RESET_POWER_ON 0x01   /* PORF */
#define KAPPA_RESET_EXTERNAL 0x02   /* EXTRF (reset pin, e.g. avrdude's DTR pulse) */
#define KAPPA_RESET_BROWN_OUT 0x04   /* BORF */
#define KAPPA_RESET_WATCHDOG 0x08   /* WDRF */

/* PIL_STEP.flags bits. */
#define KAPPA_PIL_RESET 0x01   /* initialise the observer at y (kappa_state_init) before the step */

/* Arithmetic of the board's generated controller (HELLO.numeric). */
#define KAPPA_NUMERIC_FLOAT 0   /* float32 (kappa_controller.c, the default build) */
#define KAPPA_NUMERIC_FIXED 1   /* fixed point with a proven error bound (kappa_controller_fixed.c, make NUMERIC=fixed) */

/* DEBUG.action values (each needs DEBUG_MAGIC). */
#define KAPPA_DEBUG_HANG 1   /* disable interrupts and spin: the watchdog must reset the board */
#define KAPPA_DEBUG_POISON 2   /* make the next measurement NaN: exercises the NaN failsafe */
#define KAPPA_DEBUG_STALL 3   /* make the next control period's work DEBUG_STALL_MS longer, interrupts on: the periods missed meanwhile are counted as overruns (exercises the overrun count) */

/* When a parameter may be set (PARAM_INFO.armed; the manifest's `armed`). */
#define KAPPA_ARMED_SAFE 0   /* armed or disarmed (gains, references, telemetry rate), within [min, max] */
#define KAPPA_ARMED_LOWER_ONLY 1   /* armed only to a value no higher than the one in force (a limit); any value disarmed */
#define KAPPA_ARMED_DISARMED_ONLY 2   /* disarmed only (encoder direction and resolution, motor constants, the sample time): refused while armed with STATUS_ARMED */

/* Board parameters (ids KAPPA_BOARD_PARAM_BASE + index): X(MACRO, id, kind, armed, default, min, max);
 * armed is the KAPPA_ARMED_* class */
#define KAPPA_BOARD_PARAMS(X) \
    X(TELEMETRY_DECIMATION, 128, 1, KAPPA_ARMED_SAFE, 5.0f, 0.0f, 250.0f) /* periods: control periods per TELEMETRY frame; 0 = no telemetry */ \
    X(HEARTBEAT_TIMEOUT, 129, 0, KAPPA_ARMED_LOWER_ONLY, 0.25f, 0.01f, 10.0f) /* s: while armed, disarm when no valid frame arrived for this long */ \
    X(ENCODER_PPR, 130, 1, KAPPA_ARMED_DISARMED_ONLY, 600.0f, 1.0f, 10000.0f) /* pulses/rev: encoder pulses per revolution per channel; x4 decoding gives 4 * ppr counts */ \
    X(ENCODER_INVERT, 131, 1, KAPPA_ARMED_DISARMED_ONLY, 0.0f, 0.0f, 1.0f) /* : 1 reverses the encoder's sense */ \
    X(MOTOR_TORQUE_CONSTANT, 132, 0, KAPPA_ARMED_DISARMED_ONLY, 0.1f, 0.001f, 10.0f) /* N m/A: motor torque constant Kt (= back-EMF constant in SI units) */ \
    X(MOTOR_RESISTANCE, 133, 0, KAPPA_ARMED_DISARMED_ONLY, 2.0f, 0.01f, 100.0f) /* ohm: winding resistance R */ \
    X(MOTOR_SUPPLY_VOLTAGE, 134, 0, KAPPA_ARMED_DISARMED_ONLY, 12.0f, 1.0f, 48.0f) /* V: H-bridge supply voltage */ \
    X(MOTOR_GEAR_RATIO, 135, 0, KAPPA_ARMED_DISARMED_ONLY, 5.0f, 0.1f, 100.0f) /* : arm torque / motor torque (pulleys and belt) */ \
    X(MOTOR_BACKEMF, 136, 1, KAPPA_ARMED_DISARMED_ONLY, 1.0f, 0.0f, 1.0f) /* : 1 adds Kt * gear * velocity estimate to the voltage (back-EMF compensation) */ \
    X(GYRO_ENABLE, 137, 1, KAPPA_ARMED_DISARMED_ONLY, 0.0f, 0.0f, 1.0f) /* : 1 reads the MPU6050 rate over TWI every period (disarmed only: it changes what a gyro law reads and the period's work) */ \
    /* end */

enum {
    KAPPA_BOARD_PARAM_TELEMETRY_DECIMATION = 128,
    KAPPA_BOARD_PARAM_HEARTBEAT_TIMEOUT = 129,
    KAPPA_BOARD_PARAM_ENCODER_PPR = 130,
    KAPPA_BOARD_PARAM_ENCODER_INVERT = 131,
    KAPPA_BOARD_PARAM_MOTOR_TORQUE_CONSTANT = 132,
    KAPPA_BOARD_PARAM_MOTOR_RESISTANCE = 133,
    KAPPA_BOARD_PARAM_MOTOR_SUPPLY_VOLTAGE = 134,
    KAPPA_BOARD_PARAM_MOTOR_GEAR_RATIO = 135,
    KAPPA_BOARD_PARAM_MOTOR_BACKEMF = 136,
    KAPPA_BOARD_PARAM_GYRO_ENABLE = 137,
};

/* Message ids */
#define KAPPA_MSG_HELLO_REQUEST 0x01
#define KAPPA_MSG_PARAM_LIST 0x02
#define KAPPA_MSG_PARAM_GET 0x03
#define KAPPA_MSG_PARAM_SET 0x04
#define KAPPA_MSG_PARAM_SAVE 0x05
#define KAPPA_MSG_PARAM_LOAD 0x06
#define KAPPA_MSG_PARAM_RESET 0x07
#define KAPPA_MSG_ARM 0x08
#define KAPPA_MSG_DISARM 0x09
#define KAPPA_MSG_HEARTBEAT 0x0A
#define KAPPA_MSG_REFERENCE 0x0B
#define KAPPA_MSG_PIL_STEP 0x0C
#define KAPPA_MSG_COUNTERS_REQUEST 0x0D
#define KAPPA_MSG_DEBUG 0x0E
#define KAPPA_MSG_HELLO 0x81
#define KAPPA_MSG_PARAM_INFO 0x82
#define KAPPA_MSG_PARAM_VALUE 0x83
#define KAPPA_MSG_ACK 0x84
#define KAPPA_MSG_PIL_RESULT 0x85
#define KAPPA_MSG_TELEMETRY 0x86
#define KAPPA_MSG_COUNTERS 0x87

/* Host -> board messages the board accepts: X(MACRO, id, min_len, max_len, crc_extra) */
#define KAPPA_HOST_MESSAGES(X) \
    X(HELLO_REQUEST, 0x01, 0, 0, 0x9C) \
    X(PARAM_LIST, 0x02, 1, 1, 0x80) \
    X(PARAM_GET, 0x03, 1, 1, 0x2B) \
    X(PARAM_SET, 0x04, 5, 5, 0x11) \
    X(PARAM_SAVE, 0x05, 0, 0, 0x05) \
    X(PARAM_LOAD, 0x06, 0, 0, 0x08) \
    X(PARAM_RESET, 0x07, 0, 0, 0xC5) \
    X(ARM, 0x08, 0, 0, 0xDA) \
    X(DISARM, 0x09, 0, 0, 0x3E) \
    X(HEARTBEAT, 0x0A, 0, 0, 0x1A) \
    X(REFERENCE, 0x0B, 12, 12, 0xC1) \
    X(PIL_STEP, 0x0C, 21, 21, 0x5B) \
    X(COUNTERS_REQUEST, 0x0D, 0, 0, 0xBE) \
    X(DEBUG, 0x0E, 3, 3, 0xEF) \
    /* end */

/* Board -> host messages: X(MACRO, id, min_len, max_len, crc_extra) */
#define KAPPA_BOARD_MESSAGES(X) \
    X(HELLO, 0x81, 54, 54, 0xC1) \
    X(PARAM_INFO, 0x82, 21, 21, 0x43) \
    X(PARAM_VALUE, 0x83, 6, 6, 0x95) \
    X(ACK, 0x84, 3, 3, 0x4B) \
    X(PIL_RESULT, 0x85, 28, 28, 0xA2) \
    X(TELEMETRY, 0x86, 1, 60, 0x70) \
    X(COUNTERS, 0x87, 35, 35, 0xDE) \
    /* end */

#define KAPPA_MSG_HELLO_REQUEST_LEN 0
#define KAPPA_MSG_HELLO_REQUEST_CRC_EXTRA 0x9C
#define KAPPA_MSG_PARAM_LIST_LEN 1
#define KAPPA_MSG_PARAM_LIST_CRC_EXTRA 0x80
#define KAPPA_MSG_PARAM_GET_LEN 1
#define KAPPA_MSG_PARAM_GET_CRC_EXTRA 0x2B
#define KAPPA_MSG_PARAM_SET_LEN 5
#define KAPPA_MSG_PARAM_SET_CRC_EXTRA 0x11
#define KAPPA_MSG_PARAM_SAVE_LEN 0
#define KAPPA_MSG_PARAM_SAVE_CRC_EXTRA 0x05
#define KAPPA_MSG_PARAM_LOAD_LEN 0
#define KAPPA_MSG_PARAM_LOAD_CRC_EXTRA 0x08
#define KAPPA_MSG_PARAM_RESET_LEN 0
#define KAPPA_MSG_PARAM_RESET_CRC_EXTRA 0xC5
#define KAPPA_MSG_ARM_LEN 0
#define KAPPA_MSG_ARM_CRC_EXTRA 0xDA
#define KAPPA_MSG_DISARM_LEN 0
#define KAPPA_MSG_DISARM_CRC_EXTRA 0x3E
#define KAPPA_MSG_HEARTBEAT_LEN 0
#define KAPPA_MSG_HEARTBEAT_CRC_EXTRA 0x1A
#define KAPPA_MSG_REFERENCE_LEN 12
#define KAPPA_MSG_REFERENCE_CRC_EXTRA 0xC1
#define KAPPA_MSG_PIL_STEP_LEN 21
#define KAPPA_MSG_PIL_STEP_CRC_EXTRA 0x5B
#define KAPPA_MSG_COUNTERS_REQUEST_LEN 0
#define KAPPA_MSG_COUNTERS_REQUEST_CRC_EXTRA 0xBE
#define KAPPA_MSG_DEBUG_LEN 3
#define KAPPA_MSG_DEBUG_CRC_EXTRA 0xEF
#define KAPPA_MSG_HELLO_LEN 54
#define KAPPA_MSG_HELLO_CRC_EXTRA 0xC1
#define KAPPA_MSG_PARAM_INFO_LEN 21
#define KAPPA_MSG_PARAM_INFO_CRC_EXTRA 0x43
#define KAPPA_MSG_PARAM_VALUE_LEN 6
#define KAPPA_MSG_PARAM_VALUE_CRC_EXTRA 0x95
#define KAPPA_MSG_ACK_LEN 3
#define KAPPA_MSG_ACK_CRC_EXTRA 0x4B
#define KAPPA_MSG_PIL_RESULT_LEN 28
#define KAPPA_MSG_PIL_RESULT_CRC_EXTRA 0xA2
#define KAPPA_MSG_TELEMETRY_LEN 1
#define KAPPA_MSG_TELEMETRY_MAX_LEN 60   /* with all record */
#define KAPPA_MSG_TELEMETRY_CRC_EXTRA 0x70
#define KAPPA_MSG_COUNTERS_LEN 35
#define KAPPA_MSG_COUNTERS_CRC_EXTRA 0xDE

/* Payload layouts (packed; AVR and x86 are both little-endian). */

/* PARAM_LIST (host): Ask for PARAM_INFO of every parameter from index `start` on, one frame each. */
typedef struct __attribute__((packed)) {
    uint8_t start;   /* first table index to send */
} kappa_msg_param_list_t;

/* PARAM_GET (host): Read one parameter. */
typedef struct __attribute__((packed)) {
    uint8_t id;
} kappa_msg_param_get_t;

/* PARAM_SET (host): Set one parameter; the answer carries the value actually applied, or the error and the value kept. */
typedef struct __attribute__((packed)) {
    uint8_t id;
    float value;   /* [param unit] */
} kappa_msg_param_set_t;

/* REFERENCE (host): Streamed reference (reference_mode 3), held until the next one. No answer. */
typedef struct __attribute__((packed)) {
    float r;   /* [rad] */
    float rd;   /* [rad/s] */
    float rdd;   /* [rad/s^2] */
} kappa_msg_reference_t;

/* PIL_STEP (host): Processor in the loop: run one kappa_step on these measurements (disarmed only). */
typedef struct __attribute__((packed)) {
    uint8_t flags;   /* PIL_RESET: initialise the observer at y first */
    float y;   /* [rad] */
    float gyro;   /* [rad/s] */
    float r;   /* [rad] */
    float rd;   /* [rad/s] */
    float rdd;   /* [rad/s^2] */
} kappa_msg_pil_step_t;

/* DEBUG (host): Failsafe tests (DEBUG_*); needs the magic word. */
typedef struct __attribute__((packed)) {
    uint8_t action;
    uint16_t magic;   /* must be DEBUG_MAGIC */
} kappa_msg_debug_t;

/* HELLO (board): Identity and boot state; also sent unsolicited at every boot. */
typedef struct __attribute__((packed)) {
    uint16_t request_seq;   /* seq of the HELLO_REQUEST answered; 0xFFFF: sent at boot */
    uint32_t protocol_hash;   /* PROTOCOL_HASH of the description the firmware was built from */
    uint32_t spec_hash;   /* KAPPA_SPEC_HASH: first 32 bits of the spec's SHA-256 */
    uint16_t param_hash;   /* CRC-16 of the parameter table (ids, kinds, min, max, defaults) */
    uint16_t firmware_version;   /* major << 8 | minor */
    uint8_t param_count;   /* entries in the parameter table */
    uint8_t telemetry_count;   /* fields in the TELEMETRY record */
    uint16_t telemetry_hash;   /* KAPPA_TELEMETRY_HASH: CRC-16 of the record's layout, units and scales */
    uint8_t state;   /* STATE_* bits */
    uint8_t eeprom;   /* EEPROM_* result of the boot-time load */
    uint8_t reset_cause;   /* RESET_* bits (MCUSR at boot) */
    uint8_t spec_name[16];   /* the spec's name, NUL padded */
    uint8_t eso[8];   /* ESO discretisation the controller was generated with, NUL padded */
    uint8_t model_assisted;   /* 1: generated with the nominal model in the law */
    uint8_t velocity_gyro;   /* 1: generated to use the gyro rate in the law */
    float innovation_limit;   /* clamp of the ESO innovation the controller was generated with [rad]; 0: none */
    uint16_t generator_version;   /* kappa-codegen version of the generated controller, major << 8 | minor */
    uint8_t numeric;   /* NUMERIC_*: float32 or fixed-point controller */
} kappa_msg_hello_t;

/* PARAM_INFO (board): One entry of the parameter table. */
typedef struct __attribute__((packed)) {
    uint8_t index;
    uint8_t count;   /* entries in the table */
    uint8_t id;   /* spec tunables 0.., board parameters BOARD_PARAM_BASE.. */
    uint8_t kind;   /* 0 float, 1 int (whole numbers only) */
    uint8_t armed;   /* ARMED_*: whether it may be set while armed */
    float value;
    float min;
    float max;
    float default_value;
} kappa_msg_param_info_t;

/* PARAM_VALUE (board): A parameter's value after GET or SET. */
typedef struct __attribute__((packed)) {
    uint8_t id;
    uint8_t status;   /* STATUS_* */
    float value;   /* the value in force (applied, or kept on error) */
} kappa_msg_param_value_t;

/* ACK (board): Answer to a command. */
typedef struct __attribute__((packed)) {
    uint8_t request_id;   /* msg id of the request */
    uint8_t request_seq;   /* seq of the request */
    uint8_t status;   /* STATUS_* */
} kappa_msg_ack_t;

/* PIL_RESULT (board): Answer to PIL_STEP: the step's outputs. */
typedef struct __attribute__((packed)) {
    uint8_t status;   /* STATUS_* */
    uint8_t state;   /* STATE_* bits */
    uint16_t cycles;   /* [cycles] CPU cycles of kappa_step on the board */
    float u;   /* [N m] clamped torque (0 on a NaN fault) */
    float u_unc;   /* [N m] unconstrained torque of eq. 12 */
    float kappa;   /* reduction factor of eq. 22 */
    float xh[3];   /* ESO estimate used by the law */
} kappa_msg_pil_result_t;

/* TELEMETRY (board): Every telemetry_decimation control periods: the board state, then one telemetry record laid out as the manifest's `telemetry` fields (wire order, little-endian). */
typedef struct __attribute__((packed)) {
    uint8_t state;   /* STATE_* bits */
    uint8_t record[59];   /* the manifest's telemetry fields, packed in order */
} kappa_msg_telemetry_t;

/* COUNTERS (board): Link and loop counters since boot (wrap at 2^16). */
typedef struct __attribute__((packed)) {
    uint16_t rx_frames;   /* valid frames received */
    uint16_t rx_bad_cobs;   /* frames whose COBS encoding is broken */
    uint16_t rx_too_short;   /* frames shorter than id + seq + crc */
    uint16_t rx_too_long;   /* frames longer than the receive buffer */
    uint16_t rx_unknown;   /* frames with an unknown message id */
    uint16_t rx_bad_crc;   /* frames whose CRC does not match */
    uint16_t rx_bad_length;   /* valid CRC, payload size wrong for the id */
    uint16_t rx_seq_gaps;   /* host frames missing by sequence number */
    uint16_t uart_errors;   /* UART overrun or framing errors */
    uint16_t tx_dropped;   /* TELEMETRY frames not sent because the transmit buffer was full */
    uint16_t tx_replies_dropped;   /* answers to requests not sent because the transmit buffer was full (one per answer; a PARAM_LIST restarted by the next one counts the PARAM_INFO it had not sent yet) */
    uint16_t overruns;   /* missed control periods */
    uint16_t cycles_max;   /* [cycles] longest kappa_step since boot */
    uint16_t period_cycles_max;   /* [cycles] longest control period's work since boot: the whole tick, nested interrupts included (a period at 1 kHz has 16000); 65535: a tick outlasted its period (an overrun), beyond what the cycle stamps measure exactly */
    uint32_t uptime_ms;   /* [ms] control periods since boot times the period */
    uint8_t state;   /* STATE_* bits */
    uint16_t saturated_periods;   /* [periods] armed control periods in which the motor limited the torque (TELEMETRY duty_saturated) */
} kappa_msg_counters_t;

#endif /* KAPPA_PROTOCOL_H */
