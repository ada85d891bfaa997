/*
 * What the FMI 2.0 and FMI 3.0 sanitizer hosts (smartwing_host.c, smartwing_host3.c)
 * share: the expectation counter, EXPECT, and symbol lookup.  Included by one host each.
 */
#ifndef HOST_COMMON_H
#define HOST_COMMON_H

#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>

static int failures = 0, errors_logged = 0;

/* An expectation that fails prints "FAIL (line N): ..." and makes the exit code 1. */
#define EXPECT(cond, ...)                                  \
    do {                                                   \
        if (!(cond)) {                                     \
            failures++;                                    \
            printf("FAIL (line %d): ", __LINE__);          \
            printf(__VA_ARGS__);                           \
            printf("\n");                                  \
        }                                                  \
    } while (0)

static void *sym(void *lib, const char *name)
{
    void *p = dlsym(lib, name);
    if (!p) {
        printf("FAIL: symbol %s missing\n", name);
        exit(1);
    }
    return p;
}

static void *open_library(const char *path)
{
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        printf("FAIL: dlopen %s: %s\n", path, dlerror());
        exit(1);
    }
    return lib;
}

/* The end of main: unload both libraries, report, exit code. */
static int finish(void *plant_lib, void *controller_lib)
{
    dlclose(plant_lib);
    dlclose(controller_lib);
    printf("%d expectation(s) failed; %d error message(s) logged\n", failures, errors_logged);
    return failures ? 1 : 0;
}

#endif
