/*
 * Hex tokens of the host C harnesses' line protocols (tests/c/): c_hex_parse reads "0a1b.." ("-" is
 * empty) into bytes, c_hex_print writes them.  Bad input is the test's mistake: a line on stderr naming the harness, exit 2.
 */
#ifndef C_HEX_H
#define C_HEX_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int c_hex_digit(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* tok (NULL: missing) into out, at most cap bytes; the byte count.  who names the harness. */
static size_t c_hex_parse(const char *tok, uint8_t *out, size_t cap, const char *who)
{
    size_t len, i;
    if (tok == NULL) {
        fprintf(stderr, "%s: missing hex\n", who);
        exit(2);
    }
    if (strcmp(tok, "-") == 0) return 0;
    len = strlen(tok);
    if (len % 2u != 0u || len / 2u > cap) {
        fprintf(stderr, "%s: bad hex token\n", who);
        exit(2);
    }
    for (i = 0; i < len; i += 2u) {
        int hi = c_hex_digit(tok[i]), lo = c_hex_digit(tok[i + 1u]);
        if (hi < 0 || lo < 0) {
            fprintf(stderr, "%s: bad hex digit\n", who);
            exit(2);
        }
        out[i / 2u] = (uint8_t)(hi * 16 + lo);
    }
    return len / 2u;
}

/* n bytes as hex on stdout ("-" for none). */
static void c_hex_print(const uint8_t *p, size_t n)
{
    size_t i;
    if (n == 0u) fputs("-", stdout);
    for (i = 0; i < n; i++) printf("%02x", p[i]);
}

#endif /* C_HEX_H */
