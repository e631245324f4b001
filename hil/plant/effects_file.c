/* Effects file parser (format: effects_file.h, README.md). */
#include "effects_file.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define LINE_MAX_LEN 512
#define MAX_KEYS 128

static char *trim(char *s)
{
    char *e;
    while (*s && isspace((unsigned char)*s))
        s++;
    e = s + strlen(s);
    while (e > s && isspace((unsigned char)e[-1]))
        *--e = 0;
    return s;
}

static int known_section(const char *s)
{
    size_t k;
    for (k = 0; k < fx_n_keys; k++)
        if (strcmp(fx_keys[k].section, s) == 0)
            return 1;
    return 0;
}

static void list_sections(char *buf, size_t n)
{
    size_t k, len = 0;
    buf[0] = 0;
    for (k = 0; k < fx_n_keys && len + 1 < n; k++) {
        if (k > 0 && strcmp(fx_keys[k - 1].section, fx_keys[k].section) == 0)
            continue;
        len += (size_t)snprintf(buf + len, n - len, "%s%s", len ? ", " : "", fx_keys[k].section);
    }
}

static void list_keys(const char *sec, char *buf, size_t n)
{
    size_t k, len = 0;
    buf[0] = 0;
    for (k = 0; k < fx_n_keys && len + 1 < n; k++)
        if (strcmp(fx_keys[k].section, sec) == 0)
            len += (size_t)snprintf(buf + len, n - len, "%s%s", len ? ", " : "", fx_keys[k].key);
}

int plant_effects_parse(const char *text, const char *name, plant_effects *out, char *err,
                        size_t err_len)
{
    plant_effects e;
    char line[LINE_MAX_LEN + 2], section[64] = "", list[400];
    unsigned char seen[MAX_KEYS];
    const char *p = text;
    int lineno = 0;
    if (fx_n_keys > MAX_KEYS) {
        snprintf(err, err_len, "%s: internal: too many keys", name);
        return -1;
    }
    memset(seen, 0, sizeof seen);
    fx_defaults(&e);
    while (*p) {
        const char *nl = strchr(p, '\n');
        size_t len = nl ? (size_t)(nl - p) : strlen(p);
        char *s, *c, *eq, *key, *val;
        lineno++;
        if (len > LINE_MAX_LEN) {
            snprintf(err, err_len, "%s:%d: line longer than %d characters", name, lineno,
                     LINE_MAX_LEN);
            return -1;
        }
        memcpy(line, p, len);
        line[len] = 0;
        p = nl ? nl + 1 : p + len;
        for (c = line; *c; c++)
            if (*c == ';' || *c == '#') {
                *c = 0;
                break;
            }
        s = trim(line);
        if (!*s)
            continue;
        if (*s == '[') {
            char *end = strchr(s, ']');
            char *sec;
            if (!end || trim(end + 1)[0] != 0) {
                snprintf(err, err_len, "%s:%d: malformed section header '%s' (expected [name])",
                         name, lineno, s);
                return -1;
            }
            *end = 0;
            sec = trim(s + 1);
            if (!known_section(sec) || strlen(sec) >= sizeof section) {
                list_sections(list, sizeof list);
                snprintf(err, err_len, "%s:%d: unknown section [%s] (known: %s)", name, lineno,
                         sec, list);
                return -1;
            }
            strcpy(section, sec);
            continue;
        }
        eq = strchr(s, '=');
        if (!eq) {
            snprintf(err, err_len, "%s:%d: expected 'key = value', got '%s'", name, lineno, s);
            return -1;
        }
        *eq = 0;
        key = trim(s);
        val = trim(eq + 1);
        if (!section[0]) {
            snprintf(err, err_len, "%s:%d: key '%s' before any [section]", name, lineno, key);
            return -1;
        }
        {
            size_t k;
            const fx_key *d = NULL;
            for (k = 0; k < fx_n_keys; k++)
                if (strcmp(fx_keys[k].section, section) == 0 && strcmp(fx_keys[k].key, key) == 0) {
                    d = &fx_keys[k];
                    break;
                }
            if (!d) {
                list_keys(section, list, sizeof list);
                snprintf(err, err_len, "%s:%d: [%s] unknown key '%s' (allowed: %s)", name, lineno,
                         section, key, list);
                return -1;
            }
            if (seen[k]) {
                snprintf(err, err_len, "%s:%d: [%s] key '%s' given twice", name, lineno, section,
                         key);
                return -1;
            }
            seen[k] = 1;
            if (!*val) {
                if (d->kind == FX_BOOL)
                    snprintf(err, err_len, "%s:%d: [%s] %s has no value (allowed: true, false)",
                             name, lineno, section, key);
                else
                    snprintf(err, err_len, "%s:%d: [%s] %s has no value (allowed %.10g..%.10g %s)",
                             name, lineno, section, key, d->lo, d->hi, d->unit);
                return -1;
            }
            if (d->kind == FX_BOOL) {
                int b;
                if (strcmp(val, "true") == 0)
                    b = 1;
                else if (strcmp(val, "false") == 0)
                    b = 0;
                else {
                    snprintf(err, err_len, "%s:%d: [%s] %s = %s: allowed values are true, false",
                             name, lineno, section, key, val);
                    return -1;
                }
                *(int *)((char *)&e + d->offset) = b;
            } else {
                char *endp;
                double v;
                errno = 0;
                v = strtod(val, &endp);
                if (endp == val || *trim(endp) != 0 || errno == ERANGE || !isfinite(v)) {
                    snprintf(err, err_len, "%s:%d: [%s] %s = %s: not a number (allowed range %.10g..%.10g %s)",
                             name, lineno, section, key, val, d->lo, d->hi, d->unit);
                    return -1;
                }
                if (!(v >= d->lo && v <= d->hi) || (d->kind == FX_INT && v != floor(v))) {
                    snprintf(err, err_len, "%s:%d: [%s] %s = %s: out of range, allowed %.10g..%.10g %s%s",
                             name, lineno, section, key, val, d->lo, d->hi, d->unit,
                             d->kind == FX_INT ? " (an integer)" : "");
                    return -1;
                }
                *(double *)((char *)&e + d->offset) = v;
            }
        }
    }
    *out = e;
    return 0;
}

int plant_effects_load(const char *path, plant_effects *out, char *err, size_t err_len)
{
    FILE *fp = fopen(path, "rb");
    char *buf;
    long n;
    size_t got;
    int rc;
    if (!fp) {
        snprintf(err, err_len, "%s: cannot open: %s", path, strerror(errno));
        return -1;
    }
    if (fseek(fp, 0, SEEK_END) != 0 || (n = ftell(fp)) < 0 || n > (1L << 20) ||
        fseek(fp, 0, SEEK_SET) != 0) {
        fclose(fp);
        snprintf(err, err_len, "%s: cannot read (or larger than 1 MiB)", path);
        return -1;
    }
    buf = (char *)malloc((size_t)n + 1);
    if (!buf) {
        fclose(fp);
        snprintf(err, err_len, "%s: out of memory", path);
        return -1;
    }
    got = fread(buf, 1, (size_t)n, fp);
    fclose(fp);
    buf[got] = 0;
    if (strlen(buf) != got) {
        free(buf);
        snprintf(err, err_len, "%s: contains a NUL byte", path);
        return -1;
    }
    rc = plant_effects_parse(buf, path, out, err, err_len);
    free(buf);
    return rc;
}
