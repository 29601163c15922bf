// The per-pixel hot loop of reprojection, fused into one threaded C++ pass:
//   Web Mercator pixel centre -> WGS84 lon/lat -> datum shift -> source CRS -> bilinear sample.
//
// A Frame is a source CRS reduced to numbers (built by ingest.reproject from a SourceCRS); its
// to_wgs84 / from_wgs84 are the same chain the tile loop runs, so point transforms and tiles
// cannot disagree. Bilinear sampling follows GDAL's warper (GWKBilinearResample4Sample): source
// pixel coordinate px = (x - gt0) / gt1; a point outside [0, cols) x [0, rows) or inside a void
// (NaN) pixel is void; otherwise the kernel is centred at px - 0.5, neighbours outside the grid or
// void are dropped and the rest renormalised (void below a valid weight of 1e-4, GDAL's threshold).
#include "common.hpp"
#include "krueger.hpp"
#include "lcc.hpp"
#include "shade.hpp"

#include <nanobind/stl/array.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>

#include <GeographicLib/Geocentric.hpp>
#include <GeographicLib/LambertConformalConic.hpp>
#include <GeographicLib/TransverseMercator.hpp>

#include <array>
#include <cmath>
#include <limits>
#include <memory>

namespace nb = nanobind;
using namespace nb::literals;

namespace geo {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
// WGS 84 (EPSG 7030), as ingest/units.py (WGS84_A_M, WGS84_F) defines it for Python.
constexpr double kWgs84A = 6378137.0;
constexpr double kWgs84F = 1.0 / 298.257223563;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

using Elevation = nb::ndarray<const float, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using OutImage = nb::ndarray<nb::numpy, float, nb::ndim<2>>;
using OutFloat = nb::ndarray<nb::numpy, float, nb::ndim<1>>;

enum class Kind { Geographic, TM, LCC, WebMercator };

Kind parse_kind(const std::string& s) {
  if (s == "geographic") return Kind::Geographic;
  if (s == "tm") return Kind::TM;
  if (s == "lcc") return Kind::LCC;
  if (s == "webmercator") return Kind::WebMercator;
  throw std::invalid_argument("unknown frame kind: '" + s + "' (geographic, tm, lcc, webmercator)");
}

}  // namespace

// A source CRS as numbers. Units: `unit` is source ground units per metre (projected) or per
// degree (geographic: 3600 for arc-seconds). (dx, dy, dz): geocentric translation source -> WGS84.
class Frame {
 public:
  Frame(const std::string& kind, double a, double f, double dx, double dy, double dz, double unit, double k0,
        double lon0, double lat0, double fe, double fn, double stdlat1, double stdlat2)
      : kind_(parse_kind(kind)), kind_name_(kind), a_(a), f_(f), dx_(dx), dy_(dy), dz_(dz), unit_(unit), k0_(k0),
        lon0_(lon0), lat0_(lat0), fe_(fe), fn_(fn), stdlat1_(stdlat1), stdlat2_(stdlat2),
        src_(a, f), wgs_(kWgs84A, kWgs84F) {
    if (!(unit > 0)) throw std::invalid_argument("Frame: unit must be > 0, got " + std::to_string(unit));
    // A zero translation is the identity on lon/lat (NAD83 taken as WGS84, as PROJ does), not an
    // ECEF round trip between two ellipsoids.
    shift_ = dx != 0 || dy != 0 || dz != 0;
    if (kind_ == Kind::TM) {
      tm_ = std::make_unique<KruegerTM>(a, f, k0);
      const GeographicLib::TransverseMercator ref(a, f, k0);
      double x0;
      if (lat0 != 0) ref.Forward(lon0, lat0, lon0, x0, y0_);
    } else if (kind_ == Kind::LCC) {
      lcc_ = std::make_unique<FastLCC>(a, f, stdlat1, stdlat2, k0);
      const auto ref = (std::isnan(stdlat2) || stdlat2 == stdlat1)
                           ? GeographicLib::LambertConformalConic(a, f, stdlat1, k0)
                           : GeographicLib::LambertConformalConic(a, f, stdlat1, stdlat2, k0);
      ref.Forward(lon0, lat0, lon0, x0_, y0_);
    }
  }

  bool shifts() const { return shift_; }

  // WGS84 lon/lat degrees -> lon/lat degrees on the source datum (the exact 3-parameter shift).
  void unshift(double lon, double lat, double& slon, double& slat) const {
    if (!shift_) {
      slon = lon;
      slat = lat;
      return;
    }
    double X, Y, Z, h;
    wgs_.Forward(lat, lon, 0.0, X, Y, Z);
    src_.Reverse(X - dx_, Y - dy_, Z - dz_, slat, slon, h);
  }

  // WGS84 lon/lat degrees -> source ground units.
  void from_wgs84(double lon, double lat, double& x, double& y) const {
    unshift(lon, lat, lon, lat);
    project(lon, lat, x, y);
  }

  // Source-datum lon/lat degrees -> source ground units (the projection alone).
  void project(double lon, double lat, double& x, double& y) const {
    switch (kind_) {
      case Kind::Geographic:
        x = lon * unit_;
        y = lat * unit_;
        return;
      case Kind::TM:
        tm_->Forward(lon0_, lat, lon, x, y);
        x = (x + fe_) * unit_;
        y = (y - y0_ + fn_) * unit_;
        return;
      case Kind::LCC:
        lcc_->Forward(lon0_, lat, lon, x, y);
        x = (x - x0_ + fe_) * unit_;
        y = (y - y0_ + fn_) * unit_;
        return;
      case Kind::WebMercator:
        x = a_ * lon * kDeg * unit_;
        y = a_ * std::log(std::tan(kPi / 4 + lat * kDeg / 2)) * unit_;
        return;
    }
  }

  // Source ground units -> WGS84 lon/lat degrees.
  void to_wgs84(double x, double y, double& lon, double& lat) const {
    x /= unit_;
    y /= unit_;
    switch (kind_) {
      case Kind::Geographic:
        lon = x;
        lat = y;
        break;
      case Kind::TM:
        tm_->Reverse(lon0_, x - fe_, y - fn_ + y0_, lat, lon);
        break;
      case Kind::LCC:
        lcc_->Reverse(lon0_, x - fe_ + x0_, y - fn_ + y0_, lat, lon);
        break;
      case Kind::WebMercator:
        lon = x / a_ / kDeg;
        lat = std::atan(std::sinh(y / a_)) / kDeg;
        break;
    }
    if (shift_) {
      double X, Y, Z, h;
      src_.Forward(lat, lon, 0.0, X, Y, Z);
      wgs_.Reverse(X + dx_, Y + dy_, Z + dz_, lat, lon, h);
    }
  }

  std::pair<OutArray, OutArray> from_wgs84_v(InArray lon, InArray lat) const {
    return map_points("Frame.from_wgs84", lon, lat,
                      [this](double lo, double la, double& x, double& y) { from_wgs84(lo, la, x, y); });
  }

  std::pair<OutArray, OutArray> to_wgs84_v(InArray x, InArray y) const {
    return map_points("Frame.to_wgs84", x, y,
                      [this](double xi, double yi, double& lon, double& lat) { to_wgs84(xi, yi, lon, lat); });
  }

  std::string repr() const {
    return "Frame(kind='" + kind_name_ + "', a=" + std::to_string(a_) + ", f=" + std::to_string(f_) +
           ", towgs84=(" + std::to_string(dx_) + ", " + std::to_string(dy_) + ", " + std::to_string(dz_) +
           "), unit=" + std::to_string(unit_) + ")";
  }

 private:
  Kind kind_;
  std::string kind_name_;
  double a_, f_, dx_, dy_, dz_, unit_, k0_, lon0_, lat0_, fe_, fn_, stdlat1_, stdlat2_;
  double x0_ = 0, y0_ = 0;
  bool shift_ = false;
  GeographicLib::Geocentric src_, wgs_;
  std::unique_ptr<KruegerTM> tm_;
  std::unique_ptr<FastLCC> lcc_;
};

namespace {

// A north-up grid in its geotransform (area convention) with GDAL's bilinear kernel.
struct Sampler {
  const float* z;
  long rows, cols;
  double gt0, gt1, gt3, gt5;

  // Height at source coordinates (x, y), NaN for void or outside.
  double operator()(double x, double y) const {
    const double px = (x - gt0) / gt1, py = (y - gt3) / gt5;
    if (!(px >= 0 && py >= 0 && px < cols && py < rows)) return kNaN;  // also rejects NaN
    // GDAL's warper skips a destination pixel whose *containing* source pixel is invalid before it
    // looks at the kernel, so a void pixel's whole area stays void (and data never bleeds half a
    // pixel into a void collar).
    if (std::isnan(z[static_cast<long>(py) * cols + static_cast<long>(px)])) return kNaN;
    const double sx = px - 0.5, sy = py - 0.5;
    const long ix = static_cast<long>(std::floor(sx)), iy = static_cast<long>(std::floor(sy));
    const double rx = 1.0 - (sx - ix), ry = 1.0 - (sy - iy);  // weight of the left / upper neighbour
    double acc = 0, wsum = 0;
    const long xs[2] = {ix, ix + 1};
    const long ys[2] = {iy, iy + 1};
    const double wx[2] = {rx, 1.0 - rx};
    const double wy[2] = {ry, 1.0 - ry};
    for (int j = 0; j < 2; ++j) {
      if (ys[j] < 0 || ys[j] >= rows) continue;
      for (int i = 0; i < 2; ++i) {
        if (xs[i] < 0 || xs[i] >= cols) continue;
        const float v = z[ys[j] * cols + xs[i]];
        if (std::isnan(v)) continue;
        const double w = wx[i] * wy[j];
        acc += w * v;
        wsum += w;
      }
    }
    if (wsum < 1e-4) return kNaN;  // GDAL's threshold for "no valid neighbour"
    if (wsum < 0.99999 || wsum > 1.00001) acc /= wsum;
    return acc;
  }
};

Sampler make_sampler(const Elevation& elev, const std::array<double, 6>& gt) {
  if (gt[2] != 0 || gt[4] != 0)
    throw std::invalid_argument("rotated geotransform not supported (gt[2]=" + std::to_string(gt[2]) +
                                ", gt[4]=" + std::to_string(gt[4]) + ")");
  if (gt[1] == 0 || gt[5] == 0) throw std::invalid_argument("geotransform has a zero pixel size");
  return Sampler{elev.data(), static_cast<long>(elev.shape(0)), static_cast<long>(elev.shape(1)),
                 gt[0], gt[1], gt[3], gt[5]};
}

OutFloat sample_bilinear(Elevation elev, std::array<double, 6> gt, InArray x, InArray y) {
  check_same_length(x.shape(0), y.shape(0), "sample_bilinear");
  const Sampler s = make_sampler(elev, gt);
  const size_t n = x.shape(0);
  float* out = new float[n > 0 ? n : 1];
  nb::capsule owner(out, [](void* p) noexcept { delete[] static_cast<float*>(p); });
  const double *xi = x.data(), *yi = y.data();
  {
    nb::gil_scoped_release release;
    parallel_for(n, [&](size_t b, size_t e) {
      for (size_t i = b; i < e; ++i) out[i] = static_cast<float>(s(xi[i], yi[i]));
    });
  }
  return OutFloat(out, {n}, owner);
}

// The datum shift as a smooth field over a lon/lat box: exact at the nodes of a lattice no coarser
// than kShiftStep degrees, bilinear between them. A constant ECEF translation of |d| metres moves
// points by a field whose second derivative is at most about |d| per radian^2, so the
// interpolation error is below |d| * (step in radians)^2 / 8: 240 m * (0.05 deg)^2 / 8 = 2e-5 m.
// It replaces an exact geocentric reverse (the costliest step of the chain) per pixel.
class ShiftField {
 public:
  static constexpr double kShiftStep = 0.05;  // degrees

  static long count(double span) { return std::max<long>(2, static_cast<long>(std::ceil(span / kShiftStep)) + 1); }
  static size_t nodes(double lon_w, double lon_e, double lat_s, double lat_n) {
    return static_cast<size_t>(count(lon_e - lon_w)) * static_cast<size_t>(count(lat_n - lat_s));
  }

  ShiftField(const Frame& frame, double lon_w, double lon_e, double lat_s, double lat_n)
      : lon_w_(lon_w), lat_s_(lat_s) {
    nx_ = count(lon_e - lon_w);
    ny_ = count(lat_n - lat_s);
    dx_ = (lon_e - lon_w) / (nx_ - 1);
    dy_ = (lat_n - lat_s) / (ny_ - 1);
    dlon_.resize(nx_ * ny_);
    dlat_.resize(nx_ * ny_);
    for (long r = 0; r < ny_; ++r)
      for (long c = 0; c < nx_; ++c) {
        const double lon = lon_w + c * dx_, lat = lat_s + r * dy_;
        double slon, slat;
        frame.unshift(lon, lat, slon, slat);
        dlon_[r * nx_ + c] = std::remainder(slon - lon, 360.0);
        dlat_[r * nx_ + c] = slat - lat;
      }
  }

  // Row position for a latitude: lattice row and weight, computed once per image row.
  void row(double lat, long& r, double& wy) const { cell(lat - lat_s_, dy_, ny_, r, wy); }
  void col(double lon, long& c, double& wx) const { cell(lon - lon_w_, dx_, nx_, c, wx); }

  void at(long r, double wy, long c, double wx, double& dlon, double& dlat) const {
    const long i = r * nx_ + c;
    dlon = lerp2(dlon_, i, wx, wy);
    dlat = lerp2(dlat_, i, wx, wy);
  }

 private:
  static void cell(double off, double step, long n, long& k, double& w) {
    double u = step > 0 ? off / step : 0.0;
    u = std::min(std::max(u, 0.0), static_cast<double>(n - 1));
    k = std::min(static_cast<long>(u), n - 2);
    w = u - k;
  }
  double lerp2(const std::vector<double>& v, long i, double wx, double wy) const {
    const double top = v[i] + wx * (v[i + 1] - v[i]);
    const double bot = v[i + nx_] + wx * (v[i + nx_ + 1] - v[i + nx_]);
    return top + wy * (bot - top);
  }

  double lon_w_, lat_s_, dx_ = 0, dy_ = 0;
  long nx_ = 2, ny_ = 2;
  std::vector<double> dlon_, dlat_;
};

// GDAL's approximate-transformer idea for one image: the exact WGS84 -> source transform on a
// lattice of nodes every `step` pixels (the first and last pixel centres are nodes), source
// coordinates bilinear in between. Checked before use: at the centre of every lattice cell the
// interpolation must land within `max_error` source pixels of the exact transform (GDAL allows
// 0.125); otherwise (or where any node is not finite) it refuses and the caller warps exactly.
class Lattice {
 public:
  // lons / lats: the pixel centres' longitudes (width) and latitudes (height), degrees.
  bool build(const Frame& frame, const std::vector<double>& lons, const std::vector<double>& lats, size_t step,
             double px_x, double px_y, double max_error) {
    const size_t w = lons.size(), h = lats.size();
    if (step == 0 || w < 2 || h < 2) return false;
    nx_ = std::max<size_t>(2, (w - 1 + step - 1) / step + 1);
    ny_ = std::max<size_t>(2, (h - 1 + step - 1) / step + 1);
    // Node c sits at pixel-centre index c * (w - 1) / (nx - 1) (fractional): its lon is linear in
    // Mercator x, i.e. in the index; its lat comes from the Mercator y of that index.
    auto at_index = [](const std::vector<double>& v, double t) {
      const size_t k = std::min(static_cast<size_t>(t), v.size() - 2);
      return v[k] + (t - k) * (v[k + 1] - v[k]);
    };
    sx_.resize(nx_ * ny_);
    sy_.resize(nx_ * ny_);
    fx_ = (nx_ - 1) / static_cast<double>(w - 1);
    fy_ = (ny_ - 1) / static_cast<double>(h - 1);
    std::vector<double> nlon(2 * nx_ - 1), nlat(2 * ny_ - 1);  // nodes and cell centres
    for (size_t c = 0; c < nlon.size(); ++c) nlon[c] = at_index(lons, 0.5 * c / fx_);
    for (size_t r = 0; r < nlat.size(); ++r) nlat[r] = mercator_lat(lats, 0.5 * r / fy_);
    for (size_t r = 0; r < ny_; ++r)
      for (size_t c = 0; c < nx_; ++c) {
        double x, y;
        frame.from_wgs84(nlon[2 * c], nlat[2 * r], x, y);
        if (!std::isfinite(x) || !std::isfinite(y)) return false;
        sx_[r * nx_ + c] = x;
        sy_[r * nx_ + c] = y;
      }
    for (size_t r = 0; r + 1 < ny_; ++r)
      for (size_t c = 0; c + 1 < nx_; ++c) {
        double x, y;
        frame.from_wgs84(nlon[2 * c + 1], nlat[2 * r + 1], x, y);
        const size_t i = r * nx_ + c;
        const double ix = 0.25 * (sx_[i] + sx_[i + 1] + sx_[i + nx_] + sx_[i + nx_ + 1]);
        const double iy = 0.25 * (sy_[i] + sy_[i + 1] + sy_[i + nx_] + sy_[i + nx_ + 1]);
        if (!(std::abs(ix - x) <= max_error * px_x && std::abs(iy - y) <= max_error * px_y)) return false;
      }
    return true;
  }

  // Lattice row and weight for image row i (likewise columns).
  void row(size_t i, size_t& r, double& w) const { cell(i * fy_, ny_, r, w); }
  void col(size_t j, size_t& c, double& w) const { cell(j * fx_, nx_, c, w); }

  void at(size_t r, double wy, size_t c, double wx, double& x, double& y) const {
    const size_t i = r * nx_ + c;
    x = lerp2(sx_, i, wx, wy);
    y = lerp2(sy_, i, wx, wy);
  }

 private:
  // Latitude of fractional row index t: Mercator y is linear in the index, latitude is not.
  static double mercator_lat(const std::vector<double>& lats, double t) {
    const size_t k = std::min(static_cast<size_t>(t), lats.size() - 2);
    const double y0 = std::asinh(std::tan(lats[k] * kDeg)), y1 = std::asinh(std::tan(lats[k + 1] * kDeg));
    return std::atan(std::sinh(y0 + (t - k) * (y1 - y0))) / kDeg;
  }
  static void cell(double t, size_t n, size_t& k, double& w) {
    k = std::min(static_cast<size_t>(t), n - 2);
    w = t - k;
  }
  double lerp2(const std::vector<double>& v, size_t i, double wx, double wy) const {
    const double top = v[i] + wx * (v[i + 1] - v[i]);
    const double bot = v[i + nx_] + wx * (v[i + nx_ + 1] - v[i + nx_]);
    return top + wy * (bot - top);
  }

  size_t nx_ = 0, ny_ = 0;
  double fx_ = 0, fy_ = 0;
  std::vector<double> sx_, sy_;
};

// Fills a (height, width) float32 image whose pixel (i, j) has its centre at Web Mercator
// (mx0 + (j + 0.5) res, my0 - (i + 0.5) res) metres: each sampled from the grid through frame.
// exact_shift=false (the default) interpolates the datum shift from a ShiftField (error < 2e-5 m);
// true runs the exact geocentric shift per pixel. approx_step > 0 first tries a Lattice of exact
// transforms every approx_step pixels checked to max_error source pixels (the per-pixel path when
// the check fails). Returns the image and whether the lattice was used.
std::pair<OutImage, bool> warp_mercator_impl(const Frame& frame, Elevation elev, std::array<double, 6> gt,
                                             double mx0, double my0, double res, size_t width, size_t height,
                                             bool exact_shift, size_t approx_step, double max_error) {
  const Sampler s = make_sampler(elev, gt);
  const size_t n = width * height;
  float* out = new float[n > 0 ? n : 1];
  nb::capsule owner(out, [](void* p) noexcept { delete[] static_cast<float*>(p); });
  bool used = false;
  {
    nb::gil_scoped_release release;
    std::vector<double> lons(width), lats(height);
    for (size_t j = 0; j < width; ++j) lons[j] = (mx0 + (j + 0.5) * res) / kWgs84A / kDeg;
    for (size_t i = 0; i < height; ++i) lats[i] = std::atan(std::sinh((my0 - (i + 0.5) * res) / kWgs84A)) / kDeg;
    Lattice lattice;
    used = approx_step > 0 && lattice.build(frame, lons, lats, approx_step, std::abs(gt[1]), std::abs(gt[5]),
                                            max_error);
    std::unique_ptr<ShiftField> field;
    if (!used && frame.shifts() && !exact_shift && width > 0 && height > 0 &&
        ShiftField::nodes(lons.front(), lons.back(), lats.back(), lats.front()) * 4 <= n)
      // (a lattice with more than a quarter as many nodes as pixels saves nothing: low zooms
      // shift each pixel exactly)
      field = std::make_unique<ShiftField>(frame, lons.front(), lons.back(), lats.back(), lats.front());
    std::vector<long> cols(width);
    std::vector<double> wxs(width);
    std::vector<size_t> lcols(used ? width : 0);
    if (field)
      for (size_t j = 0; j < width; ++j) field->col(lons[j], cols[j], wxs[j]);
    if (used)
      for (size_t j = 0; j < width; ++j) lattice.col(j, lcols[j], wxs[j]);
    parallel_for(
        height,
        [&](size_t b, size_t e) {
          for (size_t i = b; i < e; ++i) {
            const double lat = lats[i];
            if (used) {
              size_t r;
              double wy;
              lattice.row(i, r, wy);
              for (size_t j = 0; j < width; ++j) {
                double x, y;
                lattice.at(r, wy, lcols[j], wxs[j], x, y);
                out[i * width + j] = static_cast<float>(s(x, y));
              }
              continue;
            }
            long r = 0;
            double wy = 0;
            if (field) field->row(lat, r, wy);
            for (size_t j = 0; j < width; ++j) {
              double x, y;
              if (field) {
                double dlon, dlat;
                field->at(r, wy, cols[j], wxs[j], dlon, dlat);
                frame.project(lons[j] + dlon, lat + dlat, x, y);
              } else {
                frame.from_wgs84(lons[j], lat, x, y);
              }
              out[i * width + j] = static_cast<float>(s(x, y));
            }
          }
        },
        16);
  }
  return {OutImage(out, {height, width}, owner), used};
}

OutImage warp_mercator(const Frame& frame, Elevation elev, std::array<double, 6> gt, double mx0, double my0,
                       double res, size_t width, size_t height, bool exact_shift, size_t approx_step,
                       double max_error) {
  return warp_mercator_impl(frame, elev, gt, mx0, my0, res, width, height, exact_shift, approx_step, max_error)
      .first;
}

}  // namespace

void register_warp(nb::module_& m) {
  register_shade(m);  // shade.hpp: colour tiles (ingest.colour), compiled here
  nb::class_<Frame>(m, "Frame",
                    "A source CRS as numbers: kind ('geographic', 'tm', 'lcc', 'webmercator'), ellipsoid (a, f),\n"
                    "geocentric shift (dx, dy, dz) metres source -> WGS84, unit = ground units per metre\n"
                    "(projected) or per degree (geographic), and the projection constants (degrees, metres).")
      .def(nb::init<const std::string&, double, double, double, double, double, double, double, double, double,
                    double, double, double, double>(),
           "kind"_a, "a"_a, "f"_a, "dx"_a = 0.0, "dy"_a = 0.0, "dz"_a = 0.0, "unit"_a = 1.0, "k0"_a = 1.0,
           "lon0"_a = 0.0, "lat0"_a = 0.0, "false_easting"_a = 0.0, "false_northing"_a = 0.0,
           "stdlat1"_a = kNaN, "stdlat2"_a = kNaN)
      .def("from_wgs84", &Frame::from_wgs84_v, "lon"_a, "lat"_a,
           "WGS84 lon/lat degrees -> source ground units (x, y), datum shift included.")
      .def("to_wgs84", &Frame::to_wgs84_v, "x"_a, "y"_a,
           "Source ground units -> WGS84 lon/lat degrees, datum shift included.")
      .def("__repr__", &Frame::repr);
  m.def("sample_bilinear", &sample_bilinear, "elevation"_a, "geotransform"_a, "x"_a, "y"_a,
        "Bilinear heights (float32, NaN void) at source coordinates, GDAL's warper kernel and edge rules.");
  m.def("warp_mercator", &warp_mercator, "frame"_a, "elevation"_a, "geotransform"_a, "mx0"_a, "my0"_a, "res"_a,
        "width"_a, "height"_a, "exact_shift"_a = false, "approx_step"_a = 0, "max_error"_a = 0.002,
        "Sample the grid at the pixel centres of a north-up Web Mercator image whose north-west corner is\n"
        "(mx0, my0) metres with res metres per pixel: float32 (height, width), NaN void. The datum shift is\n"
        "interpolated from an exact lattice every 0.05 degrees (< 2e-5 m); exact_shift=True computes it per pixel.\n"
        "approx_step > 0: GDAL's approximate transformer -- the exact transform every approx_step pixels, bilinear\n"
        "between, used only if it is within max_error source pixels of exact at every lattice cell centre.");
  m.def("warp_mercator_lattice", &warp_mercator_impl, "frame"_a, "elevation"_a, "geotransform"_a, "mx0"_a,
        "my0"_a, "res"_a, "width"_a, "height"_a, "exact_shift"_a = false, "approx_step"_a = 16,
        "max_error"_a = 0.002,
        "warp_mercator, returning (image, lattice_used): whether the approximate lattice passed its check.");
}

}  // namespace geo
