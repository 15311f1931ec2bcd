/* settings.c - run-time configuration in EEPROM (see settings.h). */
#include "settings.h"

#include "defaults.h"
#include "nanolink.h"
#include "nv.h"

#if DEFAULT_THRESHOLD1_CM <= DEFAULT_THRESHOLD2_CM || DEFAULT_THRESHOLD2_CM <= DEFAULT_THRESHOLD3_CM || \
    DEFAULT_THRESHOLD3_CM <= DEFAULT_SAFETY_CM
#error "defaults.h: need threshold1 > threshold2 > threshold3 > safety"
#endif

void settings_defaults(settings_t *s)
{
    s->threshold_cm[0] = DEFAULT_THRESHOLD1_CM;
    s->threshold_cm[1] = DEFAULT_THRESHOLD2_CM;
    s->threshold_cm[2] = DEFAULT_THRESHOLD3_CM;
    s->hysteresis_cm = DEFAULT_HYSTERESIS_CM;
    s->safety_cm = DEFAULT_SAFETY_CM;
    s->distance_rate_hz = DEFAULT_DISTANCE_RATE_HZ;
}

uint8_t settings_valid(const settings_t *s)
{
    for (uint8_t i = 0; i < 3; i++)
        if (s->threshold_cm[i] < NL_SET_CONFIG_THRESHOLD1_CM_MIN ||
            s->threshold_cm[i] > NL_SET_CONFIG_THRESHOLD1_CM_MAX)
            return 0;
    if (s->hysteresis_cm > NL_SET_CONFIG_HYSTERESIS_CM_MAX)
        return 0;
    if (s->safety_cm < NL_SET_CONFIG_SAFETY_CM_MIN || s->safety_cm > NL_SET_CONFIG_SAFETY_CM_MAX)
        return 0;
    if (s->distance_rate_hz > NL_SET_CONFIG_DISTANCE_RATE_HZ_MAX)
        return 0;
    /* 32-bit arithmetic: 2 * hysteresis + threshold cannot overflow. */
    uint32_t gap = 2u * (uint32_t)s->hysteresis_cm;
    if ((uint32_t)s->threshold_cm[0] <= (uint32_t)s->threshold_cm[1] + gap ||
        (uint32_t)s->threshold_cm[1] <= (uint32_t)s->threshold_cm[2] + gap ||
        s->threshold_cm[2] <= s->safety_cm)
        return 0;
    return 1;
}

static void settings_serialise(const settings_t *s, uint8_t *b)
{
    b[0] = SETTINGS_VERSION;
    for (uint8_t i = 0; i < 3; i++)
        nl_put_u16(b + 1 + 2 * i, s->threshold_cm[i]);
    nl_put_u16(b + 7, s->hysteresis_cm);
    nl_put_u16(b + 9, s->safety_cm);
    b[11] = s->distance_rate_hz;
    nl_put_u16(b + 12, nl_crc16(b, 12));
}

uint8_t settings_load(settings_t *s)
{
    uint8_t b[SETTINGS_EEPROM_SIZE];
    nv_read_block(SETTINGS_EEPROM_ADDR, b, SETTINGS_EEPROM_SIZE);
    settings_t e;
    if (b[0] == SETTINGS_VERSION && nl_get_u16(b + 12) == nl_crc16(b, 12)) {
        for (uint8_t i = 0; i < 3; i++)
            e.threshold_cm[i] = nl_get_u16(b + 1 + 2 * i);
        e.hysteresis_cm = nl_get_u16(b + 7);
        e.safety_cm = nl_get_u16(b + 9);
        e.distance_rate_hz = b[11];
        /* A good CRC over values this firmware refuses (a bug elsewhere, an
         * edited image) must not run the triggers either. */
        if (settings_valid(&e)) {
            *s = e;
            return 1;
        }
    }
    settings_defaults(s);
    return 0;
}

uint8_t settings_save(const settings_t *s)
{
    uint8_t b[SETTINGS_EEPROM_SIZE];
    settings_serialise(s, b);
    return nv_write_block(SETTINGS_EEPROM_ADDR, b, SETTINGS_EEPROM_SIZE);
}
