/*
 * LD_PRELOAD shim for the AddressSanitizer Python-host test (tests/fmi/test_memory.py):
 * aborts the process on a dlclose() of a handle that is no longer loaded.
 *
 * Why: a host that unloads an FMU's library twice (fmpy's freeInstance() already
 * dlcloses it; builder/fmi/cosim.py called freeLibrary() after it) makes glibc's
 * _dl_close read and decrement l_direct_opencount in the link_map it has freed, i.e. in
 * whatever live block now occupies that memory: heap corruption that surfaced as
 * "corrupted double-linked list" at interpreter exit.  ld.so is not instrumented, so
 * AddressSanitizer cannot see it; this shim can: with glibc a dlopen handle is the
 * object's struct link_map, and every loaded object is on the dynamic linker's list
 * (_r_debug.r_map), so a handle that is not on it has been unloaded.
 *
 * Preload it after libasan (LD_PRELOAD="libasan.so dlclose_guard.so"): ASan's own dlclose
 * interceptor calls the next definition, this one, which calls glibc's.
 * Limits: the main namespace only (no dlmopen); a stale handle whose link_map memory was
 * reused by a library loaded since is not told apart from that library.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <link.h>
#include <stdio.h>
#include <stdlib.h>

typedef int (*dlclose_fn)(void *);

int dlclose(void *handle)
{
    static dlclose_fn real = NULL;
    const struct link_map *m;
    if (!real) *(void **)&real = dlsym(RTLD_NEXT, "dlclose");
    for (m = _r_debug.r_map; m; m = m->l_next)
        if ((const void *)m == handle) return real(handle);
    fprintf(stderr, "dlclose_guard: dlclose(%p) of a handle that is not loaded (closed twice?)\n", handle);
    fflush(stderr);
    abort();
}
