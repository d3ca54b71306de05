/* params: see params.h. */
#include "params.h"

#include <math.h>
#include <string.h>

#include "crc16.h"
#include "hal_eeprom.h"
#include "hal_flash.h"
#include "hal_timer.h"
#include "spec_params.h"

params_t params;

typedef struct {
    uint8_t kind;     /* 0 float, 1 int */
    uint8_t armed;    /* KAPPA_ARMED_*: when it may be set */
    float min, max, def;
} param_meta_t;

typedef struct __attribute__((packed)) {
    uint16_t magic;
    uint8_t version;
    uint8_t count;
    uint32_t spec_hash;
} image_header_t;

#define SPEC_META(name, kind) \
    { kind, KAPPA_##name##_ARMED, KAPPA_##name##_MIN, KAPPA_##name##_MAX, KAPPA_##name##_DEFAULT },
#define BOARD_META(name, id, kind, armed, def, lo, hi) { kind, armed, lo, hi, def },
static const param_meta_t meta_table[PARAMS_COUNT] HAL_FLASH = {
    SPEC_PARAM_TABLE(SPEC_META)
    KAPPA_BOARD_PARAMS(BOARD_META)
};
#undef SPEC_META
#undef BOARD_META

static param_meta_t meta_at(uint8_t index)
{
    param_meta_t m;
    hal_flash_read(&m, &meta_table[index], sizeof m);
    return m;
}

/* table index of an id, or 0xFF */
static uint8_t index_of(uint8_t id)
{
    if (id < KAPPA_PARAM_COUNT)
        return id;
    if (id >= KAPPA_BOARD_PARAM_BASE && id < KAPPA_BOARD_PARAM_BASE + KAPPA_BOARD_PARAM_COUNT)
        return (uint8_t)(KAPPA_PARAM_COUNT + id - KAPPA_BOARD_PARAM_BASE);
    return 0xFF;
}

uint8_t params_id_at(uint8_t index)
{
    if (index < KAPPA_PARAM_COUNT)
        return index;
    if (index < PARAMS_COUNT)
        return (uint8_t)(KAPPA_BOARD_PARAM_BASE + index - KAPPA_PARAM_COUNT);
    return 0xFF;
}

void params_defaults(void)
{
    kappa_params_init(&params.spec, &params.derived);
    for (uint8_t i = 0; i < KAPPA_BOARD_PARAM_COUNT; i++)
        params.board[i] = meta_at((uint8_t)(KAPPA_PARAM_COUNT + i)).def;
}

static float value_at(uint8_t index)
{
    return index < KAPPA_PARAM_COUNT ? params.spec.values[index] : params.board[index - KAPPA_PARAM_COUNT];
}

uint8_t params_info(uint8_t index, kappa_msg_param_info_t *out)
{
    if (index >= PARAMS_COUNT)
        return 0;
    out->index = index;
    out->count = PARAMS_COUNT;
    out->id = params_id_at(index);
    param_meta_t m = meta_at(index);
    out->kind = m.kind;
    out->armed = m.armed;
    out->value = value_at(index);
    out->min = m.min;
    out->max = m.max;
    out->default_value = m.def;
    return 1;
}

uint8_t params_get(uint8_t id, float *value)
{
    uint8_t index = index_of(id);
    if (index == 0xFF)
        return KAPPA_STATUS_UNKNOWN_PARAM;
    *value = value_at(index);
    return KAPPA_STATUS_OK;
}

/* One check for both kinds of entry, with a reason each: the generated kappa_param_set checks
 * the bounds again (its own callers have no table) but names a fraction out_of_range. */
uint8_t params_set(uint8_t id, float value, uint8_t armed)
{
    uint8_t index = index_of(id);
    if (index == 0xFF)
        return KAPPA_STATUS_UNKNOWN_PARAM;
    param_meta_t m = meta_at(index);
    if (armed && m.armed == KAPPA_ARMED_DISARMED_ONLY)
        return KAPPA_STATUS_ARMED;
    if (armed && m.armed == KAPPA_ARMED_LOWER_ONLY && value > value_at(index))
        return KAPPA_STATUS_ARMED_RAISE;
    if (!isfinite(value))
        return KAPPA_STATUS_NOT_FINITE;
    if (!(value >= m.min && value <= m.max))
        return KAPPA_STATUS_OUT_OF_RANGE;
    if (m.kind == 1 && (float)(int32_t)value != value)
        return KAPPA_STATUS_NOT_WHOLE;
    if (index < KAPPA_PARAM_COUNT) {
        /* the control period reads params.derived (and never params.spec): the derivation (some
         * 9000 cycles) fills a copy with the period running, published with the tick held back
         * for the copy alone */
        kappa_derived_t derived = params.derived;
        uint8_t status = (uint8_t)kappa_param_set(&params.spec, &derived, id, value);
        if (status == KAPPA_STATUS_OK) {
            hal_control_irq_mask(1);
            params.derived = derived;
            hal_control_irq_mask(0);
        }
        return status;
    }
    params.board[index - KAPPA_PARAM_COUNT] = value;   /* read by control_apply_params only */
    return KAPPA_STATUS_OK;
}


uint16_t params_hash(void)
{
    uint16_t crc = 0;
    for (uint8_t i = 0; i < PARAMS_COUNT; i++) {
        param_meta_t m = meta_at(i);
        crc = crc16_update(crc, params_id_at(i));
        crc = crc16_update(crc, m.kind);
        crc = crc16_block(crc, (const uint8_t *)&m.min, 4);
        crc = crc16_block(crc, (const uint8_t *)&m.max, 4);
        crc = crc16_block(crc, (const uint8_t *)&m.def, 4);
    }
    return crc;
}

#define IMAGE_VALUES (sizeof(image_header_t))
#define IMAGE_CRC (IMAGE_VALUES + 4u * PARAMS_COUNT)

uint8_t params_load(void)
{
    image_header_t h;
    uint16_t crc, stored;
    float v;
    params_defaults();
    hal_eeprom_read(0, &h, sizeof h);
    if (h.magic == 0xFFFFu && h.version == 0xFFu)
        return KAPPA_EEPROM_BLANK;
    if (h.magic != PARAMS_EEPROM_MAGIC)
        return KAPPA_EEPROM_BAD_MAGIC;
    if (h.version != PARAMS_EEPROM_VERSION || h.count != PARAMS_COUNT)
        return KAPPA_EEPROM_BAD_VERSION;
    crc = crc16_block(0, (const uint8_t *)&h, sizeof h);
    for (uint8_t i = 0; i < PARAMS_COUNT; i++) {
        hal_eeprom_read((uint16_t)(IMAGE_VALUES + 4u * i), &v, 4);
        crc = crc16_block(crc, (const uint8_t *)&v, 4);
    }
    hal_eeprom_read(IMAGE_CRC, &stored, 2);
    if (crc != stored)
        return KAPPA_EEPROM_BAD_CRC;
    if (h.spec_hash != (uint32_t)KAPPA_SPEC_HASH)
        return KAPPA_EEPROM_OTHER_SPEC;
    for (uint8_t i = 0; i < PARAMS_COUNT; i++) {
        hal_eeprom_read((uint16_t)(IMAGE_VALUES + 4u * i), &v, 4);
        if (params_set(params_id_at(i), v, 0) != KAPPA_STATUS_OK) {
            params_defaults();
            return KAPPA_EEPROM_BAD_VALUE;
        }
    }
    return KAPPA_EEPROM_LOADED;
}

void params_save(void)
{
    image_header_t h = { PARAMS_EEPROM_MAGIC, PARAMS_EEPROM_VERSION, PARAMS_COUNT,
                         (uint32_t)KAPPA_SPEC_HASH };
    uint16_t crc = crc16_block(0, (const uint8_t *)&h, sizeof h);
    hal_eeprom_update(0, &h, sizeof h);
    for (uint8_t i = 0; i < PARAMS_COUNT; i++) {
        float v = value_at(i);
        crc = crc16_block(crc, (const uint8_t *)&v, 4);
        hal_eeprom_update((uint16_t)(IMAGE_VALUES + 4u * i), &v, 4);
    }
    hal_eeprom_update(IMAGE_CRC, &crc, 2);
}
