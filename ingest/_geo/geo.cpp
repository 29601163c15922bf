// heightcast._geo: GeographicLib bound with nanobind, vectorised over numpy arrays.
//
// Every function takes 1-D float64 arrays of equal length and returns new arrays; the loop
// over points runs in C++ with the GIL released, split across hardware threads.
// Angles are degrees, lengths metres, throughout.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/tuple.h>

#include <GeographicLib/TransverseMercator.hpp>
#include <GeographicLib/UTMUPS.hpp>

#include <algorithm>
#include <cstddef>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace nb = nanobind;
using namespace nb::literals;

using InArray = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using OutArray = nb::ndarray<nb::numpy, double, nb::ndim<1>>;

namespace {

// A new float64 numpy array of n elements, owned by a capsule.
OutArray new_array(size_t n, double** data) {
  double* buf = new double[n > 0 ? n : 1];
  nb::capsule owner(buf, [](void* p) noexcept { delete[] static_cast<double*>(p); });
  *data = buf;
  return OutArray(buf, {n}, owner);
}

// Runs body(begin, end) over [0, n) in contiguous chunks on up to hardware_concurrency threads.
template <class Body>
void parallel_for(size_t n, Body body) {
  const size_t min_chunk = 4096;
  size_t threads = std::max<size_t>(1, std::thread::hardware_concurrency());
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

void check_same_length(const InArray& a, const InArray& b, const char* what) {
  if (a.shape(0) != b.shape(0))
    throw std::invalid_argument(std::string(what) + ": arrays differ in length (" +
                                std::to_string(a.shape(0)) + " vs " + std::to_string(b.shape(0)) + ")");
}

// UTM zone (1..60) to central meridian in degrees.
double utm_central_meridian(int zone) {
  if (zone < 1 || zone > 60) throw std::invalid_argument("UTM zone out of range 1..60: " + std::to_string(zone));
  return 6.0 * zone - 183.0;
}

// Transverse Mercator forward: lon/lat (degrees) -> easting/northing (metres) with false origin.
std::pair<OutArray, OutArray> tm_forward(double a, double f, double k0, double lon0, double fe, double fn,
                                         InArray lon, InArray lat) {
  check_same_length(lon, lat, "tm_forward");
  const size_t n = lon.shape(0);
  double *x, *y;
  OutArray xo = new_array(n, &x), yo = new_array(n, &y);
  const double* lo = lon.data();
  const double* la = lat.data();
  const GeographicLib::TransverseMercator tm(a, f, k0);
  {
    nb::gil_scoped_release release;
    parallel_for(n, [&](size_t b, size_t e) {
      for (size_t i = b; i < e; ++i) {
        tm.Forward(lon0, la[i], lo[i], x[i], y[i]);
        x[i] += fe;
        y[i] += fn;
      }
    });
  }
  return {xo, yo};
}

// Transverse Mercator reverse: easting/northing (metres) with false origin -> lon/lat (degrees).
std::pair<OutArray, OutArray> tm_reverse(double a, double f, double k0, double lon0, double fe, double fn,
                                         InArray x, InArray y) {
  check_same_length(x, y, "tm_reverse");
  const size_t n = x.shape(0);
  double *lon, *lat;
  OutArray lono = new_array(n, &lon), lato = new_array(n, &lat);
  const double* xi = x.data();
  const double* yi = y.data();
  const GeographicLib::TransverseMercator tm(a, f, k0);
  {
    nb::gil_scoped_release release;
    parallel_for(n, [&](size_t b, size_t e) {
      for (size_t i = b; i < e; ++i) tm.Reverse(lon0, xi[i] - fe, yi[i] - fn, lat[i], lon[i]);
    });
  }
  return {lono, lato};
}

}  // namespace

NB_MODULE(_geo, m) {
  m.doc() = "GeographicLib (C++) bound with nanobind: vectorised, threaded projections. Degrees and metres.";
  m.attr("geographiclib_version") = GEOGRAPHICLIB_VERSION_STRING;

  m.def("tm_forward", &tm_forward, "a"_a, "f"_a, "k0"_a, "lon0"_a, "false_easting"_a, "false_northing"_a,
        "lon"_a, "lat"_a,
        "Transverse Mercator forward on the ellipsoid (a metres, flattening f): lon/lat degrees -> x/y metres.");
  m.def("tm_reverse", &tm_reverse, "a"_a, "f"_a, "k0"_a, "lon0"_a, "false_easting"_a, "false_northing"_a,
        "x"_a, "y"_a,
        "Transverse Mercator reverse: x/y metres (with false origin) -> lon/lat degrees.");
  m.def(
      "utm_forward",
      [](int zone, bool north, double a, double f, InArray lon, InArray lat) {
        return tm_forward(a, f, GeographicLib::Constants::UTM_k0(), utm_central_meridian(zone), 500000.0,
                          north ? 0.0 : 10000000.0, lon, lat);
      },
      "zone"_a, "north"_a, "a"_a, "f"_a, "lon"_a, "lat"_a,
      "UTM forward in zone 1..60 on the given ellipsoid: lon/lat degrees -> easting/northing metres.");
  m.def(
      "utm_reverse",
      [](int zone, bool north, double a, double f, InArray x, InArray y) {
        return tm_reverse(a, f, GeographicLib::Constants::UTM_k0(), utm_central_meridian(zone), 500000.0,
                          north ? 0.0 : 10000000.0, x, y);
      },
      "zone"_a, "north"_a, "a"_a, "f"_a, "x"_a, "y"_a,
      "UTM reverse in zone 1..60 on the given ellipsoid: easting/northing metres -> lon/lat degrees.");
}
