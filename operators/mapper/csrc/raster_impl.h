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
 * and MAX_TILE (the largest tile side; the per-Gaussian factor rows are sized by it). */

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

/* Forward. img H*W*C, t_end H*W (final transmittance), n_done H*W (how far down its tile's list
 * the pixel got: the backward redoes the walk up to there), med H*W (if median_ch >= 0: that
 * channel of the Gaussian at which the transmittance first falls below 0.5, else untouched).
 * Each tile goes Gaussian by Gaussian over just the pixels it covers (the pixels' running state
 * is the tile's, in cache), which does per pixel exactly the front-to-back walk of the model:
 *     out += a T c,  T *= 1 - a,  until T <= t_min.
 * Returns 0, or -1 when the work buffers cannot be allocated or tile > MAX_TILE. */
int FN(forward)(int W, int H, int tile, int ntx, int nty, const int64_t *offsets, const int32_t *counts,
                const int32_t *list, const real *u, const real *v, const real *inv, const real *o, const real *ch,
                int C, double cutoff_, double t_min_, int median_ch, real *img, real *t_end, int32_t *n_done,
                real *med) {
    if (tile > MAX_TILE) return -1;
    const real cutoff = (real)cutoff_, t_min = (real)t_min_;
    const int P = tile * tile, Lmax = FN(max_count)(ntx * nty, counts);
    const size_t Cc = C > 0 ? C : 1;
    real *gx = malloc(sizeof(real) * (size_t)Lmax * tile), *gy = malloc(sizeof(real) * (size_t)Lmax * tile);
    real *acc = malloc(sizeof(real) * P * Cc), *T = malloc(sizeof(real) * P), *m = malloc(sizeof(real) * P);
    int32_t *nd = malloc(sizeof(int32_t) * P);
    int16_t *rng = malloc(sizeof(int16_t) * 4 * (size_t)Lmax);
    int ok = gx && gy && acc && T && m && nd && rng;
    if (ok)
        for (int ty = 0; ty < nty; ty++)
            for (int tx = 0; tx < ntx; tx++) {
                int t = ty * ntx + tx, L = counts[t];
                const int32_t *ids = list + offsets[t];
                int x_start = tx * tile, y_start = ty * tile;
                int pw = W - x_start < tile ? W - x_start : tile, ph = H - y_start < tile ? H - y_start : tile;
                FN(factors)(L, ids, u, v, inv, o, x_start, y_start, tile, cutoff, gx, gy, NULL, NULL, rng);
                memset(acc, 0, sizeof(real) * P * Cc);
                for (int p = 0; p < P; p++) { T[p] = 1; m[p] = 0; nd[p] = L; }
                switch (C) {                               /* the mapper's: colour + depth, and + 24 features */
                case 4: FN(fwd_tile)(L, ids, gx, gy, rng, ch, 4, tile, pw, ph, t_min, median_ch, acc, T, m, nd); break;
                case 28: FN(fwd_tile)(L, ids, gx, gy, rng, ch, 28, tile, pw, ph, t_min, median_ch, acc, T, m, nd); break;
                default: FN(fwd_tile)(L, ids, gx, gy, rng, ch, C, tile, pw, ph, t_min, median_ch, acc, T, m, nd);
                }
                for (int py = 0; py < ph; py++) {
                    size_t row = (size_t)(y_start + py) * W + x_start;
                    memcpy(img + row * C, acc + (size_t)py * tile * C, sizeof(real) * pw * C);
                    for (int px = 0; px < pw; px++) {
                        int p = py * tile + px;
                        t_end[row + px] = T[p];
                        n_done[row + px] = t_min < 1 ? nd[p] : 0;
                        if (median_ch >= 0) med[row + px] = m[p];
                    }
                }
            }
    free(gx); free(gy); free(acc); free(T); free(m); free(nd); free(rng);
    return ok ? 0 : -1;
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

/* Backward: gradients w.r.t. u, v, inv, o (N) and ch (N*C), accumulated (+=) into the given
 * arrays. Per tile the forward walk is redone over each pixel's first n_done entries, keeping
 * every touched pair's alpha and exclusive transmittance T_i (so nothing is recovered by
 * dividing through (1 - a), which underflows behind opaque surfaces); then each pixel walks
 * its pairs back:
 *   dL/dc_i = a_i T_i g,   dL/da_i = T_i (g.c_i) + (g_acc T_end - S_i) / (1 - a_i),
 * with S_i = sum over the later pairs j of a_j T_j (g.c_j). The sums per Gaussian are kept per
 * tile and added to the outputs once per tile. Returns 0, or -1 when buffers cannot be allocated
 * or tile > MAX_TILE. */
int FN(backward)(int W, int H, int tile, int ntx, int nty, const int64_t *offsets, const int32_t *counts,
                 const int32_t *list, const real *u, const real *v, const real *inv, const real *o, const real *ch,
                 int C, double cutoff_, const int32_t *n_done, const real *g_img, const real *g_acc,
                 real *gu, real *gv, real *ginv, real *go, real *gch) {
    if (tile > MAX_TILE) return -1;
    const real cutoff = (real)cutoff_;
    const int P = tile * tile, Lmax = FN(max_count)(ntx * nty, counts);
    size_t Lt = (size_t)Lmax * tile, Cc = C > 0 ? C : 1;
    real *gx = malloc(sizeof(real) * Lt), *gy = malloc(sizeof(real) * Lt);
    real *dxs = malloc(sizeof(real) * Lt), *dys = malloc(sizeof(real) * Lt);
    real *lch = malloc(sizeof(real) * Lmax * Cc), *ol = malloc(sizeof(real) * Lmax);
    real *lu = malloc(sizeof(real) * Lmax), *lv = malloc(sizeof(real) * Lmax);
    real *lq = malloc(sizeof(real) * Lmax), *lo = malloc(sizeof(real) * Lmax);
    real *T = malloc(sizeof(real) * P);
    int32_t *cnt = malloc(sizeof(int32_t) * P);
    int16_t *rng = malloc(sizeof(int16_t) * 4 * (size_t)Lmax);
    FN(touch) *buf = malloc(sizeof(FN(touch)) * (size_t)P * Lmax);
    int ok = gx && gy && dxs && dys && lch && ol && lu && lv && lq && lo && T && cnt && rng && buf;
    if (ok)
        for (int ty = 0; ty < nty; ty++)
            for (int tx = 0; tx < ntx; tx++) {
                int t = ty * ntx + tx, L = counts[t];
                if (L == 0) continue;
                const int32_t *ids = list + offsets[t];
                int x_start = tx * tile, y_start = ty * tile;
                int pw = W - x_start < tile ? W - x_start : tile, ph = H - y_start < tile ? H - y_start : tile;
                FN(factors)(L, ids, u, v, inv, o, x_start, y_start, tile, cutoff, gx, gy, dxs, dys, rng);
                for (int j = 0; j < L; j++) { ol[j] = o[ids[j]]; lu[j] = lv[j] = lq[j] = lo[j] = 0; }
                memset(lch, 0, sizeof(real) * L * Cc);
                for (int p = 0; p < P; p++) { T[p] = 1; cnt[p] = 0; }
                for (int j = 0; j < L; j++) {              /* the forward walk again, Gaussian by Gaussian */
                    const int16_t *b = rng + 4 * j;
                    int x1 = b[1] < pw ? b[1] : pw - 1, y1 = b[3] < ph ? b[3] : ph - 1;
                    const real *gxj = gx + (size_t)j * tile;
                    for (int py = b[2]; py <= y1; py++) {
                        real gyv = gy[(size_t)j * tile + py];
                        const int32_t *ndr = n_done + (size_t)(y_start + py) * W + x_start;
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
                case 4: FN(bwd_tile)(ids, dxs, dys, buf, cnt, Lmax, T, ch, 4, tile, pw, ph, W, x_start,
                                     y_start, g_img, g_acc, lu, lv, lq, lo, lch); break;
                case 28: FN(bwd_tile)(ids, dxs, dys, buf, cnt, Lmax, T, ch, 28, tile, pw, ph, W, x_start,
                                      y_start, g_img, g_acc, lu, lv, lq, lo, lch); break;
                default: FN(bwd_tile)(ids, dxs, dys, buf, cnt, Lmax, T, ch, C, tile, pw, ph, W, x_start,
                                      y_start, g_img, g_acc, lu, lv, lq, lo, lch);
                }
                for (int j = 0; j < L; j++) {
                    int gi = ids[j];
                    real ij = inv[gi];
                    gu[gi] += lu[j] * ij;                    /* da/du = a dx inv */
                    gv[gi] += lv[j] * ij;
                    ginv[gi] -= lq[j] / ij;                  /* da/dinv = -a (dx^2 + dy^2) / inv */
                    go[gi] += lo[j] / ol[j];                 /* ol > 0: a pair with o = 0 has a = 0, untouched */
                    real *restrict dst = gch + (size_t)gi * C;
                    const real *restrict src = lch + (size_t)j * C;
                    for (int c = 0; c < C; c++) dst[c] += src[c];
                }
            }
    free(gx); free(gy); free(dxs); free(dys); free(lch); free(ol); free(lu); free(lv); free(lq); free(lo);
    free(T); free(cnt); free(rng); free(buf);
    return ok ? 0 : -1;
}
