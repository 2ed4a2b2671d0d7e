// The frame of the CPU walks' SIMD lanes (constraint_lab/solver/warp/lanes.py): the lane
// types and helpers, and the loops that hand a span's instances to the translated math
// LANES at a time.  Nothing here is per-instance math: that is translated from the Warp
// source of constraint_lab/solver/warp/device.py (solver/warp/translate.py) and pasted in at
// @MATH@.  Sections are separated by "//@@ name" lines; @NAME@ is filled in by lanes.py.  A
// snippet is: guard, prelude, its vector and tuple types, its lane-wise helpers, the
// translated lambdas, projection or residual, end.

//@@ guard
#if defined(__CUDA_ARCH__)
return @ON_CUDA@;  // a GPU thread is one instance already: the scalar loop does all
#else

//@@ end
#endif

//@@ vector
struct @TYPE@ { @LANE@ v[@N@]; };

//@@ tuple
struct @TYPE@ { @MEMBERS@ };

//@@ lanewise
auto L_@NAME@ = [](@PARAMS@) { V r; for (int l = 0; l < LANES; ++l) r[l] = wp::@NAME@(@ARGS@); return r; };
(void)L_@NAME@;

//@@ prelude
#pragma clang fp contract(off)
enum { LANES = @LANES@ };
typedef double V __attribute__((ext_vector_type(LANES)));
typedef decltype(V() < V()) M;
typedef int VI __attribute__((ext_vector_type(LANES)));
// one vsqrtpd for every lane (correctly rounded, as wp::sqrt is); a clang without the builtin
// (Warp's bundled clang 15 on some platforms) gets the lane loop
#if __has_builtin(__builtin_elementwise_sqrt)
auto L_sqrt = [](V v) -> V { return __builtin_elementwise_sqrt(v); };
#else
auto L_sqrt = [](V v) -> V { V r; for (int l = 0; l < LANES; ++l) r[l] = wp::sqrt(v[l]); return r; };
#endif
(void)L_sqrt;
auto L_where = [](M c, V a, V b) -> V { return c ? a : b; };
(void)L_where;
VI lane;
for (int l = 0; l < LANES; ++l) lane[l] = l;

//@@ projection
// the span's instances LANES at a time while a group's instances share no particle; returns
// the first instance left for the scalar loop (on CUDA the span's first: a GPU thread is one
// instance already)
int i0 = span[0];
for (; i0 + LANES <= span[1]; i0 += LANES) {
    if (simultaneous == 0 && b.serial != 0) {
        // Stop before a group whose instances share a particle.  Only a serial batch's can:
        // a color's and a Gauss-Seidel run's never do, and Jacobi's write no position during
        // the sweep.  Serial Gauss-Seidel walks a batch as one span across its runs, and an
        // instance that shares a particle with an earlier one must see its correction first:
        // the scalar loop takes that group, in order, then the lanes try the next.  Every
        // point slot's indices against every rotation of every slot's: ARITY^2 (LANES - 1)
        // compares of eight at once (a loop over the pairs cost a colored central sweep 15 %).
        const int* Q = (const int*)b.idx.data;
        VI q[@ARITY@];
        for (int a = 0; a < @ARITY@; ++a)
            for (int l = 0; l < LANES; ++l) q[a][l] = Q[(i0 + l) * @ARITY@ + a];
        VI clash = (VI)(0);
        for (int t = 0; t < @ARITY@; ++t) {
            VI r = q[t];
            for (int k = 1; k < LANES; ++k) {
                r = __builtin_shufflevector(r, r, @ROTATE@);
                for (int s = 0; s < @ARITY@; ++s) clash |= (VI)(q[s] == r);
            }
        }
        if (__builtin_reduce_or(clash)) break;
    }
    const VI i = i0 + lane;
    @MATH@;
}
return i0;

//@@ residual
// the largest violation of the share's instances LANES at a time, into out[slot]; returns the
// first instance left for the scalar loop (device.violation leaves NaN rows out: no NaN
// reaches a maximum; an overflowed C counts inf)
int i0 = b.share[0];
V most = (V)(0.0);
for (; i0 + LANES <= b.share[1]; i0 += LANES) {
    const VI i = i0 + lane;
    most = L_max(most, @MATH@);
}
double v = out.data[slot];
for (int l = 0; l < LANES; ++l) v = wp::max(v, most[l]);
out.data[slot] = v;
return i0;
