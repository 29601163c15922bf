// RTIN triangle errors for ingest/decimate.py: for each right isosceles triangle (corners a, b and
// the right angle c, in posts of a row-major grid), the largest |h(p) - plane(p)| over the posts p
// of the closed triangle, the plane through the corner heights. numpy needs a gather and five
// passes per post and level (~50 ns a post); this walks each triangle's rows once (~2 ns).
//
// Semantics match decimate._level_errors_numpy: corner heights from `corner` (NaN at a corner:
// inf); posts measured from `meas`, where +inf marks a void (the error becomes inf) and NaN marks
// padding (skipped); a triangle without a valid post (only voids and padding) gets NaN, unless
// a corner is NaN (inf).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include "common.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <thread>
#include <vector>

namespace nb = nanobind;
using namespace nb::literals;

namespace {

using F64 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using I32 = nb::ndarray<const int32_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

inline int64_t floor_div(int64_t a, int64_t b) {  // b != 0
  int64_t q = a / b;
  if ((a % b != 0) && ((a < 0) != (b < 0))) --q;
  return q;
}
inline int64_t ceil_div(int64_t a, int64_t b) { return -floor_div(-a, b); }

// Tighten [lo, hi] to the x with x * k + m >= 0 (integers).
inline void half_line(int64_t k, int64_t m, int64_t& lo, int64_t& hi) {
  if (k > 0) {
    lo = std::max(lo, ceil_div(-m, k));
  } else if (k < 0) {
    hi = std::min(hi, floor_div(m, -k));
  } else if (m < 0) {
    hi = lo - 1;  // empty
  }
}

// The module's thread setting (set_threads / HEIGHTCAST_GEO_THREADS), capped by the work.
size_t threads_for(size_t work) { return std::max<size_t>(1, std::min(geo::thread_count(), work)); }

nb::ndarray<nb::numpy, double, nb::ndim<1>> rtin_errors(F64 corner, F64 meas, int64_t width, int64_t height,
                                                        I32 ax, I32 ay, I32 bx, I32 by, I32 cx, I32 cy) {
  const size_t n = ax.shape(0);
  for (const I32* v : {&ay, &bx, &by, &cx, &cy})
    if (v->shape(0) != n) throw nb::value_error("rtin_errors: the six coordinate arrays must have one length");
  const int64_t posts = width * height;
  if (width <= 0 || height <= 0 || static_cast<int64_t>(corner.shape(0)) != posts ||
      static_cast<int64_t>(meas.shape(0)) != posts)
    throw nb::value_error("rtin_errors: corner and meas must hold width * height posts");
  const int32_t *pax = ax.data(), *pay = ay.data(), *pbx = bx.data(), *pby = by.data(), *pcx = cx.data(),
                *pcy = cy.data();
  // Every corner inside the grid: then every post of the (convex) triangle is too.
  for (size_t i = 0; i < n; ++i) {
    for (auto [x, y] : {std::pair{pax[i], pay[i]}, std::pair{pbx[i], pby[i]}, std::pair{pcx[i], pcy[i]}})
      if (x < 0 || y < 0 || x >= width || y >= height) throw nb::value_error("rtin_errors: a corner lies outside the grid");
  }
  double* out = new double[n];
  nb::capsule owner(out, [](void* p) noexcept { delete[] static_cast<double*>(p); });
  const double* hc_ = corner.data();
  const double* hm = meas.data();
  const double inf = std::numeric_limits<double>::infinity();
  const double nan = std::numeric_limits<double>::quiet_NaN();

  auto body = [&](size_t i0, size_t i1) {
    for (size_t i = i0; i < i1; ++i) {
      const int64_t xa = pax[i], ya = pay[i], xb = pbx[i], yb = pby[i], xc = pcx[i], yc = pcy[i];
      const double ha = hc_[ya * width + xa], hb = hc_[yb * width + xb], hcv = hc_[yc * width + xc];
      // A void corner: error inf, unless the triangle holds no valid post (then NaN, dropped whole).
      const bool bad_corner = std::isnan(ha) || std::isnan(hb) || std::isnan(hcv);
      const int64_t ux = xa - xc, uy = ya - yc, vx = xb - xc, vy = yb - yc;
      const int64_t uu = ux * ux + uy * uy;
      const double du = (ha - hcv) / static_cast<double>(uu), dv = (hb - hcv) / static_cast<double>(uu);
      const int64_t y0 = std::min({ya, yb, yc}), y1 = std::max({ya, yb, yc});
      const int64_t x0 = std::min({xa, xb, xc}), x1 = std::max({xa, xb, xc});
      double e = -1.0;  // < 0: no valid post seen yet
      bool void_seen = false;
      auto visit = [&](int64_t px, int64_t py, const double* row) {
        const double h = row[px];
        if (std::isnan(h)) return;  // padding
        if (std::isinf(h)) {  // a void post
          void_seen = true;
          return;
        }
        if (bad_corner) {  // a valid post under a void corner: inf, not void-only
          void_seen = true;
          e = std::max(e, 0.0);
          return;
        }
        const double plane =
            hcv + du * static_cast<double>(px * ux + py * uy) + dv * static_cast<double>(px * vx + py * vy);
        e = std::max(e, std::fabs(h - plane));
      };
      if (bad_corner || (x1 - x0 + 1) * (y1 - y0 + 1) > 64) {
        for (int64_t y = y0; y <= y1; ++y) {
          if (void_seen && e >= 0.0) break;  // inf, and not void-only: nothing more to learn
          const int64_t py = y - yc;
          // Posts p - c = (px, py) with p.u >= 0, p.v >= 0, uu - p.u - p.v >= 0.
          int64_t lo = x0 - xc, hi = x1 - xc;
          half_line(ux, py * uy, lo, hi);
          half_line(vx, py * vy, lo, hi);
          half_line(-(ux + vx), uu - py * (uy + vy), lo, hi);
          const double* row = hm + y * width + xc;
          for (int64_t px = lo; px <= hi; ++px) {
            visit(px, py, row);
            if (void_seen && e >= 0.0) break;
          }
        }
      } else {
        // Small triangles (most of them): test each post of the bounding box; no divisions.
        for (int64_t y = y0; y <= y1; ++y) {
          const int64_t py = y - yc;
          const double* row = hm + y * width + xc;
          for (int64_t px = x0 - xc; px <= x1 - xc; ++px) {
            const int64_t pu = px * ux + py * uy, pv = px * vx + py * vy;
            if (pu >= 0 && pv >= 0 && pu + pv <= uu) visit(px, py, row);
          }
        }
      }
      out[i] = e < 0.0 ? nan : (void_seen ? inf : e);
    }
  };
  {
    nb::gil_scoped_release release;
    const size_t nt = threads_for(std::max<size_t>(1, n / 4096));
    if (nt <= 1) {
      body(0, n);
    } else {
      // Interleaved chunks: triangle sizes are equal within a level, but voids end scans early.
      std::vector<std::thread> pool;
      const size_t chunk = (n + nt - 1) / nt;
      for (size_t t = 0; t < nt; ++t) {
        const size_t b = t * chunk, e = std::min(n, b + chunk);
        if (b < e) pool.emplace_back(body, b, e);
      }
      for (auto& th : pool) th.join();
    }
  }
  return nb::ndarray<nb::numpy, double, nb::ndim<1>>(out, {n}, owner);
}

}  // namespace

void register_rtin(nb::module_& m) {
  m.def("rtin_errors", &rtin_errors, "corner"_a, "meas"_a, "width"_a, "height"_a, "ax"_a, "ay"_a, "bx"_a, "by"_a,
        "cx"_a, "cy"_a,
        "Exact RTIN triangle errors (ingest.decimate): for triangles (a, b, c; right angle at c; int32 column,\n"
        "row posts of a width x height row-major grid), max |meas(p) - plane(p)| over the posts of the closed\n"
        "triangle, the plane through corner heights (float64 flat). NaN corner or +inf meas post: inf;\n"
        "NaN meas posts (padding) are skipped; no valid post: NaN. Metres in, metres out; threaded.");
}
