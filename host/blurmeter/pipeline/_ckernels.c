/*
 * Compiled row kernels of the MAPE-ROPE-MAQ fast path (wrapped by _compiled.py).
 *
 * Why C: the numpy fast path spends most of a 401x401 ROI in many small
 * full-array passes (quantisation, peak masks, prominence walks, the EMA
 * recursion one column at a time). Here each row is read once and every
 * per-row result is produced in the same pass. The arithmetic follows the
 * numpy path operation for operation (the quantisation grid, the EMA recursion
 * with its multiply and add rounded apart, exact integer row moments, sigma's
 * left-to-right two-pass sums), so every per-row output has the same bits on
 * both paths. Only rho's sums run in another order than numpy's pairwise sums,
 * which moves rho by an ulp or two; it is only compared with prominences.
 *
 * Inner loops have an SSE2 version (every x86-64 CPU has SSE2) written with
 * intrinsics, because compilers leave these loops scalar (argmax-style
 * selections, early-exit walks, rounding without an SSE4.1 instruction); the
 * plain C version serves every other target and the BM_NO_SIMD build that the
 * tests compare against. Both give the same bits.
 *
 * Only the Python C API and the buffer protocol are used (no numpy headers),
 * so the module builds wherever a C compiler and Python headers exist. The
 * Python wrapper checks dtypes, shapes and contiguity; the kernels re-check
 * that every buffer is large enough, so a wrong call raises instead of
 * reading out of bounds.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#if !defined(BM_NO_SIMD) && (defined(__SSE2__) || defined(_M_X64) || (defined(_M_IX86_FP) && _M_IX86_FP >= 2))
#define BM_SSE2 1
#include <emmintrin.h>
#else
#define BM_SSE2 0
#endif

/* Bumped whenever a kernel's signature or meaning changes; _compiled.py refuses
 * a stale build (an old .so left in an editable checkout) and falls back to numpy. */
#define BM_KERNELS_VERSION 6

#define BM_BIG 4503599627370496.0 /* 2^52: from here up every double is an integer */

/* Round half to even in the default rounding mode, bit-identical to numpy.rint
 * (including the sign of a zero result). Written out because a libm call per
 * sample would cost more than the rest of the arithmetic. Needs IEEE doubles
 * without excess precision and without -ffast-math (which would fold the
 * (a + 2^52) - 2^52 away). */
static inline double bm_rint(double v)
{
    const double a = fabs(v);
    const double t = copysign((a + BM_BIG) - BM_BIG, v);
    return a < BM_BIG ? t : v; /* integers >= 2^52, inf and NaN pass unchanged */
}

#if BM_SSE2
static inline __m128d rint_pd(__m128d v)
{
    const __m128d sign = _mm_set1_pd(-0.0), big = _mm_set1_pd(BM_BIG);
    const __m128d a = _mm_andnot_pd(sign, v);
    const __m128d t = _mm_or_pd(_mm_sub_pd(_mm_add_pd(a, big), big), _mm_and_pd(v, sign));
    const __m128d small = _mm_cmplt_pd(a, big); /* false for NaN */
    return _mm_or_pd(_mm_and_pd(small, t), _mm_andnot_pd(small, v));
}

static inline __m128d select_pd(__m128d mask, __m128d yes, __m128d no)
{
    return _mm_or_pd(_mm_and_pd(mask, yes), _mm_andnot_pd(mask, no));
}
#endif

/* h[l] = rint(a[l] * sc) / factor for l < n (mape.quantize_scaled). */
static void quantize_row(const double *restrict a, double *restrict h, Py_ssize_t n, double sc,
                         double factor)
{
    Py_ssize_t l = 0;
#if BM_SSE2
    const __m128d vs = _mm_set1_pd(sc), vf = _mm_set1_pd(factor);
    for (; l + 2 <= n; l += 2)
        _mm_storeu_pd(h + l, _mm_div_pd(rint_pd(_mm_mul_pd(_mm_loadu_pd(a + l), vs)), vf));
#endif
    for (; l < n; l++)
        h[l] = bm_rint(a[l] * sc) / factor;
}

/* Sum, sum of squares, max and min of v[0..k-1]. Several independent chains (a
 * single one is latency-bound); NaN propagates into the sums, and max/min are
 * only meaningful when the sums are not NaN. */
typedef struct {
    double sum, sq, max, min;
} bm_moments;

static bm_moments moments(const double *v, Py_ssize_t k)
{
    double s[4] = {0, 0, 0, 0}, q[4] = {0, 0, 0, 0};
    double hi[4] = {-INFINITY, -INFINITY, -INFINITY, -INFINITY};
    double lo[4] = {INFINITY, INFINITY, INFINITY, INFINITY};
    Py_ssize_t i = 0;
#if BM_SSE2
    __m128d s0 = _mm_setzero_pd(), s1 = s0, q0 = s0, q1 = s0;
    __m128d hi0 = _mm_set1_pd(-INFINITY), hi1 = hi0, lo0 = _mm_set1_pd(INFINITY), lo1 = lo0;
    for (; i + 4 <= k; i += 4) {
        const __m128d x0 = _mm_loadu_pd(v + i), x1 = _mm_loadu_pd(v + i + 2);
        s0 = _mm_add_pd(s0, x0);
        s1 = _mm_add_pd(s1, x1);
        q0 = _mm_add_pd(q0, _mm_mul_pd(x0, x0));
        q1 = _mm_add_pd(q1, _mm_mul_pd(x1, x1));
        hi0 = _mm_max_pd(x0, hi0);
        hi1 = _mm_max_pd(x1, hi1);
        lo0 = _mm_min_pd(x0, lo0);
        lo1 = _mm_min_pd(x1, lo1);
    }
    _mm_storeu_pd(s, s0);
    _mm_storeu_pd(s + 2, s1);
    _mm_storeu_pd(q, q0);
    _mm_storeu_pd(q + 2, q1);
    _mm_storeu_pd(hi, hi0);
    _mm_storeu_pd(hi + 2, hi1);
    _mm_storeu_pd(lo, lo0);
    _mm_storeu_pd(lo + 2, lo1);
#else
    for (; i + 4 <= k; i += 4)
        for (int c = 0; c < 4; c++) {
            const double x = v[i + c];
            s[c] += x;
            q[c] += x * x;
            hi[c] = x > hi[c] ? x : hi[c];
            lo[c] = x < lo[c] ? x : lo[c];
        }
#endif
    for (; i < k; i++) {
        const double x = v[i];
        s[0] += x;
        q[0] += x * x;
        hi[0] = x > hi[0] ? x : hi[0];
        lo[0] = x < lo[0] ? x : lo[0];
    }
    bm_moments m = {(s[0] + s[1]) + (s[2] + s[3]), (q[0] + q[1]) + (q[2] + q[3]), hi[0], lo[0]};
    for (int c = 1; c < 4; c++) {
        if (hi[c] > m.max) m.max = hi[c];
        if (lo[c] < m.min) m.min = lo[c];
    }
    return m;
}

/* Checks that buffer b holds `rows` rows of `cols` elements of `esize` bytes, row
 * starts `stride` elements apart: ((rows - 1) * stride + cols) * esize bytes, computed
 * without overflow (a huge shape must raise, not wrap round to a small size). */
static int need(Py_buffer *b, Py_ssize_t rows, Py_ssize_t stride, Py_ssize_t cols, Py_ssize_t esize,
                const char *name)
{
    Py_ssize_t elems = 0;
    if (rows > 0) {
        if (rows - 1 > (PY_SSIZE_T_MAX - cols) / (stride ? stride : 1))
            goto too_big;
        elems = (rows - 1) * stride + cols;
    }
    if (elems > PY_SSIZE_T_MAX / esize)
        goto too_big;
    if (b->len < elems * esize) {
        PyErr_Format(PyExc_ValueError, "%s: buffer of %zd bytes, need %zd", name, b->len, elems * esize);
        return 0;
    }
    return 1;
too_big:
    PyErr_Format(PyExc_ValueError, "%s: shape too large", name);
    return 0;
}

/* ---------------------------------------------------------------- centre rows */

/* center_rows(x, m, n, ddof, flat_zero, out, out_stride, inv_std), uint8 rows only
 * (float rows are centred by numpy on both paths: no summation order to match).
 * out[r, :n] = x[r] - mean(x[r]) with the mean an exact integer sum divided once;
 * inv_std[r] = 1 / sqrt(v) with v = (n * sum(x^2) - sum(x)^2) / (n * (n - ddof)), the
 * exact integer numerator divided once, as normalize.center_rows does; NaN
 * (flat_zero = 0) or 0 (flat_zero = 1) for a constant row. */
static PyObject *center_rows(PyObject *self, PyObject *args)
{
    Py_buffer xb, ob, sb;
    Py_ssize_t m, n, stride;
    int ddof, flat_zero;
    if (!PyArg_ParseTuple(args, "y*nniiw*nw*", &xb, &m, &n, &ddof, &flat_zero, &ob, &stride, &sb))
        return NULL;
    PyObject *ret = NULL;
    const Py_ssize_t D = (Py_ssize_t)sizeof(double);
    /* n * sum(x^2) <= n^2 * 255^2 must stay within int64 */
    if (m < 0 || n < 1 || n > 10000000 || stride < n || ddof < 0 || ddof >= n) {
        PyErr_SetString(PyExc_ValueError, "center_rows: bad shape");
        goto done;
    }
    if (!need(&xb, m, n, n, 1, "center_rows x") || !need(&ob, m, stride, n, D, "center_rows out") ||
        !need(&sb, m, 1, 1, D, "center_rows inv_std"))
        goto done;
    double *out = (double *)ob.buf, *inv = (double *)sb.buf;
    const double flat_value = flat_zero ? 0.0 : NAN;
    const double denom = (double)n * (double)(n - ddof);
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < m; r++) {
        const uint8_t *x = (const uint8_t *)xb.buf + r * n;
        double *o = out + r * stride;
        int64_t sum = 0, squares = 0;
        for (Py_ssize_t j = 0; j < n; j++) {
            sum += x[j];
            squares += (int64_t)x[j] * x[j];
        }
        const double mean = (double)sum / (double)n;
        for (Py_ssize_t j = 0; j < n; j++)
            o[j] = (double)x[j] - mean;
        const int64_t num = (int64_t)n * squares - sum * sum;
        inv[r] = num == 0 ? flat_value : 1.0 / sqrt((double)num / denom);
    }
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&xb);
    PyBuffer_Release(&ob);
    PyBuffer_Release(&sb);
    return ret;
}

/* ---------------------------------------------------------------------- MAPE */

/* Minimum of h over the walk from i + step (step = +1 or -1) while the signal
 * stays <= peak (MATLAB/scipy prominence: a strictly higher sample or the row
 * end stops it); peak itself when the walk is empty. */
static double walk_min(const double *h, Py_ssize_t n, Py_ssize_t i, int step, double peak)
{
    double lo = peak;
    Py_ssize_t k = i + step;
#if BM_SSE2
    const __m128d vp = _mm_set1_pd(peak);
    __m128d m0 = vp, m1 = vp;
    if (step > 0) {
        for (; k + 4 <= n; k += 4) {
            const __m128d x0 = _mm_loadu_pd(h + k), x1 = _mm_loadu_pd(h + k + 2);
            if (_mm_movemask_pd(_mm_or_pd(_mm_cmpgt_pd(x0, vp), _mm_cmpgt_pd(x1, vp))))
                break;
            m0 = _mm_min_pd(x0, m0);
            m1 = _mm_min_pd(x1, m1);
        }
    } else {
        for (; k - 3 >= 0; k -= 4) {
            const __m128d x0 = _mm_loadu_pd(h + k - 1), x1 = _mm_loadu_pd(h + k - 3);
            if (_mm_movemask_pd(_mm_or_pd(_mm_cmpgt_pd(x0, vp), _mm_cmpgt_pd(x1, vp))))
                break;
            m0 = _mm_min_pd(x0, m0);
            m1 = _mm_min_pd(x1, m1);
        }
    }
    double part[4];
    _mm_storeu_pd(part, m0);
    _mm_storeu_pd(part + 2, m1);
    for (int c = 0; c < 4; c++)
        lo = part[c] < lo ? part[c] : lo;
#endif
    for (; k >= 0 && k < n && h[k] <= peak; k += step)
        lo = h[k] < lo ? h[k] : lo;
    return lo;
}

/* MATLAB/scipy prominence of the peak at i of h[0..n-1]: the peak minus the
 * higher of the two walk minima. */
static double prominence(const double *h, Py_ssize_t n, Py_ssize_t i)
{
    const double peak = h[i];
    const double lmin = walk_min(h, n, i, -1, peak), rmin = walk_min(h, n, i, +1, peak);
    return peak - (lmin > rmin ? lmin : rmin);
}

/* The top-valued strict peak of h[1..n-2] (the highest index among equal values;
 * -1 when there is none), and whether any two neighbours are equal (a possible
 * flat top, which this scan does not handle). Selections are done with masks in
 * independent chains: a floating-point "better ? v : best" becomes a branch,
 * which data like this mispredicts about half the time. */
static Py_ssize_t top_strict_peak(const double *restrict h, Py_ssize_t n, int *flat)
{
    Py_ssize_t best = -1;
    double best_v = -INFINITY;
    int any_eq = 0;
    Py_ssize_t i = 1;
#if BM_SSE2
    __m128d bv[2], bi[2], eq = _mm_setzero_pd();
    bv[0] = bv[1] = _mm_set1_pd(-INFINITY);
    bi[0] = bi[1] = _mm_set1_pd(-1.0);
    __m128d idx = _mm_set_pd(2.0, 1.0); /* lanes hold indices i, i + 1 */
    const __m128d two = _mm_set1_pd(2.0);
    for (int c = 0; i + 2 <= n - 1; i += 2, c ^= 1) {
        const __m128d v = _mm_loadu_pd(h + i);
        const __m128d r = _mm_loadu_pd(h + i + 1);
        const __m128d peak = _mm_and_pd(_mm_cmpgt_pd(v, _mm_loadu_pd(h + i - 1)), _mm_cmplt_pd(r, v));
        const __m128d better = _mm_and_pd(peak, _mm_cmpge_pd(v, bv[c]));
        bv[c] = select_pd(better, v, bv[c]);
        bi[c] = select_pd(better, idx, bi[c]);
        eq = _mm_or_pd(eq, _mm_cmpeq_pd(r, v));
        idx = _mm_add_pd(idx, two);
    }
    double vals[4], ids[4];
    _mm_storeu_pd(vals, bv[0]);
    _mm_storeu_pd(vals + 2, bv[1]);
    _mm_storeu_pd(ids, bi[0]);
    _mm_storeu_pd(ids + 2, bi[1]);
    for (int c = 0; c < 4; c++)
        if (ids[c] >= 0.0 && (vals[c] > best_v || (vals[c] == best_v && (Py_ssize_t)ids[c] > best))) {
            best = (Py_ssize_t)ids[c];
            best_v = vals[c];
        }
    any_eq = _mm_movemask_pd(eq) != 0;
#else
    uint64_t bv[4];
    int64_t bi[4] = {-1, -1, -1, -1};
    int eq[4] = {0, 0, 0, 0};
    for (int c = 0; c < 4; c++)
        memcpy(&bv[c], &best_v, sizeof best_v);
    for (; i + 4 <= n - 1; i += 4)
        for (int c = 0; c < 4; c++) {
            const Py_ssize_t t = i + c;
            const double v = h[t];
            double cur;
            uint64_t vbits;
            memcpy(&cur, &bv[c], sizeof cur);
            memcpy(&vbits, &v, sizeof v);
            const uint64_t mask = 0 - (uint64_t)((v > h[t - 1]) & (h[t + 1] < v) & (v >= cur));
            bv[c] = (vbits & mask) | (bv[c] & ~mask);
            bi[c] = (int64_t)(((uint64_t)t & mask) | ((uint64_t)bi[c] & ~mask));
            eq[c] |= h[t + 1] == v;
        }
    for (int c = 0; c < 4; c++) {
        double v;
        memcpy(&v, &bv[c], sizeof v);
        if (bi[c] >= 0 && (v > best_v || (v == best_v && bi[c] > best))) {
            best = (Py_ssize_t)bi[c];
            best_v = v;
        }
        any_eq |= eq[c];
    }
#endif
    for (; i < n - 1; i++) { /* the tail, after every chain: ">=" keeps the highest index */
        const double v = h[i];
        if ((v > h[i - 1]) & (h[i + 1] < v) & (v >= best_v)) {
            best_v = v;
            best = i;
        }
        any_eq |= h[i + 1] == v;
    }
    *flat = any_eq;
    return best;
}

/* One row of mape_rows; returns its "done" flag. */
static int mape_row(double *restrict a, const double *restrict c, double *restrict h, Py_ssize_t n,
                    int aliased, Py_ssize_t length, double factor, int fixed_mode, double alpha,
                    int ddof, double fixed, Py_ssize_t *restrict peaks, double *rho_out, double *p_out)
{
    const double count = (double)(2 * n - 1);
    if (aliased) {
        a[n - 1] = c[n - 1] * c[0];
        a[n - 1] *= (double)length;
    }
    quantize_row(a, h, n, (1.0 / a[0]) * factor, factor);
    const double h0 = h[0];
    const bm_moments t = moments(h + 1, n - 1);
    *p_out = NAN;
    *rho_out = NAN;
    if (t.sum != t.sum || t.sq != t.sq || h0 != h0)
        return 0; /* NaN (or inf) rows: the caller's numpy search takes them */
    double rho;
    if (fixed_mode) {
        rho = fixed;
    } else {
        const double mean = (h0 + 2.0 * t.sum) / count;
        double ss = h0 * h0 + 2.0 * t.sq - count * mean * mean;
        if (ss < 0.0) ss = 0.0;
        rho = alpha * sqrt(ss / (count - (double)ddof));
    }
    *rho_out = rho;
    /* The half search equals the full 2n-1 search only here (see mape.second_peak). */
    if (!(h0 > t.max) || !(h0 - t.min >= rho))
        return 0;
    /* Common case first: the top-valued strict peak is usually kept. */
    int flat;
    const Py_ssize_t best_i = top_strict_peak(h, n, &flat);
    if (!flat) {
        if (best_i < 0)
            return 1; /* no peak besides lag 0: K = 1, p = NaN */
        if (prominence(h, n, best_i) >= rho) {
            *p_out = -(double)best_i;
            return 1;
        }
    }
    /* General case: findpeaks on h (first sample of a run that rises from the
     * previous sample and is followed by a strictly lower run; runs touching
     * either end never count), then the peaks in (value, lag) descending order:
     * the stable sort puts lag 0 first and then the lowest index among the
     * top-valued kept peaks, -d. */
    Py_ssize_t k = 0;
    for (Py_ssize_t i = 1; i < n - 1;) {
        Py_ssize_t e = i;
        while (e + 1 < n && h[e + 1] == h[i])
            e++;
        if (h[i] > h[i - 1] && e + 1 < n && h[e + 1] < h[i])
            peaks[k++] = i;
        i = e + 1;
    }
    while (k > 0) {
        Py_ssize_t best = 0;
        for (Py_ssize_t q = 1; q < k; q++)
            if (h[peaks[q]] >= h[peaks[best]])
                best = q;
        const Py_ssize_t i = peaks[best];
        if (prominence(h, n, i) >= rho) {
            *p_out = -(double)i;
            return 1;
        }
        /* Strike it off, keeping index order so that ">=" still finds the highest lag. */
        memmove(peaks + best, peaks + best + 1, (size_t)(k - best - 1) * sizeof(Py_ssize_t));
        k--;
    }
    return 1;
}

/* mape_rows(acf, acf_stride, centred, c_stride, b, n, aliased, length, factor,
 *           fixed_mode, alpha, ddof, fixed, h, rho, p, done, peaks_scratch)
 *
 * Per row of a block of raw circular ACFs (``length`` times the correlation at
 * lags 0..n-1, as cv2.idft leaves them):
 *  - the aliased lag n-1 is replaced by its one product (acf_length's 2n-2 case);
 *  - h = rint(a * ((1 / a0) * factor)) / factor, as mape.quantize_scaled;
 *  - rho as mape.prominence_threshold (dynamic: alpha * std over the 2n-1 lags);
 *  - when lag 0 is the unique maximum and is itself kept, the second peak -d:
 *    the largest d among the top-valued peaks whose prominence >= rho (done = 1).
 * Other rows (NaN, lag-0 ties) get done = 0 and are left to the numpy full search. */
static PyObject *mape_rows(PyObject *self, PyObject *args)
{
    Py_buffer ab, cb, hb, rb, pb, db, kb;
    Py_ssize_t astride, cstride, b, n, length;
    int aliased, fixed_mode, ddof;
    double factor, alpha, fixed;
    if (!PyArg_ParseTuple(args, "w*ny*nnnpndpdidw*w*w*w*w*", &ab, &astride, &cb, &cstride, &b, &n,
                          &aliased, &length, &factor, &fixed_mode, &alpha, &ddof, &fixed,
                          &hb, &rb, &pb, &db, &kb))
        return NULL;
    PyObject *ret = NULL;
    const Py_ssize_t D = (Py_ssize_t)sizeof(double);
    if (b < 0 || n < 3 || astride < n || cstride < n) {
        PyErr_SetString(PyExc_ValueError, "mape_rows: bad shape");
        goto done;
    }
    if (!need(&ab, b, astride, n, D, "mape_rows acf") || !need(&cb, b, cstride, n, D, "mape_rows centred") ||
        !need(&hb, b, n, n, D, "mape_rows h") || !need(&rb, b, 1, 1, D, "mape_rows rho") ||
        !need(&pb, b, 1, 1, D, "mape_rows p") || !need(&db, b, 1, 1, 1, "mape_rows done") ||
        !need(&kb, 1, 1, n, (Py_ssize_t)sizeof(Py_ssize_t), "mape_rows scratch"))
        goto done;
    double *acf = (double *)ab.buf, *hh = (double *)hb.buf;
    double *rho_out = (double *)rb.buf, *p_out = (double *)pb.buf;
    const double *cen = (const double *)cb.buf;
    uint8_t *done_out = (uint8_t *)db.buf;
    Py_ssize_t *peaks = (Py_ssize_t *)kb.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < b; r++)
        done_out[r] = (uint8_t)mape_row(acf + r * astride, cen + r * cstride, hh + r * n, n, aliased,
                                        length, factor, fixed_mode, alpha, ddof, fixed, peaks,
                                        rho_out + r, p_out + r);
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&ab);
    PyBuffer_Release(&cb);
    PyBuffer_Release(&hb);
    PyBuffer_Release(&rb);
    PyBuffer_Release(&pb);
    PyBuffer_Release(&db);
    PyBuffer_Release(&kb);
    return ret;
}

/* ---------------------------------------------------------------------- ROPE */

#define ROPE_LANES 8 /* rows recursed side by side: hides the recursion's latency */

/* Per-lane results of the slope recursion over one block of rows, on the grid
 * integers k = rint(D): first slope, max and min with their first index, and the
 * sum of k (NaN or inf when a slope is not finite). */
typedef struct {
    double first[ROPE_LANES], hi[ROPE_LANES], lo[ROPE_LANES], at_hi[ROPE_LANES], at_lo[ROPE_LANES];
    double sum[ROPE_LANES], sigma[ROPE_LANES];
} rope_lanes;

/* w holds the increments transposed, w[j * ROPE_LANES + q] for slope j of lane q;
 * each is replaced by its slope s = k / factor on the way, for rope_sigma. */
static void rope_recurse(double *restrict w, Py_ssize_t ns, double keep, double factor, rope_lanes *o)
{
#if BM_SSE2
    enum { V = ROPE_LANES / 2 };
    __m128d d[V], hi[V], lo[V], ahi[V], alo[V], sum[V];
    const __m128d vk = _mm_set1_pd(keep), vf = _mm_set1_pd(factor);
    for (int q = 0; q < V; q++) {
        d[q] = _mm_loadu_pd(w + 2 * q);
        const __m128d k = rint_pd(d[q]);
        _mm_storeu_pd(o->first + 2 * q, k);
        _mm_storeu_pd(w + 2 * q, _mm_div_pd(k, vf));
        hi[q] = lo[q] = sum[q] = k;
        ahi[q] = alo[q] = _mm_setzero_pd();
    }
    __m128d jv = _mm_setzero_pd();
    const __m128d one = _mm_set1_pd(1.0);
    for (Py_ssize_t j = 1; j < ns; j++) {
        double *restrict wj = w + j * ROPE_LANES;
        jv = _mm_add_pd(jv, one);
        for (int q = 0; q < V; q++) {
            d[q] = _mm_add_pd(_mm_loadu_pd(wj + 2 * q), _mm_mul_pd(vk, d[q]));
            const __m128d k = rint_pd(d[q]);
            _mm_storeu_pd(wj + 2 * q, _mm_div_pd(k, vf));
            ahi[q] = select_pd(_mm_cmpgt_pd(k, hi[q]), jv, ahi[q]);
            alo[q] = select_pd(_mm_cmplt_pd(k, lo[q]), jv, alo[q]);
            hi[q] = _mm_max_pd(k, hi[q]); /* k > hi ? k : hi, exactly */
            lo[q] = _mm_min_pd(k, lo[q]);
            sum[q] = _mm_add_pd(sum[q], k);
        }
    }
    for (int q = 0; q < V; q++) {
        _mm_storeu_pd(o->hi + 2 * q, hi[q]);
        _mm_storeu_pd(o->lo + 2 * q, lo[q]);
        _mm_storeu_pd(o->at_hi + 2 * q, ahi[q]);
        _mm_storeu_pd(o->at_lo + 2 * q, alo[q]);
        _mm_storeu_pd(o->sum + 2 * q, sum[q]);
    }
#else
    double d[ROPE_LANES];
    for (int q = 0; q < ROPE_LANES; q++) {
        d[q] = w[q];
        const double k = bm_rint(d[q]);
        w[q] = k / factor;
        o->first[q] = o->hi[q] = o->lo[q] = o->sum[q] = k;
        o->at_hi[q] = o->at_lo[q] = 0.0;
    }
    for (Py_ssize_t j = 1; j < ns; j++) {
        double *restrict wj = w + j * ROPE_LANES;
        for (int q = 0; q < ROPE_LANES; q++) {
            d[q] = wj[q] + keep * d[q];
            const double k = bm_rint(d[q]);
            wj[q] = k / factor;
            if (k > o->hi[q]) {
                o->hi[q] = k;
                o->at_hi[q] = (double)j;
            }
            if (k < o->lo[q]) {
                o->lo[q] = k;
                o->at_lo[q] = (double)j;
            }
            o->sum[q] += k;
        }
    }
#endif
}

/* Slope std per lane (ddof 1), quantised, from the slopes rope_recurse left in w:
 * the mean, then the squared deviations, each summed left to right from the first
 * slope on, which is what maq.slope_sigma's cumsum does, so both give the same bits. */
static void rope_sigma(const double *restrict w, Py_ssize_t ns, double factor, rope_lanes *o)
{
    double sum[ROPE_LANES], ss[ROPE_LANES];
#if BM_SSE2
    enum { V = ROPE_LANES / 2 };
    __m128d vs[V], vq[V], mean[V];
    for (int q = 0; q < V; q++)
        vs[q] = _mm_loadu_pd(w + 2 * q);
    for (Py_ssize_t j = 1; j < ns; j++)
        for (int q = 0; q < V; q++)
            vs[q] = _mm_add_pd(vs[q], _mm_loadu_pd(w + j * ROPE_LANES + 2 * q));
    const __m128d vn = _mm_set1_pd((double)ns);
    for (int q = 0; q < V; q++) {
        mean[q] = _mm_div_pd(vs[q], vn);
        const __m128d dev = _mm_sub_pd(_mm_loadu_pd(w + 2 * q), mean[q]);
        vq[q] = _mm_mul_pd(dev, dev);
    }
    for (Py_ssize_t j = 1; j < ns; j++)
        for (int q = 0; q < V; q++) {
            const __m128d dev = _mm_sub_pd(_mm_loadu_pd(w + j * ROPE_LANES + 2 * q), mean[q]);
            vq[q] = _mm_add_pd(vq[q], _mm_mul_pd(dev, dev));
        }
    for (int q = 0; q < V; q++) {
        _mm_storeu_pd(sum + 2 * q, vs[q]);
        _mm_storeu_pd(ss + 2 * q, vq[q]);
    }
#else
    for (int q = 0; q < ROPE_LANES; q++)
        sum[q] = w[q];
    for (Py_ssize_t j = 1; j < ns; j++)
        for (int q = 0; q < ROPE_LANES; q++)
            sum[q] += w[j * ROPE_LANES + q];
    double mean[ROPE_LANES];
    for (int q = 0; q < ROPE_LANES; q++) {
        mean[q] = sum[q] / (double)ns;
        const double dev = w[q] - mean[q];
        ss[q] = dev * dev;
    }
    for (Py_ssize_t j = 1; j < ns; j++)
        for (int q = 0; q < ROPE_LANES; q++) {
            const double dev = w[j * ROPE_LANES + q] - mean[q];
            ss[q] += dev * dev;
        }
#endif
    for (int q = 0; q < ROPE_LANES; q++)
        o->sigma[q] = ns >= 2 ? bm_rint(sqrt(ss[q] / ((double)ns - 1.0)) * factor) / factor : NAN;
}

/* One row the general way (slopes that are not all finite), results as rope_rows;
 * s is scratch for the row's ns slopes. A NaN slope makes j_hat and v_hat NaN (numpy's
 * argmax stops at it); sigma is taken over the finite slopes. */
static void rope_row_scalar(const void *xrow, int is_u8, Py_ssize_t n, double g, double keep,
                            double factor, double *restrict s, double *j_out, double *v_out,
                            double *g_out)
{
    const Py_ssize_t ns = n - 1;
    double d = 0.0, best = 0.0;
    Py_ssize_t at = 0;
    int want_max = 0, nan_seen = 0;
    for (Py_ssize_t j = 0; j < ns; j++) {
        const double u = is_u8 ? (double)((int)((const uint8_t *)xrow)[j + 1] - (int)((const uint8_t *)xrow)[j])
                               : ((const double *)xrow)[j + 1] - ((const double *)xrow)[j];
        const double inc = u * g;
        d = j ? inc + keep * d : inc;
        const double k = bm_rint(d);
        s[j] = k / factor;
        if (k != k) {
            nan_seen = 1;
            continue;
        }
        if (j == 0) {
            want_max = k > 0.0;
            best = k;
        } else if (want_max ? k > best : k < best) {
            best = k;
            at = j;
        }
    }
    *j_out = nan_seen ? NAN : (double)(at + 1);
    *v_out = nan_seen ? NAN : best / factor;
    double sum = 0.0, ss = 0.0;
    Py_ssize_t finite = 0;
    for (Py_ssize_t j = 0; j < ns; j++)
        if (isfinite(s[j])) {
            sum += s[j];
            finite++;
        }
    const double mean = sum / (double)finite;
    for (Py_ssize_t j = 0; j < ns; j++)
        if (isfinite(s[j])) {
            const double dev = s[j] - mean;
            ss += dev * dev;
        }
    *g_out = finite >= 2 ? bm_rint(sqrt(ss / ((double)finite - 1.0)) * factor) / factor : NAN;
}

/* rope_rows(x, m, n, is_u8, alpha, factor, scale, j_hat, v_hat, sigma)
 *
 * Per row: the EMA slopes s_j = E(j+1) - E(j) of x * scale[r] by the difference
 * recursion of rope.ema_slope (D_j = g u_j + (1 - alpha) D_(j-1), g = alpha *
 * factor * scale, s = rint(D) / factor, the multiply and the add rounded apart);
 * the steepest step (max if s_1 > 0, else min, first occurrence, 1-based); and the
 * slope std (ddof 1) as maq.slope_sigma takes it. Comparisons are made on the grid
 * integers k = rint(D): k / factor is monotone and exact to the grid, so they agree
 * with comparisons on s. */
static PyObject *rope_rows(PyObject *self, PyObject *args)
{
    Py_buffer xb, sb, jb, vb, gb;
    Py_ssize_t m, n;
    int is_u8;
    double alpha, factor;
    if (!PyArg_ParseTuple(args, "y*nnpddy*w*w*w*", &xb, &m, &n, &is_u8, &alpha, &factor, &sb,
                          &jb, &vb, &gb))
        return NULL;
    PyObject *ret = NULL;
    double *w = NULL;
    const Py_ssize_t D = (Py_ssize_t)sizeof(double);
    if (m < 0 || n < 2) {
        PyErr_SetString(PyExc_ValueError, "rope_rows: bad shape");
        goto done;
    }
    if (!need(&xb, m, n, n, is_u8 ? 1 : D, "rope_rows x") || !need(&sb, m, 1, 1, D, "rope_rows scale") ||
        !need(&jb, m, 1, 1, D, "rope_rows j_hat") || !need(&vb, m, 1, 1, D, "rope_rows v_hat") ||
        !need(&gb, m, 1, 1, D, "rope_rows sigma"))
        goto done;
    if (m == 0) { /* nothing to do, and n is not bounded by any buffer */
        ret = Py_None;
        Py_INCREF(ret);
        goto done;
    }
    const Py_ssize_t ns = n - 1; /* slopes per row */
    /* The lanes' slopes, then one row's worth of scratch for rope_row_scalar. */
    w = (double *)PyMem_RawMalloc((size_t)ns * (ROPE_LANES + 1) * sizeof(double));
    if (!w) {
        PyErr_NoMemory();
        goto done;
    }
    double *row_scratch = w + ns * ROPE_LANES;
    const double *scale = (const double *)sb.buf;
    double *j_out = (double *)jb.buf, *v_out = (double *)vb.buf, *g_out = (double *)gb.buf;
    const double keep = 1.0 - alpha;
    const uint8_t *xu = (const uint8_t *)xb.buf;
    const double *xd = (const double *)xb.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r0 = 0; r0 < m; r0 += ROPE_LANES) {
        const int lanes = (int)(m - r0 < ROPE_LANES ? m - r0 : ROPE_LANES);
        double g[ROPE_LANES];
        /* Increments, transposed so that the recursion reads the lanes side by side. */
        for (int q = 0; q < ROPE_LANES; q++) {
            g[q] = q < lanes ? alpha * factor * scale[r0 + q] : 0.0;
            if (q >= lanes) {
                for (Py_ssize_t j = 0; j < ns; j++)
                    w[j * ROPE_LANES + q] = 0.0;
            } else if (is_u8) {
                const uint8_t *x = xu + (r0 + q) * n;
                for (Py_ssize_t j = 0; j < ns; j++)
                    w[j * ROPE_LANES + q] = (double)((int)x[j + 1] - (int)x[j]) * g[q];
            } else {
                const double *x = xd + (r0 + q) * n;
                for (Py_ssize_t j = 0; j < ns; j++)
                    w[j * ROPE_LANES + q] = (x[j + 1] - x[j]) * g[q];
            }
        }
        rope_lanes o;
        rope_recurse(w, ns, keep, factor, &o);
        rope_sigma(w, ns, factor, &o);
        for (int q = 0; q < lanes; q++) {
            const Py_ssize_t r = r0 + q;
            if (!isfinite(o.sum[q])) { /* a slope that is NaN or infinite */
                const void *xrow = is_u8 ? (const void *)(xu + r * n) : (const void *)(xd + r * n);
                rope_row_scalar(xrow, is_u8, n, g[q], keep, factor, row_scratch, j_out + r, v_out + r,
                                g_out + r);
                continue;
            }
            const int want_max = o.first[q] > 0.0;
            j_out[r] = (want_max ? o.at_hi[q] : o.at_lo[q]) + 1.0;
            v_out[r] = (want_max ? o.hi[q] : o.lo[q]) / factor;
            g_out[r] = o.sigma[q];
        }
    }
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyMem_RawFree(w);
    PyBuffer_Release(&xb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&jb);
    PyBuffer_Release(&vb);
    PyBuffer_Release(&gb);
    return ret;
}

/* ---------------------------------------------------------------- power spectra */

/* power_ccs(spec, b, length, out): power spectra of b rows in OpenCV's packed real
 * DFT layout [Re0, Re1, Im1, ..., Re(L/2)] (even length): Re^2 + Im^2 with zero
 * imaginary parts, the multiply and add rounded apart: the values of
 * cv2.mulSpectrums(spec, spec, conjB=True), which the numpy path uses, at half the cost. */
static PyObject *power_ccs(PyObject *self, PyObject *args)
{
    Py_buffer sb, ob;
    Py_ssize_t b, length;
    if (!PyArg_ParseTuple(args, "y*nnw*", &sb, &b, &length, &ob))
        return NULL;
    PyObject *ret = NULL;
    const Py_ssize_t D = (Py_ssize_t)sizeof(double);
    if (b < 0 || length < 2 || length % 2) {
        PyErr_SetString(PyExc_ValueError, "power_ccs: bad shape");
        goto done;
    }
    if (!need(&sb, b, length, length, D, "power_ccs spec") || !need(&ob, b, length, length, D, "power_ccs out"))
        goto done;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < b; r++) {
        const double *restrict s = (const double *)sb.buf + r * length;
        double *restrict o = (double *)ob.buf + r * length;
        o[0] = s[0] * s[0];
        o[length - 1] = s[length - 1] * s[length - 1];
        for (Py_ssize_t k = 1; k + 1 < length; k += 2) {
            const double re = s[k], im = s[k + 1];
            const double p = re * re;
            const double q = im * im;
            o[k] = p + q;
            o[k + 1] = 0.0;
        }
    }
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&sb);
    PyBuffer_Release(&ob);
    return ret;
}

/* ---------------------------------------------------------------------- grey */

/* grey_rgb_u8(rgb, npix, lut_r, lut_g, lut_b, out): out[i] = trunc(lut_r[R] + lut_g[G]
 * + lut_b[B] + 0.5), summed in that order, for packed 8-bit RGB pixels. The tables
 * are grey.py's (w * 0..255), so the bits are those of grey.to_grey's numpy path;
 * truncating a sum >= 0.5 is MATLAB's round half away from zero. */
static PyObject *grey_rgb_u8(PyObject *self, PyObject *args)
{
    Py_buffer xb, rb, gb, bb, ob;
    Py_ssize_t npix;
    if (!PyArg_ParseTuple(args, "y*ny*y*y*w*", &xb, &npix, &rb, &gb, &bb, &ob))
        return NULL;
    PyObject *ret = NULL;
    const Py_ssize_t D = (Py_ssize_t)sizeof(double);
    if (npix < 0) {
        PyErr_SetString(PyExc_ValueError, "grey_rgb_u8: bad shape");
        goto done;
    }
    if (!need(&xb, npix, 3, 3, 1, "grey_rgb_u8 rgb") || !need(&rb, 1, 1, 256, D, "grey_rgb_u8 lut_r") ||
        !need(&gb, 1, 1, 256, D, "grey_rgb_u8 lut_g") || !need(&bb, 1, 1, 256, D, "grey_rgb_u8 lut_b") ||
        !need(&ob, npix, 1, 1, 1, "grey_rgb_u8 out"))
        goto done;
    const uint8_t *x = (const uint8_t *)xb.buf;
    const double *lr = (const double *)rb.buf, *lg = (const double *)gb.buf, *lb = (const double *)bb.buf;
    uint8_t *out = (uint8_t *)ob.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < npix; i++) {
        const double v = ((lr[x[3 * i]] + lg[x[3 * i + 1]]) + lb[x[3 * i + 2]]) + 0.5;
        out[i] = (uint8_t)(int)v; /* v in [0.5, 255.5]: the cast truncates toward zero */
    }
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&xb);
    PyBuffer_Release(&rb);
    PyBuffer_Release(&gb);
    PyBuffer_Release(&bb);
    PyBuffer_Release(&ob);
    return ret;
}

static PyObject *rint_array(PyObject *self, PyObject *args)
{
    /* bm_rint over a float64 buffer in place: lets the tests hold it to numpy.rint. */
    Py_buffer b;
    if (!PyArg_ParseTuple(args, "w*", &b))
        return NULL;
    double *v = (double *)b.buf;
    Py_ssize_t k = b.len / (Py_ssize_t)sizeof(double);
    for (Py_ssize_t i = 0; i < k; i++)
        v[i] = bm_rint(v[i]);
    PyBuffer_Release(&b);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"center_rows", center_rows, METH_VARARGS, "Centre rows into a strided float64 buffer; 1/std per row."},
    {"mape_rows", mape_rows, METH_VARARGS, "Quantised half ACF, rho and the second peak per row."},
    {"rope_rows", rope_rows, METH_VARARGS, "EMA-slope steepest step and slope std per row."},
    {"power_ccs", power_ccs, METH_VARARGS, "Power spectra of packed real DFT rows."},
    {"grey_rgb_u8", grey_rgb_u8, METH_VARARGS, "MATLAB rgb2gray of packed uint8 RGB pixels."},
    {"rint_array", rint_array, METH_VARARGS, "Round half to even in place (test hook)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_ckernels",
    "Compiled row kernels of the blurmeter fast path (see _compiled.py).", -1, methods,
};

PyMODINIT_FUNC PyInit__ckernels(void)
{
    PyObject *mod = PyModule_Create(&module);
    if (mod && (PyModule_AddIntConstant(mod, "VERSION", BM_KERNELS_VERSION) < 0 ||
                PyModule_AddIntConstant(mod, "SIMD", BM_SSE2) < 0)) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
