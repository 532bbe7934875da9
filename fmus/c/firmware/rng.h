/* The wearer's noise source: a portable, seedable generator written for
 * exotwin, so that a simulated session is bit-for-bit the same on every
 * machine that has IEEE 754 doubles and a correctly rounded sqrt and log.
 *
 * - seeding: splitmix64 (Steele, Lea, Flood 2014) expands the 64-bit seed
 *   into the four words of the state, so nearby seeds give unrelated streams;
 * - uniform bits: xoshiro256** (Blackman, Vigna 2018), period 2^256 − 1;
 * - doubles in (0, 1): the top 53 bits, offset by half an ulp;
 * - normal deviates: Marsaglia's polar method, which needs only sqrt and log
 *   (sqrt is exact in IEEE 754; log is the one libm call), keeping the
 *   second deviate of each pair for the next draw.
 * The whole state is a plain struct, copied with the FMU state. */
#ifndef FW_RNG_H
#define FW_RNG_H

#include <math.h>
#include <stdint.h>

typedef struct {
    uint64_t s[4];
    double spare;   /* the second deviate of the last polar pair */
    int has_spare;
} FwRng;

static inline uint64_t fw_splitmix64(uint64_t *x) {
    uint64_t z = (*x += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static inline void fw_rng_seed(FwRng *r, uint64_t seed) {
    uint64_t x = seed;
    for (int i = 0; i < 4; i++) r->s[i] = fw_splitmix64(&x);
    r->spare = 0.0;
    r->has_spare = 0;
}

static inline uint64_t fw_rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

static inline uint64_t fw_rng_next(FwRng *r) {
    uint64_t *s = r->s;
    uint64_t result = fw_rotl(s[1] * 5u, 7) * 9u;
    uint64_t t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = fw_rotl(s[3], 45);
    return result;
}

/* Uniform in the open interval (0, 1). */
static inline double fw_rng_uniform(FwRng *r) {
    return ((double)(fw_rng_next(r) >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}

/* Standard normal deviate. */
static inline double fw_rng_normal(FwRng *r) {
    if (r->has_spare) {
        r->has_spare = 0;
        return r->spare;
    }
    double u, v, s;
    do {
        u = 2.0 * fw_rng_uniform(r) - 1.0;
        v = 2.0 * fw_rng_uniform(r) - 1.0;
        s = u * u + v * v;
    } while (s >= 1.0 || s == 0.0);
    double f = sqrt(-2.0 * log(s) / s);
    r->spare = v * f;
    r->has_spare = 1;
    return u * f;
}

#endif
