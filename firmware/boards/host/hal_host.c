/*
 * it3gen HAL for a POSIX host: the firmware as a process.
 *
 * The "UART" is a pseudo-terminal: hal_init() opens one (posix_openpt), puts
 * its slave side in raw mode, prints "PTY <slave path>" on stdout and serves
 * the protocol on the master side; a host harness opens the slave path like
 * any serial port (pyserial).  The slave stays open here too, so the link
 * survives the harness closing and reopening it.
 * BENCH builds use stdout as the UART instead.
 *
 * hal_cycles() is CLOCK_MONOTONIC in nanoseconds (hal_cpu_hz() = 1e9), so
 * step costs are wall-clock ns of this machine, not MCU cycles.
 * When no byte is waiting, hal_uart_getc() sleeps in poll() until a byte
 * arrives, the next period starts or 50 ms pass: no busy loop.
 */
#define _XOPEN_SOURCE 600
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/select.h>
#include <sys/time.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "it3_hal.h"

#define IDLE_WAIT_NS 50000000L        /* longest sleep in hal_uart_getc (input wakes it at once) */
#define TX_WAIT_MS 200                /* give up on a byte the reader does not take */

static int s_in = -1, s_out = -1;
static uint8_t s_rx[256];
static size_t s_rx_len, s_rx_pos;
static uint8_t s_tx[256];
static size_t s_tx_len;

#ifndef IT3_BENCH
static int s_slave = -1;

static void die(const char *what)
{
    fprintf(stderr, "it3 host firmware: %s: %s\n", what, strerror(errno));
    exit(2);
}
#endif

static void tx_flush(void)
{
    size_t done = 0;
    while (done < s_tx_len) {
        ssize_t n = write(s_out, s_tx + done, s_tx_len - done);
        if (n > 0) {
            done += (size_t)n;
        } else if (n < 0 && (errno == EAGAIN || errno == EINTR)) {
            struct pollfd p;
            p.fd = s_out;
            p.events = POLLOUT;
            p.revents = 0;
            if (poll(&p, 1, TX_WAIT_MS) <= 0) break;      /* nobody reads: drop, as a UART would */
        } else {
            break;
        }
    }
    s_tx_len = 0;
}

void hal_init(void)
{
#ifdef IT3_BENCH
    s_in = -1;
    s_out = STDOUT_FILENO;
#else
    struct termios t;
    const char *name;
    int m = posix_openpt(O_RDWR | O_NOCTTY);
    if (m < 0) die("posix_openpt");
    if (grantpt(m) != 0) die("grantpt");
    if (unlockpt(m) != 0) die("unlockpt");
    name = ptsname(m);
    if (name == NULL) die("ptsname");
    s_slave = open(name, O_RDWR | O_NOCTTY);
    if (s_slave < 0) die("open pty slave");
    if (tcgetattr(s_slave, &t) != 0) die("tcgetattr");
    t.c_iflag &= ~(tcflag_t)(IGNBRK | BRKINT | PARMRK | ISTRIP | INLCR | IGNCR | ICRNL | IXON | IXOFF);
    t.c_oflag &= ~(tcflag_t)OPOST;
    t.c_lflag &= ~(tcflag_t)(ECHO | ECHONL | ICANON | ISIG | IEXTEN);
    t.c_cflag &= ~(tcflag_t)(CSIZE | PARENB);
    t.c_cflag |= (tcflag_t)CS8;
    t.c_cc[VMIN] = 1;
    t.c_cc[VTIME] = 0;
    if (tcsetattr(s_slave, TCSANOW, &t) != 0) die("tcsetattr");
    if (fcntl(m, F_SETFL, fcntl(m, F_GETFL) | O_NONBLOCK) != 0) die("fcntl");
    s_in = m;
    s_out = m;
    printf("PTY %s\n", name);
    fflush(stdout);
#endif
}

/* How long hal_uart_getc may sleep for input: up to 50 ms, never past the next period. */
static long idle_wait_ns(void)
{
    const hal_sched_t *period = it3_period();
    uint32_t left;
    if (period == NULL) return IDLE_WAIT_NS;
    left = period->next - hal_cycles();
    if (left >= 0x80000000u) return 0;              /* deadline passed: the core polls it next */
    return left >= (uint32_t)IDLE_WAIT_NS ? IDLE_WAIT_NS : (long)left;
}

int hal_uart_getc(uint8_t *c)
{
    int attempt;
    if (s_in < 0) return 0;
    for (attempt = 0; attempt < 2 && s_rx_pos >= s_rx_len; attempt++) {
        ssize_t n;
        if (attempt == 1) {
            fd_set rd;
            struct timeval tv;
            long ns = idle_wait_ns();
            if (ns <= 0) return 0;
            if (s_tx_len != 0u) tx_flush();
            FD_ZERO(&rd);
            FD_SET(s_in, &rd);
            tv.tv_sec = 0;
            tv.tv_usec = (suseconds_t)(ns / 1000L);
            (void)select(s_in + 1, &rd, NULL, NULL, &tv);
        }
        n = read(s_in, s_rx, sizeof s_rx);
        if (n > 0) {
            s_rx_len = (size_t)n;
            s_rx_pos = 0;
        }
    }
    if (s_rx_pos >= s_rx_len) return 0;
    *c = s_rx[s_rx_pos++];
    return 1;
}

void hal_uart_putc(uint8_t c)
{
    s_tx[s_tx_len++] = c;
    if (c == 0u || c == '\n' || s_tx_len == sizeof s_tx) tx_flush();   /* end of frame / line */
}

uint32_t hal_cycles(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint32_t)((uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec);
}

uint32_t hal_cpu_hz(void)
{
    return 1000000000u;
}

void hal_halt(void)
{
    tx_flush();
    exit(0);
}
