// The CPU team's meeting point (constraint_lab/solver/warp/team.py), the body of the native
// Warp function barrier(team).  team.sync = [arrived, generation, abort, sleepers]: the last
// thread to arrive starts the next generation; the others spin on it a little while -- on an
// idle machine a barrier costs 0.1-1.5 us, and the wait is over before the spin is -- and then
// sleep on the generation word (a Linux futex, through team.futex_fn, the address of the C
// library's syscall, and team.futex_nr, SYS_futex on this machine: this code sees no system
// header), so that a thread whose partner was descheduled by a busy machine gives its core
// back instead of spinning its time slice away.  Without a futex (another OS) it yields its
// core now and then (team.yield_fn, the C library's sched_yield; 0: spin only).  A sleeper
// wakes every millisecond to look at abort: a thread whose launch failed (or Ctrl-C) sets it,
// which releases the others, so a failure never leaves them waiting.  With one party it does
// nothing (every CUDA launch: the whole body is host code).
#if !defined(__CUDA_ARCH__)
if (team.parties > 1) {
    enum { SPINS = 4096, FUTEX_WAIT_PRIVATE = 128, FUTEX_WAKE_PRIVATE = 129 };
    struct sleep_t { long tv_sec; long tv_nsec; };
    typedef long (*futex_t)(long, ...);
    typedef wp::int32 (*yield_t)(void);
    wp::int32* s = (wp::int32*)team.sync.data;
    if (__atomic_load_n(s + 2, __ATOMIC_ACQUIRE) == 0) {
        wp::int32 gen = __atomic_load_n(s + 1, __ATOMIC_ACQUIRE);
        if (__atomic_add_fetch(s, 1, __ATOMIC_ACQ_REL) == team.parties) {
            __atomic_store_n(s, 0, __ATOMIC_RELAXED);
            __atomic_store_n(s + 1, gen + 1, __ATOMIC_SEQ_CST);
            // a sleeper counted itself before its last look at the generation (both in
            // sequential consistency): it either sees the new one or is counted here
            if (team.futex_fn && __atomic_load_n(s + 3, __ATOMIC_SEQ_CST) > 0)
                ((futex_t)team.futex_fn)(team.futex_nr, s + 1, (long)FUTEX_WAKE_PRIVATE, 0x7fffffffL, 0L, 0L, 0L);
        } else {
            wp::int32 spins = 0;
            while (__atomic_load_n(s + 1, __ATOMIC_ACQUIRE) == gen
                   && __atomic_load_n(s + 2, __ATOMIC_ACQUIRE) == 0) {
#if defined(__x86_64__) || defined(__i386__)
                __builtin_ia32_pause();
#endif
                if (++spins < SPINS)
                    continue;
                if (team.futex_fn) {
                    spins = SPINS;  // asleep from now on: each wake looks once, then sleeps again
                    __atomic_add_fetch(s + 3, 1, __ATOMIC_SEQ_CST);
                    if (__atomic_load_n(s + 1, __ATOMIC_SEQ_CST) == gen && __atomic_load_n(s + 2, __ATOMIC_SEQ_CST) == 0) {
                        sleep_t ms = {0, 1000000};
                        ((futex_t)team.futex_fn)(team.futex_nr, s + 1, (long)FUTEX_WAIT_PRIVATE, (long)gen, &ms, 0L, 0L);
                    }
                    __atomic_sub_fetch(s + 3, 1, __ATOMIC_SEQ_CST);
                } else {
                    spins = SPINS - 256;
                    if (team.yield_fn) ((yield_t)team.yield_fn)();
                }
            }
        }
    }
}
#endif
