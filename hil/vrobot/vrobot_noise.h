/*
 * Noise for the virtual sensors and the radio's air: one independent stream per user, each a function
 * of (seed, stream) alone, so one sensor's draws never change another's.
 * xoshiro256** seeded through splitmix64; normal draws by the Box-Muller transform.
 */
#ifndef VROBOT_NOISE_H
#define VROBOT_NOISE_H

#include <stdint.h>

typedef struct {
    uint64_t s[4];
    double spare;                 /* the second normal draw of the last Box-Muller pair */
    int has_spare;
} vrobot_noise_t;

enum { VROBOT_STREAM_RANGE = 1, VROBOT_STREAM_OBSTACLE = 2, VROBOT_STREAM_IMU = 3, VROBOT_STREAM_RADIO = 4 };

void vrobot_noise_init(vrobot_noise_t *n, uint64_t seed, uint64_t stream);
/* Uniform in (0, 1]: never 0 (the normal draws take its logarithm). */
double vrobot_noise_uniform(vrobot_noise_t *n);
/* A standard normal draw. */
double vrobot_noise_normal(vrobot_noise_t *n);

#endif /* VROBOT_NOISE_H */
