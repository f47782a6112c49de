/// @file float_dot.h
/// Dot products of float rows (a table element's K and L) with a double vector, each product
/// and sum in double: the float entries are exact in double, so the result is the stored
/// row's exact dot product up to double rounding. One row and two rows at once give the same
/// bits (the same order of operations per row). No allocation.
#pragma once

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace npe {

#if defined(__SSE2__)
namespace detail {
// Two floats at p (any alignment) as two doubles.
inline __m128d load2(const float* p) {
  return _mm_cvtps_pd(_mm_castsi128_ps(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(p))));
}
inline double hsum(__m128d a) { return _mm_cvtsd_f64(a) + _mm_cvtsd_f64(_mm_unpackhi_pd(a, a)); }
// The accumulators of one row: column pairs (8 q, 8 q + 1) ... (8 q + 6, 8 q + 7) in s[0..3],
// then the remaining pairs in s[0], s[1], s[2], then the last column alone.
inline double finish(const __m128d s[4], const float* a, const double* x, int j, int n) {
  double r = (hsum(s[0]) + hsum(s[1])) + (hsum(s[2]) + hsum(s[3]));
  if (j < n) r += static_cast<double>(a[j]) * x[j];
  return r;
}
}  // namespace detail
#endif

/// sum_j a[j] x[j] for j < n (four double accumulators of column pairs; see detail::finish).
inline double floatDot(const float* a, const double* x, int n) {
#if defined(__SSE2__)
  __m128d s[4] = {_mm_setzero_pd(), _mm_setzero_pd(), _mm_setzero_pd(), _mm_setzero_pd()};
  int j = 0;
  for (; j + 8 <= n; j += 8)
    for (int q = 0; q < 4; ++q)
      s[q] =
          _mm_add_pd(s[q], _mm_mul_pd(detail::load2(a + j + 2 * q), _mm_loadu_pd(x + j + 2 * q)));
  for (int q = 0; j + 2 <= n; j += 2, ++q)
    s[q] = _mm_add_pd(s[q], _mm_mul_pd(detail::load2(a + j), _mm_loadu_pd(x + j)));
  return detail::finish(s, a, x, j, n);
#else
  double s[4][2] = {{0.0, 0.0}, {0.0, 0.0}, {0.0, 0.0}, {0.0, 0.0}};
  int j = 0;
  for (; j + 8 <= n; j += 8)
    for (int q = 0; q < 4; ++q)
      for (int p = 0; p < 2; ++p)
        s[q][p] += static_cast<double>(a[j + 2 * q + p]) * x[j + 2 * q + p];
  for (int q = 0; j + 2 <= n; j += 2, ++q)
    for (int p = 0; p < 2; ++p) s[q][p] += static_cast<double>(a[j + p]) * x[j + p];
  double r =
      ((s[0][0] + s[0][1]) + (s[1][0] + s[1][1])) + ((s[2][0] + s[2][1]) + (s[3][0] + s[3][1]));
  if (j < n) r += static_cast<double>(a[j]) * x[j];
  return r;
#endif
}

/// y[i] = floatDot(A + i * stride, x, n) for i < rows, two rows at a time (x loaded once per
/// column pair for both).
inline void floatRowsDot(const float* A, int rows, int stride, const double* x, int n, double* y) {
  int i = 0;
#if defined(__SSE2__)
  for (; i + 2 <= rows; i += 2) {
    const float* r0 = A + static_cast<long>(i) * stride;
    const float* r1 = r0 + stride;
    __m128d s[4] = {_mm_setzero_pd(), _mm_setzero_pd(), _mm_setzero_pd(), _mm_setzero_pd()};
    __m128d t[4] = {_mm_setzero_pd(), _mm_setzero_pd(), _mm_setzero_pd(), _mm_setzero_pd()};
    int j = 0;
    for (; j + 8 <= n; j += 8)
      for (int q = 0; q < 4; ++q) {
        const __m128d xq = _mm_loadu_pd(x + j + 2 * q);
        s[q] = _mm_add_pd(s[q], _mm_mul_pd(detail::load2(r0 + j + 2 * q), xq));
        t[q] = _mm_add_pd(t[q], _mm_mul_pd(detail::load2(r1 + j + 2 * q), xq));
      }
    for (int q = 0; j + 2 <= n; j += 2, ++q) {
      const __m128d xq = _mm_loadu_pd(x + j);
      s[q] = _mm_add_pd(s[q], _mm_mul_pd(detail::load2(r0 + j), xq));
      t[q] = _mm_add_pd(t[q], _mm_mul_pd(detail::load2(r1 + j), xq));
    }
    y[i] = detail::finish(s, r0, x, j, n);
    y[i + 1] = detail::finish(t, r1, x, j, n);
  }
#endif
  for (; i < rows; ++i) y[i] = floatDot(A + static_cast<long>(i) * stride, x, n);
}

/// sum_j (x[j] - a[j])^2 for j < n, in double. No allocation.
inline double floatDistanceSquared(const float* a, const double* x, int n) {
  int j = 0;
  double r = 0.0;
#if defined(__SSE2__)
  __m128d s0 = _mm_setzero_pd(), s1 = _mm_setzero_pd();
  for (; j + 4 <= n; j += 4) {
    const __m128d d0 = _mm_sub_pd(_mm_loadu_pd(x + j), detail::load2(a + j));
    const __m128d d1 = _mm_sub_pd(_mm_loadu_pd(x + j + 2), detail::load2(a + j + 2));
    s0 = _mm_add_pd(s0, _mm_mul_pd(d0, d0));
    s1 = _mm_add_pd(s1, _mm_mul_pd(d1, d1));
  }
  r = detail::hsum(s0) + detail::hsum(s1);
#endif
  for (; j < n; ++j) {
    const double d = x[j] - static_cast<double>(a[j]);
    r += d * d;
  }
  return r;
}

}  // namespace npe
