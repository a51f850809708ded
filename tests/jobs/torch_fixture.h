// Shared helpers of the jobs tests that use torch.
#pragma once

#include <torch/torch.h>

namespace vabs::jobs::testing {

// Gives every BatchNorm of `module` statistics and an affine map far from the identity, as
// after training, so that folding them into the convolutions (FoldForInference) is tested.
inline void RandomiseBatchNorms(torch::nn::Module& module) {
  torch::NoGradGuard no_grad;
  for (auto& m : module.modules(/*include_self=*/false)) {
    if (auto* bn = m->as<torch::nn::BatchNorm2d>()) {
      bn->running_mean.uniform_(-0.5, 0.5);
      bn->running_var.uniform_(0.5, 2.0);
      bn->weight.uniform_(0.5, 1.5);
      bn->bias.uniform_(-0.2, 0.2);
    }
  }
}

}  // namespace vabs::jobs::testing
