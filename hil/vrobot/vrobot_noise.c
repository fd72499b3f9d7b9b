/* Noise streams (vrobot_noise.h). */
#include "vrobot_noise.h"

#include <math.h>

#include "vrobot_params.h"   /* VROBOT_PI */

static uint64_t splitmix64(uint64_t *x)
{
    uint64_t z = (*x += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static uint64_t rotl(uint64_t x, int k)
{
    return (x << k) | (x >> (64 - k));
}

static uint64_t next(vrobot_noise_t *n)
{
    uint64_t *s = n->s;
    const uint64_t result = rotl(s[1] * 5, 7) * 9;
    const uint64_t t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    return result;
}

double vrobot_noise_uniform(vrobot_noise_t *n)
{
    return ((double)(next(n) >> 11) + 1.0) * 0x1.0p-53;
}

void vrobot_noise_init(vrobot_noise_t *n, uint64_t seed, uint64_t stream)
{
    uint64_t x = seed ^ (stream * 0xD1B54A32D192ED03ull);
    for (int i = 0; i < 4; i++)
        n->s[i] = splitmix64(&x);
    n->has_spare = 0;
    n->spare = 0.0;
}

double vrobot_noise_normal(vrobot_noise_t *n)
{
    if (n->has_spare) {
        n->has_spare = 0;
        return n->spare;
    }
    const double r = sqrt(-2.0 * log(vrobot_noise_uniform(n)));
    const double a = 2.0 * VROBOT_PI * vrobot_noise_uniform(n);
    n->spare = r * sin(a);
    n->has_spare = 1;
    return r * cos(a);
}
