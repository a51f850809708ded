// The ResNet basic block of the policy's and the perception's backbones. Internal to jobs/.
#pragma once

#include <torch/torch.h>

namespace vabs::jobs {

// Two 3×3 convs with BatchNorm and a ReLU after each (the second after the skip is added), and
// a 1×1 projection with BatchNorm on the skip when the shape changes (stride ≠ 1 or in ≠ out).
// Its parameters are registered as conv1, bn1, conv2, bn2 and down, in that order: the names
// and the order are those of every model file written, and initialisation draws in it.
class BasicBlockImpl : public torch::nn::Module {
 public:
  BasicBlockImpl(int in, int out, int stride);
  // [B, in, H, W] → [B, out, H / stride, W / stride]
  torch::Tensor forward(torch::Tensor x);

 private:
  torch::nn::Conv2d conv1_;
  torch::nn::BatchNorm2d bn1_;
  torch::nn::Conv2d conv2_;
  torch::nn::BatchNorm2d bn2_;
  torch::nn::Sequential down_{nullptr};
};
TORCH_MODULE(BasicBlock);

}  // namespace vabs::jobs
