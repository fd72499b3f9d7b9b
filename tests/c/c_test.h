/*
 * The named tests of a host C harness (tests/c/): CHECK and c_test_main.
 *
 * c_test_main runs the tests named on the command line, every one without a name, and with --list
 * prints their names.  A failed check prints "FAIL <test>: line <n>: <message>"; a test with none
 * prints "ok <test>".  Exit status: 0, 1 when a test failed, 2 for a name that is not a test.
 * after_each (may be NULL) runs after each test inside it, e.g. a register model's own checks.
 */
#ifndef C_TEST_H
#define C_TEST_H

#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

typedef struct {
    const char *name;
    void (*run)(void);
} c_test_t;

static const char *c_test_name;       /* the test running */
static int c_test_failed;             /* a check of it failed */

static void c_check(int ok, int line, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static void c_check(int ok, int line, const char *fmt, ...)
{
    va_list ap;
    if (ok) return;
    c_test_failed = 1;
    printf("FAIL %s: line %d: ", c_test_name, line);
    va_start(ap, fmt);
    vprintf(fmt, ap);
    va_end(ap);
    printf("\n");
}

#define CHECK(cond, ...) c_check((cond) != 0, __LINE__, __VA_ARGS__)

static int c_test_run(const c_test_t *t, void (*after_each)(void))
{
    c_test_name = t->name;
    c_test_failed = 0;
    t->run();
    if (after_each != NULL) after_each();
    if (!c_test_failed) printf("ok %s\n", c_test_name);
    return c_test_failed;
}

static int c_test_main(const c_test_t *tests, size_t n, void (*after_each)(void), int argc, char **argv)
{
    size_t i;
    int a, failed = 0;
    if (argc == 2 && strcmp(argv[1], "--list") == 0) {
        for (i = 0u; i < n; i++) printf("%s\n", tests[i].name);
        return 0;
    }
    for (i = 0u; argc == 1 && i < n; i++) failed |= c_test_run(&tests[i], after_each);
    for (a = 1; a < argc; a++) {
        for (i = 0u; i < n && strcmp(argv[a], tests[i].name) != 0; i++) {
        }
        if (i == n) {
            printf("FAIL %s: no such test\n", argv[a]);
            return 2;
        }
        failed |= c_test_run(&tests[i], after_each);
    }
    return failed;
}

#endif /* C_TEST_H */
