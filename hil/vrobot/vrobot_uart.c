/* The UART link (vrobot_uart.h). */
#define _DEFAULT_SOURCE           /* sockets, poll, nanosleep, openpty, cfmakeraw */
#include "vrobot_uart.h"

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <pty.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <avr_uart.h>

#define VROBOT_UCSR0B 0xC1u       /* ATmega328P data-space address */
#define VROBOT_RXEN0 4u
#define CLOSE_WAIT_MS 2000        /* at most, to send the last bytes to the host */
#define PTY_CLOSE_WAIT_MS 200     /* the same into a pty (whose reader may never come) */

static void to_host(struct avr_irq_t *irq, uint32_t value, void *param)
{
    vrobot_uart_t *u = (vrobot_uart_t *)param;
    const uint8_t byte = (uint8_t)value;
    (void)irq;
    u->bytes_out++;
    if (u->out)
        fputc(byte, u->out);
    if (u->client_fd < 0)
        return;
    if (u->to_host_len == sizeof u->to_host) {
        u->bytes_dropped++;                           /* the host reads too slowly */
        return;
    }
    u->to_host[u->to_host_len++] = byte;
}

static void xoff_changed(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    ((vrobot_uart_t *)param)->xoff = (uint8_t)(value != 0);
}

static int non_blocking(int fd)
{
    const int flags = fcntl(fd, F_GETFL, 0);
    return flags < 0 ? -1 : fcntl(fd, F_SETFL, flags | O_NONBLOCK);
}

int vrobot_uart_attach(vrobot_uart_t *u, avr_t *avr, const char *out_option, const char *out_path, int port,
                       char *err, size_t err_len)
{
    memset(u, 0, sizeof *u);
    u->avr = avr;
    u->listen_fd = u->client_fd = u->pty_slave_fd = -1;
    uint32_t flags = 0;                               /* no console printing, no sleeping on polls */
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    u->input = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), to_host, u);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), xoff_changed, u);
    if (out_path) {
        u->out = fopen(out_path, "wb");
        if (!u->out) {
            snprintf(err, err_len, "%s %s: %s", out_option, out_path, strerror(errno));
            return -1;
        }
    }
    if (port < 0)
        return 0;
    struct sockaddr_in addr;
    memset(&addr, 0, sizeof addr);
    addr.sin_family = AF_INET;
    addr.sin_port = htons((uint16_t)port);
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    const int one = 1;
    u->listen_fd = socket(AF_INET, SOCK_STREAM, 0);
    if (u->listen_fd < 0 || setsockopt(u->listen_fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one) < 0
        || bind(u->listen_fd, (struct sockaddr *)&addr, sizeof addr) < 0 || listen(u->listen_fd, 1) < 0
        || non_blocking(u->listen_fd) < 0) {
        snprintf(err, err_len, "--uart-port %d: %s", port, strerror(errno));
        return -1;
    }
    socklen_t len = sizeof addr;
    getsockname(u->listen_fd, (struct sockaddr *)&addr, &len);
    fprintf(stderr, "vrobot: uart on 127.0.0.1:%u\n", (unsigned)ntohs(addr.sin_port));
    fflush(stderr);
    return 0;
}

int vrobot_uart_attach_pty(vrobot_uart_t *u, avr_t *avr, const char *out_option, const char *out_path,
                           const char *path_file, char *err, size_t err_len)
{
    char name[256], tmp[4096];
    int master, slave;
    struct termios raw;
    if (vrobot_uart_attach(u, avr, out_option, out_path, -1, err, err_len))
        return -1;
    if (openpty(&master, &slave, name, NULL, NULL) < 0) {
        snprintf(err, err_len, "--bridge-pty: no pseudo-terminal: %s", strerror(errno));
        return -1;
    }
    u->client_fd = master;
    u->pty_slave_fd = slave;
    int failed = tcgetattr(slave, &raw) < 0;
    if (!failed) {
        cfmakeraw(&raw);                              /* no echo, no line editing, 8 bits through */
        failed = tcsetattr(slave, TCSANOW, &raw) < 0 || non_blocking(master) < 0;
    }
    if (failed) {
        snprintf(err, err_len, "--bridge-pty: cannot make %s raw: %s", name, strerror(errno));
        return -1;
    }
    snprintf(tmp, sizeof tmp, "%s.tmp", path_file);
    FILE *f = fopen(tmp, "w");
    if (!f || fprintf(f, "%s\n", name) < 0 || fclose(f) || rename(tmp, path_file)) {
        snprintf(err, err_len, "--bridge-pty %s: %s", path_file, strerror(errno));
        return -1;
    }
    fprintf(stderr, "vrobot: bridge uart on %s\n", name);
    fflush(stderr);
    return 0;
}

/* The host's bytes: a socket's (a closed one: -1, errno 0) or the pty's; -1 with EAGAIN when none. */
static ssize_t host_read(vrobot_uart_t *u, uint8_t *buf, size_t n)
{
    if (u->pty_slave_fd >= 0)
        return read(u->client_fd, buf, n);
    const ssize_t got = recv(u->client_fd, buf, n, 0);
    if (got == 0)
        errno = 0;
    return got == 0 ? -1 : got;
}

static ssize_t host_write(vrobot_uart_t *u, const uint8_t *buf, size_t n)
{
    if (u->pty_slave_fd >= 0)
        return write(u->client_fd, buf, n);
    return send(u->client_fd, buf, n, MSG_NOSIGNAL);
}

static void accept_client(vrobot_uart_t *u)
{
    if (u->listen_fd < 0 || u->client_fd >= 0)
        return;
    const int fd = accept(u->listen_fd, NULL, NULL);
    if (fd < 0)
        return;
    if (non_blocking(fd) < 0) {
        close(fd);
        return;
    }
    u->client_fd = fd;
}

static void drop_client(vrobot_uart_t *u)
{
    close(u->client_fd);
    u->client_fd = -1;
    u->to_host_len = 0;
}

int vrobot_uart_wait_client(vrobot_uart_t *u, double seconds)
{
    if (u->listen_fd < 0)
        return 0;
    struct pollfd pfd = {u->listen_fd, POLLIN, 0};
    if (poll(&pfd, 1, (int)(seconds * 1000.0)) > 0)
        accept_client(u);
    return u->client_fd >= 0;
}

void vrobot_uart_service(vrobot_uart_t *u)
{
    accept_client(u);
    if (u->client_fd < 0)
        return;
    const size_t end = u->from_host_start + u->from_host_len;
    if (u->from_host_start && end == sizeof u->from_host) {
        memmove(u->from_host, u->from_host + u->from_host_start, u->from_host_len);
        u->from_host_start = 0;
    }
    const size_t room = sizeof u->from_host - u->from_host_start - u->from_host_len;
    if (room) {
        const ssize_t got = host_read(u, u->from_host + u->from_host_start + u->from_host_len, room);
        if (got > 0) {
            u->from_host_len += (size_t)got;
        } else if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR && u->pty_slave_fd < 0) {
            drop_client(u);                           /* the host hung up */
            return;
        }
    }
    if (u->to_host_len) {
        const ssize_t sent = host_write(u, u->to_host, u->to_host_len);
        if (sent > 0) {
            memmove(u->to_host, u->to_host + sent, u->to_host_len - (size_t)sent);
            u->to_host_len -= (size_t)sent;
        } else if (sent < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR && u->pty_slave_fd < 0) {
            drop_client(u);
        }
    }
}

void vrobot_uart_feed(vrobot_uart_t *u)
{
    if (!(u->avr->data[VROBOT_UCSR0B] & (1u << VROBOT_RXEN0)))
        return;                                       /* the receiver is off: the bytes wait */
    while (u->from_host_len && !u->xoff) {
        avr_raise_irq(u->input, u->from_host[u->from_host_start]);
        u->from_host_start++;
        u->from_host_len--;
        u->bytes_in++;
    }
    if (!u->from_host_len)
        u->from_host_start = 0;
}

void vrobot_uart_close(vrobot_uart_t *u)
{
    if (u->client_fd >= 0) {
        struct timespec pause = {0, 1000000};
        const int wait_ms = u->pty_slave_fd >= 0 ? PTY_CLOSE_WAIT_MS : CLOSE_WAIT_MS;
        for (int waited = 0; u->to_host_len && u->client_fd >= 0 && waited < wait_ms; waited++) {
            vrobot_uart_service(u);
            nanosleep(&pause, NULL);
        }
        if (u->client_fd >= 0)
            drop_client(u);
    }
    if (u->listen_fd >= 0)
        close(u->listen_fd);
    if (u->pty_slave_fd >= 0)
        close(u->pty_slave_fd);
    u->listen_fd = u->pty_slave_fd = -1;
    if (u->out)
        fclose(u->out);
    u->out = NULL;
}
