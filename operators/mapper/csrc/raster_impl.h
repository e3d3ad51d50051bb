/* Tile rasteriser for isotropic Gaussians, one precision. Included twice by raster.c: once with
 * real = float, once with real = double (the double build is there so the tests can check the
 * backward against finite differences; the mapper runs the float one).
 *
 * The model is the torch tile path's (operators/mapper/raster.py): a Gaussian covers the pixels
 * within cutoff * sigma_pi of its centre on each axis (a box), alpha = o * gy(py) * gx(px) with
 * gx = exp(-dx^2 / 2), dx = (px - u) * inv, and each tile composites at most max_k Gaussians,
 * nearest first. Where the torch path stops a whole tile once all its pixels are below t_min,
 * this one stops each pixel (as 3DGS's kernels do): the result is exact to within t_min.
 *
 * The footprint is separable, so per tile and Gaussian only tile + tile exponentials are taken
 * (one per column, one per row) instead of one per pixel.
 *
 * Needs from the includer: real, FN(name), EXP (vectorisable where it can be), FABS, CEIL, FLOOR,
 * MAX_TILE (the largest tile side; the per-Gaussian factor rows are sized by it), and the thread
 * helpers run_threads and take (raster.c). */

/* Pass 1 of the binning: for the Gaussians in depth order, the tile box each one covers (or
 * tx0 = -1 when it is not visible) and the uncapped count of Gaussians per tile. Returns how
 * many are visible. The pixel box is the torch path's: ceil(u - r) .. floor(u + r), clipped. */
int64_t FN(bin_count)(int64_t n, const int64_t *order, const real *u, const real *v, const real *r, const real *z,
                      double near, int W, int H, int tile, int ntx, int32_t *box, int32_t *counts) {
    int64_t visible = 0;
    for (int64_t q = 0; q < n; q++) {
        int64_t i = order[q];
        int32_t *b = box + 4 * q;
        b[0] = -1;
        if (!(z[i] > (real)near) || !isfinite(u[i]) || !isfinite(v[i])) continue;
        real x0 = CEIL(u[i] - r[i]), x1 = FLOOR(u[i] + r[i]);
        real y0 = CEIL(v[i] - r[i]), y1 = FLOOR(v[i] + r[i]);
        if (x0 < 0) x0 = 0;
        if (y0 < 0) y0 = 0;
        if (x1 > W - 1) x1 = (real)(W - 1);
        if (y1 > H - 1) y1 = (real)(H - 1);
        if (!(x0 <= x1) || !(y0 <= y1)) continue;   /* also false for NaN */
        b[0] = (int32_t)x0 / tile; b[1] = (int32_t)x1 / tile;
        b[2] = (int32_t)y0 / tile; b[3] = (int32_t)y1 / tile;
        for (int ty = b[2]; ty <= b[3]; ty++)
            for (int tx = b[0]; tx <= b[1]; tx++) counts[ty * ntx + tx]++;
        visible++;
    }
    return visible;
}

/* Pass 2: each tile's list (from offsets[t], at most cap[t] long) filled in depth order, so a
 * tile over its bound keeps its nearest Gaussians. */
void FN(bin_fill)(int64_t n, const int64_t *order, const int32_t *box, int ntx, const int64_t *offsets,
                  const int32_t *cap, int32_t *fill, int32_t *list) {
    for (int64_t q = 0; q < n; q++) {
        const int32_t *b = box + 4 * q;
        if (b[0] < 0) continue;
        for (int ty = b[2]; ty <= b[3]; ty++)
            for (int tx = b[0]; tx <= b[1]; tx++) {
                int t = ty * ntx + tx;
                if (fill[t] < cap[t]) list[offsets[t] + fill[t]++] = (int32_t)order[q];
            }
    }
}

/* Per tile, the separable footprint factors of its list, [list index][column or row]
 * (gx[j * tile + i]), and the range of tile columns and rows each Gaussian covers (rng[4j..]:
 * x from, x to, y from, y to; empty when to < from). The cover test |dx| <= cutoff is the torch
 * path's mask and picks a contiguous range. The row factor carries the opacity (a = gy * gx);
 * dx, dy are kept when asked (the backward). */
static void FN(factors)(int L, const int32_t *ids, const real *u, const real *v, const real *inv, const real *o,
                        int x_start, int y_start, int tile, real cutoff, real *gx, real *gy, real *dxs, real *dys,
                        int16_t *rng) {
    real dx[MAX_TILE], dy[MAX_TILE], ex[MAX_TILE], ey[MAX_TILE];
    for (int j = 0; j < L; j++) {
        int g = ids[j];
        real uj = u[g], vj = v[g], ij = inv[g], oj = o[g];
        for (int i = 0; i < tile; i++) {
            dx[i] = ((real)(x_start + i) - uj) * ij;
            dy[i] = ((real)(y_start + i) - vj) * ij;
        }
        for (int i = 0; i < tile; i++) {                 /* separate loop: vectorises with a vector EXP */
            ex[i] = EXP((real)-0.5 * dx[i] * dx[i]);
            ey[i] = EXP((real)-0.5 * dy[i] * dy[i]);
        }
        int16_t *b = rng + 4 * j;
        b[0] = b[2] = (int16_t)tile; b[1] = b[3] = -1;
        real *gxj = gx + (size_t)j * tile, *gyj = gy + (size_t)j * tile;
        for (int i = 0; i < tile; i++) {
            int inx = FABS(dx[i]) <= cutoff, iny = FABS(dy[i]) <= cutoff;
            gxj[i] = inx ? ex[i] : (real)0;
            gyj[i] = iny ? ey[i] * oj : (real)0;
            if (inx) { if (i < b[0]) b[0] = (int16_t)i; b[1] = (int16_t)i; }
            if (iny) { if (i < b[2]) b[2] = (int16_t)i; b[3] = (int16_t)i; }
        }
        if (dxs) {
            memcpy(dxs + (size_t)j * tile, dx, sizeof(real) * tile);
            memcpy(dys + (size_t)j * tile, dy, sizeof(real) * tile);
        }
    }
}

static int FN(max_count)(int nt, const int32_t *counts) {
    int m = 1;
    for (int t = 0; t < nt; t++) if (counts[t] > m) m = counts[t];
    return m;
}

/* One tile of the forward, written for a channel count C that the callers below make a
 * compile-time constant where they can (always_inline + a switch), so the per-pair channel
 * loops are unrolled. acc (P*C), T, m (P) and nd (P) are the tile's pixel state. */
static inline __attribute__((always_inline)) void FN(fwd_tile)(
        int L, const int32_t *ids, const real *gx, const real *gy, const int16_t *rng, const real *ch, const int C,
        int tile, int pw, int ph, real t_min, int median_ch, real *restrict acc, real *restrict T,
        real *restrict m, int32_t *restrict nd) {
    int live = t_min < 1 ? pw * ph : 0;                 /* pixels still compositing */
    for (int j = 0; j < L && live > 0; j++) {
        const int16_t *b = rng + 4 * j;
        int x1 = b[1] < pw ? b[1] : pw - 1, y1 = b[3] < ph ? b[3] : ph - 1;
        const real *restrict cj = ch + (size_t)ids[j] * C;
        const real *gxj = gx + (size_t)j * tile;
        for (int py = b[2]; py <= y1; py++) {
            real gyv = gy[(size_t)j * tile + py];
            for (int px = b[0]; px <= x1; px++) {
                int p = py * tile + px;
                if (nd[p] < L) continue;                   /* this pixel has stopped */
                real a = gyv * gxj[px];
                if (a == 0) continue;
                real Tp = T[p], w = a * Tp;
                real *restrict out = acc + (size_t)p * C;
                for (int c = 0; c < C; c++) out[c] += w * cj[c];
                real Tn = Tp * ((real)1 - a);
                if (median_ch >= 0 && Tp >= (real)0.5 && Tn < (real)0.5) m[p] = cj[median_ch];
                T[p] = Tn;
                if (Tn <= t_min) { nd[p] = j + 1; live--; }
            }
        }
    }
}

/* A forward call's arguments and its tile queue, shared by the threads working on it. */
typedef struct {
    int W, H, tile, ntx, nty, C, median_ch, Lmax;
    const int64_t *offsets;
    const int32_t *counts, *list;
    const real *u, *v, *inv, *o, *ch;
    real cutoff, t_min;
    real *img, *t_end, *med;
    int32_t *n_done;
    int next, failed;                 /* next tile to take; set when a thread could not allocate */
} FN(fwd_job);

/* One forward thread: its own work buffers, tiles from the queue until none is left. A tile's
 * pixels are written by whoever takes it and by no one else, so the image is the same for any
 * number of threads and any schedule. */
static void *FN(fwd_worker)(void *arg) {
    FN(fwd_job) *J = arg;
    const int tile = J->tile, P = tile * tile, C = J->C, W = J->W, H = J->H, nt = J->ntx * J->nty;
    const size_t Cc = C > 0 ? C : 1;
    real *gx = malloc(sizeof(real) * (size_t)J->Lmax * tile), *gy = malloc(sizeof(real) * (size_t)J->Lmax * tile);
    real *acc = malloc(sizeof(real) * P * Cc), *T = malloc(sizeof(real) * P), *m = malloc(sizeof(real) * P);
    int32_t *nd = malloc(sizeof(int32_t) * P);
    int16_t *rng = malloc(sizeof(int16_t) * 4 * (size_t)J->Lmax);
    if (!(gx && gy && acc && T && m && nd && rng))
        __atomic_store_n(&J->failed, 1, __ATOMIC_RELAXED);
    else
        for (int t; (t = take(&J->next)) < nt;) {
            int L = J->counts[t], tx = t % J->ntx, ty = t / J->ntx, median_ch = J->median_ch;
            const int32_t *ids = J->list + J->offsets[t];
            int x_start = tx * tile, y_start = ty * tile;
            int pw = W - x_start < tile ? W - x_start : tile, ph = H - y_start < tile ? H - y_start : tile;
            FN(factors)(L, ids, J->u, J->v, J->inv, J->o, x_start, y_start, tile, J->cutoff, gx, gy, NULL, NULL, rng);
            memset(acc, 0, sizeof(real) * P * Cc);
            for (int p = 0; p < P; p++) { T[p] = 1; m[p] = 0; nd[p] = L; }
            switch (C) {                                   /* the mapper's: colour + depth, and + 24 features */
            case 4: FN(fwd_tile)(L, ids, gx, gy, rng, J->ch, 4, tile, pw, ph, J->t_min, median_ch, acc, T, m, nd); break;
            case 28: FN(fwd_tile)(L, ids, gx, gy, rng, J->ch, 28, tile, pw, ph, J->t_min, median_ch, acc, T, m, nd); break;
            default: FN(fwd_tile)(L, ids, gx, gy, rng, J->ch, C, tile, pw, ph, J->t_min, median_ch, acc, T, m, nd);
            }
            for (int py = 0; py < ph; py++) {
                size_t row = (size_t)(y_start + py) * W + x_start;
                memcpy(J->img + row * C, acc + (size_t)py * tile * C, sizeof(real) * pw * C);
                for (int px = 0; px < pw; px++) {
                    int p = py * tile + px;
                    J->t_end[row + px] = T[p];
                    J->n_done[row + px] = J->t_min < 1 ? nd[p] : 0;
                    if (median_ch >= 0) J->med[row + px] = m[p];
                }
            }
        }
    free(gx); free(gy); free(acc); free(T); free(m); free(nd); free(rng);
    return NULL;
}

/* Forward. img H*W*C, t_end H*W (final transmittance), n_done H*W (how far down its tile's list
 * the pixel got: the backward redoes the walk up to there), med H*W (if median_ch >= 0: that
 * channel of the Gaussian at which the transmittance first falls below 0.5, else untouched).
 * Each tile goes Gaussian by Gaussian over just the pixels it covers (the pixels' running state
 * is the tile's, in cache), which does per pixel exactly the front-to-back walk of the model:
 *     out += a T c,  T *= 1 - a,  until T <= t_min.
 * Tiles are independent: `threads` threads share them (1: all in the calling thread).
 * Returns 0, or -1 when the work buffers cannot be allocated or tile > MAX_TILE. */
int FN(forward)(int W, int H, int tile, int ntx, int nty, const int64_t *offsets, const int32_t *counts,
                const int32_t *list, const real *u, const real *v, const real *inv, const real *o, const real *ch,
                int C, double cutoff_, double t_min_, int median_ch, real *img, real *t_end, int32_t *n_done,
                real *med, int threads) {
    if (tile > MAX_TILE) return -1;
    FN(fwd_job) J = {W, H, tile, ntx, nty, C, median_ch, FN(max_count)(ntx * nty, counts), offsets, counts, list,
                     u, v, inv, o, ch, (real)cutoff_, (real)t_min_, img, t_end, med, n_done, 0, 0};
    run_threads(threads, ntx * nty, FN(fwd_worker), &J);
    return J.failed ? -1 : 0;
}

/* One touched (Gaussian, pixel) pair of the backward's redone forward walk. */
typedef struct { int32_t j; real a, T; } FN(touch);

/* The per-pixel reverse walk of one tile (C as in fwd_tile): for each pixel its touched pairs
 * back to front, adding to the tile's per-Gaussian sums lu, lv, lq, lo (u, v, inv, o before
 * their chain factors) and lch (channels). */
static inline __attribute__((always_inline)) void FN(bwd_tile)(
        const int32_t *ids, const real *dxs, const real *dys,
        const FN(touch) *buf, const int32_t *cnt, size_t stride, const real *T, const real *ch, const int C,
        int tile, int pw, int ph, int W, int x_start, int y_start, const real *g_img, const real *g_acc,
        real *restrict lu, real *restrict lv, real *restrict lq, real *restrict lo, real *restrict lch) {
    for (int py = 0; py < ph; py++)
        for (int px = 0; px < pw; px++) {
            int p = py * tile + px;
            size_t pix = (size_t)(y_start + py) * W + x_start + px;
            const real *restrict g = g_img + pix * C;
            real rest = g_acc[pix] * T[p], S = 0;          /* rest = g_acc T_end */
            const FN(touch) *first = buf + (size_t)p * stride;
            for (const FN(touch) *e = first + cnt[p] - 1; e >= first; e--) {
                int j = e->j;
                real a = e->a, Ti = e->T, w = a * Ti, gc = 0;
                const real *restrict cj = ch + (size_t)ids[j] * C;
                real *restrict lc = lch + (size_t)j * C;
#pragma omp simd reduction(+ : gc)
                for (int c = 0; c < C; c++) gc += g[c] * cj[c];
                for (int c = 0; c < C; c++) lc[c] += w * g[c];
                real g_a = Ti * gc + (rest - S) / ((real)1 - a);
                S += w * gc;
                size_t jx = (size_t)j * tile + px, jy = (size_t)j * tile + py;
                real ta = g_a * a, dx = dxs[jx], dy = dys[jy];
                lo[j] += ta;                                   /* da/do = a / o: divided per tile */
                lu[j] += ta * dx;
                lv[j] += ta * dy;
                lq[j] += ta * (dx * dx + dy * dy);
            }
        }
}

/* Adds one tile's per-Gaussian sums (lu, lv, lq, lo, lch for its list ids[0..L)) to the
 * gradients, with their chain factors, for the Gaussians with index in [from, to) only (the
 * single-threaded backward: all of them, right after the tile; the threaded one: each thread
 * its own range, tile after tile). Both add the same terms in the same tile order, so they give
 * the same bits. */
static inline void FN(flush)(int L, const int32_t *ids, const real *lu, const real *lv, const real *lq,
                             const real *lo, const real *lch, int C, const real *inv, const real *o, int64_t from,
                             int64_t to, real *gu, real *gv, real *ginv, real *go, real *gch) {
    for (int j = 0; j < L; j++) {
        int gi = ids[j];
        if (gi < from || gi >= to) continue;
        real ij = inv[gi];
        gu[gi] += lu[j] * ij;                    /* da/du = a dx inv */
        gv[gi] += lv[j] * ij;
        ginv[gi] -= lq[j] / ij;                  /* da/dinv = -a (dx^2 + dy^2) / inv */
        go[gi] += lo[j] / o[gi];                 /* o > 0: a pair with o = 0 has a = 0, untouched */
        real *restrict dst = gch + (size_t)gi * C;
        const real *restrict src = lch + (size_t)j * C;
        for (int c = 0; c < C; c++) dst[c] += src[c];
    }
}

/* A backward call's arguments and its queues. With more than one thread, the per-tile sums go
 * to their own slots of the pair buffers (slot offsets[t] + j, as the list: pu, pv, pq, po, and
 * pch with C per slot) instead of straight into the gradients, which several tiles share. */
typedef struct {
    int W, H, tile, ntx, nty, C, Lmax, parts;
    const int64_t *offsets;
    const int32_t *counts, *list, *n_done;
    const real *u, *v, *inv, *o, *ch, *g_img, *g_acc;
    real cutoff;
    real *gu, *gv, *ginv, *go, *gch;
    real *pu, *pv, *pq, *po, *pch;    /* NULL: single thread, flush each tile at once */
    int64_t n;
    int next, next_part, failed;
} FN(bwd_job);

/* One backward thread, first phase: tiles from the queue, each tile's sums computed in this
 * thread's buffers (single thread) or its pair slots. */
static void *FN(bwd_worker)(void *arg) {
    FN(bwd_job) *J = arg;
    const int tile = J->tile, P = tile * tile, C = J->C, W = J->W, H = J->H, nt = J->ntx * J->nty, Lmax = J->Lmax;
    size_t Lt = (size_t)Lmax * tile, Cc = C > 0 ? C : 1;
    real *gx = malloc(sizeof(real) * Lt), *gy = malloc(sizeof(real) * Lt);
    real *dxs = malloc(sizeof(real) * Lt), *dys = malloc(sizeof(real) * Lt);
    real *wch = malloc(sizeof(real) * Lmax * Cc);
    real *wu = malloc(sizeof(real) * Lmax), *wv = malloc(sizeof(real) * Lmax);
    real *wq = malloc(sizeof(real) * Lmax), *wo = malloc(sizeof(real) * Lmax);
    real *T = malloc(sizeof(real) * P);
    int32_t *cnt = malloc(sizeof(int32_t) * P);
    int16_t *rng = malloc(sizeof(int16_t) * 4 * (size_t)Lmax);
    FN(touch) *buf = malloc(sizeof(FN(touch)) * (size_t)P * Lmax);
    if (!(gx && gy && dxs && dys && wch && wu && wv && wq && wo && T && cnt && rng && buf))
        __atomic_store_n(&J->failed, 1, __ATOMIC_RELAXED);
    else
        for (int t; (t = take(&J->next)) < nt;) {
            int L = J->counts[t];
            if (L == 0) continue;
            const int32_t *ids = J->list + J->offsets[t];
            int tx = t % J->ntx, ty = t / J->ntx, x_start = tx * tile, y_start = ty * tile;
            int pw = W - x_start < tile ? W - x_start : tile, ph = H - y_start < tile ? H - y_start : tile;
            size_t s = (size_t)J->offsets[t];
            real *lu = J->pu ? J->pu + s : wu, *lv = J->pu ? J->pv + s : wv, *lq = J->pu ? J->pq + s : wq;
            real *lo = J->pu ? J->po + s : wo, *lch = J->pu ? J->pch + s * C : wch;
            FN(factors)(L, ids, J->u, J->v, J->inv, J->o, x_start, y_start, tile, J->cutoff, gx, gy, dxs, dys, rng);
            for (int j = 0; j < L; j++) lu[j] = lv[j] = lq[j] = lo[j] = 0;
            memset(lch, 0, sizeof(real) * L * C);
            for (int p = 0; p < P; p++) { T[p] = 1; cnt[p] = 0; }
            for (int j = 0; j < L; j++) {                  /* the forward walk again, Gaussian by Gaussian */
                const int16_t *b = rng + 4 * j;
                int x1 = b[1] < pw ? b[1] : pw - 1, y1 = b[3] < ph ? b[3] : ph - 1;
                const real *gxj = gx + (size_t)j * tile;
                for (int py = b[2]; py <= y1; py++) {
                    real gyv = gy[(size_t)j * tile + py];
                    const int32_t *ndr = J->n_done + (size_t)(y_start + py) * W + x_start;
                    for (int px = b[0]; px <= x1; px++) {
                        if (j >= ndr[px]) continue;
                        real a = gyv * gxj[px];
                        if (a == 0) continue;
                        int p = py * tile + px;
                        FN(touch) *e = buf + (size_t)p * Lmax + cnt[p]++;
                        e->j = j; e->a = a; e->T = T[p];
                        T[p] *= (real)1 - a;
                    }
                }
            }
            switch (C) {
            case 4: FN(bwd_tile)(ids, dxs, dys, buf, cnt, Lmax, T, J->ch, 4, tile, pw, ph, W, x_start,
                                 y_start, J->g_img, J->g_acc, lu, lv, lq, lo, lch); break;
            case 28: FN(bwd_tile)(ids, dxs, dys, buf, cnt, Lmax, T, J->ch, 28, tile, pw, ph, W, x_start,
                                  y_start, J->g_img, J->g_acc, lu, lv, lq, lo, lch); break;
            default: FN(bwd_tile)(ids, dxs, dys, buf, cnt, Lmax, T, J->ch, C, tile, pw, ph, W, x_start,
                                  y_start, J->g_img, J->g_acc, lu, lv, lq, lo, lch);
            }
            if (!J->pu)
                FN(flush)(L, ids, lu, lv, lq, lo, lch, C, J->inv, J->o, 0, INT64_MAX, J->gu, J->gv, J->ginv, J->go,
                          J->gch);
        }
    free(gx); free(gy); free(dxs); free(dys); free(wch); free(wu); free(wv); free(wq); free(wo);
    free(T); free(cnt); free(rng); free(buf);
    return NULL;
}

/* Second phase of a threaded backward: the pair slots into the gradients, one range of
 * Gaussian indices per part, every tile in order (each thread writes only its range). */
static void *FN(bwd_reduce)(void *arg) {
    FN(bwd_job) *J = arg;
    const int nt = J->ntx * J->nty;
    for (int k; (k = take(&J->next_part)) < J->parts;) {
        int64_t from = J->n * k / J->parts, to = J->n * (k + 1) / J->parts;
        for (int t = 0; t < nt; t++) {
            size_t s = (size_t)J->offsets[t];
            FN(flush)(J->counts[t], J->list + s, J->pu + s, J->pv + s, J->pq + s, J->po + s, J->pch + s * J->C, J->C,
                      J->inv, J->o, from, to, J->gu, J->gv, J->ginv, J->go, J->gch);
        }
    }
    return NULL;
}

/* Backward: gradients w.r.t. u, v, inv, o (n) and ch (n*C), accumulated (+=) into the given
 * arrays. Per tile the forward walk is redone over each pixel's first n_done entries, keeping
 * every touched pair's alpha and exclusive transmittance T_i (so nothing is recovered by
 * dividing through (1 - a), which underflows behind opaque surfaces); then each pixel walks
 * its pairs back:
 *   dL/dc_i = a_i T_i g,   dL/da_i = T_i (g.c_i) + (g_acc T_end - S_i) / (1 - a_i),
 * with S_i = sum over the later pairs j of a_j T_j (g.c_j). The sums per Gaussian are kept per
 * tile and added to the outputs tile after tile. With threads > 1 the tiles are shared out and
 * their sums kept per (tile, Gaussian) pair, then added up per Gaussian range in tile order:
 * the same additions in the same order, so the gradients do not depend on the thread count.
 * Returns 0, or -1 when buffers cannot be allocated or tile > MAX_TILE. */
int FN(backward)(int W, int H, int tile, int ntx, int nty, const int64_t *offsets, const int32_t *counts,
                 const int32_t *list, const real *u, const real *v, const real *inv, const real *o, const real *ch,
                 int C, double cutoff_, const int32_t *n_done, const real *g_img, const real *g_acc,
                 real *gu, real *gv, real *ginv, real *go, real *gch, int64_t n, int threads) {
    if (tile > MAX_TILE) return -1;
    const int nt = ntx * nty;
    FN(bwd_job) J = {W, H, tile, ntx, nty, C, FN(max_count)(nt, counts), 0, offsets, counts, list, n_done,
                     u, v, inv, o, ch, g_img, g_acc, (real)cutoff_, gu, gv, ginv, go, gch,
                     NULL, NULL, NULL, NULL, NULL, n, 0, 0, 0};
    const int workers = threads < nt ? threads : nt;
    real *pairs = NULL;
    if (workers > 1) {
        size_t np = nt > 0 ? (size_t)(offsets[nt - 1] + counts[nt - 1]) : 0;
        pairs = malloc(sizeof(real) * np * (4 + (size_t)C) + 1);
        if (!pairs) return -1;
        J.pu = pairs; J.pv = pairs + np; J.pq = pairs + 2 * np; J.po = pairs + 3 * np; J.pch = pairs + 4 * np;
        J.parts = workers;
    }
    run_threads(workers, nt, FN(bwd_worker), &J);
    if (pairs && !J.failed)
        run_threads(workers, J.parts, FN(bwd_reduce), &J);
    free(pairs);
    return J.failed ? -1 : 0;
}
