/*
 * The AVR's USART0 to the host: every byte it sends goes to a file (--uart-out) and, when a host
 * is connected, to a TCP socket (--uart-port, on 127.0.0.1: one client at a time) or to a
 * pseudo-terminal (--bridge-pty: the bridge's UART); the bytes the host sends go to the USART's
 * input, at most as fast as its receive FIFO takes them (simavr paces them at the baud rate) and
 * held while the receiver is off.  Bytes the host does not take are held (VROBOT_UART_BUFFER),
 * then dropped and counted.
 * The pty is raw (no echo, no line editing) and its master non-blocking; the program keeps the
 * slave open too, so that bytes wait in it for a reader (`it3gen monitor --port PATH`) that comes
 * later or goes away.
 * simavr's own console printing of the UART is switched off.
 */
#ifndef VROBOT_UART_H
#define VROBOT_UART_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#include <sim_avr.h>
#include <sim_irq.h>

#define VROBOT_UART_BUFFER 65536u

typedef struct {
    avr_t *avr;
    avr_irq_t *input;             /* the USART's input IRQ */
    FILE *out;                    /* NULL: no file */
    int listen_fd, client_fd;     /* -1: none; with a pty, client_fd is its master */
    int pty_slave_fd;             /* -1: no pty */
    uint8_t xoff;                 /* the USART's receive FIFO is full */
    uint8_t to_host[VROBOT_UART_BUFFER];
    size_t to_host_len;
    uint8_t from_host[VROBOT_UART_BUFFER];
    size_t from_host_start, from_host_len;
    uint64_t bytes_out, bytes_in, bytes_dropped;
} vrobot_uart_t;

/* Attach to USART0; out_path NULL for no file (out_option: its option, for the message), port < 0 for
 * no socket (0: any free port, printed on stderr as "vrobot: uart on 127.0.0.1:PORT").  0, or -1 with
 * a message in err. */
int vrobot_uart_attach(vrobot_uart_t *u, avr_t *avr, const char *out_option, const char *out_path, int port,
                       char *err, size_t err_len);
/* Attach to USART0 (as vrobot_uart_attach, no socket) with a pty: its slave's path is written to
 * path_file (a line, the file complete once it exists) and to stderr ("vrobot: bridge uart on PATH").
 * 0, or -1 with a message in err. */
int vrobot_uart_attach_pty(vrobot_uart_t *u, avr_t *avr, const char *out_option, const char *out_path,
                           const char *path_file, char *err, size_t err_len);
/* Wait up to seconds (wall time) for a host to connect; 1 connected, 0 not. */
int vrobot_uart_wait_client(vrobot_uart_t *u, double seconds);
/* Move bytes: accept a host, read what it sent, send what the AVR sent (non-blocking). */
void vrobot_uart_service(vrobot_uart_t *u);
/* Hand held host bytes to the USART while its FIFO has room (cheap: no system call). */
void vrobot_uart_feed(vrobot_uart_t *u);
/* Send what is left (bounded wait), close the socket or the pty and the file. */
void vrobot_uart_close(vrobot_uart_t *u);

#endif /* VROBOT_UART_H */
