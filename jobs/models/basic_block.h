// The ResNet basic block of the policy's and the perception's backbones. Internal to jobs/.
// Defined here, inline, for the two model files that already include torch (a translation unit
// of its own would cost another torch compile).
#pragma once

#include <torch/torch.h>

namespace vabs::jobs {

// Two 3×3 convs with BatchNorm and a ReLU after each (the second after the skip is added), and
// a 1×1 projection with BatchNorm on the skip when the shape changes (stride ≠ 1 or in ≠ out).
// Its parameters are registered as conv1, bn1, conv2, bn2 and down, in that order: the names
// and the order are those of every model file written, and initialisation draws in it.
class BasicBlockImpl : public torch::nn::Module {
 public:
  BasicBlockImpl(int in, int out, int stride)
      : conv1_(torch::nn::Conv2dOptions(in, out, 3).stride(stride).padding(1).bias(false)),
        bn1_(out),
        conv2_(torch::nn::Conv2dOptions(out, out, 3).padding(1).bias(false)),
        bn2_(out) {
    register_module("conv1", conv1_);
    register_module("bn1", bn1_);
    register_module("conv2", conv2_);
    register_module("bn2", bn2_);
    if (stride != 1 || in != out) {
      down_ = register_module(
          "down", torch::nn::Sequential(
                      torch::nn::Conv2d(
                          torch::nn::Conv2dOptions(in, out, 1).stride(stride).bias(false)),
                      torch::nn::BatchNorm2d(out)));
    }
  }

  // [B, in, H, W] → [B, out, H / stride, W / stride]
  torch::Tensor forward(torch::Tensor x) {
    auto y = torch::relu(bn1_(conv1_(x)));
    y = bn2_(conv2_(y));
    return torch::relu(y + (down_ ? down_->forward(x) : x));
  }

 private:
  torch::nn::Conv2d conv1_;
  torch::nn::BatchNorm2d bn1_;
  torch::nn::Conv2d conv2_;
  torch::nn::BatchNorm2d bn2_;
  torch::nn::Sequential down_{nullptr};
};
TORCH_MODULE(BasicBlock);

}  // namespace vabs::jobs
