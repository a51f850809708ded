#include "jobs/models/invariant_linear.h"

#include <cstring>

namespace vabs::jobs {
namespace {

// Sixteen lanes whatever the instruction set: the compiler splits them into the registers it has,
// lane for lane the same arithmetic.
typedef float V16 __attribute__((vector_size(64)));
constexpr int kLanes = 16;

inline void Load(const float* p, V16* v) { std::memcpy(v, p, sizeof *v); }

// The sixteen partial sums added pairwise: (0+8, 1+9, …), then (0+4, …), (0+2, …), 0+1.
inline float Reduce(const V16& v) {
  float a[kLanes];
  std::memcpy(a, &v, sizeof a);
  for (int width = kLanes / 2; width >= 1; width /= 2) {
    for (int i = 0; i < width; ++i) a[i] += a[i + width];
  }
  return a[0];
}

// NB weight rows against BB samples: NB × BB running sums, each over the whole of k.
template <int NB, int BB>
void Block(const float* x, const float* w, const float* bias, int64_t out, int64_t in, float* y) {
  const int64_t full = in - in % kLanes;
  V16 acc[NB][BB] = {};
  for (int64_t k = 0; k < full; k += kLanes) {
    V16 wv[NB], xv[BB];
#pragma GCC unroll 4
    for (int i = 0; i < NB; ++i) Load(w + i * in + k, &wv[i]);
#pragma GCC unroll 4
    for (int j = 0; j < BB; ++j) Load(x + j * in + k, &xv[j]);
#pragma GCC unroll 4
    for (int i = 0; i < NB; ++i) {
#pragma GCC unroll 4
      for (int j = 0; j < BB; ++j) acc[i][j] += wv[i] * xv[j];
    }
  }
  for (int i = 0; i < NB; ++i) {
    for (int j = 0; j < BB; ++j) {
      float s = Reduce(acc[i][j]);
      for (int64_t k = full; k < in; ++k) s += w[i * in + k] * x[j * in + k];
      y[j * out + i] = s + bias[i];
    }
  }
}

template <int NB>
void Rows(const float* x, int64_t rows, const float* w, const float* bias, int64_t out,
          int64_t in, float* y) {
  int64_t b = 0;
  for (; b + 4 <= rows; b += 4) Block<NB, 4>(x + b * in, w, bias, out, in, y + b * out);
  switch (rows - b) {
    case 3: Block<NB, 3>(x + b * in, w, bias, out, in, y + b * out); break;
    case 2: Block<NB, 2>(x + b * in, w, bias, out, in, y + b * out); break;
    case 1: Block<NB, 1>(x + b * in, w, bias, out, in, y + b * out); break;
    default: break;
  }
}

}  // namespace

// Built for three instruction sets, the best one chosen at load time; flatten inlines the
// blocks into each.
__attribute__((flatten, target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
void InvariantLinear(const float* x, int64_t rows, const float* w, const float* bias,
                     int64_t out, int64_t in, float* y) {
  // Four weight rows at a time stay in the first-level cache while every sample passes them.
  int64_t n = 0;
  for (; n + 4 <= out; n += 4) Rows<4>(x, rows, w + n * in, bias + n, out, in, y + n);
  for (; n < out; ++n) Rows<1>(x, rows, w + n * in, bias + n, out, in, y + n);
}

}  // namespace vabs::jobs
