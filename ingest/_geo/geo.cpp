// heightcast._geo: GeographicLib bound with nanobind, vectorised over numpy arrays.
//
// Every function takes 1-D float64 arrays of equal length and returns new arrays; the loop
// over points runs in C++ with the GIL released, split across threads (parallel_for).
// Angles are degrees, lengths metres, throughout; (a, f) name the ellipsoid: equatorial radius
// in metres and flattening.
#include "common.hpp"
#include "krueger.hpp"
#include "lcc.hpp"

#include <nanobind/stl/pair.h>
#include <nanobind/stl/tuple.h>

#include <GeographicLib/Geocentric.hpp>
#include <GeographicLib/LambertConformalConic.hpp>
#include <GeographicLib/LocalCartesian.hpp>
#include <GeographicLib/TransverseMercator.hpp>
#include <GeographicLib/UTMUPS.hpp>

#include <atomic>
#include <cstdlib>
#include <cmath>
#include <tuple>

namespace nb = nanobind;
using namespace nb::literals;
using geo::InArray;
using geo::OutArray;
using geo::map_points;

namespace geo {
std::atomic<size_t> g_threads{0};
// HEIGHTCAST_GEO_THREADS (read once) caps threads per call: worker processes that already run
// one per core set it to 1. set_threads(n > 0) overrides it.
size_t env_threads() {
  static const size_t n = [] {
    const char* v = std::getenv("HEIGHTCAST_GEO_THREADS");
    const long k = v ? std::strtol(v, nullptr, 10) : 0;
    return k > 0 ? static_cast<size_t>(k) : size_t{0};
  }();
  return n;
}
size_t thread_count() {
  const size_t t = g_threads.load();
  if (t > 0) return t;
  if (env_threads() > 0) return env_threads();
  return std::max<size_t>(1, std::thread::hardware_concurrency());
}
void register_warp(nb::module_& m);  // warp.cpp
}  // namespace geo

namespace {

using Pair = std::pair<OutArray, OutArray>;
using Triple = std::tuple<OutArray, OutArray, OutArray>;

// UTM zone (1..60) to central meridian in degrees.
double utm_central_meridian(int zone) {
  if (zone < 1 || zone > 60) throw std::invalid_argument("UTM zone out of range 1..60: " + std::to_string(zone));
  return 6.0 * zone - 183.0;
}

// Transverse Mercator forward: lon/lat (degrees) -> easting/northing (metres) with false origin
// at (lon0, lat0). reference=false runs the inlined Krüger series (krueger.hpp, GeographicLib's
// algorithm, 4-6x faster); reference=true calls GeographicLib::TransverseMercator per point.
Pair tm_forward(double a, double f, double k0, double lon0, double fe, double fn, InArray lon, InArray lat,
                double lat0, bool reference) {
  const GeographicLib::TransverseMercator tm(a, f, k0);
  const geo::KruegerTM fast(a, f, k0);
  double x0 = 0, y0 = 0;
  if (lat0 != 0) tm.Forward(lon0, lat0, lon0, x0, y0);  // y0: scaled meridian arc to lat0
  return map_points("tm_forward", lon, lat, [&](double lo, double la, double& x, double& y) {
    if (reference)
      tm.Forward(lon0, la, lo, x, y);
    else
      fast.Forward(lon0, la, lo, x, y);
    x += fe;
    y += fn - y0;
  });
}

// Transverse Mercator reverse: easting/northing (metres) with false origin -> lon/lat (degrees).
Pair tm_reverse(double a, double f, double k0, double lon0, double fe, double fn, InArray x, InArray y,
                double lat0, bool reference) {
  const GeographicLib::TransverseMercator tm(a, f, k0);
  const geo::KruegerTM fast(a, f, k0);
  double x0 = 0, y0 = 0;
  if (lat0 != 0) tm.Forward(lon0, lat0, lon0, x0, y0);
  return map_points("tm_reverse", x, y, [&](double xi, double yi, double& lon, double& lat) {
    if (reference)
      tm.Reverse(lon0, xi - fe, yi - fn + y0, lat, lon);
    else
      fast.Reverse(lon0, xi - fe, yi - fn + y0, lat, lon);
  });
}

// Lambert Conformal Conic. stdlat2 NaN (or equal to stdlat1) = one standard parallel with scale
// k0 there; otherwise two standard parallels with scale k0 on both (1 for State Plane).
// GeographicLib measures y from its own origin latitude; the false northing fn applies at lat0.
// reference=false runs the inlined closed form (lcc.hpp); true, GeographicLib's class per point.
GeographicLib::LambertConformalConic make_lcc(double a, double f, double stdlat1, double stdlat2, double k0) {
  if (std::isnan(stdlat2) || stdlat2 == stdlat1) return GeographicLib::LambertConformalConic(a, f, stdlat1, k0);
  return GeographicLib::LambertConformalConic(a, f, stdlat1, stdlat2, k0);
}

Pair lcc_forward(double a, double f, double stdlat1, double stdlat2, double k0, double lat0, double lon0,
                 double fe, double fn, InArray lon, InArray lat, bool reference) {
  const auto lcc = make_lcc(a, f, stdlat1, stdlat2, k0);
  const geo::FastLCC fast(a, f, stdlat1, stdlat2, k0);
  double x0, y0;
  lcc.Forward(lon0, lat0, lon0, x0, y0);
  return map_points("lcc_forward", lon, lat, [&](double lo, double la, double& x, double& y) {
    if (reference)
      lcc.Forward(lon0, la, lo, x, y);
    else
      fast.Forward(lon0, la, lo, x, y);
    x += fe - x0;
    y += fn - y0;
  });
}

Pair lcc_reverse(double a, double f, double stdlat1, double stdlat2, double k0, double lat0, double lon0,
                 double fe, double fn, InArray x, InArray y, bool reference) {
  const auto lcc = make_lcc(a, f, stdlat1, stdlat2, k0);
  const geo::FastLCC fast(a, f, stdlat1, stdlat2, k0);
  double x0, y0;
  lcc.Forward(lon0, lat0, lon0, x0, y0);
  return map_points("lcc_reverse", x, y, [&](double xi, double yi, double& lon, double& lat) {
    if (reference)
      lcc.Reverse(lon0, xi - fe + x0, yi - fn + y0, lat, lon);
    else
      fast.Reverse(lon0, xi - fe + x0, yi - fn + y0, lat, lon);
  });
}

// Geodetic (lat, lon degrees, h metres above the ellipsoid) -> geocentric X, Y, Z metres.
Triple geocentric_forward(double a, double f, InArray lat, InArray lon, InArray h) {
  const GeographicLib::Geocentric earth(a, f);
  return map_points("geocentric_forward", lat, lon, h,
                    [&](double la, double lo, double hi, double& X, double& Y, double& Z) {
                      earth.Forward(la, lo, hi, X, Y, Z);
                    });
}

Triple geocentric_reverse(double a, double f, InArray X, InArray Y, InArray Z) {
  const GeographicLib::Geocentric earth(a, f);
  return map_points("geocentric_reverse", X, Y, Z,
                    [&](double x, double y, double z, double& lat, double& lon, double& h) {
                      earth.Reverse(x, y, z, lat, lon, h);
                    });
}

// Local east-north-up Cartesian frame at (lat0, lon0, h0) on the ellipsoid.
Triple local_cartesian_forward(double lat0, double lon0, double h0, InArray lat, InArray lon, InArray h, double a,
                               double f) {
  const GeographicLib::LocalCartesian lc(lat0, lon0, h0, GeographicLib::Geocentric(a, f));
  return map_points("local_cartesian_forward", lat, lon, h,
                    [&](double la, double lo, double hi, double& E, double& N, double& U) {
                      lc.Forward(la, lo, hi, E, N, U);
                    });
}

Triple local_cartesian_reverse(double lat0, double lon0, double h0, InArray E, InArray N, InArray U, double a,
                               double f) {
  const GeographicLib::LocalCartesian lc(lat0, lon0, h0, GeographicLib::Geocentric(a, f));
  return map_points("local_cartesian_reverse", E, N, U,
                    [&](double e, double n, double u, double& lat, double& lon, double& h) {
                      lc.Reverse(e, n, u, lat, lon, h);
                    });
}

// Geocentric 3-parameter datum shift: geodetic on ellipsoid 1 (height 0) -> X,Y,Z + (dx,dy,dz)
// -> geodetic on ellipsoid 2 (height dropped). Degrees in and out.
Pair datum_shift_3(double a1, double f1, double a2, double f2, double dx, double dy, double dz, InArray lon,
                   InArray lat) {
  const GeographicLib::Geocentric e1(a1, f1), e2(a2, f2);
  return map_points("datum_shift_3", lon, lat, [&](double lo, double la, double& lon_out, double& lat_out) {
    double X, Y, Z, h;
    e1.Forward(la, lo, 0.0, X, Y, Z);
    e2.Reverse(X + dx, Y + dy, Z + dz, lat_out, lon_out, h);
  });
}

}  // namespace

NB_MODULE(_geo, m) {
  m.doc() = "GeographicLib (C++) bound with nanobind: vectorised, threaded projections. Degrees and metres.";
  m.attr("geographiclib_version") = GEOGRAPHICLIB_VERSION_STRING;

  m.def(
      "set_threads", [](size_t n) { geo::g_threads.store(n); }, "n"_a,
      "Use n threads per call (0: HEIGHTCAST_GEO_THREADS if set, else one per hardware thread).");
  m.def("get_threads", &geo::thread_count, "Threads a call uses now.");

  m.def("tm_forward", &tm_forward, "a"_a, "f"_a, "k0"_a, "lon0"_a, "false_easting"_a, "false_northing"_a,
        "lon"_a, "lat"_a, "lat0"_a = 0.0, "reference"_a = false,
        "Transverse Mercator forward on the ellipsoid (a metres, flattening f): lon/lat degrees -> x/y metres,\n"
        "false origin (false_easting, false_northing) at (lon0, lat0). reference=True: GeographicLib's\n"
        "TransverseMercator class per point instead of the inlined series (same algorithm, ~1e-8 m apart).");
  m.def("tm_reverse", &tm_reverse, "a"_a, "f"_a, "k0"_a, "lon0"_a, "false_easting"_a, "false_northing"_a,
        "x"_a, "y"_a, "lat0"_a = 0.0, "reference"_a = false,
        "Transverse Mercator reverse: x/y metres (with false origin) -> lon/lat degrees.");
  m.def(
      "utm_forward",
      [](int zone, bool north, double a, double f, InArray lon, InArray lat, bool reference) {
        return tm_forward(a, f, GeographicLib::Constants::UTM_k0(), utm_central_meridian(zone), 500000.0,
                          north ? 0.0 : 10000000.0, lon, lat, 0.0, reference);
      },
      "zone"_a, "north"_a, "a"_a, "f"_a, "lon"_a, "lat"_a, "reference"_a = false,
      "UTM forward in zone 1..60 on the given ellipsoid: lon/lat degrees -> easting/northing metres.");
  m.def(
      "utm_reverse",
      [](int zone, bool north, double a, double f, InArray x, InArray y, bool reference) {
        return tm_reverse(a, f, GeographicLib::Constants::UTM_k0(), utm_central_meridian(zone), 500000.0,
                          north ? 0.0 : 10000000.0, x, y, 0.0, reference);
      },
      "zone"_a, "north"_a, "a"_a, "f"_a, "x"_a, "y"_a, "reference"_a = false,
      "UTM reverse in zone 1..60 on the given ellipsoid: easting/northing metres -> lon/lat degrees.");
  m.def("lcc_forward", &lcc_forward, "a"_a, "f"_a, "stdlat1"_a, "stdlat2"_a, "k0"_a, "lat0"_a, "lon0"_a,
        "false_easting"_a, "false_northing"_a, "lon"_a, "lat"_a, "reference"_a = false,
        "Lambert Conformal Conic forward: lon/lat degrees -> x/y metres. stdlat2 NaN: one standard parallel\n"
        "(scale k0 on it); else two (scale k0 on both). False origin at (lon0, lat0). reference=True:\n"
        "GeographicLib's LambertConformalConic per point instead of the inlined closed form (~1e-8 m apart).");
  m.def("lcc_reverse", &lcc_reverse, "a"_a, "f"_a, "stdlat1"_a, "stdlat2"_a, "k0"_a, "lat0"_a, "lon0"_a,
        "false_easting"_a, "false_northing"_a, "x"_a, "y"_a, "reference"_a = false,
        "Lambert Conformal Conic reverse: x/y metres (with false origin) -> lon/lat degrees.");
  m.def("geocentric_forward", &geocentric_forward, "a"_a, "f"_a, "lat"_a, "lon"_a, "h"_a,
        "Geodetic lat/lon degrees, h metres -> geocentric (ECEF) X, Y, Z metres on the ellipsoid.");
  m.def("geocentric_reverse", &geocentric_reverse, "a"_a, "f"_a, "X"_a, "Y"_a, "Z"_a,
        "Geocentric X, Y, Z metres -> geodetic (lat, lon degrees, h metres) on the ellipsoid.");
  m.def("local_cartesian_forward", &local_cartesian_forward, "lat0"_a, "lon0"_a, "h0"_a, "lat"_a, "lon"_a, "h"_a,
        "a"_a, "f"_a,
        "Geodetic lat/lon degrees, h metres -> local east, north, up metres at origin (lat0, lon0, h0).");
  m.def("local_cartesian_reverse", &local_cartesian_reverse, "lat0"_a, "lon0"_a, "h0"_a, "e"_a, "n"_a, "u"_a,
        "a"_a, "f"_a, "Local east, north, up metres at (lat0, lon0, h0) -> geodetic (lat, lon degrees, h metres).");
  m.def("datum_shift_3", &datum_shift_3, "a1"_a, "f1"_a, "a2"_a, "f2"_a, "dx"_a, "dy"_a, "dz"_a, "lon"_a, "lat"_a,
        "Geocentric translation datum shift: lon/lat degrees on ellipsoid 1 (h = 0) -> ECEF + (dx, dy, dz) metres\n"
        "-> lon/lat degrees on ellipsoid 2 (height dropped), as PROJ's +towgs84=dx,dy,dz does for 2-D points.");
  geo::register_warp(m);
  void register_usgsdem(nanobind::module_&); register_usgsdem(m);  // usgsdem_fields.cpp: the USGS DEM field parser
  void register_rtin(nanobind::module_&); register_rtin(m);  // rtin.cpp: RTIN errors for USD export decimation
}
