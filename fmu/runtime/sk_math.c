/* Portable elementary functions: the same bits on every platform (see sk_math.h).
 *
 * Written for skidsteer-cosim from the mathematics (Taylor series, Cody-Waite and
 * Payne-Hanek argument reduction, Dekker's exact products, Knuth's two-sum); no libm code.
 * Every operation is an IEEE 754 double add, subtract, multiply, divide or sqrt, or integer
 * arithmetic; built with -ffp-contract=off (fmu/build.py CFLAGS), so no compiler may fuse a
 * multiply-add and change the bits. The constants are hex literals (exact), computed with
 * mpmath: split constants (LN2_HI, PIO2_1...) hold few bits so k * LN2_HI is exact.
 *
 * Method per function (r: the reduced argument, carried as a double-double r + rl):
 *  exp   x = k ln2 + r, |r| <= ln2/2 (Cody-Waite, ln2 in two parts); e^r by its Taylor series
 *        to r^14 (truncation < 2^-63); 1 + r added exactly (two-sum); 2^k by the exponent bits.
 *  log   x = 2^k m, m in [sqrt(1/2), sqrt(2)); m = c (1 + f), c = j/64 nearest m (a table of
 *        log c in double-double), f = (m - c)/c in double-double (m - c exact), |f| <= 1/90;
 *        log(1 + f) by its Taylor series to f^11, f - f^2/2 exactly: about 2^-68 relative.
 *  sin, cos, tan  x = n pi/2 + r, |r| <= pi/4: |x| < 2^19 pi/2 by Cody-Waite (pi/2 in four
 *        parts, 152 bits: exact products with n), larger |x| by Payne-Hanek (the bits of 2/pi
 *        in integer arithmetic, 192-bit window: exact for every double); Taylor series of sin
 *        to r^19 and cos to r^20 on the double-double r; tan = sin/cos in double-double.
 *  tanh  |x| < 0.4: Taylor series to x^41; else 1 - 2 / (e^2|x| + 1) in double-double;
 *        |x| > 22: +-1.
 *  sinh, cosh  (e^|x| +- e^-|x|) / 2 in double-double; sinh for |x| < 1 by its Taylor series.
 *  atan  atan(1/x) = pi/2 - atan(x) for x > 1; then x = c + d with c = j/8 and
 *        atan(x) = atan(c) + atan((x - c) / (1 + x c)), |.| <= 1/16, series to t^17.
 *  atan2, asin, acos  atan of a double-double quotient: y/x, x/sqrt(1-x^2), sqrt(1-x^2)/x with
 *        (1-x)(1+x) exact; quadrant and special values as C99 Annex F.
 *  pow   integer |y| <= 64 and 2^-15 <= |x| <= 2^15: binary powering in double-double
 *        (1/x^n by a double-double division); otherwise e^(y log x) with log x and the
 *        product in double-double and e^ of a double-double argument.
 *
 * Accuracy (benchmarks/sk_math_ulps.py, against mpmath): see docs/fmu-export.md ("Math
 * functions"); at most 1 ulp everywhere, results in the subnormal range (double rounding) in ulps of
 * the subnormal. */
#include <math.h>
#include <stdint.h>
#include <string.h>
#include "sk_math.h"

typedef struct { double hi, lo; } dd;

static uint64_t bits_of(double x) { uint64_t u; memcpy(&u, &x, sizeof u); return u; }
static double of_bits(uint64_t u) { double x; memcpy(&x, &u, sizeof x); return x; }
static double abs_of(double x) { return of_bits(bits_of(x) & 0x7fffffffffffffffULL); }
static int is_nan_or_inf(double x) { return (bits_of(x) & 0x7ff0000000000000ULL) == 0x7ff0000000000000ULL; }
/* 2^k for -1022 <= k <= 1023 */
static double pow2(int k) { return of_bits((uint64_t)(k + 1023) << 52); }

/* x * 2^k for x in [0.5, 2] and -1100 < k < 1100: exact unless the result is subnormal
 * (then one rounding) or overflows (then inf) */
static double scale(double x, int k)
{
    if (k > 1023) return x * pow2(1023) * pow2(k - 1023);
    if (k < -1021) return x * pow2(k + 600) * pow2(-600);
    return x * pow2(k);
}

/* a + b exactly, as hi + lo (Knuth) */
static dd two_sum(double a, double b)
{
    dd r;
    double bb;
    r.hi = a + b;
    bb = r.hi - a;
    r.lo = (a - (r.hi - bb)) + (b - bb);
    return r;
}

/* a + b exactly for |a| >= |b| (or a == 0) */
static dd fast_two_sum(double a, double b)
{
    dd r;
    r.hi = a + b;
    r.lo = b - (r.hi - a);
    return r;
}

/* a * b exactly, as hi + lo (Dekker; |a|, |b| < 2^995 and no underflow) */
static dd two_prod(double a, double b)
{
    const double split = 0x1.0000002p27;  /* 2^27 + 1 */
    double ca = split * a, cb = split * b, ah, al, bh, bl;
    dd r;
    ah = ca - (ca - a);
    al = a - ah;
    bh = cb - (cb - b);
    bl = b - bh;
    r.hi = a * b;
    r.lo = ((ah * bh - r.hi) + ah * bl + al * bh) + al * bl;
    return r;
}

static dd dd_add(dd a, dd b)
{
    dd s = two_sum(a.hi, b.hi);
    return fast_two_sum(s.hi, s.lo + a.lo + b.lo);
}

static dd dd_mul(dd a, dd b)
{
    dd p = two_prod(a.hi, b.hi);
    return fast_two_sum(p.hi, p.lo + (a.hi * b.lo + a.lo * b.hi));
}

static dd dd_div(dd a, dd b)
{
    double q = a.hi / b.hi;
    dd p = two_prod(q, b.hi);
    return fast_two_sum(q, (((a.hi - p.hi) - p.lo) + a.lo - q * b.lo) / b.hi);
}

static dd dd_neg(dd a) { a.hi = -a.hi; a.lo = -a.lo; return a; }

static const dd PIO2 = {0x1.921fb54442d18p+0, 0x1.1a62633145c07p-54};
static const dd PI = {0x1.921fb54442d18p+1, 0x1.1a62633145c07p-53};
#define PIO4_HI 0x1.921fb54442d18p-1
#define LN2_HI 0x1.62e42fee00000p-1   /* 32 bits: k * LN2_HI exact for |k| < 2^21 */
#define LN2_LO 0x1.a39ef35793c76p-33
#define LN2_LO2 0x1.cc01f97b57a08p-87
#define INV_LN2 0x1.71547652b82fep+0
#define TWO_OVER_PI 0x1.45f306dc9c883p-1

/* ---- exp --------------------------------------------------------------------------------- */

/* e^(x + xl) = 2^k (hi + lo) for |x| <= 746, |xl| <= 2^-40 |x| (hi + lo within 2^-62 relative) */
static dd exp_core(double x, double xl, int *k)
{
    double kd = x * INV_LN2, n, r, p;
    dd red, s;
    *k = (int)(kd < 0 ? kd - 0.5 : kd + 0.5);
    n = (double)*k;
    /* x - n LN2_HI is exact (Sterbenz); the rest of n ln2 and xl enter the low part */
    red = two_sum(x - n * LN2_HI, xl - n * LN2_LO);
    red.lo -= n * LN2_LO2;
    r = red.hi;
    /* p = e^r - 1 - r */
    p = r * r * (0x1.0000000000000p-1 + r * (0x1.5555555555555p-3 + r * (0x1.5555555555555p-5 +
        r * (0x1.1111111111111p-7 + r * (0x1.6c16c16c16c17p-10 + r * (0x1.a01a01a01a01ap-13 +
        r * (0x1.a01a01a01a01ap-16 + r * (0x1.71de3a556c734p-19 + r * (0x1.27e4fb7789f5cp-22 +
        r * (0x1.ae64567f544e4p-26 + r * (0x1.1eed8eff8d898p-29 + r * (0x1.6124613a86d09p-33 +
        r * 0x1.93974a8c07c9dp-37))))))))))));
    /* e^(r + rl) = e^r (1 + rl) to 2^-100 */
    s = fast_two_sum(1.0, r);
    return fast_two_sum(s.hi, s.lo + (p + red.lo * (1.0 + r)));
}

double sk_exp(double x)
{
    dd e;
    int k;
    if (x != x) return x + x;
    if (x > 710.0) return HUGE_VAL;
    if (x < -746.0) return 0.0;
    if (abs_of(x) < 0x1p-54) return 1.0 + x;
    e = exp_core(x, 0.0, &k);
    return scale(e.hi + e.lo, k);
}

/* ---- log --------------------------------------------------------------------------------- */

/* log(j/64), j = 45..91, as double-double */
static const dd LOG_J64[47] = {
    {-0x1.68ac83e9c6a14p-2, -0x1.a64eadd740178p-58}, {-0x1.522ae0738a3d8p-2, 0x1.8f7e9b38a6979p-57},
    {-0x1.3c25277333184p-2, 0x1.2ad27e50a8ec6p-56}, {-0x1.269621134db92p-2, -0x1.e0efadd9db02bp-56},
    {-0x1.1178e8227e47cp-2, 0x1.0e63a5f01c691p-57}, {-0x1.f991c6cb3b379p-3, -0x1.f665066f980a2p-57},
    {-0x1.d1037f2655e7bp-3, -0x1.60629242471a2p-57}, {-0x1.a93ed3c8ad9e3p-3, -0x1.bcafa9de97203p-57},
    {-0x1.823c16551a3c2p-3, 0x1.1232ce70be781p-57}, {-0x1.5bf406b543db2p-3, 0x1.1f5b44c0df7e7p-61},
    {-0x1.365fcb0159016p-3, -0x1.7d411a5b944adp-58}, {-0x1.1178e8227e47cp-3, 0x1.0e63a5f01c691p-58},
    {-0x1.da727638446a2p-4, -0x1.401fa71733019p-58}, {-0x1.9335e5d594989p-4, 0x1.478a85704ccb7p-58},
    {-0x1.4d3115d207eacp-4, -0x1.769f42c7842ccp-58}, {-0x1.08598b59e3a07p-4, 0x1.dd7009902bf32p-58},
    {-0x1.894aa149fb343p-5, -0x1.a8be97660a23dp-60}, {-0x1.0415d89e74444p-5, -0x1.c05cf1d753622p-59},
    {-0x1.0205658935847p-6, -0x1.27c8e8416e71fp-60}, {0x0.0p+0, 0x0.0p+0},
    {0x1.fc0a8b0fc03e4p-7, -0x1.83092c59642a1p-62}, {0x1.f829b0e783300p-6, 0x1.33e3f04f1ef23p-60},
    {0x1.77458f632dcfcp-5, 0x1.18d3ca87b9296p-59}, {0x1.f0a30c01162a6p-5, 0x1.85f325c5bbacdp-59},
    {0x1.341d7961bd1d1p-4, -0x1.b599f227becbbp-58}, {0x1.6f0d28ae56b4cp-4, -0x1.906d99184b992p-58},
    {0x1.a926d3a4ad563p-4, 0x1.942f48aa70ea9p-58}, {0x1.e27076e2af2e6p-4, -0x1.61578001e0162p-60},
    {0x1.0d77e7cd08e59p-3, 0x1.9a5dc5e9030acp-57}, {0x1.29552f81ff523p-3, 0x1.301771c407dbfp-57},
    {0x1.44d2b6ccb7d1ep-3, 0x1.9f4f6543e1f88p-57}, {0x1.5ff3070a793d4p-3, -0x1.bc60efafc6f6ep-58},
    {0x1.7ab890210d909p-3, 0x1.be36b2d6a0608p-59}, {0x1.9525a9cf456b4p-3, 0x1.d904c1d4e2e26p-57},
    {0x1.af3c94e80bff3p-3, -0x1.398cff3641985p-58}, {0x1.c8ff7c79a9a22p-3, -0x1.4f689f8434012p-57},
    {0x1.e27076e2af2e6p-3, -0x1.61578001e0162p-59}, {0x1.fb9186d5e3e2bp-3, -0x1.caaae64f21acbp-57},
    {0x1.0a324e27390e3p-2, 0x1.7dcfde8061c03p-56}, {0x1.1675cababa60ep-2, 0x1.ce63eab883717p-61},
    {0x1.22941fbcf7966p-2, -0x1.76f5eb09628afp-56}, {0x1.2e8e2bae11d31p-2, -0x1.8f4cdb95ebdf9p-56},
    {0x1.3a64c556945eap-2, -0x1.c68651945f97cp-57}, {0x1.4618bc21c5ec2p-2, 0x1.f42decdeccf1dp-56},
    {0x1.51aad872df82dp-2, 0x1.3927ac19f55e3p-59}, {0x1.5d1bdbf5809cap-2, 0x1.4236383dc7fe1p-56},
    {0x1.686c81e9b14afp-2, -0x1.ddea0f7f58e3dp-57}};

/* log x = hi + lo (about 2^-68 relative) for finite x > 0: x = 2^k m, m in [sqrt(1/2),
 * sqrt(2)), m = c (1 + f) with c = j/64 nearest m, log x = k ln2 + log c + log(1 + f) */
static dd log_core(double x)
{
    uint64_t u = bits_of(x);
    int k = 0, j;
    double m, c, d, T, kd;
    dd f, p, sq, s, a, b;
    if (u < 0x0010000000000000ULL) {  /* subnormal */
        x *= 0x1p54;
        k = -54;
        u = bits_of(x);
    }
    k += (int)(u >> 52) - 1023;
    m = of_bits((u & 0x000fffffffffffffULL) | 0x3ff0000000000000ULL);
    if (m > 0x1.6a09e667f3bcdp+0) {  /* sqrt(2) */
        m *= 0.5;
        k += 1;
    }
    j = (int)(m * 64.0 + 0.5);
    c = j / 64.0;
    d = m - c;  /* exact (Sterbenz) */
    /* f = d / c in double-double, |f| <= 1/90 */
    f.hi = d / c;
    p = two_prod(f.hi, c);
    f.lo = ((d - p.hi) - p.lo) / c;
    /* log(1 + f) = f - f^2/2 + f^3 (1/3 - f/4 + ... + f^8/11), the first two terms exact */
    T = f.hi * f.hi * f.hi * (0x1.5555555555555p-2 + f.hi * (-0x1.0000000000000p-2 +
        f.hi * (0x1.999999999999ap-3 + f.hi * (-0x1.5555555555555p-3 + f.hi * (0x1.2492492492492p-3 +
        f.hi * (-0x1.0000000000000p-3 + f.hi * (0x1.c71c71c71c71cp-4 + f.hi * (-0x1.999999999999ap-4 +
        f.hi * 0x1.745d1745d1746p-4))))))));
    sq = two_prod(f.hi, f.hi);
    s = two_sum(f.hi, -0.5 * sq.hi);
    kd = (double)k;
    a = two_sum(kd * LN2_HI, LOG_J64[j - 45].hi);
    b = two_sum(a.hi, s.hi);
    return fast_two_sum(b.hi, a.lo + b.lo + (s.lo - 0.5 * sq.lo + f.lo * (1.0 - f.hi) + T) +
                        LOG_J64[j - 45].lo + kd * LN2_LO + kd * LN2_LO2);
}

double sk_log(double x)
{
    dd l;
    if (x != x) return x + x;
    if (x < 0.0) return NAN;
    if (x == 0.0) return -HUGE_VAL;
    if (x == HUGE_VAL) return x;
    l = log_core(x);
    return l.hi + l.lo;
}

/* ---- sin, cos, tan ---------------------------------------------------------------------- */

#define PIO2_1 0x1.921fb54400000p+0   /* pi/2 in 33 + 33 + 33 + 53 bits */
#define PIO2_2 0x1.0b4611a600000p-34
#define PIO2_3 0x1.3198a2e000000p-69
#define PIO2_4 0x1.b839a252049c1p-104

/* the bits of 2/pi after the binary point, 32 a word (1280 bits) */
static const uint32_t TWO_OVER_PI_BITS[40] = {
    0xa2f9836e, 0x4e441529, 0xfc2757d1, 0xf534ddc0, 0xdb629599, 0x3c439041, 0xfe5163ab,
    0xdebbc561, 0xb7246e3a, 0x424dd2e0, 0x06492eea, 0x09d1921c, 0xfe1deb1c, 0xb129a73e,
    0xe88235f5, 0x2ebb4484, 0xe99c7026, 0xb45f7e41, 0x3991d639, 0x835339f4, 0x9c845f8b,
    0xbdf9283b, 0x1ff897ff, 0xde05980f, 0xef2f118b, 0x5a0a6d1f, 0x6d367ecf, 0x27cb09b7,
    0x4f463f66, 0x9e5fea2d, 0x7527bac7, 0xebe5f17b, 0x3d0739f7, 0x8a5292ea, 0x6bfb5fb1,
    0x1f8d5d08, 0x56033046, 0xfc7b6bab, 0xf0cfbc20, 0x9af4361d};

/* bits p .. p+31 of 2/pi (bit 1 is the first after the point; bits before it are 0) */
static uint32_t two_over_pi_word(int p)
{
    int idx, off;
    uint64_t w;
    if (p <= -31) return 0;
    if (p < 1) return TWO_OVER_PI_BITS[0] >> (1 - p);
    idx = (p - 1) / 32;
    off = (p - 1) % 32;
    w = ((uint64_t)TWO_OVER_PI_BITS[idx] << 32) | (idx + 1 < 40 ? TWO_OVER_PI_BITS[idx + 1] : 0);
    return (uint32_t)(w >> (32 - off));
}

/* Payne-Hanek: x = (n + f) pi/2 for finite x >= 2^19 pi/2, |f| <= 1/2; returns n mod 4 and
 * r = f pi/2. x = m 2^e; x 2/pi mod 4 = (m V mod 2^192) 2^-190 with V the 192 bits of 2/pi
 * from bit e-1 (earlier bits contribute multiples of 4); later bits change f by < 2^-137. */
static int reduce_huge(double x, dd *r)
{
    uint64_t u = bits_of(x), m = (u & 0x000fffffffffffffULL) | 0x0010000000000000ULL;
    int e = (int)(u >> 52) - 1075, n, i, j, negative;
    uint32_t L[6], P[6] = {0, 0, 0, 0, 0, 0}, m32[2];
    dd acc = {0.0, 0.0};
    m32[0] = (uint32_t)m;
    m32[1] = (uint32_t)(m >> 32);
    for (j = 0; j < 6; j++)  /* L[0] least significant */
        L[j] = two_over_pi_word(e - 1 + 32 * (5 - j));
    for (i = 0; i < 2; i++) {
        uint64_t carry = 0;
        for (j = 0; j + i < 6; j++) {
            uint64_t t = (uint64_t)L[j] * m32[i] + P[j + i] + carry;
            P[j + i] = (uint32_t)t;
            carry = t >> 32;
        }
    }
    n = (int)(P[5] >> 30);
    P[5] &= 0x3fffffffU;
    negative = (P[5] & 0x20000000U) != 0;
    if (negative) {  /* f >= 1/2: n + 1 and f - 1, kept as its magnitude 2^190 - F */
        uint64_t carry = 1;
        n += 1;
        for (j = 0; j < 6; j++) {
            uint64_t t = (uint64_t)(uint32_t)~P[j] + carry;
            P[j] = (uint32_t)t;
            carry = t >> 32;
        }
        P[5] &= 0x3fffffffU;
    }
    for (j = 5; j >= 0; j--) {  /* F 2^-190 in double-double, most significant limb first */
        dd s = two_sum(acc.hi, (double)P[j] * pow2(32 * j - 190));
        acc = fast_two_sum(s.hi, s.lo + acc.lo);
    }
    *r = dd_mul(acc, PIO2);
    if (negative) *r = dd_neg(*r);
    return n & 3;
}

/* x = n pi/2 + r (|r| <= pi/4 + tiny); returns n mod 4 (x finite) */
static int reduce(double x, dd *r)
{
    double a = abs_of(x);
    if (a <= PIO4_HI) {
        r->hi = x;
        r->lo = 0.0;
        return 0;
    }
    if (a < 0x1p19 * PIO2_1) {
        double kd = x * TWO_OVER_PI, k;
        long long n = (long long)(kd < 0 ? kd - 0.5 : kd + 0.5);
        dd s, s2;
        k = (double)n;
        s = two_sum(x - k * PIO2_1, -k * PIO2_2);  /* x - k PIO2_1 and the products: exact */
        s2 = two_sum(s.hi, -k * PIO2_3);
        *r = fast_two_sum(s2.hi, (s.lo + s2.lo) - k * PIO2_4);
        return (int)(n & 3);
    }
    if (x < 0) {
        int n = reduce_huge(-x, r);
        *r = dd_neg(*r);
        return (4 - n) & 3;
    }
    return reduce_huge(x, r);
}

/* sin(r + rl), |r| <= pi/4 + tiny, as double-double */
static dd sin_kernel(dd r)
{
    double z = r.hi * r.hi;
    double S = z * (-0x1.5555555555555p-3 + z * (0x1.1111111111111p-7 + z * (-0x1.a01a01a01a01ap-13 +
               z * (0x1.71de3a556c734p-19 + z * (-0x1.ae64567f544e4p-26 + z * (0x1.6124613a86d09p-33 +
               z * (-0x1.ae7f3e733b81fp-41 + z * (0x1.952c77030ad4ap-49 +
               z * -0x1.2f49b46814157p-57))))))));
    /* sin(r + rl) = sin r + rl cos r */
    return fast_two_sum(r.hi, r.hi * S + r.lo * (1.0 - 0.5 * z));
}

/* cos(r + rl), |r| <= pi/4 + tiny, as double-double */
static dd cos_kernel(dd r)
{
    dd z = two_prod(r.hi, r.hi);
    double hz = 0.5 * z.hi, w = 1.0 - hz, zz = z.hi;
    double C = zz * zz * (0x1.5555555555555p-5 + zz * (-0x1.6c16c16c16c17p-10 + zz * (0x1.a01a01a01a01ap-16 +
               zz * (-0x1.27e4fb7789f5cp-22 + zz * (0x1.1eed8eff8d898p-29 + zz * (-0x1.93974a8c07c9dp-37 +
               zz * (0x1.ae7f3e733b81fp-45 + zz * (-0x1.6827863b97d97p-53 +
               zz * 0x1.e542ba4020225p-62))))))));
    /* 1 - hz = w + ((1 - w) - hz) exactly (Sterbenz: w >= 0.69); cos(r + rl) = cos r - rl sin r */
    return fast_two_sum(w, (((1.0 - w) - hz) - 0.5 * z.lo) + (C - r.hi * r.lo));
}

double sk_sin(double x)
{
    dd r, s;
    if (is_nan_or_inf(x)) return x - x;
    if (abs_of(x) < 0x1p-26) return x;
    switch (reduce(x, &r)) {
    case 0: s = sin_kernel(r); break;
    case 1: s = cos_kernel(r); break;
    case 2: s = dd_neg(sin_kernel(r)); break;
    default: s = dd_neg(cos_kernel(r)); break;
    }
    return s.hi + s.lo;
}

double sk_cos(double x)
{
    dd r, c;
    if (is_nan_or_inf(x)) return x - x;
    if (abs_of(x) < 0x1p-27) return 1.0;
    switch (reduce(x, &r)) {
    case 0: c = cos_kernel(r); break;
    case 1: c = dd_neg(sin_kernel(r)); break;
    case 2: c = dd_neg(cos_kernel(r)); break;
    default: c = sin_kernel(r); break;
    }
    return c.hi + c.lo;
}

double sk_tan(double x)
{
    dd r, t;
    if (is_nan_or_inf(x)) return x - x;
    if (abs_of(x) < 0x1p-27) return x;
    if (reduce(x, &r) & 1) t = dd_neg(dd_div(cos_kernel(r), sin_kernel(r)));
    else t = dd_div(sin_kernel(r), cos_kernel(r));
    return t.hi + t.lo;
}

/* ---- hyperbolic ------------------------------------------------------------------------- */

/* e^a as double-double for 0 <= a <= 22 (scaled: no overflow) */
static dd exp_dd(double a)
{
    int k;
    dd e = exp_core(a, 0.0, &k);
    e.hi *= pow2(k);
    e.lo *= pow2(k);
    return e;
}

double sk_tanh(double x)
{
    double a = abs_of(x), t;
    if (x != x) return x + x;
    if (a > 22.0) return x > 0 ? 1.0 : -1.0;
    if (a < 0x1p-28) return x;
    if (a < 0.4) {
        double z = x * x;
        double T = z * (-0x1.5555555555555p-2 + z * (0x1.1111111111111p-3 + z * (-0x1.ba1ba1ba1ba1cp-5 +
                   z * (0x1.664f4882c10fap-6 + z * (-0x1.226e355e6c23dp-7 + z * (0x1.d6d3d0e157de0p-9 +
                   z * (-0x1.7da36452b75e3p-10 + z * (0x1.3558248036744p-11 + z * (-0x1.f57d7734d1664p-13 +
                   z * (0x1.967e18afcafadp-14 + z * (-0x1.497d8eea25259p-15 + z * (0x1.0b132d39a6050p-16 +
                   z * (-0x1.b0f72d3ee24e9p-18 + z * (0x1.5ef2da474e5b7p-19 + z * (-0x1.1c77df95c1c0dp-20 +
                   z * (0x1.cd299de4ae6bbp-22 + z * (-0x1.75cde6563fed9p-23 + z * (0x1.2efe8db3aff1fp-24 +
                   z * (-0x1.eb3229047434cp-26 + z * 0x1.8e25ff9327e2cp-27)))))))))))))))))));
        return x + x * T;
    }
    {
        /* 1 - 2 / (e^2a + 1) in double-double */
        dd d = dd_add(exp_dd(2.0 * a), (dd){1.0, 0.0});
        dd q = dd_div((dd){2.0, 0.0}, d);
        dd s = two_sum(1.0, -q.hi);
        t = s.hi + (s.lo - q.lo);
    }
    return x > 0 ? t : -t;
}

double sk_cosh(double x)
{
    double a = abs_of(x);
    dd e;
    if (x != x) return x * x;
    if (a > 711.0) return HUGE_VAL;
    if (a < 0x1p-27) return 1.0;
    if (a > 22.0) {  /* e^-a below half an ulp of e^a */
        int k;
        e = exp_core(a, 0.0, &k);
        return scale(e.hi + e.lo, k - 1);
    }
    e = exp_dd(a);
    e = dd_add(e, dd_div((dd){1.0, 0.0}, e));
    return 0.5 * (e.hi + e.lo);
}

double sk_sinh(double x)
{
    double a = abs_of(x), s;
    dd e;
    if (x != x) return x + x;
    if (a > 711.0) return x > 0 ? HUGE_VAL : -HUGE_VAL;
    if (a < 0x1p-27) return x;
    if (a < 1.0) {
        double z = x * x;
        double S = z * (0x1.5555555555555p-3 + z * (0x1.1111111111111p-7 + z * (0x1.a01a01a01a01ap-13 +
                   z * (0x1.71de3a556c734p-19 + z * (0x1.ae64567f544e4p-26 + z * (0x1.6124613a86d09p-33 +
                   z * (0x1.ae7f3e733b81fp-41 + z * (0x1.952c77030ad4ap-49 + z * (0x1.2f49b46814157p-57 +
                   z * 0x1.71b8ef6dcf572p-66)))))))));
        return x + x * S;
    }
    if (a > 22.0) {
        int k;
        e = exp_core(a, 0.0, &k);
        s = scale(e.hi + e.lo, k - 1);
    } else {
        e = exp_dd(a);
        e = dd_add(e, dd_neg(dd_div((dd){1.0, 0.0}, e)));
        s = 0.5 * (e.hi + e.lo);
    }
    return x > 0 ? s : -s;
}

/* ---- atan, atan2, asin, acos ------------------------------------------------------------ */

/* atan(j/8), j = 0..8, as double-double */
static const dd ATAN_J8[9] = {
    {0.0, 0.0},
    {0x1.fd5ba9aac2f6ep-4, -0x1.cd37686760c17p-59},
    {0x1.f5b75f92c80ddp-3, 0x1.8ab6e3cf7afbdp-57},
    {0x1.6f61941e4def1p-2, -0x1.c63aae6f6e918p-56},
    {0x1.dac670561bb4fp-2, 0x1.a2b7f222f65e2p-56},
    {0x1.1e00babdefeb4p-1, -0x1.928df287a668fp-58},
    {0x1.4978fa3269ee1p-1, 0x1.2419a87f2a458p-56},
    {0x1.700a7c5784634p-1, -0x1.8c34d25aadef6p-56},
    {0x1.921fb54442d18p-1, 0x1.1a62633145c07p-55}};

/* atan(v) for 0 <= v <= 1 (double-double v), as double-double */
static dd atan_unit(dd v)
{
    int j = (int)(v.hi * 8.0 + 0.5);
    double c = j / 8.0, z, A;
    dd t;
    if (j == 0) {
        t = v;
    } else {
        /* t = (v - c) / (1 + v c): v.hi - c is exact (Sterbenz), v c exactly (two_prod) */
        dd num = two_sum(v.hi - c, v.lo);
        dd vc = two_prod(v.hi, c), den = two_sum(1.0, vc.hi);
        den = fast_two_sum(den.hi, den.lo + vc.lo + v.lo * c);
        t = dd_div(num, den);
    }
    z = t.hi * t.hi;
    A = z * (-0x1.5555555555555p-2 + z * (0x1.999999999999ap-3 + z * (-0x1.2492492492492p-3 +
        z * (0x1.c71c71c71c71cp-4 + z * (-0x1.745d1745d1746p-4 + z * (0x1.3b13b13b13b14p-4 +
        z * (-0x1.1111111111111p-4 + z * 0x1.e1e1e1e1e1e1ep-5)))))));
    /* atan(t) = t + t A(t^2), to 2^-60 relative for |t| <= 1/16 */
    {
        dd s = two_sum(ATAN_J8[j].hi, t.hi);
        return fast_two_sum(s.hi, s.lo + ATAN_J8[j].lo + t.lo + t.hi * A);
    }
}

/* atan(v) for v >= 0 (double-double, v.hi < 2^900), as double-double */
static dd atan_pos(dd v)
{
    if (v.hi > 0x1p60) return PIO2;
    if (v.hi > 1.0) return dd_add(PIO2, dd_neg(atan_unit(dd_div((dd){1.0, 0.0}, v))));
    return atan_unit(v);
}

double sk_atan(double x)
{
    double a = abs_of(x);
    dd r;
    if (x != x) return x + x;
    if (a < 0x1p-27) return x;
    if (a > 0x1p60) r = PIO2;  /* also inf */
    else r = atan_pos((dd){a, 0.0});
    return x < 0 ? -(r.hi + r.lo) : r.hi + r.lo;
}

/* the angle of (x, y) from the double-double quotient q = |y| / |x| (x > 0 or x < 0) */
static double angle(dd q, int x_negative, int y_negative)
{
    dd a = atan_pos(q);
    double r;
    if (x_negative) a = dd_add(PI, dd_neg(a));
    r = a.hi + a.lo;
    return y_negative ? -r : r;
}

/* exponent of a finite nonzero double */
static int exponent_of(double x)
{
    int e = (int)((bits_of(x) >> 52) & 0x7ff);
    if (e == 0) return exponent_of(x * 0x1p64) - 64;
    return e - 1023;
}

double sk_atan2(double y, double x)
{
    int xn = (bits_of(x) >> 63) != 0, yn = (bits_of(y) >> 63) != 0, ex, ey, d;
    double ax = abs_of(x), ay = abs_of(y), sx, sy;
    dd q;
    if (x != x || y != y) return x + y;
    if (y == 0.0) return xn ? (yn ? -PI.hi : PI.hi) : y;
    if (x == 0.0 || ay == HUGE_VAL) {
        if (ax == HUGE_VAL) return (yn ? -1.0 : 1.0) * (xn ? 3.0 * PIO4_HI : PIO4_HI);
        return yn ? -PIO2.hi : PIO2.hi;
    }
    if (ax == HUGE_VAL) return xn ? (yn ? -PI.hi : PI.hi) : (yn ? -0.0 : 0.0);
    ex = exponent_of(ax);
    ey = exponent_of(ay);
    d = ey - ex;
    if (d > 60) return angle((dd){0x1p61, 0.0}, xn, yn);  /* atan: pi/2 to 2^-60 */
    if (d < -60) {  /* atan(q) = q to 2^-120 relative */
        if (!xn) return y / x;
        return yn ? -PI.hi : PI.hi;
    }
    /* scale both by one power of 2 (exact, in two steps where 2^-ex is not normal) so the
     * double-double quotient cannot over- or underflow */
    if (ex < -1000) {
        sx = ax * 0x1p600 * pow2(-ex - 600);
        sy = ay * 0x1p600 * pow2(-ex - 600);
    } else if (ex > 1000) {
        sx = ax * 0x1p-600 * pow2(-ex + 600);
        sy = ay * 0x1p-600 * pow2(-ex + 600);
    } else {
        sx = ax * pow2(-ex);
        sy = ay * pow2(-ex);
    }
    q = dd_div((dd){sy, 0.0}, (dd){sx, 0.0});
    return angle(q, xn, yn);
}

/* sqrt((1 - x)(1 + x)) as double-double, |x| <= 1 */
static dd sqrt_one_minus_square(double x)
{
    dd a = two_sum(1.0, -x), b = two_sum(1.0, x), p, sq;
    double s;
    p = two_prod(a.hi, b.hi);
    p = fast_two_sum(p.hi, p.lo + (a.hi * b.lo + a.lo * b.hi));
    s = sqrt(p.hi);  /* IEEE: correctly rounded everywhere */
    if (s == 0.0) return (dd){0.0, 0.0};
    sq = two_prod(s, s);
    return fast_two_sum(s, ((p.hi - sq.hi) - sq.lo + p.lo) / (2.0 * s));
}

double sk_asin(double x)
{
    double a = abs_of(x), r;
    dd c;
    if (x != x) return x + x;
    if (a > 1.0) return NAN;
    if (a < 0x1p-26) return x;
    if (a == 1.0) r = PIO2.hi;
    else {
        c = sqrt_one_minus_square(a);
        r = angle(dd_div((dd){a, 0.0}, c), 0, 0);
    }
    return x < 0 ? -r : r;
}

double sk_acos(double x)
{
    dd c;
    if (x != x) return x + x;
    if (abs_of(x) > 1.0) return NAN;
    if (x == 1.0) return 0.0;
    if (x == -1.0) return PI.hi;
    if (abs_of(x) < 0x1p-60) return PIO2.hi;
    c = sqrt_one_minus_square(x);
    return angle(dd_div(c, (dd){abs_of(x), 0.0}), x < 0, 0);
}

/* ---- pow -------------------------------------------------------------------------------- */

/* y is an integer: 0 no, 1 odd, 2 even */
static int integer_kind(double y)
{
    double a = abs_of(y);
    long long n;
    if (a >= 0x1p53) return 2;  /* every double this large is even */
    n = (long long)a;
    if ((double)n != a) return 0;
    return (n & 1) ? 1 : 2;
}

double sk_pow(double x, double y)
{
    int kind, negative = 0, k;
    double ax;
    dd l, arg, e;
    if (y == 0.0 || x == 1.0) return 1.0;
    if (y == 2.0) return x * x;  /* correctly rounded: the common square, without a call chain */
    if (x != x || y != y) return x + y;
    kind = integer_kind(y);
    ax = abs_of(x);
    if (x == 0.0) {
        int odd = kind == 1;
        if (y < 0) return odd ? 1.0 / x : HUGE_VAL;
        return odd ? x : 0.0;
    }
    if (abs_of(y) == HUGE_VAL) {
        if (ax == 1.0) return 1.0;
        return ((ax < 1.0) == (y < 0)) ? HUGE_VAL : 0.0;
    }
    if (ax == HUGE_VAL) {
        double r = y < 0 ? 0.0 : HUGE_VAL;
        return (x < 0 && kind == 1) ? -r : r;
    }
    if (x < 0) {
        if (kind == 0) return NAN;
        negative = kind == 1;
    }
    if (kind && abs_of(y) <= 64.0 && ax >= 0x1p-15 && ax <= 0x1p15) {
        /* binary powering in double-double: |x|^n within [2^-960, 2^960] */
        int n = (int)abs_of(y);
        dd base = {ax, 0.0}, acc = {1.0, 0.0};
        double r;
        while (n) {
            if (n & 1) acc = dd_mul(acc, base);
            n >>= 1;
            if (n) base = dd_mul(base, base);
        }
        if (y < 0) acc = dd_div((dd){1.0, 0.0}, acc);
        r = acc.hi + acc.lo;
        return negative ? -r : r;
    }
    /* e^(y log|x|) with log|x| and the product in double-double */
    l = log_core(ax);
    {
        double p = y * l.hi;
        if (p > 710.0 || p < -746.0) {
            double r = p > 0 ? HUGE_VAL : 0.0;
            return negative ? -r : r;
        }
        arg = two_prod(y, l.hi);
        arg = fast_two_sum(arg.hi, arg.lo + y * l.lo);
    }
    e = exp_core(arg.hi, arg.lo, &k);
    {
        double r = scale(e.hi + e.lo, k);
        return negative ? -r : r;
    }
}
