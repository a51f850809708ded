#include "jobs/models/cilrs.h"

#include <algorithm>
#include <tuple>
#include <vector>

#include "jobs/models/basic_block.h"
#include "jobs/models/invariant_linear.h"

namespace vabs::jobs {
namespace {

namespace nn = torch::nn;

struct BackboneShape {
  int stem_channels, stem_kernel;
  bool stem_pool;
  std::vector<int> widths;
  std::vector<int> blocks;
};

Result<BackboneShape> ShapeOf(const std::string& name) {
  if (name == "resnet_small") return BackboneShape{16, 5, false, {16, 32, 64, 128}, {1, 1, 1, 1}};
  if (name == "resnet18") return BackboneShape{64, 7, true, {64, 128, 256, 512}, {2, 2, 2, 2}};
  if (name == "resnet34") return BackboneShape{64, 7, true, {64, 128, 256, 512}, {3, 4, 6, 3}};
  return Status::InvalidArgument("policy backbone \"" + name +
                                 "\" is unknown; use resnet_small, resnet18 or resnet34");
}

// Output size of a conv along one axis.
int ConvOut(int n, int k, int s, int p) { return (n + 2 * p - k) / s + 1; }

nn::Sequential Mlp(std::initializer_list<int> sizes, double dropout, bool last_plain) {
  nn::Sequential s;
  std::vector<int> v(sizes);
  for (size_t i = 0; i + 1 < v.size(); ++i) {
    s->push_back(nn::Linear(v[i], v[i + 1]));
    const bool last = i + 2 == v.size();
    if (last && last_plain) break;
    s->push_back(nn::ReLU());
    if (dropout > 0 && !last) s->push_back(nn::Dropout(dropout));
  }
  return s;
}

// y = x · wᵀ + bias for a Linear layer (CPU), each row on its own (InvariantLinear).
void LinearRows(const nn::LinearImpl& linear, const float* x, int64_t rows, float* y) {
  InvariantLinear(x, rows, linear.weight.data_ptr<float>(), linear.bias.data_ptr<float>(),
                  linear.weight.size(0), linear.weight.size(1), y);
}

// An Mlp (Linear, ReLU, Dropout) in inference on `rows` rows of x [rows, in] (CPU), dropout the
// identity as in eval mode. *y gets [rows, width]; returns the width.
int64_t MlpRows(const nn::Sequential& mlp, const float* x, int64_t rows, int64_t in,
                std::vector<float>* y) {
  std::vector<float> a, b;  // a: the last layer's output, once there is one
  const auto current = [&] { return a.empty() ? x : a.data(); };
  for (const auto& m : mlp->children()) {
    if (const auto* linear = m->as<nn::Linear>()) {
      in = linear->weight.size(0);
      b.resize(static_cast<size_t>(rows * in));
      LinearRows(*linear, current(), rows, b.data());
      a.swap(b);
    } else if (m->as<nn::ReLU>() != nullptr) {
      if (a.empty()) a.assign(x, x + rows * in);
      for (float& v : a) v = std::max(v, 0.0f);
    }
  }
  if (a.empty()) a.assign(x, x + rows * in);
  *y = std::move(a);
  return in;
}

// MlpRows on a CPU tensor [rows, in].
torch::Tensor InferMlp(const nn::Sequential& mlp, const torch::Tensor& x) {
  const auto xc = x.contiguous();
  std::vector<float> y;
  const int64_t width = MlpRows(mlp, xc.data_ptr<float>(), xc.size(0), xc.size(1), &y);
  return torch::from_blob(y.data(), {xc.size(0), width}, torch::kFloat32).clone();
}

}  // namespace

Status CheckCilrsConfig(const CilrsConfig& c) {
  VABS_RETURN_IF_ERROR(ShapeOf(c.backbone).status());
  if (c.in_channels <= 0 || c.width < 16 || c.height < 16) {
    return Status::InvalidArgument("policy input " + std::to_string(c.in_channels) + "×" +
                                   std::to_string(c.width) + "×" + std::to_string(c.height) +
                                   " is too small (at least 1×16×16)");
  }
  return Status::Ok();
}

int CommandBranch(int command) {
  switch (command) {
    case 3:
      return 1;
    case 4:
      return 2;
    case 5:
      return 3;
    default:
      return 0;
  }
}

CilrsNetImpl::CilrsNetImpl(const CilrsConfig& config) : config_(config) {
  const BackboneShape shape = *ShapeOf(config.backbone);
  int h = config.height, w = config.width;
  auto count_conv = [&](int in, int out, int k, int s, int p) {
    h = ConvOut(h, k, s, p);
    w = ConvOut(w, k, s, p);
    flops_ += 2.0 * in * out * k * k * h * w;
  };
  backbone_ = nn::Sequential();
  backbone_->push_back(nn::Conv2d(nn::Conv2dOptions(config.in_channels, shape.stem_channels,
                                                    shape.stem_kernel)
                                      .stride(2)
                                      .padding(shape.stem_kernel / 2)
                                      .bias(false)));
  count_conv(config.in_channels, shape.stem_channels, shape.stem_kernel, 2, shape.stem_kernel / 2);
  backbone_->push_back(nn::BatchNorm2d(shape.stem_channels));
  backbone_->push_back(nn::ReLU());
  if (shape.stem_pool) {
    backbone_->push_back(nn::MaxPool2d(nn::MaxPool2dOptions(3).stride(2).padding(1)));
    h = ConvOut(h, 3, 2, 1);
    w = ConvOut(w, 3, 2, 1);
  }
  int in = shape.stem_channels;
  for (size_t stage = 0; stage < shape.widths.size(); ++stage) {
    for (int b = 0; b < shape.blocks[stage]; ++b) {
      const int stride = (b == 0 && stage > 0) ? 2 : 1;
      const int out = shape.widths[stage];
      backbone_->push_back(BasicBlock(in, out, stride));
      count_conv(in, out, 3, stride, 1);
      count_conv(out, out, 3, 1, 1);
      if (stride != 1 || in != out) flops_ += 2.0 * in * out * h * w;
      in = out;
    }
  }
  // The paper: "we flatten the output of the embedding branch". A global average pool here
  // (torchvision's ResNet head) throws away where things are in the image — where the lane
  // edge is, how far the junction — which the small nets of a quick study cannot recover
  // from their channels: with the pool, priv6 at the quick budget reached 12.5 % on empty
  // Town02 (train_policy v1).
  backbone_->push_back(nn::Flatten());
  register_module("backbone", backbone_);
  // CILRS: the perception module outputs 512 features, a projection of the flattened map.
  image_fc_ = register_module("image_fc", nn::Linear(in * h * w, 512));
  flops_ += 2.0 * in * h * w * 512;
  speed_in_ = register_module("speed_in", Mlp({1, 128, 128}, 0.0, false));
  join_ = register_module("join", Mlp({512 + 128, 512}, 0.0, false));
  branches_ = register_module("branches", nn::ModuleList());
  for (int i = 0; i < kBranches; ++i) {
    branches_->push_back(Mlp({512, 256, 256, 3}, config.dropout, true));
  }
  speed_head_ = register_module("speed_head", Mlp({512, 256, 256, 1}, config.dropout, true));
  // Registered last, and only when asked, so that a net without it initialises as before;
  // without dropout, so that it draws no random numbers and the dropout masks of the rest
  // stay those of the net without it. A tower of its own: on the features the CILRS loss
  // trains, a head predicted 3-7 m/s close behind a standing car (they hardly tell how near it
  // is), and trained into the backbone it made the empty town worse (docs/experiments.md).
  if (config.speed_control) {
    target_speed_tower_ = nn::Sequential();
    int th = config.height, tw = config.width, tin = config.in_channels;
    for (const auto& [out, k, s] : {std::tuple{16, 5, 2}, std::tuple{32, 3, 2},
                                    std::tuple{32, 3, 2}, std::tuple{64, 3, 1}}) {
      target_speed_tower_->push_back(
          nn::Conv2d(nn::Conv2dOptions(tin, out, k).stride(s).padding(k / 2).bias(false)));
      target_speed_tower_->push_back(nn::BatchNorm2d(out));
      target_speed_tower_->push_back(nn::ReLU());
      th = ConvOut(th, k, s, k / 2);
      tw = ConvOut(tw, k, s, k / 2);
      tin = out;
    }
    target_speed_tower_->push_back(nn::Flatten());
    register_module("target_speed_tower", target_speed_tower_);
    target_speed_head_ = register_module(
        "target_speed_head", Mlp({tin * th * tw, 256, 256, kBranches}, /*dropout=*/0.0, true));
  }
}

CilrsOutput CilrsNetImpl::forward(const torch::Tensor& image, const torch::Tensor& speed) {
  auto features = torch::relu(image_fc_(backbone_->forward(image)));  // [B, 512]
  auto joined = join_->forward(torch::cat({features, speed_in_->forward(speed)}, 1));  // [B, 512]
  std::vector<torch::Tensor> outs;
  for (const auto& branch : *branches_) {
    outs.push_back(branch->as<nn::Sequential>()->forward(joined));  // [B, 3]
  }
  CilrsOutput out{torch::stack(outs, 1), speed_head_->forward(features)};  // [B, 4, 3], [B, 1]
  // From the image alone: a policy that saw its own speed here would learn that standing
  // predicts standing (the inertia problem of behaviour cloning). Through a tower of its own,
  // so that the CILRS part of the net, the steer above all, learns exactly what it learns
  // without it.
  if (!target_speed_head_.is_empty()) out.target_speed = TargetSpeedOnly(image);  // [B, 4]
  return out;
}

torch::Tensor SelectBranch(const torch::Tensor& controls, const torch::Tensor& branch) {
  const auto index = branch.view({-1, 1, 1}).expand({controls.size(0), 1, 3});
  return controls.gather(1, index).squeeze(1);  // [B, 3]
}

CilrsDriveOutput CilrsNetImpl::Drive(const torch::Tensor& image, const torch::Tensor& speed,
                                     const torch::Tensor& branch) {
  CilrsDriveOutput out;
  if (!image.is_cpu()) {  // another device: forward's outputs, selected
    const auto all = forward(image, speed);
    out.controls = SelectBranch(all.controls, branch);
    if (all.target_speed.defined()) out.target_speed = SelectTargetSpeed(all.target_speed, branch);
    return out;
  }
  // At batch 1 torch runs small convolutions through its own kernels instead of oneDNN's,
  // whose result for a sample is the same in any batch of two or more; the folded
  // convolutions call oneDNN's at every batch size (FoldedConv). Unfolded, a lone sample goes
  // through the convolutions as a pair with itself.
  const int64_t n = image.size(0);
  const bool lone = n == 1 && !folded_backbone_;
  const auto convs_in = lone ? torch::cat({image, image}) : image;
  const auto first = [&](const torch::Tensor& t) { return lone ? t.slice(0, 0, 1) : t; };
  const auto backbone = [&](const torch::Tensor& x) {
    return folded_backbone_ ? (*folded_backbone_)(x) : backbone_->forward(x);
  };
  const auto flat = first(backbone(convs_in)).contiguous();
  auto features = torch::empty({n, image_fc_->weight.size(0)}, torch::kFloat32);
  LinearRows(*image_fc_, flat.data_ptr<float>(), n, features.data_ptr<float>());
  features.relu_();
  const auto joined = InferMlp(join_, torch::cat({features, InferMlp(speed_in_, speed)}, 1));
  // Each sample through its commanded branch alone, the rows of one branch together.
  const auto commanded = branch.to(torch::kInt64).contiguous();
  const int64_t* command = commanded.data_ptr<int64_t>();
  const int64_t width = joined.size(1);
  out.controls = torch::zeros({n, 3}, torch::kFloat32);  // a branch out of range stays 0
  std::vector<int64_t> mine;
  std::vector<float> rows, y;
  for (int k = 0; k < kBranches; ++k) {
    mine.clear();
    for (int64_t i = 0; i < n; ++i) {
      if (command[i] == k) mine.push_back(i);
    }
    if (mine.empty()) continue;
    rows.resize(mine.size() * static_cast<size_t>(width));
    for (size_t r = 0; r < mine.size(); ++r) {
      std::copy_n(joined[mine[r]].data_ptr<float>(), width, rows.data() + r * width);
    }
    const nn::Sequential mlp(std::dynamic_pointer_cast<nn::SequentialImpl>((*branches_)[k]));
    MlpRows(mlp, rows.data(), static_cast<int64_t>(mine.size()), width, &y);
    for (size_t r = 0; r < mine.size(); ++r) {
      std::copy_n(y.data() + r * 3, 3, out.controls[mine[r]].data_ptr<float>());
    }
  }
  if (!target_speed_head_.is_empty()) {
    const auto tower = first(folded_tower_ ? (*folded_tower_)(convs_in)
                                           : target_speed_tower_->forward(convs_in));
    out.target_speed = SelectTargetSpeed(InferMlp(target_speed_head_, tower), commanded);
  }
  return out;
}

void CilrsNetImpl::FoldForInference() {
  using Run = std::function<torch::Tensor(const torch::Tensor&)>;
  folded_backbone_ = std::make_shared<const Run>(FoldedSequence(backbone_));
  if (!target_speed_tower_.is_empty()) {
    folded_tower_ = std::make_shared<const Run>(FoldedSequence(target_speed_tower_));
  }
}

torch::Tensor CilrsNetImpl::TargetSpeedOnly(const torch::Tensor& image) {
  return target_speed_head_->forward(target_speed_tower_->forward(image));
}

std::vector<torch::Tensor> CilrsNetImpl::TargetSpeedParameters() const {
  if (target_speed_head_.is_empty()) return {};
  auto all = target_speed_tower_->parameters();
  for (auto& p : target_speed_head_->parameters()) all.push_back(p);
  return all;
}

std::vector<torch::Tensor> CilrsNetImpl::TargetSpeedState() const {
  auto all = TargetSpeedParameters();
  if (!target_speed_tower_.is_empty()) {
    for (auto& b : target_speed_tower_->buffers()) all.push_back(b);
  }
  return all;
}

torch::Tensor SelectTargetSpeed(const torch::Tensor& target_speed, const torch::Tensor& branch) {
  return target_speed.gather(1, branch.view({-1, 1}));  // [B, 1]
}

torch::Tensor CilrsLoss(const CilrsOutput& out, const torch::Tensor& branch,
                        const torch::Tensor& target_controls, const torch::Tensor& target_speed,
                        const CilrsLossOptions& options,
                        const torch::Tensor& expert_target_speed) {
  const float w[3] = {0.5f, 0.45f, static_cast<float>(options.brake_weight)};
  const auto chosen = SelectBranch(out.controls, branch);  // [B, 3]
  const auto weights = torch::from_blob(const_cast<float*>(w), {1, 3}, torch::kFloat32)
                           .clone()
                           .to(chosen.device());
  torch::Tensor error;
  if (options.throttle_quantile == 0.5 && options.brake_quantile == 0.5) {
    error = (chosen - target_controls).abs();  // [B, 3]
  } else {
    const auto u = target_controls - chosen;  // > 0: the policy's control is below the expert's
    const float t[3] = {0.5f, static_cast<float>(options.throttle_quantile),
                        static_cast<float>(options.brake_quantile)};
    const auto tau = torch::from_blob(const_cast<float*>(t), {1, 3}, torch::kFloat32)
                         .clone()
                         .to(chosen.device());
    const auto pinball = 2.0 * torch::max(tau * u, (tau - 1.0) * u);
    const auto moving =
        (target_speed >= options.quantile_min_speed_mps / kSpeedNormMps).expand_as(u);  // [B, 3]
    error = torch::where(moving, pinball, u.abs());
  }
  const auto control_loss = (error * weights).sum(1).mean();
  const auto speed_loss = (out.speed - target_speed).abs().mean();
  auto loss = 0.95 * control_loss + 0.05 * speed_loss;
  if (out.target_speed.defined()) {
    loss = loss + TargetSpeedLoss(out.target_speed, branch, expert_target_speed, options);
  }
  return loss;
}

torch::Tensor TargetSpeedLoss(const torch::Tensor& target_speed, const torch::Tensor& branch,
                              const torch::Tensor& expert_target_speed,
                              const CilrsLossOptions& options) {
  const auto u = expert_target_speed - SelectTargetSpeed(target_speed, branch);
  const double tau = options.target_speed_quantile;
  const auto error = tau == 0.5 ? u.abs() : 2.0 * torch::max(tau * u, (tau - 1.0) * u);
  return kTargetSpeedWeight * error.mean();
}

void TestTimeControls(float* steer, float* throttle, float* brake) {
  *steer = std::clamp(*steer, -1.0f, 1.0f);
  *throttle = std::clamp(*throttle, 0.0f, 1.0f);
  *brake = std::clamp(*brake, 0.0f, 1.0f);
  if (*brake < 0.05f) *brake = 0.0f;
  if (*throttle > *brake) *brake = 0.0f;
}

double TestTimeTargetSpeed(double predicted_mps, const CilrsConfig& config) {
  return predicted_mps < config.stop_below_mps ? 0.0 : std::max(0.0, predicted_mps);
}

}  // namespace vabs::jobs
