/*
 * The params file reader (vrobot_params.h): a table of the names, each with where its
 * values go and how many it takes.
 */
#define _POSIX_C_SOURCE 200809L   /* strtok_r */
#include "vrobot_params.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define LINE_MAX_CHARS 4096

typedef struct {
    const char *name;
    double *values;               /* where the values go */
    size_t max;                   /* 1 for a number, VROBOT_CAL_MAX for a list */
    size_t count;                 /* values read (0: not given yet) */
} entry_t;

/* The integer fields are read as doubles first, then checked to be whole. */
typedef struct {
    double steps_per_rev, microsteps, seed;
    double cal_volts[VROBOT_CAL_MAX], cal_metres[VROBOT_CAL_MAX];
} staging_t;

static int fail(char *err, size_t err_len, const char *path, unsigned line, const char *what)
{
    if (line)
        snprintf(err, err_len, "%s:%u: %s", path, line, what);
    else
        snprintf(err, err_len, "%s: %s", path, what);
    return -1;
}

static size_t count_of(const entry_t *table, size_t n_entries, const char *name)
{
    for (size_t i = 0; i < n_entries; i++)
        if (strcmp(table[i].name, name) == 0)
            return table[i].count;
    return 0;
}

static int whole(double v, double lo, double hi, uint64_t *out)
{
    if (!(v >= lo && v <= hi) || floor(v) != v)
        return -1;
    *out = (uint64_t)v;
    return 0;
}

int vrobot_params_read(const char *path, vrobot_params_t *p, char *err, size_t err_len)
{
    staging_t s;
    memset(p, 0, sizeof *p);
    memset(&s, 0, sizeof s);
    entry_t table[] = {
        {"substep", &p->substep, 1, 0},
        {"disturbance_ts", &p->disturbance_ts, 1, 0},
        {"wheel_radius", &p->wheel_radius, 1, 0},
        {"steps_per_rev", &s.steps_per_rev, 1, 0},
        {"microsteps", &s.microsteps, 1, 0},
        {"mass", &p->mass, 1, 0},
        {"holding_torque", &p->holding_torque, 1, 0},
        {"rotor_inertia", &p->rotor_inertia, 1, 0},
        {"pull_out_speed", &p->pull_out_speed, 1, 0},
        {"motor_damping", &p->motor_damping, 1, 0},
        {"slope", &p->slope, 1, 0},
        {"wall_distance", &p->wall_distance, 1, 0},
        {"calibration_volts", s.cal_volts, VROBOT_CAL_MAX, 0},
        {"calibration_metres", s.cal_metres, VROBOT_CAL_MAX, 0},
        {"range_noise", &p->range_noise, 1, 0},
        {"imu_accel_noise", &p->imu_accel_noise, 1, 0},
        {"imu_accel_bias", &p->imu_accel_bias, 1, 0},
        {"imu_gyro_noise", &p->imu_gyro_noise, 1, 0},
        {"seed", &s.seed, 1, 0},
        {"initial_position", &p->initial_position, 1, 0},
        {"initial_velocity", &p->initial_velocity, 1, 0},
    };
    const size_t n_entries = sizeof table / sizeof table[0];
    char msg[256];

    FILE *f = fopen(path, "r");
    if (!f) {
        snprintf(msg, sizeof msg, "cannot read: %s", strerror(errno));
        return fail(err, err_len, path, 0, msg);
    }
    char line[LINE_MAX_CHARS];
    unsigned lineno = 0;
    while (fgets(line, sizeof line, f)) {
        lineno++;
        char *save = NULL;
        char *name = strtok_r(line, " \t\r\n", &save);
        if (!name || name[0] == '#')
            continue;
        entry_t *e = NULL;
        for (size_t i = 0; i < n_entries; i++)
            if (strcmp(table[i].name, name) == 0)
                e = &table[i];
        if (!e) {
            fclose(f);
            snprintf(msg, sizeof msg, "unknown name %.64s", name);
            return fail(err, err_len, path, lineno, msg);
        }
        if (e->count) {
            fclose(f);
            snprintf(msg, sizeof msg, "%s given twice", e->name);
            return fail(err, err_len, path, lineno, msg);
        }
        for (char *tok = strtok_r(NULL, " \t\r\n", &save); tok; tok = strtok_r(NULL, " \t\r\n", &save)) {
            char *end = NULL;
            double v = strtod(tok, &end);
            if (e->count == e->max || *end != '\0' || !isfinite(v)) {
                fclose(f);
                snprintf(msg, sizeof msg, "%s: expected at most %zu finite number(s), got %.32s", e->name, e->max,
                         tok);
                return fail(err, err_len, path, lineno, msg);
            }
            e->values[e->count++] = v;
        }
        if (!e->count) {
            fclose(f);
            snprintf(msg, sizeof msg, "%s: no value", e->name);
            return fail(err, err_len, path, lineno, msg);
        }
    }
    fclose(f);
    for (size_t i = 0; i < n_entries; i++)
        if (!table[i].count) {
            snprintf(msg, sizeof msg, "%s is missing", table[i].name);
            return fail(err, err_len, path, 0, msg);
        }

    uint64_t v;
    if (whole(s.steps_per_rev, 4, 100000, &v) || v % 4u)
        return fail(err, err_len, path, 0, "steps_per_rev: a whole multiple of 4 (4 full steps an electrical cycle)");
    p->steps_per_rev = (uint32_t)v;
    if (whole(s.microsteps, 1, 256, &v))
        return fail(err, err_len, path, 0, "microsteps: a whole number 1 .. 256");
    p->microsteps = (uint32_t)v;
    if (whole(s.seed, 0, 9007199254740992.0, &p->seed))
        return fail(err, err_len, path, 0, "seed: a whole number >= 0");

    const double positive[] = {p->substep, p->disturbance_ts, p->wheel_radius, p->mass, p->holding_torque,
                               p->pull_out_speed};
    const char *positive_names[] = {"substep", "disturbance_ts", "wheel_radius", "mass", "holding_torque",
                                    "pull_out_speed"};
    for (size_t i = 0; i < sizeof positive / sizeof positive[0]; i++)
        if (!(positive[i] > 0)) {
            snprintf(msg, sizeof msg, "%s must be > 0", positive_names[i]);
            return fail(err, err_len, path, 0, msg);
        }
    const double non_negative[] = {p->rotor_inertia, p->motor_damping, p->range_noise, p->imu_accel_noise,
                                   p->imu_gyro_noise};
    const char *non_negative_names[] = {"rotor_inertia", "motor_damping", "range_noise", "imu_accel_noise",
                                        "imu_gyro_noise"};
    for (size_t i = 0; i < sizeof non_negative / sizeof non_negative[0]; i++)
        if (!(non_negative[i] >= 0)) {
            snprintf(msg, sizeof msg, "%s must be >= 0", non_negative_names[i]);
            return fail(err, err_len, path, 0, msg);
        }

    size_t n = count_of(table, n_entries, "calibration_volts");
    if (count_of(table, n_entries, "calibration_metres") != n || n < 2)
        return fail(err, err_len, path, 0,
                    "calibration_volts and calibration_metres: the same number (>= 2) of points");
    for (size_t i = 0; i < n; i++) {
        if (i && !(s.cal_metres[i] > s.cal_metres[i - 1] && s.cal_volts[i] < s.cal_volts[i - 1]))
            return fail(err, err_len, path, 0,
                        "calibration: metres increasing and volts decreasing from point to point");
        if (!(s.cal_metres[i] > 0 && s.cal_volts[i] > 0))
            return fail(err, err_len, path, 0, "calibration: every point's volts and metres > 0");
        p->calibration_volts[i] = s.cal_volts[i];
        p->calibration_metres[i] = s.cal_metres[i];
    }
    p->calibration_n = (uint32_t)n;
    return 0;
}
