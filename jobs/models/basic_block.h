// The ResNet basic block of the policy's and the perception's backbones. Internal to jobs/.
// Defined here, inline, for the two model files that already include torch (a translation unit
// of its own would cost another torch compile).
#pragma once

#include <torch/torch.h>

#include <functional>
#include <memory>
#include <vector>

#include "jobs/models/dnnl_conv.h"

namespace vabs::jobs {

// A convolution with the BatchNorm after it folded in, for inference. In eval mode a BatchNorm
// is an affine map per channel, so conv then BatchNorm is one convolution with W' = W·s and
// bias b' = β − μ·s (+ the conv's own bias · s), s = γ / √(σ² + ε): the same function up to
// rounding, and one pass over the activations instead of two. What follows it (a ReLU, a
// residual add and a ReLU) runs in the same pass. A copy of the weights as they are: a module
// trained afterwards is not seen.
//
// On the CPU it runs through oneDNN directly (DnnlConv), its primitive built once per input
// shape: a sample's result is the same in any batch, alone included, and a call at batch 1
// costs the arithmetic, not the setting up. Elsewhere (another device) through torch.
class FoldedConv {
 public:
  using After = DnnlConv::After;

  FoldedConv() = default;
  FoldedConv(const torch::nn::Conv2dImpl& conv, const torch::nn::BatchNorm2dImpl* bn,
             After after = After::kNothing)
      : after_(after),
        stride_(conv.options.stride()->begin(), conv.options.stride()->end()),
        padding_(c10::get<torch::ExpandingArray<2>>(conv.options.padding())->begin(),
                 c10::get<torch::ExpandingArray<2>>(conv.options.padding())->end()) {
    TORCH_CHECK(conv.options.groups() == 1 && (*conv.options.dilation())[0] == 1 &&
                    (*conv.options.dilation())[1] == 1,
                "FoldedConv: grouped or dilated convolution");
    torch::NoGradGuard no_grad;
    if (bn == nullptr) {
      weight_ = conv.weight.detach().clone();
      if (conv.bias.defined()) bias_ = conv.bias.detach().clone();
    } else {
      const auto scale = bn->weight / torch::sqrt(bn->running_var + bn->options.eps());  // [out]
      weight_ = (conv.weight * scale.view({-1, 1, 1, 1}))
                    .contiguous(conv.weight.suggest_memory_format());
      bias_ = bn->bias - bn->running_mean * scale;
      if (conv.bias.defined()) bias_ = bias_ + conv.bias * scale;
    }
    if (weight_.is_cpu() && weight_.scalar_type() == torch::kFloat32) {
      const auto w = weight_.contiguous();
      const auto b = bias_.defined() ? bias_.contiguous() : torch::Tensor();
      DnnlConv::Shape shape;
      shape.out = static_cast<int>(w.size(0));
      shape.in = static_cast<int>(w.size(1));
      shape.kernel_h = static_cast<int>(w.size(2));
      shape.kernel_w = static_cast<int>(w.size(3));
      shape.stride_h = static_cast<int>(stride_[0]);
      shape.stride_w = static_cast<int>(stride_[1]);
      shape.pad_h = static_cast<int>(padding_[0]);
      shape.pad_w = static_cast<int>(padding_[1]);
      dnnl_ = std::make_shared<const DnnlConv>(shape, w.data_ptr<float>(),
                                               b.defined() ? b.data_ptr<float>() : nullptr, after);
    }
  }

  // [B, in, H, W] → [B, out, H', W'] (channels-last on the CPU), then its ReLU if it has one.
  torch::Tensor operator()(const torch::Tensor& x) const {
    TORCH_CHECK(after_ != After::kAddRelu, "FoldedConv: a residual add needs its residual");
    if (!OnDnnl(x)) {
      auto y = torch::conv2d(x, weight_, bias_, stride_, padding_);
      return after_ == After::kRelu ? y.relu_() : y;
    }
    const auto in = x.contiguous(at::MemoryFormat::ChannelsLast);
    auto y = torch::empty({in.size(0), weight_.size(0), dnnl_->OutHeight(in.size(2)),
                           dnnl_->OutWidth(in.size(3))},
                          in.options().memory_format(at::MemoryFormat::ChannelsLast));
    Run(in, y);
    return y;
  }

  // max(0, conv(x) + residual). With `owned` the residual is a tensor of the caller's that may
  // become the result; else it is left as it is.
  torch::Tensor AddRelu(const torch::Tensor& x, const torch::Tensor& residual, bool owned) const {
    TORCH_CHECK(after_ == After::kAddRelu, "FoldedConv: not made for a residual add");
    if (!OnDnnl(x)) {
      return torch::conv2d(x, weight_, bias_, stride_, padding_).add_(residual).relu_();
    }
    const auto in = x.contiguous(at::MemoryFormat::ChannelsLast);
    torch::Tensor y = owned && residual.is_contiguous(at::MemoryFormat::ChannelsLast)
                          ? residual
                          : residual.clone(at::MemoryFormat::ChannelsLast);
    TORCH_CHECK(y.size(0) == in.size(0) && y.size(1) == weight_.size(0) &&
                    y.size(2) == dnnl_->OutHeight(in.size(2)) &&
                    y.size(3) == dnnl_->OutWidth(in.size(3)),
                "FoldedConv: the residual's shape is not the convolution's output's");
    Run(in, y);
    return y;
  }

  bool defined() const { return weight_.defined(); }

 private:
  bool OnDnnl(const torch::Tensor& x) const {
    return dnnl_ && x.is_cpu() && x.scalar_type() == torch::kFloat32 && x.dim() == 4 &&
           x.size(1) == weight_.size(1);
  }
  void Run(const torch::Tensor& in, torch::Tensor& y) const {
    dnnl_->Run(in.data_ptr<float>(), static_cast<int>(in.size(0)), static_cast<int>(in.size(2)),
               static_cast<int>(in.size(3)), y.data_ptr<float>());
  }

  After after_ = After::kNothing;
  torch::Tensor weight_, bias_;
  std::vector<int64_t> stride_, padding_;
  std::shared_ptr<const DnnlConv> dnnl_;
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

  // The block for inference (eval mode), its BatchNorms folded into the convolutions, each
  // ReLU and the skip's add inside the convolution before it.
  std::function<torch::Tensor(const torch::Tensor&)> Folded() const {
    using After = FoldedConv::After;
    FoldedConv down;
    if (down_) {
      down = FoldedConv(*down_->ptr(0)->as<torch::nn::Conv2d>(),
                        down_->ptr(1)->as<torch::nn::BatchNorm2d>());
    }
    return [conv1 = FoldedConv(*conv1_, bn1_.get(), After::kRelu),
            conv2 = FoldedConv(*conv2_, bn2_.get(), After::kAddRelu),
            down](const torch::Tensor& x) {
      const auto y = conv1(x);
      return down.defined() ? conv2.AddRelu(y, down(x), /*owned=*/true)
                            : conv2.AddRelu(y, x, /*owned=*/false);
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
// it (FoldedConv) and a ReLU after them run inside it, the BasicBlocks folded, every other
// module run as it is. Holds copies of the folded weights: a module trained afterwards is not
// seen.
class FoldedSequence {
 public:
  FoldedSequence() = default;
  explicit FoldedSequence(const torch::nn::Sequential& sequence) {
    const std::vector<torch::nn::AnyModule> modules(sequence->begin(), sequence->end());
    bool fresh = false;  // the last step's output is a tensor of its own (a ReLU may overwrite it)
    for (size_t i = 0; i < modules.size(); ++i) {
      const auto module = modules[i].ptr();
      if (const auto* conv = module->as<torch::nn::Conv2d>()) {
        const auto next = [&](size_t j) {
          return j < modules.size() ? modules[j].ptr() : std::shared_ptr<torch::nn::Module>();
        };
        const torch::nn::BatchNorm2dImpl* bn =
            next(i + 1) ? next(i + 1)->as<torch::nn::BatchNorm2d>() : nullptr;
        if (bn != nullptr) ++i;
        const bool relu = next(i + 1) && next(i + 1)->as<torch::nn::ReLU>() != nullptr;
        if (relu) ++i;
        steps_.push_back(
            FoldedConv(*conv, bn, relu ? FoldedConv::After::kRelu : FoldedConv::After::kNothing));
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
