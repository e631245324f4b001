/* Parameter table (FW_PARAM_LIST of protocol.h) with EEPROM storage. */
#ifndef FW_PARAMS_H
#define FW_PARAMS_H
#include <stdint.h>

#include "protocol.h"

extern float g_param[FW_PARAM_COUNT];
#define P(name) (g_param[FW_P_##name])

/* Loads the EEPROM copy; on a bad magic, size, CRC or out-of-range value the
 * defaults are used and 1 is returned (FW_F_EEPROM_DEFAULTS). */
uint8_t params_load(void);
/* Allowed range of a parameter now (SERVO_MIN_US <= SERVO_MAX_US). */
void params_range(uint8_t id, float *lo, float *hi);
/* The same in a candidate table (a parameter set checked before it applies). */
void params_range_in(const float *table, uint8_t id, float *lo, float *hi);
/* 1 when table[id] is within its range in that table. */
uint8_t params_valid_in(const float *table, uint8_t id);
/* fw_param_when of a parameter. */
uint8_t params_when(uint8_t id);
/* 0 or a fw_error; the value is applied only when 0. */
uint8_t params_set(uint8_t id, float v);
/* Writes the table to EEPROM and reads it back: 0 or FW_E_EEPROM. */
uint8_t params_save(void);
#endif
