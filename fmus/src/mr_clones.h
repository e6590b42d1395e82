/* Included first by the generated mr_model.c (cosim.fmu.build marks its functions MR_CLONES).
 *
 * On x86-64 Linux with GCC the generated model functions are built twice, for AVX and for the baseline, and the
 * loader picks one per CPU (target_clones, an ifunc): the VEX three-operand encodings drop most register copies
 * of CasADi's straight-line code, about 9 % of a tick. The operations are the same IEEE ones (ISO C mode
 * contracts nothing into FMAs), and the binary still loads on any x86-64. Elsewhere MR_CLONES is empty. */
#ifndef MR_CLONES_H
#define MR_CLONES_H

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define MR_CLONES __attribute__((target_clones("avx", "default")))
#else
#define MR_CLONES
#endif

#endif
