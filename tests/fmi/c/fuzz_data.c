/*
 * Mutation fuzz of the native runtime's model-data reader (smartwing_data.c), built by
 * tests/fmi/test_native.py with -fsanitize=address,undefined.
 *
 * usage: fuzz_data VALID_DATA_FILE SCRATCH_FILE ROUNDS
 * Each round takes the valid file, damages it deterministically (a linear congruential
 * generator with a fixed seed: flipped bytes, overwritten size fields with huge or zero
 * values, truncation, appended junk), writes it to SCRATCH_FILE and reads it back.  The
 * reader must return 0 or 1 and never touch memory out of bounds (the sanitizers abort
 * the process otherwise); a file it accepts is queried for every matrix and text.
 * Prints the counts of accepted and refused files.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "smartwing_runtime.h"

static unsigned long long state = 0x2545F4914F6CDD1DULL;

static unsigned long rnd(void)
{
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    return (unsigned long)(state >> 33);
}

static void *my_calloc(size_t n, size_t s) { return calloc(n, s); }

int main(int argc, char **argv)
{
    FILE *f;
    long len;
    unsigned char *orig, *buf;
    long rounds, r;
    int accepted = 0, refused = 0;
    smw_alloc a = {my_calloc, free};
    char err[SMW_MSG_LEN];
    if (argc != 4) return 2;
    f = fopen(argv[1], "rb");
    if (!f) return 2;
    fseek(f, 0, SEEK_END);
    len = ftell(f);
    fseek(f, 0, SEEK_SET);
    orig = (unsigned char *)malloc((size_t)len);
    buf = (unsigned char *)malloc((size_t)len + 64);
    if (!orig || !buf || fread(orig, 1, (size_t)len, f) != (size_t)len) return 2;
    fclose(f);
    rounds = strtol(argv[3], NULL, 10);
    for (r = 0; r < rounds; r++) {
        long n = len, k, edits = 1 + (long)(rnd() % 4);
        smw_data d;
        memcpy(buf, orig, (size_t)len);
        for (k = 0; k < edits; k++) {
            unsigned long kind = rnd() % 5;
            long at = n > 0 ? (long)(rnd() % (unsigned long)n) : 0;
            if (kind == 0 && n > 0) {
                buf[at] ^= (unsigned char)(1u << (rnd() % 8));               /* flip a bit */
            } else if (kind == 1 && n >= 4) {                                /* a huge or zero uint32 */
                unsigned long v = rnd() % 2 ? 0xFFFFFFFFUL - rnd() % 16 : rnd() % 3;
                at = at > n - 4 ? n - 4 : at;
                at -= at % 4;
                buf[at] = (unsigned char)v;
                buf[at + 1] = (unsigned char)(v >> 8);
                buf[at + 2] = (unsigned char)(v >> 16);
                buf[at + 3] = (unsigned char)(v >> 24);
            } else if (kind == 2) {
                n = at;                                                      /* truncate */
            } else if (kind == 3 && n + 16 <= len + 64) {                    /* append junk */
                long j;
                for (j = 0; j < 16; j++) buf[n + j] = (unsigned char)rnd();
                n += 16;
            } else if (n > 0) {
                buf[at] = (unsigned char)rnd();                              /* overwrite a byte */
            }
        }
        /* a new file each round, not the old one truncated: ext4 (auto_da_alloc) flushes a file
           truncated and rewritten at its close, so rewriting it waited for the disk 20,000 times
           (15.8 s of a 16 s run, 3.6 s of it CPU); a new file is written back by the kernel, or
           never, as it is removed before that */
        remove(argv[2]);
        f = fopen(argv[2], "wb");
        if (!f) return 2;
        if (n > 0 && fwrite(buf, 1, (size_t)n, f) != (size_t)n) return 2;
        fclose(f);
        if (smw_data_read(argv[2], &a, &d, err, sizeof err) == 0) {
            size_t i;
            accepted++;
            for (i = 0; i < d.n; i++) {
                size_t rows = 0, cols = 0;
                if (d.entries[i].is_text)
                    (void)smw_data_text(&d, d.entries[i].name);
                else
                    (void)smw_data_matrix(&d, d.entries[i].name, &rows, &cols, err, sizeof err);
            }
            smw_data_free(&d, &a);
        } else {
            refused++;
        }
    }
    printf("%d accepted, %d refused\n", accepted, refused);
    free(orig);
    free(buf);
    return 0;
}
