// A 2-D convolution for inference on the CPU, straight through oneDNN (the library libtorch's
// own CPU convolutions call), with its ReLU and residual add fused in. Internal to jobs/.
// Without torch: it reads and writes plain float arrays, NHWC.
//
// Why not at::mkldnn_convolution: through it every call builds oneDNN's descriptors and
// memory objects anew and reorders the weights, which at the batch sizes of a closed-loop
// evaluation (often one or two samples) costs as much as the arithmetic. Here the primitive
// and the reordered weights are built once per input shape and kept.
#pragma once

#include <memory>

namespace vabs::jobs {

class DnnlConv {
 public:
  struct Shape {
    int out = 0, in = 0, kernel_h = 0, kernel_w = 0;
    int stride_h = 1, stride_w = 1, pad_h = 0, pad_w = 0;
  };
  // What follows the convolution (and its bias) inside the same pass over the output.
  enum class After {
    kNothing,
    kRelu,     // y = max(0, conv(x))
    kAddRelu,  // y = max(0, conv(x) + y), y holding the residual when Run is called
  };

  // `weight` [out, in, kernel_h, kernel_w] contiguous; `bias` [out] or null. Both copied.
  DnnlConv(const Shape& shape, const float* weight, const float* bias, After after);
  ~DnnlConv();
  DnnlConv(const DnnlConv&) = delete;
  DnnlConv& operator=(const DnnlConv&) = delete;

  int OutHeight(int height) const;
  int OutWidth(int width) const;

  // x: [n, height, width, in] → y: [n, OutHeight, OutWidth, out], both NHWC and dense. Each
  // sample's result is the same whatever n. Safe to call from several threads at once.
  void Run(const float* x, int n, int height, int width, float* y) const;

 private:
  struct Impl;
  Shape shape_;
  After after_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace vabs::jobs
