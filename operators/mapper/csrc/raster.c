/* Native CPU backend of operators/mapper/raster.py (backend "native"): binning, forward and
 * backward of the tile rasteriser, in float (raster_*_f32) and double (raster_*_f64).
 * Built and loaded by operators/mapper/raster_native.py (cc -O3 -shared, ctypes); plain C99,
 * single-threaded (the mapper shares two cores with the rest of the graph). */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define real float
#define FN(name) raster_##name##_f32
#define EXP expf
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
