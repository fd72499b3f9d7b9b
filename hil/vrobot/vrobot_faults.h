/*
 * The faults a run injects, each "kind@seconds" of simulated time (0: from boot):
 *   imu       the MPU6050 stops acknowledging (it is lost, or was never there)
 *   range     the position rangefinder reads 0 V (disconnected)
 *   steps     a wheel jam: a resistance of VROBOT_JAM_FORCE_FACTOR times the motors' holding force
 *             for VROBOT_JAM_SECONDS, enough that the steppers slip
 *   obstacle  an object appears in front of the obstacle rangefinder
 *   watchdog  the firmware hangs (interrupts off, the CPU parked in avr-libc's __stop_program) so
 *             that only its watchdog can reset it
 *   radio     the robot's NRF24L01 is unplugged: it stops answering on SPI (MISO reads 0x00),
 *             sending and hearing; its IRQ stays high
 * imu, range, obstacle and radio last to the end of the run.
 */
#ifndef VROBOT_FAULTS_H
#define VROBOT_FAULTS_H

#include <stddef.h>

#define VROBOT_FAULTS_MAX 32u
#define VROBOT_JAM_FORCE_FACTOR 3.0
#define VROBOT_JAM_SECONDS 0.3

typedef enum { VROBOT_FAULT_IMU, VROBOT_FAULT_RANGE, VROBOT_FAULT_STEPS, VROBOT_FAULT_OBSTACLE,
               VROBOT_FAULT_WATCHDOG, VROBOT_FAULT_RADIO, VROBOT_FAULT_KINDS } vrobot_fault_kind_t;

typedef struct {
    vrobot_fault_kind_t kind;
    double time;                  /* s */
    int done;                     /* a watchdog hang already injected */
} vrobot_fault_t;

typedef struct {
    vrobot_fault_t fault[VROBOT_FAULTS_MAX];
    size_t n;
} vrobot_faults_t;

/* Add "kind@seconds": 0, or -1 with a one-line message in err. */
int vrobot_faults_add(vrobot_faults_t *f, const char *text, char *err, size_t err_len);
/* The earliest time of a fault of this kind (INFINITY: none), for the faults that last. */
double vrobot_faults_first(const vrobot_faults_t *f, vrobot_fault_kind_t kind);
/* 1 while a wheel jam is on at time t. */
int vrobot_faults_jammed(const vrobot_faults_t *f, double t);
/* 1 once for each watchdog fault whose time has come by t (marked done). */
int vrobot_faults_take_hang(vrobot_faults_t *f, double t);

#endif /* VROBOT_FAULTS_H */
