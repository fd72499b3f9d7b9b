/* The fault schedule (vrobot_faults.h). */
#include "vrobot_faults.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *const kind_names[VROBOT_FAULT_KINDS] = {"imu", "range", "steps", "obstacle", "watchdog",
                                                           "radio"};

int vrobot_faults_add(vrobot_faults_t *f, const char *text, char *err, size_t err_len)
{
    const char *at = strchr(text, '@');
    if (f->n == VROBOT_FAULTS_MAX) {
        snprintf(err, err_len, "--fault: more than %u faults", VROBOT_FAULTS_MAX);
        return -1;
    }
    for (int k = 0; at && k < VROBOT_FAULT_KINDS; k++) {
        if (strlen(kind_names[k]) != (size_t)(at - text) || strncmp(text, kind_names[k], (size_t)(at - text)))
            continue;
        char *end = NULL;
        double t = strtod(at + 1, &end);
        if (end == at + 1 || *end != '\0' || !(t >= 0) || !isfinite(t)) {
            snprintf(err, err_len, "--fault %s: the time after @ must be seconds >= 0", text);
            return -1;
        }
        f->fault[f->n].kind = (vrobot_fault_kind_t)k;
        f->fault[f->n].time = t;
        f->fault[f->n].done = 0;
        f->n++;
        return 0;
    }
    snprintf(err, err_len, "--fault %s: expected KIND@SECONDS, KIND one of imu, range, steps, obstacle, watchdog, "
             "radio", text);
    return -1;
}

double vrobot_faults_first(const vrobot_faults_t *f, vrobot_fault_kind_t kind)
{
    double first = INFINITY;
    for (size_t i = 0; i < f->n; i++)
        if (f->fault[i].kind == kind && f->fault[i].time < first)
            first = f->fault[i].time;
    return first;
}

int vrobot_faults_jammed(const vrobot_faults_t *f, double t)
{
    for (size_t i = 0; i < f->n; i++)
        if (f->fault[i].kind == VROBOT_FAULT_STEPS && t >= f->fault[i].time
            && t < f->fault[i].time + VROBOT_JAM_SECONDS)
            return 1;
    return 0;
}

int vrobot_faults_take_hang(vrobot_faults_t *f, double t)
{
    for (size_t i = 0; i < f->n; i++)
        if (f->fault[i].kind == VROBOT_FAULT_WATCHDOG && !f->fault[i].done && t >= f->fault[i].time) {
            f->fault[i].done = 1;
            return 1;
        }
    return 0;
}
