// A fully connected layer for inference whose result for a sample does not depend on the other
// samples of its batch, to the bit. Internal to jobs/ (no torch).
#pragma once

#include <cstdint>

namespace vabs::jobs {

// y[b][n] = bias[n] + Σ_k w[n][k] · x[b][k] for b < rows, n < out, k < in; row-major x [rows,
// in], w [out, in] (torch's Linear weight), y [rows, out]. Every (b, n) is summed in one fixed
// order: sixteen running partial sums over k ≡ 0..15 (mod 16), added pairwise, then the tail of k
// one by one, then the bias. A matrix product (OpenBLAS) instead packs the whole weight matrix
// on every call, whatever the batch (at batch 1 five times the cost of reading it once), and
// its summation order may change with the batch size.
void InvariantLinear(const float* x, int64_t rows, const float* w, const float* bias,
                     int64_t out, int64_t in, float* y);

}  // namespace vabs::jobs
