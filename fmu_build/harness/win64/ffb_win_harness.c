/*
 * ffb_win_harness.c - a minimal FMI 2.0 co-simulation master that loads a *binary* FMU at run
 * time, the way an importing tool does: LoadLibrary/GetProcAddress on Windows (compiled with
 * mingw-w64, run under wine by tests/test_fmu_win64.py), dlopen/dlsym on Linux. The same source
 * runs the win64 .dll and the linux64 .so, so the two binaries are compared like for like.
 *
 *   ffb_win_harness [--x87-pc53] BINARY MODEL_DESCRIPTION OUT_CSV [N_STEPS]
 *
 * Reads the GUID and the value references of tau1, tau2, q1, q2, u1, u18, xC, yC from
 * modelDescription.xml, instantiates (co-simulation, default parameters, start at home at rest),
 * runs N_STEPS (default 1000) doSteps of 1 ms of the impulse test (tau1 = 0.5 N.m on 0-10 ms,
 * tau2 = -0.5 N.m on 20-30 ms, inputs held over each step), writes "k,t,q1,q2,u1,u18,xC,yC"
 * per step (outputs after the step, %.17g: exact round trip) to OUT_CSV, terminates and frees.
 * The step is computed as fmpy's master does, h = (k+1)*dt - k*dt, so the run is also bit for
 * bit what tests/fmu_support.run_impulse does. Prints the wall time of the stepping loop.
 * --x87-pc53 sets the x87 precision control to 53 bits before loading the FMU, as an MSVC-built
 * host (Simulink, Dymola) runs on Windows x64 (the x64 calling convention's default FPCSR); a
 * mingw-built program like this one starts with 64 bits. It matters for code that computes in
 * x87 long double: mingw-w64's pow does (sin/cos use fsin/fcos, which precision control does
 * not affect; the FMU's own arithmetic is SSE2).
 * Exit code 0 on success; 1 on any FMI error; 2 on bad usage or unreadable files.
 */
#if !defined(_WIN32)
#define _POSIX_C_SOURCE 200809L
#endif

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

#if defined(_WIN32)
#include <windows.h>
typedef HMODULE lib_handle;
#else
#include <dlfcn.h>
#include <time.h>
typedef void *lib_handle;
#endif

#define N_OUT 6
static const char *const out_names[N_OUT] = {"q1", "q2", "u1", "u18", "xC", "yC"};

/* ---- loading ------------------------------------------------------------------------------ */

static lib_handle lib_open(const char *path)
{
#if defined(_WIN32)
    return LoadLibraryA(path);
#else
    return dlopen(path, RTLD_NOW | RTLD_LOCAL);
#endif
}

static void lib_close(lib_handle h)
{
#if defined(_WIN32)
    FreeLibrary(h);
#else
    dlclose(h);
#endif
}

static void lib_error(const char *what, const char *name)
{
#if defined(_WIN32)
    fprintf(stderr, "%s %s failed (GetLastError %lu)\n", what, name,
            (unsigned long)GetLastError());
#else
    const char *e = dlerror();
    fprintf(stderr, "%s %s failed: %s\n", what, name, e ? e : "?");
#endif
}

/* A function pointer from the library; NULL (and a message) when missing. */
typedef void (*generic_fn)(void);

static generic_fn lib_sym(lib_handle h, const char *name)
{
    generic_fn f;
#if defined(_WIN32)
    FARPROC p = GetProcAddress(h, name);
    memcpy(&f, &p, sizeof f);
#else
    void *p = dlsym(h, name);
    /* object pointer to function pointer: not ISO C, but what POSIX dlsym guarantees */
    memcpy(&f, &p, sizeof f);
#endif
    if (!f) lib_error("looking up", name);
    return f;
}

/* x87 precision control := 53 bits (PC field, bits 8-9 of the control word, = 10b). */
static int set_x87_pc53(void)
{
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
    unsigned short cw;
    __asm__ volatile("fnstcw %0" : "=m"(cw));
    cw = (unsigned short)((cw & ~0x300u) | 0x200u);
    __asm__ volatile("fldcw %0" : : "m"(cw));
    return 0;
#else
    return -1;
#endif
}

static double now(void)
{
#if defined(_WIN32)
    LARGE_INTEGER c, fr;
    QueryPerformanceCounter(&c);
    QueryPerformanceFrequency(&fr);
    return (double)c.QuadPart / (double)fr.QuadPart;
#else
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
#endif
}

/* ---- modelDescription.xml (just enough of it) ----------------------------------------------- */

static char *read_file(const char *path)
{
    FILE *f = fopen(path, "rb");
    char *buf;
    long n;
    if (!f) return NULL;
    if (fseek(f, 0, SEEK_END) != 0 || (n = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) {
        fclose(f);
        return NULL;
    }
    buf = (char *)malloc((size_t)n + 1);
    if (buf && fread(buf, 1, (size_t)n, f) != (size_t)n) {
        free(buf);
        buf = NULL;
    }
    if (buf) buf[n] = '\0';
    fclose(f);
    return buf;
}

/* Value of attribute `attr` inside [start, end) copied into out; 0 if found. The attribute must
 * be preceded by white space (so that "guid" does not match inside another name). */
static int attribute(const char *start, const char *end, const char *attr, char *out,
                     size_t size)
{
    const size_t la = strlen(attr);
    const char *p;
    for (p = start + 1; p + la + 2 < end; p++) {
        if ((p[-1] == ' ' || p[-1] == '\n' || p[-1] == '\t' || p[-1] == '\r') &&
            strncmp(p, attr, la) == 0 && p[la] == '=' && p[la + 1] == '"') {
            const char *v = p + la + 2;
            const char *q = memchr(v, '"', (size_t)(end - v));
            if (!q || (size_t)(q - v) >= size) return -1;
            memcpy(out, v, (size_t)(q - v));
            out[q - v] = '\0';
            return 0;
        }
    }
    return -1;
}

/* Value reference of the ScalarVariable called `name`; 0 if found. */
static int value_reference(const char *xml, const char *name, fmi2ValueReference *vr)
{
    const char *p = xml;
    while ((p = strstr(p, "<ScalarVariable")) != NULL) {
        const char *end = strchr(p, '>');
        char buf[256];
        if (!end) return -1;
        if (attribute(p, end, "name", buf, sizeof buf) == 0 && strcmp(buf, name) == 0 &&
            attribute(p, end, "valueReference", buf, sizeof buf) == 0) {
            *vr = (fmi2ValueReference)strtoul(buf, NULL, 10);
            return 0;
        }
        p = end;
    }
    fprintf(stderr, "variable %s not found in modelDescription.xml\n", name);
    return -1;
}

/* ---- the master --------------------------------------------------------------------------- */

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    char buf[2048];
    va_list ap;
    (void)env;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message, ap);
    va_end(ap);
    fprintf(stderr, "[%s|%d|%s] %s\n", name ? name : "", (int)status, category ? category : "",
            buf);
}

static void impulse(double t, double *tau)
{
    /* the impulse test, as fmu_build.reference.impulse_torque */
    tau[0] = (t < 0.010 - 1e-12) ? 0.5 : 0.0;
    tau[1] = (t >= 0.020 - 1e-12 && t < 0.030 - 1e-12) ? -0.5 : 0.0;
}

struct fmi2_api {
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup_experiment;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2GetVersionTYPE *get_version;
};

#define LOAD(field, name)                                                                     \
    do {                                                                                      \
        generic_fn f_ = lib_sym(h, name);                                                     \
        if (!f_) return -1;                                                                   \
        memcpy(&api->field, &f_, sizeof f_);                                                  \
    } while (0)

static int load_api(lib_handle h, struct fmi2_api *api)
{
    LOAD(instantiate, "fmi2Instantiate");
    LOAD(setup_experiment, "fmi2SetupExperiment");
    LOAD(enter_init, "fmi2EnterInitializationMode");
    LOAD(exit_init, "fmi2ExitInitializationMode");
    LOAD(set_real, "fmi2SetReal");
    LOAD(get_real, "fmi2GetReal");
    LOAD(do_step, "fmi2DoStep");
    LOAD(terminate, "fmi2Terminate");
    LOAD(free_instance, "fmi2FreeInstance");
    LOAD(get_version, "fmi2GetVersion");
    return 0;
}

#define CHECK(call, what)                                                                     \
    do {                                                                                      \
        if ((call) != fmi2OK) {                                                               \
            fprintf(stderr, "%s failed\n", what);                                             \
            rc = 1;                                                                           \
            goto done;                                                                        \
        }                                                                                     \
    } while (0)

int main(int argc, char **argv)
{
    const double dt = 1e-3;
    fmi2CallbackFunctions callbacks;
    fmi2ValueReference tau_vr[2], out_vr[N_OUT];
    struct fmi2_api api;
    char guid[128];
    char *xml;
    const char *md_start;
    lib_handle h;
    fmi2Component c = NULL;
    FILE *csv = NULL;
    double t0, elapsed = 0.0;
    int n_steps = 1000, k, i, rc = 0, pc53 = 0;

    if (argc >= 2 && strcmp(argv[1], "--x87-pc53") == 0) {
        pc53 = 1;
        argv++;
        argc--;
    }
    if (argc < 4 || argc > 5) {
        fprintf(stderr, "usage: %s [--x87-pc53] BINARY MODEL_DESCRIPTION OUT_CSV [N_STEPS]\n",
                argv[0]);
        return 2;
    }
    if (pc53 && set_x87_pc53() != 0) {
        fprintf(stderr, "--x87-pc53: not an x86 build\n");
        return 2;
    }
    if (argc == 5) n_steps = atoi(argv[4]);
    if (n_steps <= 0) {
        fprintf(stderr, "N_STEPS must be positive\n");
        return 2;
    }
    xml = read_file(argv[2]);
    if (!xml) {
        fprintf(stderr, "cannot read %s\n", argv[2]);
        return 2;
    }
    md_start = strstr(xml, "<fmiModelDescription");
    if (!md_start || attribute(md_start, strchr(md_start, '>'), "guid", guid, sizeof guid) != 0) {
        fprintf(stderr, "no guid in %s\n", argv[2]);
        free(xml);
        return 2;
    }
    if (value_reference(xml, "tau1", &tau_vr[0]) != 0 ||
        value_reference(xml, "tau2", &tau_vr[1]) != 0) {
        free(xml);
        return 2;
    }
    for (i = 0; i < N_OUT; i++) {
        if (value_reference(xml, out_names[i], &out_vr[i]) != 0) {
            free(xml);
            return 2;
        }
    }
    free(xml);

    h = lib_open(argv[1]);
    if (!h) {
        lib_error("loading", argv[1]);
        return 1;
    }
    if (load_api(h, &api) != 0) {
        lib_close(h);
        return 1;
    }
    callbacks.logger = logger;
    callbacks.allocateMemory = calloc;
    callbacks.freeMemory = free;
    callbacks.stepFinished = NULL;
    callbacks.componentEnvironment = NULL;
    printf("FMI version %s, GUID %s\n", api.get_version(), guid);
    c = api.instantiate("harness", fmi2CoSimulation, guid, "", &callbacks, fmi2False, fmi2False);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate failed\n");
        lib_close(h);
        return 1;
    }
    csv = fopen(argv[3], "w");
    if (!csv) {
        fprintf(stderr, "cannot write %s\n", argv[3]);
        rc = 2;
        goto done;
    }
    fprintf(csv, "k,t");
    for (i = 0; i < N_OUT; i++) fprintf(csv, ",%s", out_names[i]);
    fprintf(csv, "\n");
    CHECK(api.setup_experiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment");
    CHECK(api.enter_init(c), "fmi2EnterInitializationMode");
    CHECK(api.exit_init(c), "fmi2ExitInitializationMode");
    for (k = 0; k < n_steps; k++) {
        const double t = k * dt;
        double tau[2], y[N_OUT];
        impulse(t, tau);
        t0 = now();
        CHECK(api.set_real(c, tau_vr, 2, tau), "fmi2SetReal");
        CHECK(api.do_step(c, t, (k + 1) * dt - t, fmi2True), "fmi2DoStep");
        CHECK(api.get_real(c, out_vr, N_OUT, y), "fmi2GetReal");
        elapsed += now() - t0;
        fprintf(csv, "%d,%.17g", k + 1, (k + 1) * dt);
        for (i = 0; i < N_OUT; i++) {
            if (!isfinite(y[i])) {
                fprintf(stderr, "non-finite %s at step %d\n", out_names[i], k + 1);
                rc = 1;
                goto done;
            }
            fprintf(csv, ",%.17g", y[i]);
        }
        fprintf(csv, "\n");
    }
    CHECK(api.terminate(c), "fmi2Terminate");
    printf("%d doSteps in %.4f s: %.2f us/doStep\n", n_steps, elapsed, elapsed / n_steps * 1e6);
done:
    if (csv && fclose(csv) != 0 && rc == 0) rc = 2;
    api.free_instance(c);
    lib_close(h);
    return rc;
}
