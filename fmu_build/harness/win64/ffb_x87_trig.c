/*
 * ffb_x87_trig.c - sin, cos and sincos computed the way mingw-w64's static runtime computes
 * them (mingw-w64-crt 10, math/x86: the argument is loaded into the 80-bit x87 stack, fsin /
 * fcos / fsincos, the result is rounded to double). Linked in front of the linux64 objects by
 * tests/test_fmu_win64.py, it makes the linux64 binary use the win64 binary's trigonometry:
 * the remaining difference between the two (none, measured: they are then equal bit for bit) is
 * what is *not* explained by the C library. For |x| < 2^63 no argument reduction is needed
 * (x87 reduces with its own 66-bit pi, as mingw's code does in that range); the mechanism's
 * angles are a few radians.
 *
 * Test-only code (x86-64, gcc): not part of the FMU.
 */
#if !defined(__x86_64__) && !defined(__i386__)
#error "x87 instructions are needed"
#endif

double sin(double x);
double cos(double x);
void sincos(double x, double *s, double *c);

__attribute__((visibility("hidden"))) double sin(double x)
{
    long double r = x;
    __asm__("fsin" : "+t"(r));
    return (double)r;
}

__attribute__((visibility("hidden"))) double cos(double x)
{
    long double r = x;
    __asm__("fcos" : "+t"(r));
    return (double)r;
}

__attribute__((visibility("hidden"))) void sincos(double x, double *s, double *c)
{
    long double sn = x, cs;
    /* fsincos: st(0) = cos, st(1) = sin */
    __asm__("fsincos" : "=t"(cs), "=u"(sn) : "0"(sn));
    *s = (double)sn;
    *c = (double)cs;
}
