#include "params.h"

#include <avr/eeprom.h>
#include <avr/pgmspace.h>
#include <avr/wdt.h>
#include <string.h>

#include "crc16.h"

typedef struct {
    float def, lo, hi;
    uint8_t when; /* fw_param_when */
} param_def;

#define PARAM_DEF(name, id, unit, d, l, h, w) {d, l, h, w},
static const param_def defs[FW_PARAM_COUNT] PROGMEM = {FW_PARAM_LIST(PARAM_DEF)};
#undef PARAM_DEF

float g_param[FW_PARAM_COUNT];

#define EE_MAGIC 0x5353u /* "SS" */
typedef struct {
    uint16_t magic;
    uint8_t version;
    uint8_t count;
    float v[FW_PARAM_COUNT];
    uint16_t crc;
} ee_image;

#define EE_ADDR ((void *)0)

static void def_of(uint8_t id, param_def *d)
{
    memcpy_P(d, &defs[id], sizeof *d);
}

void params_range_in(const float *table, uint8_t id, float *lo, float *hi)
{
    param_def d;
    def_of(id, &d);
    *lo = d.lo;
    *hi = d.hi;
    if (id == FW_P_SERVO_MIN_US) {
        *hi = table[FW_P_SERVO_MAX_US];
    } else if (id == FW_P_SERVO_MAX_US) {
        *lo = table[FW_P_SERVO_MIN_US];
    }
}

void params_range(uint8_t id, float *lo, float *hi)
{
    params_range_in(g_param, id, lo, hi);
}

uint8_t params_when(uint8_t id)
{
    return pgm_read_byte(&defs[id].when);
}

static uint8_t in_range(float v, float lo, float hi)
{
    return v >= lo && v <= hi; /* false for NaN */
}

uint8_t params_valid_in(const float *table, uint8_t id)
{
    float lo, hi;
    params_range_in(table, id, &lo, &hi);
    return in_range(table[id], lo, hi);
}

uint8_t params_set(uint8_t id, float v)
{
    float lo, hi;
    if (id >= FW_PARAM_COUNT) {
        return FW_E_UNKNOWN_PARAM;
    }
    params_range(id, &lo, &hi);
    if (!in_range(v, lo, hi)) {
        return FW_E_RANGE;
    }
    g_param[id] = v;
    return 0;
}

static uint16_t image_crc(const ee_image *im)
{
    return crc16_update(CRC16_INIT, (const uint8_t *)im, (uint8_t)offsetof(ee_image, crc));
}

uint8_t params_load(void)
{
    ee_image im;
    uint8_t i;
    uint8_t ok;
    eeprom_read_block(&im, EE_ADDR, sizeof im);
    ok = im.magic == EE_MAGIC && im.version == FW_PROTOCOL_VERSION && im.count == FW_PARAM_COUNT &&
         im.crc == image_crc(&im);
    for (i = 0; ok && i < FW_PARAM_COUNT; i++) {
        ok = params_valid_in(im.v, i); /* the pair SERVO_MIN_US <= SERVO_MAX_US included */
    }
    for (i = 0; i < FW_PARAM_COUNT; i++) {
        param_def d;
        def_of(i, &d);
        g_param[i] = ok ? im.v[i] : d.def;
    }
    return !ok;
}

uint8_t params_save(void)
{
    ee_image im, back;
    uint8_t i;
    const uint8_t *src = (const uint8_t *)&im;
    im.magic = EE_MAGIC;
    im.version = FW_PROTOCOL_VERSION;
    im.count = FW_PARAM_COUNT;
    memcpy(im.v, g_param, sizeof im.v);
    im.crc = image_crc(&im);
    /* byte by byte: each write takes ~3.4 ms, the watchdog must not bite */
    for (i = 0; i < sizeof im; i++) {
        wdt_reset();
        eeprom_update_byte((uint8_t *)EE_ADDR + i, src[i]);
    }
    eeprom_busy_wait();
    eeprom_read_block(&back, EE_ADDR, sizeof back);
    return memcmp(&im, &back, sizeof im) ? FW_E_EEPROM : 0;
}
