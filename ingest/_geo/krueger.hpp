// Transverse Mercator by Krüger's series to order n^6, inlined for the hot loops.
//
// The mathematics is GeographicLib::TransverseMercator's: C. F. F. Karney, "Transverse Mercator
// with an accuracy of a few nanometers", J. Geodesy 85, 475-485 (2011): the rectifying radius
// (eq. 14), Krüger's alpha and beta series (eqs. 35, 36) summed by Clenshaw's method in complex
// arithmetic (section 4). For the conformal latitude we use the n^6 series between phi and phi'
// that GeographicLib's TransverseMercator.cpp documents in its comments ("Conversion from phi to
// phip ... c[1..6]", "phip to phi ... d[1..6]") instead of its Newton solve, which costs four
// times as much here. No convergence/scale outputs (half the complex arithmetic), and
// double-angle identities instead of repeated trigonometry.
//
// Points outside the fast path's domain (more than 60 degrees of longitude from the central
// meridian, the poles, the projection's back side, non-finite input) go to
// GeographicLib::TransverseMercator itself, so the domain and edge behaviour are the library's.
// tests/python/test_geo_projection.py holds the two to 1e-8 m against each other.
#pragma once

#include <GeographicLib/TransverseMercator.hpp>

#include <cmath>

namespace geo {

// sum_{j=1..6} c[j] sin(2 j theta), given sin(2 theta) and cos(2 theta) (Clenshaw, real).
inline double sin_series6(const double* c, double s2, double c2) {
  const double a = 2 * c2;
  double b1 = 0, b2 = 0;
  for (int j = 6; j >= 1; --j) {
    const double b0 = a * b1 - b2 + c[j];
    b2 = b1;
    b1 = b0;
  }
  return b1 * s2;
}

// Geodetic <-> conformal latitude by the n^6 series (n third flattening) that GeographicLib's
// TransverseMercator.cpp documents: phi' = phi + sum c_j sin(2 j phi), phi = phi' + sum d_j sin(2 j phi').
struct ConformalSeries {
  double c[7] = {0, 0, 0, 0, 0, 0, 0};
  double d[7] = {0, 0, 0, 0, 0, 0, 0};
  explicit ConformalSeries(double f) {
    const double n = f / (2 - f), n2 = n * n, n3 = n2 * n, n4 = n3 * n, n5 = n4 * n, n6 = n5 * n;
    c[1] = -2 * n + 2 * n2 / 3 + 4 * n3 / 3 - 82 * n4 / 45 + 32 * n5 / 45 + 4642 * n6 / 4725;
    c[2] = 5 * n2 / 3 - 16 * n3 / 15 - 13 * n4 / 9 + 904 * n5 / 315 - 1522 * n6 / 945;
    c[3] = -26 * n3 / 15 + 34 * n4 / 21 + 8 * n5 / 5 - 12686 * n6 / 2835;
    c[4] = 1237 * n4 / 630 - 12 * n5 / 5 - 24832 * n6 / 14175;
    c[5] = -734 * n5 / 315 + 109598 * n6 / 31185;
    c[6] = 444337 * n6 / 155925;
    d[1] = 2 * n - 2 * n2 / 3 - 2 * n3 + 116 * n4 / 45 + 26 * n5 / 45 - 2854 * n6 / 675;
    d[2] = 7 * n2 / 3 - 8 * n3 / 5 - 227 * n4 / 45 + 2704 * n5 / 315 + 2323 * n6 / 945;
    d[3] = 56 * n3 / 15 - 136 * n4 / 35 - 1262 * n5 / 105 + 73814 * n6 / 2835;
    d[4] = 4279 * n4 / 630 - 332 * n5 / 35 - 399572 * n6 / 14175;
    d[5] = 4174 * n5 / 315 - 144838 * n6 / 6237;
    d[6] = 601676 * n6 / 22275;
  }

  // sin and cos of the conformal latitude, from sin and cos of the geodetic one.
  void to_conformal(double sphi, double cphi, double& schi, double& cchi) const {
    const double S = sin_series6(c, 2 * sphi * cphi, cphi * cphi - sphi * sphi);  // |S| < 0.004 rad
    const double S2 = S * S, sS = S * (1 - S2 / 6 * (1 - S2 / 20)), cS = 1 - S2 / 2 * (1 - S2 / 12);
    schi = sphi * cS + cphi * sS;
    cchi = cphi * cS - sphi * sS;
  }

  // geodetic latitude (radians) from the conformal one given as its sine and cosine.
  double to_geodetic(double schi, double cchi) const {
    return std::atan2(schi, cchi) + sin_series6(d, 2 * schi * cchi, cchi * cchi - schi * schi);
  }
};

class KruegerTM {
 public:
  KruegerTM(double a, double f, double k0) : ref_(a, f, k0), conf_(f) {
    const double n = f / (2 - f), n2 = n * n, n3 = n2 * n, n4 = n3 * n, n5 = n4 * n, n6 = n5 * n;
    ak_ = a / (1 + n) * (1 + n2 / 4 + n4 / 64 + n6 / 256) * k0;  // rectifying radius times k0
    // Krüger's alpha (forward) and beta (reverse), Karney 2011 eqs. (35) and (36).
    alp_[1] = n / 2 - 2 * n2 / 3 + 5 * n3 / 16 + 41 * n4 / 180 - 127 * n5 / 288 + 7891 * n6 / 37800;
    alp_[2] = 13 * n2 / 48 - 3 * n3 / 5 + 557 * n4 / 1440 + 281 * n5 / 630 - 1983433 * n6 / 1935360;
    alp_[3] = 61 * n3 / 240 - 103 * n4 / 140 + 15061 * n5 / 26880 + 167603 * n6 / 181440;
    alp_[4] = 49561 * n4 / 161280 - 179 * n5 / 168 + 6601661 * n6 / 7257600;
    alp_[5] = 34729 * n5 / 80640 - 3418889 * n6 / 1995840;
    alp_[6] = 212378941 * n6 / 319334400;
    bet_[1] = n / 2 - 2 * n2 / 3 + 37 * n3 / 96 - n4 / 360 - 81 * n5 / 512 + 96199 * n6 / 604800;
    bet_[2] = n2 / 48 + n3 / 15 - 437 * n4 / 1440 + 46 * n5 / 105 - 1118711 * n6 / 3870720;
    bet_[3] = 17 * n3 / 480 - 37 * n4 / 840 - 209 * n5 / 4480 + 5569 * n6 / 90720;
    bet_[4] = 4397 * n4 / 161280 - 11 * n5 / 504 - 830251 * n6 / 7257600;
    bet_[5] = 4583 * n5 / 161280 - 108847 * n6 / 3991680;
    bet_[6] = 20648693 * n6 / 638668800;
  }

  // lon/lat degrees -> x/y metres (no false origin), central meridian lon0.
  void Forward(double lon0, double lat, double lon, double& x, double& y) const {
    const double lam_d = lon - lon0;
    if (!(std::abs(lam_d) <= 60 && std::abs(lat) < 90)) {  // far out, poles, NaN: the library
      ref_.Forward(lon0, lat, lon, x, y);
      return;
    }
    const double phi = lat * kDeg, lam = lam_d * kDeg;
    double schi, cchi;  // conformal latitude
    conf_.to_conformal(std::sin(phi), std::cos(phi), schi, cchi);
    const double slam = std::sin(lam), clam = std::cos(lam);
    // Gauss-Schreiber: xi' = atan2(sin chi, cos chi cos lam), eta' = atanh(cos chi sin lam)
    const double X = cchi * clam, Y = schi;
    const double xip = std::atan2(Y, X);
    const double R2 = X * X + Y * Y;
    const double s2x = 2 * X * Y / R2, c2x = (X * X - Y * Y) / R2;
    const double t = cchi * slam;
    const double q = (1 + t) / (1 - t);  // exp(2 eta')
    const double etap = 0.5 * std::log1p(2 * t / (1 - t));
    const double ch2 = (q + 1 / q) / 2, sh2 = (q - 1 / q) / 2;
    double xi, eta;
    clenshaw(alp_, +1, xip, etap, s2x, c2x, ch2, sh2, xi, eta);
    y = ak_ * xi;
    x = ak_ * eta;
  }

  // x/y metres (no false origin) -> lon/lat degrees, central meridian lon0.
  void Reverse(double lon0, double x, double y, double& lat, double& lon) const {
    const double xi = y / ak_, eta = x / ak_;
    if (!(std::abs(xi) < 1.5 && std::abs(eta) < 1.5)) {  // near a pole, far out, NaN: the library
      ref_.Reverse(lon0, x, y, lat, lon);
      return;
    }
    const double s2x = std::sin(2 * xi), c2x = std::cos(2 * xi);
    const double e2 = std::exp(2 * eta), ie2 = 1 / e2;
    double xip, etap;
    clenshaw(bet_, -1, xi, eta, s2x, c2x, (e2 + ie2) / 2, (e2 - ie2) / 2, xip, etap);
    const double sxip = std::sin(xip), cxip = std::cos(xip);
    const double E = std::exp(etap), iE = 1 / E;
    const double sh = (E - iE) / 2, ch = (E + iE) / 2;
    // chi from tan chi = sin xi' / hypot(sinh eta', cos xi'); the pair normalised by cosh eta'
    const double D = std::sqrt(sh * sh + cxip * cxip);
    const double phi = conf_.to_geodetic(sxip / ch, D / ch);
    lat = phi / kDeg;
    lon = std::atan2(sh, cxip) / kDeg + lon0;
    if (!(lon <= 180 && lon > -180)) lon = std::remainder(lon, 360.0);
    if (lon == -180.0) lon = 180.0;  // GeographicLib's AngNormalize range (-180, 180]
  }

 private:
  static constexpr double kPi = 3.14159265358979323846;
  static constexpr double kDeg = kPi / 180.0;

  // zeta' -> zeta = zeta' + sign * sum_j c_j sin(2 j zeta') for complex zeta' = xi0 + i eta0, given
  // sin/cos(2 xi0) and cosh/sinh(2 eta0): Clenshaw in complex arithmetic written out in reals.
  static void clenshaw(const double* c, double sign, double xi0, double eta0, double s0, double c0, double ch0,
                       double sh0, double& xi, double& eta) {
    const double ar = 2 * c0 * ch0, ai = -2 * s0 * sh0;  // a = 2 cos(2 zeta')
    double y0r = 0, y0i = 0, y1r = 0, y1i = 0;
    for (int j = 6; j > 0; j -= 2) {
      double tr = ar * y0r - ai * y0i - y1r + sign * c[j];
      double ti = ar * y0i + ai * y0r - y1i;
      y1r = tr;
      y1i = ti;
      tr = ar * y1r - ai * y1i - y0r + sign * c[j - 1];
      ti = ar * y1i + ai * y1r - y0i;
      y0r = tr;
      y0i = ti;
    }
    const double sr = s0 * ch0, si = c0 * sh0;  // sin(2 zeta')
    xi = xi0 + sr * y0r - si * y0i;
    eta = eta0 + sr * y0i + si * y0r;
  }

  GeographicLib::TransverseMercator ref_;
  ConformalSeries conf_;
  double ak_;
  double alp_[7] = {0, 0, 0, 0, 0, 0, 0};
  double bet_[7] = {0, 0, 0, 0, 0, 0, 0};
};

}  // namespace geo
