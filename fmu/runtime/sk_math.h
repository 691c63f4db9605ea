/* Portable elementary functions (sk_math.c): the same bits on every platform and compiler.
 *
 * Generated code calls these instead of libm's, so an exported FMU's Windows (msvcrt /
 * MinGW-w64), ARM and Linux binaries, and the compiled engine, compute identical results:
 * plain IEEE double arithmetic only (build with -ffp-contract=off: no fused multiply-add),
 * no tables of the platform, no long double. sqrt, fabs, floor, ceil, fmod, fmin, fmax and
 * ldexp are exact (correctly rounded) in IEEE 754 and stay libm's.
 *
 * Accuracy (fmu/runtime/sk_math.c's header, docs/fmu-export.md "Math functions"): at most
 * 1 ulp over the whole double range, measured against mpmath; special values (0, -0, inf,
 * nan) as C99 Annex F. */
#ifndef SK_MATH_H
#define SK_MATH_H

#ifdef SK_HOST_MATH
/* The in-process compiled engine (fmu/compiled.py) runs on the machine that built it: there
 * the host's libm is the faster choice (the duct loop: 62 against 95 ms for 60 s), and its
 * last bits are those of the Python engines. Exported FMUs never define SK_HOST_MATH. */
#include <math.h>
#define sk_sin sin
#define sk_cos cos
#define sk_tan tan
#define sk_exp exp
#define sk_log log
#define sk_pow pow
#define sk_sinh sinh
#define sk_cosh cosh
#define sk_tanh tanh
#define sk_atan atan
#define sk_atan2 atan2
#define sk_asin asin
#define sk_acos acos
#else
double sk_sin(double x);
double sk_cos(double x);
double sk_tan(double x);
double sk_exp(double x);
double sk_log(double x);
double sk_pow(double x, double y);
double sk_sinh(double x);
double sk_cosh(double x);
double sk_tanh(double x);
double sk_atan(double x);
double sk_atan2(double y, double x);
double sk_asin(double x);
double sk_acos(double x);
#endif

#endif
