// The ResNet basic block (jobs/models/basic_block.h).
#include "jobs/models/basic_block.h"

namespace vabs::jobs {

namespace nn = torch::nn;

BasicBlockImpl::BasicBlockImpl(int in, int out, int stride)
    : conv1_(nn::Conv2dOptions(in, out, 3).stride(stride).padding(1).bias(false)),
      bn1_(out),
      conv2_(nn::Conv2dOptions(out, out, 3).padding(1).bias(false)),
      bn2_(out) {
  register_module("conv1", conv1_);
  register_module("bn1", bn1_);
  register_module("conv2", conv2_);
  register_module("bn2", bn2_);
  if (stride != 1 || in != out) {
    down_ = register_module(
        "down", nn::Sequential(nn::Conv2d(nn::Conv2dOptions(in, out, 1).stride(stride).bias(false)),
                               nn::BatchNorm2d(out)));
  }
}

torch::Tensor BasicBlockImpl::forward(torch::Tensor x) {
  auto y = torch::relu(bn1_(conv1_(x)));
  y = bn2_(conv2_(y));
  return torch::relu(y + (down_ ? down_->forward(x) : x));
}

}  // namespace vabs::jobs
