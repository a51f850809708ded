// The ResNet basic block of the policy's and the perception's backbones. Internal to jobs/.
// Defined here, inline, for the two model files that already include torch (a translation unit
// of its own would cost another torch compile).
#pragma once

#include <torch/torch.h>

#include <functional>
#include <vector>

namespace vabs::jobs {

// A convolution with the BatchNorm after it folded in, for inference. In eval mode a BatchNorm
// is an affine map per channel, so conv then BatchNorm is one convolution with W' = W·s and
// bias b' = β − μ·s (+ the conv's own bias · s), s = γ / √(σ² + ε): the same function up to
// rounding, and one pass over the activations instead of two. A copy of the weights as they
// are: a module trained afterwards is not seen.
class FoldedConv {
 public:
  FoldedConv() = default;
  FoldedConv(const torch::nn::Conv2dImpl& conv, const torch::nn::BatchNorm2dImpl* bn)
      : stride_(conv.options.stride()->begin(), conv.options.stride()->end()),
        padding_(c10::get<torch::ExpandingArray<2>>(conv.options.padding())->begin(),
                 c10::get<torch::ExpandingArray<2>>(conv.options.padding())->end()) {
    TORCH_CHECK(conv.options.groups() == 1 && (*conv.options.dilation())[0] == 1 &&
                    (*conv.options.dilation())[1] == 1,
                "FoldedConv: grouped or dilated convolution");
    torch::NoGradGuard no_grad;
    if (bn == nullptr) {
      weight_ = conv.weight.detach().clone();
      if (conv.bias.defined()) bias_ = conv.bias.detach().clone();
      return;
    }
    const auto scale = bn->weight / torch::sqrt(bn->running_var + bn->options.eps());  // [out]
    weight_ = (conv.weight * scale.view({-1, 1, 1, 1}))
                  .contiguous(conv.weight.suggest_memory_format());
    bias_ = bn->bias - bn->running_mean * scale;
    if (conv.bias.defined()) bias_ = bias_ + conv.bias * scale;
  }
  // On the CPU through oneDNN's convolution at every batch size (torch picks its own kernels
  // for small convolutions at batch 1, which round differently): a sample's result is the same
  // in any batch, alone included.
  torch::Tensor operator()(const torch::Tensor& x) const {
    if (x.is_cpu() && x.scalar_type() == torch::kFloat32) {
      return at::mkldnn_convolution(x, weight_, bias_, padding_, stride_, {1, 1}, 1);
    }
    return torch::conv2d(x, weight_, bias_, stride_, padding_);
  }
  bool defined() const { return weight_.defined(); }

 private:
  torch::Tensor weight_, bias_;
  std::vector<int64_t> stride_, padding_;
};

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

  // The block for inference (eval mode), its BatchNorms folded into the convolutions.
  std::function<torch::Tensor(const torch::Tensor&)> Folded() const {
    FoldedConv down;
    if (down_) {
      down = FoldedConv(*down_->ptr(0)->as<torch::nn::Conv2d>(),
                        down_->ptr(1)->as<torch::nn::BatchNorm2d>());
    }
    return [conv1 = FoldedConv(*conv1_, bn1_.get()), conv2 = FoldedConv(*conv2_, bn2_.get()),
            down](const torch::Tensor& x) {
      auto y = conv2(conv1(x).relu_());
      return y.add_(down.defined() ? down(x) : x).relu_();
    };
  }

 private:
  torch::nn::Conv2d conv1_;
  torch::nn::BatchNorm2d bn1_;
  torch::nn::Conv2d conv2_;
  torch::nn::BatchNorm2d bn2_;
  torch::nn::Sequential down_{nullptr};
};
TORCH_MODULE(BasicBlock);

// A Sequential for inference (eval mode): each BatchNorm that follows a convolution folded into
// it (FoldedConv), the BasicBlocks folded, every other module run as it is. Holds copies of
// the folded weights: a module trained afterwards is not seen.
class FoldedSequence {
 public:
  FoldedSequence() = default;
  explicit FoldedSequence(const torch::nn::Sequential& sequence) {
    const std::vector<torch::nn::AnyModule> modules(sequence->begin(), sequence->end());
    bool fresh = false;  // the last step's output is a tensor of its own (a ReLU may overwrite it)
    for (size_t i = 0; i < modules.size(); ++i) {
      const auto module = modules[i].ptr();
      if (const auto* conv = module->as<torch::nn::Conv2d>()) {
        const torch::nn::BatchNorm2dImpl* bn =
            i + 1 < modules.size() ? modules[i + 1].ptr()->as<torch::nn::BatchNorm2d>() : nullptr;
        if (bn != nullptr) ++i;
        steps_.push_back([f = FoldedConv(*conv, bn)](const torch::Tensor& x) { return f(x); });
        fresh = true;
      } else if (const auto* block = module->as<BasicBlock>()) {
        steps_.push_back(block->Folded());
        fresh = true;
      } else if (module->as<torch::nn::ReLU>() != nullptr) {
        if (fresh) {
          steps_.push_back([](const torch::Tensor& x) { return torch::Tensor(x).relu_(); });
        } else {
          steps_.push_back([](const torch::Tensor& x) { return torch::relu(x); });
        }
      } else {
        steps_.push_back([m = modules[i]](const torch::Tensor& x) mutable {
          return m.forward(x);
        });
        fresh = false;
      }
    }
  }
  torch::Tensor operator()(torch::Tensor x) const {
    for (const auto& step : steps_) x = step(x);
    return x;
  }

 private:
  std::vector<std::function<torch::Tensor(const torch::Tensor&)>> steps_;
};

}  // namespace vabs::jobs
