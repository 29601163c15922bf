// Lambert Conformal Conic on the ellipsoid, inlined for the hot loops (State Plane zones).
//
// Snyder's closed form (USGS Professional Paper 1395, eqs. 15-1 to 15-11 and 14-15): rho =
// a k F t^nc, theta = nc (lon - lon0), with t = tan(pi/4 - chi/2) written through the conformal
// latitude chi (ConformalSeries, krueger.hpp) so that neither direction iterates. The cone constant
// nc and F come from the standard parallels exactly as Snyder gives them; the coordinates are
// GeographicLib::LambertConformalConic's (x from the central meridian, y from the library's own
// origin latitude), so callers offset them as they offset the library's. Points off the fast
// path (within 1 degree of a pole, more than 90 degrees of longitude out, non-finite) go to
// GeographicLib::LambertConformalConic itself. tests/python/test_geo_projection.py holds the two
// to 1e-7 m over a whole hemisphere (5e-9 m over a State Plane zone).
#pragma once

#include "krueger.hpp"

#include <GeographicLib/LambertConformalConic.hpp>

#include <cmath>

namespace geo {

class FastLCC {
 public:
  // stdlat2 NaN or equal to stdlat1: one standard parallel with scale k there; else two with scale k on both.
  FastLCC(double a, double f, double stdlat1, double stdlat2, double k)
      : ref_(make(a, f, stdlat1, stdlat2, k)), conf_(f), e_(std::sqrt(f * (2 - f))) {
    const double p1 = stdlat1 * kDeg;
    if (std::isnan(stdlat2) || stdlat2 == stdlat1) {
      nc_ = std::sin(p1);
    } else {
      const double p2 = stdlat2 * kDeg;
      nc_ = (std::log(m(p1)) - std::log(m(p2))) / (std::log(t(p1)) - std::log(t(p2)));
    }
    akF_ = a * k * m(p1) / (nc_ * std::pow(t(p1), nc_));
    rho_origin_ = akF_ * std::pow(t(ref_.OriginLatitude() * kDeg), nc_);
    ok_ = std::isfinite(akF_) && std::isfinite(rho_origin_) && nc_ > 0;  // southern cones: the library
  }

  // lon/lat degrees -> x/y metres in GeographicLib's frame (x from lon0, y from its origin latitude).
  void Forward(double lon0, double lat, double lon, double& x, double& y) const {
    const double dlon = lon - lon0;
    if (!(ok_ && std::abs(lat) < 89 && std::abs(dlon) <= 90)) {
      ref_.Forward(lon0, lat, lon, x, y);
      return;
    }
    const double phi = lat * kDeg;
    double schi, cchi;
    conf_.to_conformal(std::sin(phi), std::cos(phi), schi, cchi);
    const double rho = akF_ * std::exp(nc_ * std::log(cchi / (1 + schi)));  // t = tan(pi/4 - chi/2)
    const double theta = nc_ * dlon * kDeg;
    x = rho * std::sin(theta);
    y = rho_origin_ - rho * std::cos(theta);
  }

  void Reverse(double lon0, double x, double y, double& lat, double& lon) const {
    if (!ok_) {
      ref_.Reverse(lon0, x, y, lat, lon);
      return;
    }
    const double yr = rho_origin_ - y;
    const double rho = std::sqrt(x * x + yr * yr);
    const double tt = std::exp(std::log(rho / akF_) / nc_);
    const double theta = std::atan2(x, yr);
    if (!(rho > 0 && std::isfinite(tt) && std::abs(theta / nc_) <= kPi / 2)) {
      ref_.Reverse(lon0, x, y, lat, lon);
      return;
    }
    // chi = pi/2 - 2 atan t: sin chi = (1 - t^2)/(1 + t^2), cos chi = 2t/(1 + t^2)
    const double t2 = tt * tt;
    const double schi = (1 - t2) / (1 + t2), cchi = 2 * tt / (1 + t2);
    lat = conf_.to_geodetic(schi, cchi) / kDeg;
    if (!(std::abs(lat) < 89)) {
      ref_.Reverse(lon0, x, y, lat, lon);
      return;
    }
    lon = theta / nc_ / kDeg + lon0;
    if (!(lon <= 180 && lon > -180)) lon = std::remainder(lon, 360.0);
    if (lon == -180.0) lon = 180.0;
  }

 private:
  static constexpr double kPi = 3.14159265358979323846;
  static constexpr double kDeg = kPi / 180.0;

  static GeographicLib::LambertConformalConic make(double a, double f, double s1, double s2, double k) {
    if (std::isnan(s2) || s2 == s1) return GeographicLib::LambertConformalConic(a, f, s1, k);
    return GeographicLib::LambertConformalConic(a, f, s1, s2, k);
  }
  double m(double phi) const {
    const double s = std::sin(phi);
    return std::cos(phi) / std::sqrt(1 - e_ * e_ * s * s);
  }
  double t(double phi) const {
    const double s = std::sin(phi);
    return std::tan(kPi / 4 - phi / 2) / std::pow((1 - e_ * s) / (1 + e_ * s), e_ / 2);
  }

  GeographicLib::LambertConformalConic ref_;
  ConformalSeries conf_;
  double e_, nc_ = 0, akF_ = 0, rho_origin_ = 0;
  bool ok_ = false;
};

}  // namespace geo
