/* Seeded pseudo-random numbers: splitmix64 (Steele, Lea & Flood 2014) and ziggurat normals (Marsaglia & Tsang
 * 2000, Doornik's 128-layer ZIGNOR layout). The layer tables mr_zig_x / mr_zig_ratio are generated into
 * mr_layout.c from cosim/fmu/prng.py, a bit-exact Python twin used by the tests and reference simulations. */
#ifndef MR_PRNG_H
#define MR_PRNG_H

#include <math.h>
#include <stdint.h>

#include "mr_layout.h"

#define PRNG_ZIG_R 3.442619855899

static inline uint64_t splitmix64_next(uint64_t *state) {
    uint64_t z = (*state += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

/* 53 random bits as a double in (0, 1), offset by half a unit so that log() never sees 0. */
static inline double prng_unit(uint64_t bits) { return ((double)(bits >> 11) + 0.5) * (1.0 / 9007199254740992.0); }

static inline double prng_uniform(uint64_t *state) { return prng_unit(splitmix64_next(state)); }

/* A normal beyond +-R (Marsaglia 1964): the base layer's part outside its rectangle. */
static double prng_normal_tail(uint64_t *state, int negative) {
    double x, y;
    do {
        x = log(prng_uniform(state)) / PRNG_ZIG_R;
        y = log(prng_uniform(state));
    } while (-2.0 * y < x * x);
    return negative ? x - PRNG_ZIG_R : PRNG_ZIG_R - x;
}

/* One standard normal. One draw gives the layer (low 7 bits) and the signed abscissa (high 53 bits); ~99 % of
 * draws end at the first comparison, a second uniform and two exp() only in a layer's wedge. */
static inline double prng_normal(uint64_t *state) {
    for (;;) {
        uint64_t bits = splitmix64_next(state);
        unsigned i = (unsigned)(bits & 0x7F);
        double u = 2.0 * prng_unit(bits) - 1.0, x, f0, f1;
        if (fabs(u) < mr_zig_ratio[i]) return u * mr_zig_x[i];
        if (i == 0) return prng_normal_tail(state, u < 0.0);
        x = u * mr_zig_x[i];
        f0 = exp(-0.5 * (mr_zig_x[i] * mr_zig_x[i] - x * x));
        f1 = exp(-0.5 * (mr_zig_x[i + 1] * mr_zig_x[i + 1] - x * x));
        if (f1 + prng_uniform(state) * (f0 - f1) < 1.0) return x;
    }
}

/* Independent streams per purpose, so enabling sensor noise does not change the turbulence. */
static inline uint64_t prng_stream_seed(int seed, uint64_t stream) {
    uint64_t s = (uint64_t)(uint32_t)seed ^ (stream * 0xD1B54A32D192ED03ULL);
    return splitmix64_next(&s);
}

#define PRNG_STREAM_TURBULENCE 1ULL
#define PRNG_STREAM_SENSOR 2ULL

#endif
