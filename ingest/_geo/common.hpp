// Shared helpers of the heightcast._geo translation units: numpy array types, a new-array
// factory and the threaded parallel_for.
#pragma once

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <algorithm>
#include <cstddef>
#include <stdexcept>
#include <string>
#include <thread>
#include <tuple>
#include <utility>
#include <vector>

namespace geo {

namespace nb = nanobind;

using InArray = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using OutArray = nb::ndarray<nb::numpy, double, nb::ndim<1>>;

// A new float64 numpy array of n elements, owned by a capsule.
inline OutArray new_array(size_t n, double** data) {
  double* buf = new double[n > 0 ? n : 1];
  nb::capsule owner(buf, [](void* p) noexcept { delete[] static_cast<double*>(p); });
  *data = buf;
  return OutArray(buf, {n}, owner);
}

// Threads to use: HEIGHTCAST_GEO_THREADS when set (>= 1), else hardware_concurrency.
size_t thread_count();

// Runs body(begin, end) over [0, n) in contiguous chunks on up to thread_count() threads.
template <class Body>
void parallel_for(size_t n, Body body, size_t min_chunk = 4096) {
  size_t threads = thread_count();
  threads = std::min(threads, std::max<size_t>(1, n / min_chunk));
  if (threads <= 1) {
    body(size_t{0}, n);
    return;
  }
  std::vector<std::thread> pool;
  const size_t chunk = (n + threads - 1) / threads;
  for (size_t t = 0; t < threads; ++t) {
    const size_t b = t * chunk, e = std::min(n, b + chunk);
    if (b < e) pool.emplace_back([=] { body(b, e); });
  }
  for (auto& th : pool) th.join();
}

inline void check_same_length(size_t a, size_t b, const char* what) {
  if (a != b)
    throw std::invalid_argument(std::string(what) + ": arrays differ in length (" + std::to_string(a) + " vs " +
                                std::to_string(b) + ")");
}

// Vectorised point maps, the shape of every per-point binding: check the inputs' lengths, allocate
// the outputs, then run point(in..., out...) for every index on parallel_for with the GIL released.
template <class Point>
std::pair<OutArray, OutArray> map_points(const char* what, const InArray& a, const InArray& b, Point point) {
  check_same_length(a.shape(0), b.shape(0), what);
  const size_t n = a.shape(0);
  double *p, *q;
  OutArray po = new_array(n, &p), qo = new_array(n, &q);
  const double *ai = a.data(), *bi = b.data();
  {
    nb::gil_scoped_release release;
    parallel_for(n, [&](size_t s, size_t e) {
      for (size_t i = s; i < e; ++i) point(ai[i], bi[i], p[i], q[i]);
    });
  }
  return {po, qo};
}

template <class Point>
std::tuple<OutArray, OutArray, OutArray> map_points(const char* what, const InArray& a, const InArray& b,
                                                    const InArray& c, Point point) {
  check_same_length(a.shape(0), b.shape(0), what);
  check_same_length(a.shape(0), c.shape(0), what);
  const size_t n = a.shape(0);
  double *p, *q, *r;
  OutArray po = new_array(n, &p), qo = new_array(n, &q), ro = new_array(n, &r);
  const double *ai = a.data(), *bi = b.data(), *ci = c.data();
  {
    nb::gil_scoped_release release;
    parallel_for(n, [&](size_t s, size_t e) {
      for (size_t i = s; i < e; ++i) point(ai[i], bi[i], ci[i], p[i], q[i], r[i]);
    });
  }
  return {po, qo, ro};
}

}  // namespace geo

