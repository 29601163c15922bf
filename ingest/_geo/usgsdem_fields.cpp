// USGS DEM elevation kernel: parse the I6 elevation slots of every profile and place them in the
// north-up output grid, on several threads. The Python reader (ingest/usgsdem.py) finds the
// profiles and their geometry; this does the per-post work that numpy cannot do in one pass.
//
// Blocks are 1024-byte records of 170 six-byte slots; a profile whose first block is k has its
// posts in flat slots k*170 + 24 + e (e = 0 .. m-1), south to north. Semantics match
// ingest._usgsdem_fields.parse_slots_numpy: blanks ignored anywhere (Fortran BN), a sign only
// before the digits; -32767 is void (NaN).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include "common.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <thread>
#include <vector>

namespace nb = nanobind;
using namespace nb::literals;

namespace {

using Blocks = nb::ndarray<const uint8_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using I64 = nb::ndarray<const int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using F64 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Out = nb::ndarray<float, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

constexpr int64_t kSlots = 170, kHeaderSlots = 24, kBlock = 1024;
constexpr int32_t kInvalid = std::numeric_limits<int32_t>::min();
constexpr int32_t kBlank = kInvalid + 1;
constexpr int32_t kVoid = -32767;

inline int32_t parse6(const uint8_t* p) {
  int32_t acc = 0;
  bool digit = false, sign = false, neg = false;
  for (int j = 0; j < 6; ++j) {
    const uint8_t c = p[j];
    if (c >= '0' && c <= '9') {
      acc = acc * 10 + (c - '0');
      digit = true;
    } else if (c == ' ') {
    } else if ((c == '-' || c == '+') && !digit && !sign) {
      sign = true;
      neg = c == '-';
    } else {
      return kInvalid;
    }
  }
  if (!digit) return kBlank;
  return neg ? -acc : acc;
}

// The module's thread setting (set_threads / HEIGHTCAST_GEO_THREADS), capped by the work.
size_t threads_for(size_t work) { return std::max<size_t>(1, std::min(geo::thread_count(), work)); }

// Writes every cell of out (NaN outside the profiles). Returns the flat slot index of the first
// unparsable elevation, or -1.
int64_t usgsdem_fill(Blocks blocks, I64 starts, I64 counts, I64 tops, F64 zoff, double zres, Out out) {
  const int64_t nprof = static_cast<int64_t>(starts.shape(0));
  if (counts.shape(0) != starts.shape(0) || tops.shape(0) != starts.shape(0) || zoff.shape(0) != starts.shape(0))
    throw nb::value_error("usgsdem_fill: starts, counts, tops and zoff must have the same length");
  if (blocks.shape(1) != kBlock) throw nb::value_error("usgsdem_fill: blocks must be (n, 1024) uint8");
  const int64_t nslots = static_cast<int64_t>(blocks.shape(0)) * kSlots;
  const int64_t rows = static_cast<int64_t>(out.shape(0)), cols = static_cast<int64_t>(out.shape(1));
  const uint8_t* base = blocks.data();
  const int64_t* st = starts.data();
  const int64_t* ct = counts.data();
  const int64_t* tp = tops.data();
  const double* zo = zoff.data();
  float* dst = out.data();
  // Bounds are checked here once, so a bad caller cannot make the threads read out of range.
  for (int64_t p = 0; p < nprof; ++p) {
    if (ct[p] < 0 || st[p] < 0 || st[p] * kSlots + kHeaderSlots + ct[p] > nslots)
      throw nb::value_error("usgsdem_fill: a profile runs past the blocks");
  }
  std::atomic<int64_t> first_bad{std::numeric_limits<int64_t>::max()};
  // Posts of one profile go down a column of the row-major output (a stride of cols floats).
  // Walking 16 neighbouring profiles together, 512 posts at a time, fills whole cache lines and
  // keeps the pages touched few enough for the TLB: several times faster than profile by profile.
  constexpr int64_t kGroup = 16, kChunk = 512;
  auto body = [&](int64_t p0, int64_t p1) {
    int64_t bad = std::numeric_limits<int64_t>::max();
    p1 = std::min(p1, cols);
    for (int64_t g = p0; g < p1; g += kGroup) {
      const int64_t g1 = std::min(p1, g + kGroup);
      int64_t longest = 0;
      for (int64_t p = g; p < g1; ++p) longest = std::max(longest, ct[p]);
      bool stop[kGroup] = {};
      // rows outside each profile's posts (the void collar): NaN, so out needs no prior fill
      for (int64_t p = g; p < g1; ++p) {
        const int64_t lo = std::max<int64_t>(0, tp[p] - ct[p] + 1), hi = std::min(rows - 1, tp[p]);
        for (int64_t r = 0; r < rows; ++r) {
          if (r >= lo && r <= hi) {
            r = hi;
            continue;
          }
          dst[r * cols + p] = std::numeric_limits<float>::quiet_NaN();
        }
      }
      for (int64_t c = 0; c < longest; c += kChunk) {
        for (int64_t p = g; p < g1; ++p) {
          if (stop[p - g]) continue;
          const int64_t s0 = st[p] * kSlots + kHeaderSlots, m = std::min(ct[p], c + kChunk), top = tp[p];
          const double off = zo[p];
          for (int64_t e = c; e < m; ++e) {
            const int64_t s = s0 + e;
            const int32_t raw = parse6(base + (s / kSlots) * kBlock + (s % kSlots) * 6);
            if (raw <= kBlank) {
              bad = std::min(bad, s);
              stop[p - g] = true;
              break;
            }
            const int64_t r = top - e;
            if (r < 0 || r >= rows) continue;
            dst[r * cols + p] = raw == kVoid ? std::numeric_limits<float>::quiet_NaN()
                                             : static_cast<float>(static_cast<double>(raw) * zres + off);
          }
        }
      }
    }
    int64_t cur = first_bad.load();
    while (bad < cur && !first_bad.compare_exchange_weak(cur, bad)) {
    }
  };
  {
    nb::gil_scoped_release release;
    const size_t nt = threads_for(static_cast<size_t>(std::max<int64_t>(1, nprof / 64)));
    if (nt <= 1) {
      body(0, nprof);
    } else {
      std::vector<std::thread> pool;
      const int64_t chunk = (nprof + static_cast<int64_t>(nt) - 1) / static_cast<int64_t>(nt);
      for (size_t t = 0; t < nt; ++t) {
        const int64_t b = static_cast<int64_t>(t) * chunk, e = std::min(nprof, b + chunk);
        if (b < e) pool.emplace_back(body, b, e);
      }
      for (auto& th : pool) th.join();
    }
  }
  const int64_t bad = first_bad.load();
  return bad == std::numeric_limits<int64_t>::max() ? -1 : bad;
}

}  // namespace

void register_usgsdem(nb::module_& m) {
  m.def("usgsdem_fill", &usgsdem_fill, "blocks"_a, "starts"_a, "counts"_a, "tops"_a, "zoff"_a, "zres"_a, "out"_a,
        "USGS DEM posts -> out (float32 rows x cols, north-up): profile p's posts are the I6 slots\n"
        "starts[p]*170 + 24 + e of the (n, 1024) uint8 blocks, south to north from row tops[p];\n"
        "value = raw * zres + zoff[p], -32767 -> NaN, NaN outside the profiles (every cell is written).\n"
        "Returns the first bad flat slot index or -1.");
}
