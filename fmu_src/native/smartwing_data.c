/*
 * The model data file (resources/smartwing_data.bin) and the resource URI.
 *
 * Format (all integers uint32 little-endian, values float64 little-endian; written by
 * builder/fmi/interface.py, write_model_data):
 *     "SMWDATA1"                       8 bytes: magic and format version
 *     n_entries, 0                     2 x uint32
 *     n_entries times:
 *         name                         32 bytes, NUL-padded (at most 31 characters)
 *         kind, rows, cols, 0          4 x uint32; kind 1 = float64 matrix (row-major),
 *                                      kind 2 = UTF-8 text of `rows` bytes (cols = 1)
 *         payload                      rows * cols * 8 bytes, or rows bytes padded with
 *                                      NULs to a multiple of 8
 * Every size is checked against the file length before it is used; anything else is a
 * named error, never a read out of bounds.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "smartwing_runtime.h"

static const char MAGIC[8] = {'S', 'M', 'W', 'D', 'A', 'T', 'A', '1'};

static unsigned long rd_u32(const unsigned char *p)
{
    return (unsigned long)p[0] | ((unsigned long)p[1] << 8) | ((unsigned long)p[2] << 16) |
           ((unsigned long)p[3] << 24);
}

static double rd_f64(const unsigned char *p)
{
    /* assemble the little-endian bit pattern, then reinterpret it on this host */
    unsigned char b[8];
    double x;
    const unsigned int one = 1;
    if (*(const unsigned char *)&one == 1) {
        memcpy(b, p, 8);
    } else {
        int i;
        for (i = 0; i < 8; i++) b[i] = p[7 - i];
    }
    memcpy(&x, b, 8);
    return x;
}

void smw_data_free(smw_data *d, const smw_alloc *a)
{
    size_t i;
    if (!d || !d->entries) return;
    for (i = 0; i < d->n; i++) {
        a->free_fn(d->entries[i].values);
        a->free_fn(d->entries[i].text);
    }
    a->free_fn(d->entries);
    d->entries = NULL;
    d->n = 0;
}

int smw_data_read(const char *path, const smw_alloc *a, smw_data *d, char *err, size_t errlen)
{
    FILE *f;
    long len;
    unsigned char *buf = NULL;
    size_t pos, i, n;
    int rc = 1;

    d->n = 0;
    d->entries = NULL;
    f = fopen(path, "rb");
    if (!f) {
        snprintf(err, errlen, "cannot open the model data file '%s'", path);
        return 1;
    }
    if (fseek(f, 0, SEEK_END) != 0 || (len = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) {
        snprintf(err, errlen, "cannot read the model data file '%s'", path);
        fclose(f);
        return 1;
    }
    buf = (unsigned char *)a->calloc_fn((size_t)len + 1, 1);
    if (!buf) {
        snprintf(err, errlen, "out of memory reading '%s' (%ld bytes)", path, len);
        fclose(f);
        return 1;
    }
    if (fread(buf, 1, (size_t)len, f) != (size_t)len) {
        snprintf(err, errlen, "cannot read the model data file '%s'", path);
        goto done;
    }
    if (len < 16 || memcmp(buf, MAGIC, 8) != 0) {
        snprintf(err, errlen, "'%s' is not a smartwing model data file (format SMWDATA1)", path);
        goto done;
    }
    n = rd_u32(buf + 8);
    if (n == 0 || n > 4096) {
        snprintf(err, errlen, "'%s': %lu entries (1..4096 expected)", path, (unsigned long)n);
        goto done;
    }
    d->entries = (smw_entry *)a->calloc_fn(n, sizeof(smw_entry));
    if (!d->entries) {
        snprintf(err, errlen, "out of memory reading '%s'", path);
        goto done;
    }
    d->n = n;
    pos = 16;
    for (i = 0; i < n; i++) {
        smw_entry *e = d->entries + i;
        unsigned long kind, rows, cols;
        size_t bytes, k;
        if ((size_t)len - pos < 48) {
            snprintf(err, errlen, "'%s' is truncated (entry %lu of %lu)", path, (unsigned long)i + 1,
                     (unsigned long)n);
            goto done;
        }
        if (memchr(buf + pos, 0, 32) == NULL) {
            snprintf(err, errlen, "'%s': entry %lu has no NUL-terminated name", path, (unsigned long)i + 1);
            goto done;
        }
        memcpy(e->name, buf + pos, 32);
        kind = rd_u32(buf + pos + 32);
        rows = rd_u32(buf + pos + 36);
        cols = rd_u32(buf + pos + 40);
        pos += 48;
        if (kind == 1) {
            if (rows > 1000000UL || cols > 1000000UL || (rows && cols > 100000000UL / rows)) {
                snprintf(err, errlen, "'%s': matrix %s of %lu x %lu is too large", path, e->name, rows, cols);
                goto done;
            }
            bytes = (size_t)rows * cols * 8;
        } else if (kind == 2 && cols == 1 && rows <= 100000000UL) {
            bytes = ((size_t)rows + 7) / 8 * 8;
        } else {
            snprintf(err, errlen, "'%s': entry %s has an unknown kind %lu", path, e->name, kind);
            goto done;
        }
        if ((size_t)len - pos < bytes) {
            snprintf(err, errlen, "'%s' is truncated (entry %s)", path, e->name);
            goto done;
        }
        e->rows = rows;
        e->cols = cols;
        if (kind == 1) {
            e->values = (double *)a->calloc_fn((rows && cols) ? (size_t)rows * cols : 1, sizeof(double));
            if (!e->values) {
                snprintf(err, errlen, "out of memory reading '%s'", path);
                goto done;
            }
            for (k = 0; k < (size_t)rows * cols; k++) e->values[k] = rd_f64(buf + pos + 8 * k);
        } else {
            e->is_text = 1;
            e->text = (char *)a->calloc_fn((size_t)rows + 1, 1);
            if (!e->text) {
                snprintf(err, errlen, "out of memory reading '%s'", path);
                goto done;
            }
            memcpy(e->text, buf + pos, rows);
        }
        pos += bytes;
    }
    rc = 0;
done:
    fclose(f);
    a->free_fn(buf);
    if (rc) smw_data_free(d, a);
    return rc;
}

const double *smw_data_matrix(const smw_data *d, const char *name, size_t *rows, size_t *cols, char *err,
                              size_t errlen)
{
    size_t i;
    for (i = 0; i < d->n; i++) {
        const smw_entry *e = d->entries + i;
        if (e->is_text || strcmp(e->name, name) != 0) continue;
        if ((*rows && e->rows != *rows) || (*cols && e->cols != *cols)) {
            snprintf(err, errlen, "model data: %s is %lu x %lu, %lu x %lu expected", name, (unsigned long)e->rows,
                     (unsigned long)e->cols, (unsigned long)*rows, (unsigned long)*cols);
            return NULL;
        }
        *rows = e->rows;
        *cols = e->cols;
        return e->values;
    }
    snprintf(err, errlen, "model data: no matrix named %s", name);
    return NULL;
}

const char *smw_data_text(const smw_data *d, const char *name)
{
    size_t i;
    for (i = 0; i < d->n; i++)
        if (d->entries[i].is_text && strcmp(d->entries[i].name, name) == 0) return d->entries[i].text;
    return NULL;
}

int smw_data_vrs(const smw_data *d, const char *name, size_t n, size_t nv, size_t *out, char *err, size_t errlen)
{
    size_t one = 1, i;
    const double *v = smw_data_matrix(d, name, &n, &one, err, errlen);
    if (!v) return 1;
    for (i = 0; i < n; i++) {
        if (!(v[i] >= 0 && v[i] < (double)nv && v[i] == floor(v[i]))) {
            snprintf(err, errlen, "model data: %s[%lu] = %g is not a value reference (0..%lu)", name,
                     (unsigned long)i, v[i], (unsigned long)nv - 1);
            return 1;
        }
        out[i] = (size_t)v[i];
    }
    return 0;
}

static int hexval(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/*
 * The forms importers pass (FMI 2.0 section 2.1.7: an RFC 3986 URI, "file" scheme):
 *     file:///home/u/fmu/resources      -> /home/u/fmu/resources
 *     file://localhost/home/u/...       -> /home/u/...
 *     file:/home/u/...                  -> /home/u/...   (one slash, as some tools write it)
 *     file:///C:/Users/u/...            -> C:/Users/u/... (Windows drive letter)
 *     file://server/share/...           -> //server/share/... (UNC)
 * with percent-escapes decoded (%20 -> ' ').  A string without the file scheme is taken
 * as a plain path (some importers pass one).  Returns nonzero for a bad escape, another
 * scheme, or an output that would not fit.
 */
int smw_uri_to_path(const char *uri, char *out, size_t outlen)
{
    const char *p = uri;
    size_t o = 0;
    if (!uri || !out || outlen < 2) return 1;
    if (strncmp(p, "file:", 5) == 0) {
        p += 5;
        if (strncmp(p, "//", 2) == 0) {
            p += 2;
            if (*p == '\0') return 1;                      /* "file://": no path */
            if (strncmp(p, "localhost/", 10) == 0) {
                p += 9;
            } else if (*p != '/') {                      /* an authority: UNC path */
                out[o++] = '/';
                out[o++] = '/';
            }
        }
    } else {
        const char *colon = strchr(p, ':');
        const char *slash = strpbrk(p, "/\\");
        /* another scheme ("http:...") is refused; "C:\..." or "C:/..." is a path */
        if (colon && (!slash || colon < slash) && colon - p > 1) return 1;
    }
    for (; *p; p++) {
        char c = *p;
        if (c == '%') {
            int hi = hexval(p[1]), lo = hi < 0 ? -1 : hexval(p[2]);
            if (hi < 0 || lo < 0) return 1;
            c = (char)(hi * 16 + lo);
            if (c == '\0') return 1;
            p += 2;
        }
        if (o + 1 >= outlen) return 1;
        out[o++] = c;
    }
    out[o] = '\0';
    /* "/C:/..." (or "/C|/...") -> "C:/..." */
    if (o >= 3 && out[0] == '/' && ((out[1] >= 'A' && out[1] <= 'Z') || (out[1] >= 'a' && out[1] <= 'z')) &&
        (out[2] == ':' || out[2] == '|') && (o == 3 || out[3] == '/' || out[3] == '\\')) {
        memmove(out, out + 1, o);
        out[1] = ':';
        o--;
    }
    if (o == 0) return 1;
    return 0;
}
