// Colour tiles in one pass: Horn hillshade x hypsometric ramp -> RGBA, for ingest.colour.
//
// The same arithmetic as ingest.colour.hillshade + colour_tile (float32, the same order of
// operations, the same 8.8 fixed-point shading), fused so that a block's colour costs one pass
// over its heights instead of a dozen numpy temporaries. The numpy functions stay the reference:
// tests/python/test_colour.py holds this kernel to them (and them to gdaldem).
// Header-only, registered from warp.cpp's register_warp (one translation unit: no build change).
#pragma once
#include "common.hpp"

#include <cmath>
#include <cstdint>
#include <vector>


namespace geo {

namespace shade {

using Heights = nb::ndarray<const float, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using RowScale = nb::ndarray<const float, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Table = nb::ndarray<const uint8_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using OutRGBA = nb::ndarray<nb::numpy, uint8_t, nb::ndim<3>>;

// heights: (rows, cols) metres north-up, NaN void. dx: ground metres per pixel east-west, one per
// row; dy: north-south (scalar). table: (n, 4) RGBA ramp over [lo, hi] (nearest entry).
// sun: (east, north, up) unit vector; strength: hillshade weight (0 = ramp only, no shade computed).
// wrap: the padding continues from the opposite edge (tileable sets), else edge replication.
inline OutRGBA shaded_colour(Heights heights, RowScale dx, double dy, Table table, double lo, double hi, double strength,
                      float sun_e, float sun_n, float sun_u, bool shade, bool wrap) {
  const long rows = static_cast<long>(heights.shape(0)), cols = static_cast<long>(heights.shape(1));
  if (static_cast<long>(dx.shape(0)) != rows)
    throw std::invalid_argument("shaded_colour: dx has " + std::to_string(dx.shape(0)) + " values for " +
                                std::to_string(rows) + " rows");
  if (table.shape(1) != 4 || table.shape(0) < 2)
    throw std::invalid_argument("shaded_colour: table must be (n >= 2, 4) RGBA");
  const long lut = static_cast<long>(table.shape(0));
  const size_t n = static_cast<size_t>(rows) * cols;
  uint8_t* out = new uint8_t[n > 0 ? 4 * n : 4];
  nb::capsule owner(out, [](void* p) noexcept { delete[] static_cast<uint8_t*>(p); });
  const float* h = heights.data();
  const float* dxs = dx.data();
  const uint8_t* tab = table.data();
  {
    nb::gil_scoped_release release;
    // Voids take the mean valid height (for the slope only; they are painted transparent).
    double sum = 0;
    size_t valid = 0;
    for (size_t i = 0; i < n; ++i)
      if (!std::isnan(h[i])) {
        sum += h[i];
        ++valid;
      }
    const float fill = valid ? static_cast<float>(sum / valid) : 0.0f;
    // Constants rounded to float32 where numpy rounds them (ingest.colour._index, colour_tile).
    const double span = hi > lo ? hi - lo : 1.0;
    const float scale = static_cast<float>((lut - 1) / span), flo = static_cast<float>(lo);
    const float base = static_cast<float>(256.0 * (1.0 - strength) + 0.5), gain = static_cast<float>(256.0 * strength);
    const float ky = static_cast<float>(0.125 / dy);
    // The padded grid, as ingest.colour.hillshade builds it.
    const long pc = cols + 2;
    std::vector<float> p(shade && valid ? static_cast<size_t>(rows + 2) * pc : 0);
    if (!p.empty()) {
      for (long r = 0; r < rows; ++r)
        for (long c = 0; c < cols; ++c) {
          const float v = h[r * cols + c];
          p[(r + 1) * pc + c + 1] = std::isnan(v) ? fill : v;
        }
      for (long c = 1; c <= cols; ++c) {
        p[c] = p[(wrap ? rows : 1) * pc + c];
        p[(rows + 1) * pc + c] = p[(wrap ? 1 : rows) * pc + c];
      }
      for (long r = 0; r < rows + 2; ++r) {
        p[r * pc] = p[r * pc + (wrap ? cols : 1)];
        p[r * pc + cols + 1] = p[r * pc + (wrap ? 1 : cols)];
      }
    }
    for (long r = 0; r < rows; ++r) {
      const float kx = 0.125f / dxs[r];
      const float* up = p.empty() ? nullptr : &p[r * pc];
      const float* mid = up ? up + pc : nullptr;
      const float* dn = up ? mid + pc : nullptr;
      for (long c = 0; c < cols; ++c) {
        const float v = h[r * cols + c];
        uint8_t* o = out + 4 * (static_cast<size_t>(r) * cols + c);
        if (std::isnan(v)) {
          o[0] = o[1] = o[2] = o[3] = 0;
          continue;
        }
        float t = (v - flo) * scale + 0.5f;
        t = t < 0 ? 0 : (t > lut - 1 ? static_cast<float>(lut - 1) : t);
        const uint8_t* rgba = tab + 4 * static_cast<long>(t);
        if (!up) {
          o[0] = rgba[0], o[1] = rgba[1], o[2] = rgba[2], o[3] = rgba[3];
          continue;
        }
        // Horn: [1 2 1] across, central difference along (rows go south: north = up - down).
        const float vr = (up[c + 2] + dn[c + 2]) + 2 * mid[c + 2];
        const float vl = (up[c] + dn[c]) + 2 * mid[c];
        const float wu = (up[c] + up[c + 2]) + 2 * up[c + 1];
        const float wd = (dn[c] + dn[c + 2]) + 2 * dn[c + 1];
        const float gx = (vr - vl) * kx, gy = (wu - wd) * ky;
        float s = (gx * -sun_e - gy * sun_n + sun_u) / std::sqrt(gx * gx + gy * gy + 1.0f);
        s = s < 0 ? 0 : (s > 1 ? 1 : s);
        const uint32_t f = static_cast<uint16_t>(base + gain * s);
        for (int k = 0; k < 3; ++k) o[k] = static_cast<uint8_t>((rgba[k] * f + 128) >> 8);
        o[3] = rgba[3];
      }
    }
  }
  return OutRGBA(out, {static_cast<size_t>(rows), static_cast<size_t>(cols), size_t{4}}, owner);
}

}  // namespace shade

inline void register_shade(nb::module_& m) {
  using shade::shaded_colour;
  using namespace nanobind::literals;
  m.def("shaded_colour", &shaded_colour, "heights"_a, "dx"_a, "dy"_a, "table"_a, "lo"_a, "hi"_a, "strength"_a,
        "sun_e"_a, "sun_n"_a, "sun_u"_a, "shade"_a = true, "wrap"_a = false,
        "Ramp x Horn hillshade of north-up heights (metres, NaN void) -> uint8 (rows, cols, 4) RGBA, alpha 0 at\n"
        "voids: ingest.colour.colour_tile(h, ..., shade=hillshade(h, dx, dy)) fused in one pass.");
}

}  // namespace geo
