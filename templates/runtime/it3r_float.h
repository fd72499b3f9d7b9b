/*
 * it3r_float.h - the single-precision runtime of the generated controller (float mode):
 * clamp, |x|, compensated accumulators, tanh.
 *
 * it3gen copies the lines between the two marker comments into every float-mode
 * <prefix>_controller.c, with it3r_ / IT3R_ renamed to the prefix (codegen/c_runtime.py).
 * On its own this header is ordinary C99, compiled and tested by tests/test_runtime.py.
 * The includer may define IT3R_ROM to place the tanh table.
 */
#ifndef IT3R_FLOAT_H
#define IT3R_FLOAT_H

#include <stdint.h>

#ifndef IT3R_ROM
#define IT3R_ROM const
#endif

/* it3gen: begin runtime */
/* a function that only some designs call (the adaptive laws' update): no warning where unused */
#if defined(__GNUC__)
#define IT3R_MAYBE_UNUSED __attribute__((unused))
#else
#define IT3R_MAYBE_UNUSED
#endif

static float it3r_clampf(float v, float lo, float hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

static float it3r_absf(float v)
{
    return v < 0.0f ? -v : v;
}

/* value = hi + lo: compensated (Kahan) accumulation, so small updates of the
 * adaptive laws are not lost to float rounding; kept in [low, high]. */
IT3R_MAYBE_UNUSED static void it3r_acc_add(float *hi, float *lo, float delta, float low, float high)
{
    float y = delta + *lo;
    float t = *hi + y;
    *lo = y - (t - *hi);
    *hi = t;
    if (*hi < low || *hi > high) {
        *hi = it3r_clampf(*hi, low, high);
        *lo = 0.0f;
    }
}

/* tanh(k / 16), k = 0 .. 128 */
static IT3R_ROM float it3r_tanh_table[129] = {
0.000000000e+00f, 6.241874675e-02f, 1.243530018e-01f, 1.853331999e-01f, 2.449186624e-01f, 3.027097293e-01f,
3.583573984e-01f, 4.115700557e-01f, 4.621171573e-01f, 5.098299737e-01f, 5.545997223e-01f, 5.963735555e-01f,
6.351489524e-01f, 6.709670742e-01f, 7.039056039e-01f, 7.340715196e-01f, 7.615941560e-01f, 7.866188121e-01f,
8.093010702e-01f, 8.298019100e-01f, 8.482836400e-01f, 8.649066177e-01f, 8.798266997e-01f, 8.931933404e-01f,
9.051482536e-01f, 9.158245442e-01f, 9.253462253e-01f, 9.338280432e-01f, 9.413755385e-01f, 9.480852856e-01f,
9.540452602e-01f, 9.593352933e-01f, 9.640275801e-01f, 9.681872166e-01f, 9.718727459e-01f, 9.751366983e-01f,
9.780261147e-01f, 9.805830470e-01f, 9.828450292e-01f, 9.848455175e-01f, 9.866142982e-01f, 9.881778623e-01f,
9.895597486e-01f, 9.907808556e-01f, 9.918597246e-01f, 9.928127948e-01f, 9.936546343e-01f, 9.943981461e-01f,
9.950547537e-01f, 9.956345671e-01f, 9.961465307e-01f, 9.965985552e-01f, 9.969976355e-01f, 9.973499552e-01f,
9.976609795e-01f, 9.979355379e-01f, 9.981778976e-01f, 9.983918281e-01f, 9.985806592e-01f, 9.987473317e-01f,
9.988944427e-01f, 9.990242858e-01f, 9.991388858e-01f, 9.992400310e-01f, 9.993292997e-01f, 9.994080858e-01f,
9.994776194e-01f, 9.995389866e-01f, 9.995931460e-01f, 9.996409441e-01f, 9.996831276e-01f, 9.997203558e-01f,
9.997532108e-01f, 9.997822062e-01f, 9.998077952e-01f, 9.998303779e-01f, 9.998503075e-01f, 9.998678957e-01f,
9.998834175e-01f, 9.998971156e-01f, 9.999092043e-01f, 9.999198726e-01f, 9.999292875e-01f, 9.999375962e-01f,
9.999449286e-01f, 9.999513995e-01f, 9.999571101e-01f, 9.999621497e-01f, 9.999665972e-01f, 9.999705220e-01f,
9.999739857e-01f, 9.999770425e-01f, 9.999797400e-01f, 9.999821206e-01f, 9.999842215e-01f, 9.999860755e-01f,
9.999877117e-01f, 9.999891556e-01f, 9.999904298e-01f, 9.999915543e-01f, 9.999925467e-01f, 9.999934225e-01f,
9.999941954e-01f, 9.999948774e-01f, 9.999954794e-01f, 9.999960105e-01f, 9.999964793e-01f, 9.999968930e-01f,
9.999972581e-01f, 9.999975803e-01f, 9.999978646e-01f, 9.999981155e-01f, 9.999983369e-01f, 9.999985324e-01f,
9.999987048e-01f, 9.999988570e-01f, 9.999989913e-01f, 9.999991098e-01f, 9.999992144e-01f, 9.999993067e-01f,
9.999993882e-01f, 9.999994601e-01f, 9.999995235e-01f, 9.999995795e-01f, 9.999996289e-01f, 9.999996725e-01f,
9.999997110e-01f, 9.999997450e-01f, 9.999997749e-01f,
};

/* tanh(x): cubic Hermite interpolation of the table, sign(x) beyond |x| = 8.0; |error| <= 5e-07. */
static float it3r_tanh(float x)
{
    float ax = it3r_absf(x);
    float u, t, t2, t3, y0, y1, m0, m1, y;
    int idx;
    if (ax >= 8.000000000e+00f) {
        return x < 0.0f ? -1.0f : 1.0f;
    }
    u = ax * 1.600000000e+01f;
    idx = (int)u;
    t = u - (float)idx;
    t2 = t * t;
    t3 = t2 * t;
    y0 = it3r_tanh_table[idx];
    y1 = it3r_tanh_table[idx + 1];
    m0 = (1.0f - y0 * y0) * 6.250000000e-02f;
    m1 = (1.0f - y1 * y1) * 6.250000000e-02f;
    y = (2.0f * t3 - 3.0f * t2 + 1.0f) * y0 + (t3 - 2.0f * t2 + t) * m0
        + (3.0f * t2 - 2.0f * t3) * y1 + (t3 - t2) * m1;
    return x < 0.0f ? -y : y;
}
/* it3gen: end runtime */

#endif /* IT3R_FLOAT_H */
