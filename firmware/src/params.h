/* params: the board's parameter table (spec tunables 0.., board parameters
 * KAPPA_BOARD_PARAM_BASE..), validation, and the EEPROM image.
 *
 * EEPROM image at address 0: magic 0x4B50 (u16), layout version (u8), entry count (u8),
 * spec hash (u32), the values (f32, table order), CRC-16/XMODEM of all of it (u16). */
#ifndef KAPPA_PARAMS_H
#define KAPPA_PARAMS_H

#include <stdint.h>

#include "controller.h"
#include "kappa_protocol.h"

#define PARAMS_COUNT (KAPPA_PARAM_COUNT + KAPPA_BOARD_PARAM_COUNT)
#define PARAMS_EEPROM_MAGIC 0x4B50u
#define PARAMS_EEPROM_VERSION 1u

typedef struct {
    kappa_params_t spec;                       /* the generated controller's tunables */
    kappa_derived_t derived;                   /* and the constants derived from them */
    float board[KAPPA_BOARD_PARAM_COUNT];      /* the firmware's own, KAPPA_BOARD_PARAMS order */
} params_t;

extern params_t params;

/* Value of a board parameter by its KAPPA_BOARD_PARAM_<NAME> id. */
#define PARAM_BOARD(id) (params.board[(id) - KAPPA_BOARD_PARAM_BASE])

void params_defaults(void);
uint8_t params_id_at(uint8_t index);                 /* 0xFF past the end */
uint8_t params_info(uint8_t index, kappa_msg_param_info_t *out);   /* 0 past the end */
uint8_t params_get(uint8_t id, float *value);        /* KAPPA_STATUS_* */
/* Set `id` to `value`: KAPPA_STATUS_OK, or the reason it is refused (nothing changes then).
 * With armed, the parameter's KAPPA_ARMED_* class applies: a disarmed_only one is refused with
 * _ARMED, a lower_only one above the value in force with _ARMED_RAISE. */
uint8_t params_set(uint8_t id, float value, uint8_t armed);
uint16_t params_hash(void);                          /* HELLO.param_hash */
uint8_t params_load(void);                           /* KAPPA_EEPROM_*; defaults unless LOADED */
void params_save(void);

#endif
