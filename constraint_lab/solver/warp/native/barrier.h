// The CPU team's meeting point (constraint_lab/solver/warp/team.py), the body of the native
// Warp function barrier(team).  team.sync = [arrived, generation, abort]: the last thread to
// arrive starts the next generation; the others spin on it briefly and then yield their core
// (team.yield_fn: the address of the C library's sched_yield, 0 for none: this code sees no
// system header).  A thread whose launch failed sets abort, which releases the others, so a
// failure never leaves them waiting.  With one party it does nothing (every CUDA launch: the
// whole body is host code).
#if !defined(__CUDA_ARCH__)
if (team.parties > 1) {
    wp::int32* s = (wp::int32*)team.sync.data;
    if (__atomic_load_n(s + 2, __ATOMIC_ACQUIRE) == 0) {
        wp::int32 gen = __atomic_load_n(s + 1, __ATOMIC_ACQUIRE);
        if (__atomic_add_fetch(s, 1, __ATOMIC_ACQ_REL) == team.parties) {
            __atomic_store_n(s, 0, __ATOMIC_RELAXED);
            __atomic_store_n(s + 1, gen + 1, __ATOMIC_RELEASE);
        } else {
            typedef wp::int32 (*yield_t)(void);
            wp::int32 spins = 0;
            while (__atomic_load_n(s + 1, __ATOMIC_ACQUIRE) == gen
                   && __atomic_load_n(s + 2, __ATOMIC_ACQUIRE) == 0) {
#if defined(__x86_64__) || defined(__i386__)
                __builtin_ia32_pause();
#endif
                if (++spins == 256) {
                    spins = 0;
                    if (team.yield_fn) ((yield_t)team.yield_fn)();
                }
            }
        }
    }
}
#endif
