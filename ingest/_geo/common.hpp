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

}  // namespace geo
