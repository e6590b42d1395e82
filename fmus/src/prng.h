/* Seeded pseudo-random numbers: splitmix64 (Steele, Lea & Flood 2014) and Box-Muller normals.
 * cosim/fmu/prng.py is a bit-exact Python twin used by the tests and reference simulations. */
#ifndef MR_PRNG_H
#define MR_PRNG_H

#include <math.h>
#include <stdint.h>

static inline uint64_t splitmix64_next(uint64_t *state) {
    uint64_t z = (*state += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

/* Uniform in (0, 1): 53 random bits, offset by half a unit so that log() never sees 0. */
static inline double prng_uniform(uint64_t *state) {
    return ((double)(splitmix64_next(state) >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}

/* One standard normal per call (the sine branch is dropped to keep the twin trivial). */
static inline double prng_normal(uint64_t *state) {
    double u1 = prng_uniform(state);
    double u2 = prng_uniform(state);
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}

/* Independent streams per purpose, so enabling sensor noise does not change the turbulence. */
static inline uint64_t prng_stream_seed(int seed, uint64_t stream) {
    uint64_t s = (uint64_t)(uint32_t)seed ^ (stream * 0xD1B54A32D192ED03ULL);
    return splitmix64_next(&s);
}

#define PRNG_STREAM_TURBULENCE 1ULL
#define PRNG_STREAM_SENSOR 2ULL

#endif
