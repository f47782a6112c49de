/// @file float_dot.h
/// Dot products of float rows (a table element's K and L) with a double vector, each product
/// and sum in double: the float entries are exact in double, so the result is the stored
/// row's exact dot product up to double rounding. One row and several rows at once give the
/// same bits (the same order of operations per row). No allocation.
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
}  // namespace detail
#endif

/// sum_j a[j] x[j] for j < n: columns 0, 1 mod 4 and 2, 3 mod 4 in two double accumulators
/// (pairs), added, then a trailing pair and a trailing single column.
inline double floatDot(const float* a, const double* x, int n) {
#if defined(__SSE2__)
  __m128d s0 = _mm_setzero_pd(), s1 = _mm_setzero_pd();
  int j = 0;
  for (; j + 4 <= n; j += 4) {
    s0 = _mm_add_pd(s0, _mm_mul_pd(detail::load2(a + j), _mm_loadu_pd(x + j)));
    s1 = _mm_add_pd(s1, _mm_mul_pd(detail::load2(a + j + 2), _mm_loadu_pd(x + j + 2)));
  }
  if (j + 2 <= n) {
    s0 = _mm_add_pd(s0, _mm_mul_pd(detail::load2(a + j), _mm_loadu_pd(x + j)));
    j += 2;
  }
  double s = detail::hsum(s0) + detail::hsum(s1);
  if (j < n) s += static_cast<double>(a[j]) * x[j];
  return s;
#else
  double s0[2] = {0.0, 0.0}, s1[2] = {0.0, 0.0};
  int j = 0;
  for (; j + 4 <= n; j += 4) {
    s0[0] += static_cast<double>(a[j]) * x[j];
    s0[1] += static_cast<double>(a[j + 1]) * x[j + 1];
    s1[0] += static_cast<double>(a[j + 2]) * x[j + 2];
    s1[1] += static_cast<double>(a[j + 3]) * x[j + 3];
  }
  if (j + 2 <= n) {
    s0[0] += static_cast<double>(a[j]) * x[j];
    s0[1] += static_cast<double>(a[j + 1]) * x[j + 1];
    j += 2;
  }
  double s = (s0[0] + s0[1]) + (s1[0] + s1[1]);
  if (j < n) s += static_cast<double>(a[j]) * x[j];
  return s;
#endif
}

/// y[i] = floatDot(A + i * stride, x, n) for i < rows, four rows at a time (x loaded once
/// per column pair for all four).
inline void floatRowsDot(const float* A, int rows, int stride, const double* x, int n, double* y) {
  int i = 0;
#if defined(__SSE2__)
  for (; i + 4 <= rows; i += 4) {
    const float* r0 = A + static_cast<long>(i) * stride;
    const float *r1 = r0 + stride, *r2 = r1 + stride, *r3 = r2 + stride;
    __m128d a0 = _mm_setzero_pd(), a1 = _mm_setzero_pd(), b0 = _mm_setzero_pd(),
            b1 = _mm_setzero_pd(), c0 = _mm_setzero_pd(), c1 = _mm_setzero_pd(),
            d0 = _mm_setzero_pd(), d1 = _mm_setzero_pd();
    int j = 0;
    for (; j + 4 <= n; j += 4) {
      const __m128d x0 = _mm_loadu_pd(x + j), x1 = _mm_loadu_pd(x + j + 2);
      a0 = _mm_add_pd(a0, _mm_mul_pd(detail::load2(r0 + j), x0));
      a1 = _mm_add_pd(a1, _mm_mul_pd(detail::load2(r0 + j + 2), x1));
      b0 = _mm_add_pd(b0, _mm_mul_pd(detail::load2(r1 + j), x0));
      b1 = _mm_add_pd(b1, _mm_mul_pd(detail::load2(r1 + j + 2), x1));
      c0 = _mm_add_pd(c0, _mm_mul_pd(detail::load2(r2 + j), x0));
      c1 = _mm_add_pd(c1, _mm_mul_pd(detail::load2(r2 + j + 2), x1));
      d0 = _mm_add_pd(d0, _mm_mul_pd(detail::load2(r3 + j), x0));
      d1 = _mm_add_pd(d1, _mm_mul_pd(detail::load2(r3 + j + 2), x1));
    }
    if (j + 2 <= n) {
      const __m128d x0 = _mm_loadu_pd(x + j);
      a0 = _mm_add_pd(a0, _mm_mul_pd(detail::load2(r0 + j), x0));
      b0 = _mm_add_pd(b0, _mm_mul_pd(detail::load2(r1 + j), x0));
      c0 = _mm_add_pd(c0, _mm_mul_pd(detail::load2(r2 + j), x0));
      d0 = _mm_add_pd(d0, _mm_mul_pd(detail::load2(r3 + j), x0));
      j += 2;
    }
    double s[4] = {detail::hsum(a0) + detail::hsum(a1), detail::hsum(b0) + detail::hsum(b1),
                   detail::hsum(c0) + detail::hsum(c1), detail::hsum(d0) + detail::hsum(d1)};
    if (j < n) {
      s[0] += static_cast<double>(r0[j]) * x[j];
      s[1] += static_cast<double>(r1[j]) * x[j];
      s[2] += static_cast<double>(r2[j]) * x[j];
      s[3] += static_cast<double>(r3[j]) * x[j];
    }
    for (int q = 0; q < 4; ++q) y[i + q] = s[q];
  }
#endif
  for (; i < rows; ++i) y[i] = floatDot(A + static_cast<long>(i) * stride, x, n);
}

}  // namespace npe
