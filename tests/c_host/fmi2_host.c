/* A plain C FMI 2.0 co-simulation host: no Python, no LD_PRELOAD.
 *
 *   fmi2_host UNZIPPED_DIR MODEL_IDENTIFIER GUID N_STEPS H [SET ...] -- OUT_VR...
 *   SET: r:VR=VALUE (Real), i:VR=VALUE (Integer), s:VR=VALUE (String), set before
 *        fmi2EnterInitializationMode (VALUE may be "V0,V1,..." for one value per instance).
 *   Options before the directory: --cycles N (instantiate/free N times, print max RSS),
 *   --instances N (N instances stepped alternately, outputs of the last one printed),
 *   --bench VR=VALUE: set this Real input before every doStep (as a master does), print only
 *   the last row, and "WALL <s>" for the fastest of --repeats R (default 5) runs of N_STEPS
 *   steps after --warmup W (default 200) untimed ones, one instance; --ramp DV: the value set
 *   before step k is VALUE + DV k (a run-up).
 *
 * Prints "t=<%a> <%a>..." after exitInitializationMode and after every step (hex floats: bit
 * exact), the FMU's log lines as "LOG <status> <category> <message>", and exits 0 when every call
 * returned fmi2OK, 1 otherwise.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>

#include "fmi2FunctionTypes.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    (void)name;
    char text[8192];
    va_list ap;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message, ap);
    va_end(ap);
    printf("LOG %d %s %s\n", (int)status, category, text);
}

#define F(name) static name##TYPE *name
F(fmi2Instantiate); F(fmi2FreeInstance); F(fmi2SetupExperiment); F(fmi2EnterInitializationMode);
F(fmi2ExitInitializationMode); F(fmi2DoStep); F(fmi2Terminate); F(fmi2GetReal); F(fmi2SetReal);
F(fmi2SetInteger); F(fmi2SetString);
#undef F

static int failures = 0;
static void check(fmi2Status s, const char *call)
{
    if (s != fmi2OK) {
        printf("CALL %s returned %d\n", call, (int)s);
        failures++;
    }
}

int main(int argc, char **argv)
{
    int cycles = 1, instances = 1, a = 1, repeats = 5, warmup = 200, bench = 0;
    fmi2ValueReference bench_vr = 0;
    double bench_value = 0.0, ramp = 0.0;
    while (a + 1 < argc && strncmp(argv[a], "--", 2) == 0 && argv[a][2]) {
        if (strcmp(argv[a], "--cycles") == 0) cycles = atoi(argv[a + 1]);
        if (strcmp(argv[a], "--instances") == 0) instances = atoi(argv[a + 1]);
        if (strcmp(argv[a], "--repeats") == 0) repeats = atoi(argv[a + 1]);
        if (strcmp(argv[a], "--warmup") == 0) warmup = atoi(argv[a + 1]);
        if (strcmp(argv[a], "--ramp") == 0) ramp = strtod(argv[a + 1], NULL);
        if (strcmp(argv[a], "--bench") == 0) {
            bench = 1;
            bench_vr = (fmi2ValueReference)strtoul(argv[a + 1], NULL, 10);
            bench_value = strtod(strchr(argv[a + 1], '=') ? strchr(argv[a + 1], '=') + 1 : "0", NULL);
        }
        a += 2;
    }
    if (argc - a < 5) {
        fprintf(stderr, "usage: %s [--cycles N] [--instances N] DIR ID GUID N H [SET...] -- VR...\n", argv[0]);
        return 2;
    }
    const char *dir = argv[a], *id = argv[a + 1], *guid = argv[a + 2];
    int n_steps = atoi(argv[a + 3]);
    double h = strtod(argv[a + 4], NULL);
    char lib[4096], uri[4096];
    snprintf(lib, sizeof lib, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    void *handle = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (handle == NULL) {
        printf("DLOPEN %s\n", dlerror());
        return 3;
    }
#define L(name) *(void **)&name = dlsym(handle, #name); if (!name) { printf("DLSYM %s\n", #name); return 3; }
    L(fmi2Instantiate) L(fmi2FreeInstance) L(fmi2SetupExperiment) L(fmi2EnterInitializationMode)
    L(fmi2ExitInitializationMode) L(fmi2DoStep) L(fmi2Terminate) L(fmi2GetReal) L(fmi2SetReal)
    L(fmi2SetInteger) L(fmi2SetString)
#undef L
    int first_set = a + 5, sep = first_set;
    while (sep < argc && strcmp(argv[sep], "--") != 0) sep++;
    int n_out = argc - sep - 1 > 0 ? argc - sep - 1 : 0;
    fmi2ValueReference *out = calloc(n_out + 1, sizeof *out);
    double *values = calloc(n_out + 1, sizeof *values);
    for (int i = 0; i < n_out; ++i) out[i] = (fmi2ValueReference)strtoul(argv[sep + 1 + i], NULL, 10);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    long rss_first = 0;
    for (int cycle = 0; cycle < cycles; ++cycle) {
        fmi2Component c[16] = {0};
        if (instances > 16) instances = 16;
        for (int k = 0; k < instances; ++k) {
            char name[32];
            snprintf(name, sizeof name, "instance%d", k);
            c[k] = fmi2Instantiate(name, fmi2CoSimulation, guid, uri, &cb, fmi2False, fmi2True);
            if (c[k] == NULL) {
                printf("INSTANTIATE returned NULL\n");
                return 4;
            }
            for (int i = first_set; i < sep; ++i) {
                char kind = argv[i][0];
                char *eq = strchr(argv[i], '=');
                if (eq == NULL) continue;
                fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i] + 2, NULL, 10);
                /* "K:VR=VALUE" or, per instance, "K:VR=V0,V1,..." */
                char value[1024];
                snprintf(value, sizeof value, "%s", eq + 1);
                char *item = value, *comma = NULL;
                for (int skip = 0; skip < k && (comma = strchr(item, ',')); ++skip) item = comma + 1;
                if ((comma = strchr(item, ','))) *comma = 0;
                if (kind == 'r') {
                    double x = strtod(item, NULL);
                    check(fmi2SetReal(c[k], &vr, 1, &x), "fmi2SetReal");
                } else if (kind == 'i') {
                    int x = atoi(item);
                    check(fmi2SetInteger(c[k], &vr, 1, &x), "fmi2SetInteger");
                } else if (kind == 's') {
                    fmi2String x = item;
                    check(fmi2SetString(c[k], &vr, 1, &x), "fmi2SetString");
                }
            }
            check(fmi2SetupExperiment(c[k], fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment");
            check(fmi2EnterInitializationMode(c[k]), "fmi2EnterInitializationMode");
            check(fmi2ExitInitializationMode(c[k]), "fmi2ExitInitializationMode");
        }
        int print = cycle == cycles - 1;
        if (bench) {
            double best = 1e300;
            long k = 0;
            for (int run = 0; run <= repeats; ++run) {
                struct timespec t0, t1;
                clock_gettime(CLOCK_MONOTONIC, &t0);
                for (int i = 0; i < (run == 0 ? warmup : n_steps); ++i, ++k) {
                    double v = bench_value + ramp * (double)k;
                    check(fmi2SetReal(c[0], &bench_vr, 1, &v), "fmi2SetReal");
                    check(fmi2DoStep(c[0], k * h, h, fmi2True), "fmi2DoStep");
                    check(fmi2GetReal(c[0], out, n_out, values), "fmi2GetReal");
                }
                clock_gettime(CLOCK_MONOTONIC, &t1);
                double wall = (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
                if (run > 0 && wall < best) best = wall;
            }
            printf("t=%a", k * h);
            for (int i = 0; i < n_out; ++i) printf(" %a", values[i]);
            printf("\nWALL %.9f\n", best);
            n_steps = -1;   /* no further stepping below */
        }
        for (int step = 0; step <= n_steps; ++step) {
            double t = step * h;   /* the same time arithmetic as the fmpy reference */
            for (int k = 0; k < instances; ++k) {
                if (step > 0) check(fmi2DoStep(c[k], (step - 1) * h, h, fmi2True), "fmi2DoStep");
                check(fmi2GetReal(c[k], out, n_out, values), "fmi2GetReal");
            }
            if (print) {
                printf("t=%a", t);
                for (int i = 0; i < n_out; ++i) printf(" %a", values[i]);
                printf("\n");
            }
        }
        for (int k = 0; k < instances; ++k) {
            check(fmi2Terminate(c[k]), "fmi2Terminate");
            fmi2FreeInstance(c[k]);
        }
        struct rusage ru;
        getrusage(RUSAGE_SELF, &ru);
        if (cycle == 0) rss_first = ru.ru_maxrss;
        if (cycles > 1 && print) printf("RSS first=%ld last=%ld kB\n", rss_first, ru.ru_maxrss);
    }
    free(out);
    free(values);
    dlclose(handle);
    /* is the FMU's library really gone from the process after dlclose? */
    int mapped = 0;
    FILE *maps = fopen("/proc/self/maps", "r");
    char line[8192];
    while (maps && fgets(line, sizeof line, maps))
        if (strstr(line, "/binaries/linux64/") && strstr(line, id)) mapped = 1;
    if (maps) fclose(maps);
    printf("UNLOADED %s\n", mapped ? "no" : "yes");
    printf("DONE failures=%d\n", failures);
    return failures ? 1 : 0;
}
