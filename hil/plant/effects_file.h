/* The effects file: a small INI format, one [section] per effect.
 *
 *   ; comment (also #), blank lines ignored
 *   [servo]
 *   enabled = true
 *   tau = 0.05        ; s
 *
 * Sections and keys are those of fx_keys (effects.c; listed with units,
 * defaults and ranges in hil/plant/README.md). A section or key not in the
 * file keeps its default (every effect off). Unknown sections or keys,
 * repeated keys, malformed lines and values out of range are errors; the
 * message names the file, the line, the key and the allowed range, and *out
 * is left untouched (nothing is applied, nothing is clamped).
 */
#ifndef PLANT_EFFECTS_FILE_H
#define PLANT_EFFECTS_FILE_H

#include <stddef.h>

#include "effects.h"

/* Parse text (name is used in messages). Returns 0, or -1 with err filled. */
int plant_effects_parse(const char *text, const char *name, plant_effects *out, char *err,
                        size_t err_len);

/* Read and parse the file at path. Returns 0, or -1 with err filled. */
int plant_effects_load(const char *path, plant_effects *out, char *err, size_t err_len);

#endif
