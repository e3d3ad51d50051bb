/* Native CPU backend of operators/mapper/raster.py (backend "native"): binning, forward and
 * backward of the tile rasteriser, in float (raster_*_f32) and double (raster_*_f64).
 * Built and loaded by operators/mapper/raster_native.py (cc -O3 -shared -pthread, ctypes);
 * C99 and POSIX threads. The forward and backward share their tiles among `threads` threads
 * (the caller's setting: the mapper shares two cores with the rest of the graph). */
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define MAX_TILE 32
#define MAX_THREADS 64

/* The next item of a work queue (a counter shared by the threads of one call). Only which
 * thread does an item depends on the schedule, never what the item computes or where it writes. */
static inline int take(int *next) { return __atomic_fetch_add(next, 1, __ATOMIC_RELAXED); }

/* Runs work(arg) on min(threads, items) threads, the calling one among them, and waits for all.
 * A thread that cannot be started leaves its share to the others (the queue hands out every
 * item to whoever asks), so this never fails; threads <= 1 runs in the caller only. */
static void run_threads(int threads, int items, void *(*work)(void *), void *arg) {
    pthread_t tid[MAX_THREADS];
    int n = threads < items ? threads : items, started = 0;
    if (n > MAX_THREADS) n = MAX_THREADS;
    for (int i = 1; i < n && pthread_create(&tid[started], NULL, work, arg) == 0; i++) started++;
    work(arg);
    for (int i = 0; i < started; i++) pthread_join(tid[i], NULL);
}

/* exp(x) for x <= 0 (the footprint's -dx^2/2), branch-free so the factor loops vectorise:
 * 2^k e^r with |r| <= ln2/2 and a degree-6 Taylor polynomial for e^r (error ~1e-7 relative,
 * a few ulp); x is clamped at -87, where exp is ~1e-38 (the result is then that, not smaller).
 * The clamp only becomes a vector max under -fno-trapping-math (raster_native.FLAGS). */
static inline float exp_neg_f32(float x) {
    x = x > -87.0f ? x : -87.0f;
    float k = (x * 1.44269504088896341f + 12582912.0f) - 12582912.0f;   /* round to nearest: 1.5 * 2^23 */
    float r = x - k * 0.693359375f + k * 2.12194440e-4f;   /* ln2 in two parts, so r is exact */
    float p = 1.0f / 720;
    p = p * r + 1.0f / 120;
    p = p * r + 1.0f / 24;
    p = p * r + 1.0f / 6;
    p = p * r + 0.5f;
    p = p * r + 1.0f;
    p = p * r + 1.0f;
    int32_t bits = ((int32_t)k + 127) << 23;
    float scale;
    memcpy(&scale, &bits, sizeof scale);
    return p * scale;
}

#define real float
#define FN(name) raster_##name##_f32
#define EXP exp_neg_f32
#define FABS fabsf
#define CEIL ceilf
#define FLOOR floorf
#include "raster_impl.h"
#undef real
#undef FN
#undef EXP
#undef FABS
#undef CEIL
#undef FLOOR

#define real double
#define FN(name) raster_##name##_f64
#define EXP exp
#define FABS fabs
#define CEIL ceil
#define FLOOR floor
#include "raster_impl.h"
