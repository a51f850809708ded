// The CILRS policy (docs/design.md, Codevilla et al. 2019): a ResNet image branch, a speed input,
// a join, four command branches and a speed head. Internal to jobs/ (includes torch).
#pragma once

#include <torch/torch.h>

#include <functional>
#include <memory>
#include <string>

#include "shared/status.h"

namespace vabs::jobs {

struct CilrsConfig {
  std::string backbone = "resnet_small";  // "resnet_small" | "resnet18" | "resnet34"
  int in_channels = 6;  // K one-hot channels, or 3 for RGB
  int width = 200, height = 88;
  double dropout = 0.5;
  // A target-speed net (one output per command branch, from the image alone, through a small
  // conv tower of its own) that the speed controller drives toward; off: CILRS as published.
  // The rest of the net trains exactly as without it.
  bool speed_control = false;
  // With speed_control: a target speed below this (m/s) drives as a stop (0: none).
  double stop_below_mps = 0;
};

// InvalidArgument naming the backbone if it is unknown.
Status CheckCilrsConfig(const CilrsConfig& c);

// Commands → branch: 2 follow lane → 0, 3 left → 1, 4 right → 2, 5 straight → 3 (0 → 0).
int CommandBranch(int command);
inline constexpr int kBranches = 4;
inline constexpr double kSpeedNormMps = 12.0;

struct CilrsOutput {
  torch::Tensor controls;  // [B, 4, 3] steer, throttle, brake of every branch
  torch::Tensor speed;     // [B, 1] predicted speed / kSpeedNormMps
  torch::Tensor target_speed;  // [B, 4] target speed / kSpeedNormMps per branch; undefined
                               // without speed_control
};

// What driving needs of the net, per sample: the commanded branch's controls and, with
// speed_control, its target speed.
struct CilrsDriveOutput {
  torch::Tensor controls;      // [B, 3] steer, throttle, brake of each sample's branch
  torch::Tensor target_speed;  // [B, 1] target speed / kSpeedNormMps; undefined without
                               // speed_control
};

class CilrsNetImpl : public torch::nn::Module {
 public:
  explicit CilrsNetImpl(const CilrsConfig& config);
  // image: [B, C, H, W] float; speed: [B, 1] speed / kSpeedNormMps.
  CilrsOutput forward(const torch::Tensor& image, const torch::Tensor& speed);
  // Inference (eval mode, no grad) of what driving uses: each sample through its commanded
  // branch alone (branch: [B] int64, CommandBranch), the speed head left out, the fully
  // connected layers through InvariantLinear (jobs/models/invariant_linear.h). On the CPU a
  // sample's result does not depend on the others in its batch, to the bit, and may differ
  // from forward's in the last bits; on another device it is forward's.
  CilrsDriveOutput Drive(const torch::Tensor& image, const torch::Tensor& speed,
                         const torch::Tensor& branch);
  // From now on Drive runs the convolutions with their BatchNorms folded in (FoldedSequence,
  // jobs/models/basic_block.h): a copy of the weights as they are now, for a net that no longer
  // trains. The same function up to rounding; forward is unchanged.
  void FoldForInference();
  // The target-speed net alone (speed_control), in the net's mode: [B, 4] target speed /
  // kSpeedNormMps per branch. It shares nothing with the CILRS part, which it leaves as it is.
  torch::Tensor TargetSpeedOnly(const torch::Tensor& image);
  // The target-speed net's weights (empty without speed_control), and its whole state: the
  // weights and its BatchNorm statistics.
  std::vector<torch::Tensor> TargetSpeedParameters() const;
  std::vector<torch::Tensor> TargetSpeedState() const;
  // The image branch's FLOPs (multiply-adds × 2) for one sample, counted from the layers.
  double ForwardFlops() const { return flops_; }
  const CilrsConfig& config() const { return config_; }

 private:
  CilrsConfig config_;
  torch::nn::Sequential backbone_{nullptr};
  torch::nn::Linear image_fc_{nullptr};
  torch::nn::Sequential speed_in_{nullptr}, join_{nullptr}, speed_head_{nullptr};
  torch::nn::Sequential target_speed_tower_{nullptr}, target_speed_head_{nullptr};
  torch::nn::ModuleList branches_{nullptr};
  // FoldForInference's backbone and target-speed tower; null until it is called.
  std::shared_ptr<const std::function<torch::Tensor(const torch::Tensor&)>> folded_backbone_,
      folded_tower_;
  double flops_ = 0;
};
TORCH_MODULE(CilrsNet);

// The branch of each sample selected: controls [B, 4, 3], branch [B] int64 → [B, 3].
torch::Tensor SelectBranch(const torch::Tensor& controls, const torch::Tensor& branch);
// The target speed of each sample's branch: target_speed [B, 4], branch [B] → [B, 1].
torch::Tensor SelectTargetSpeed(const torch::Tensor& target_speed, const torch::Tensor& branch);

// CILRS loss: 0.95 · mean_b Σ_k w_k |a_k − â_k| (w = 0.5, 0.45, brake_weight for steer,
// throttle, brake, on the commanded branch) + 0.05 · mean_b |v − v̂| (speeds normalised).
//
// With quantiles other than 0.5, the throttle and brake terms of the frames where the ego moves
// (≥ quantile_min_speed_mps) are pinball losses 2·max(τ·u, (τ − 1)·u), u = a − â, whose minimum is the τ
// quantile of the expert's control instead of its median (τ = 0.5 is |u|). From one frame a
// policy cannot tell a car that stands ahead from one that drives on, and the expert brakes for
// the first only: the median of such a mixture is "do not brake". A brake quantile above 0.5
// brakes where the expert brakes in more than 1 − τ of the frames that look alike. Standing
// frames keep |u|, so that a policy at rest is not taught to stay there.
inline constexpr double kCilrsBrakeWeight = 0.05;
struct CilrsLossOptions {
  double brake_weight = kCilrsBrakeWeight;
  double throttle_quantile = 0.5;
  double brake_quantile = 0.5;
  double quantile_min_speed_mps = 0.5;  // frames at this speed or more count as moving
  double target_speed_quantile = 0.5;   // of the target-speed term, on every frame
};
// With a target-speed head, the loss adds kTargetSpeedWeight · mean_b |t − t̂| (the expert's
// target speed t on the commanded branch, normalised like the speeds): the weight of the
// throttle, whose role it takes over. With target_speed_quantile τ ≠ 0.5 the term is the
// pinball loss 2·max(τ·u, (τ − 1)·u), u = t − t̂.
inline constexpr double kTargetSpeedWeight = 0.45;
// `expert_target_speed` [B, 1] (normalised) is needed when `out` has a target speed.
torch::Tensor CilrsLoss(const CilrsOutput& out, const torch::Tensor& branch,
                        const torch::Tensor& target_controls, const torch::Tensor& target_speed,
                        const CilrsLossOptions& options = {},
                        const torch::Tensor& expert_target_speed = {});

// The target-speed term of CilrsLoss alone: kTargetSpeedWeight · mean_b |t − t̂| (or its
// pinball loss), on target_speed [B, 4] of the commanded branch.
torch::Tensor TargetSpeedLoss(const torch::Tensor& target_speed, const torch::Tensor& branch,
                              const torch::Tensor& expert_target_speed,
                              const CilrsLossOptions& options = {});

// CILRS's test-time rule: brake < 0.05 → 0; brake = 0 when throttle > brake. Also clamps the
// controls to their ranges.
void TestTimeControls(float* steer, float* throttle, float* brake);

// The target speed (m/s) a speed-control policy drives toward for a predicted one: 0 below
// the net's stop threshold (CilrsConfig::stop_below_mps), never negative.
double TestTimeTargetSpeed(double predicted_mps, const CilrsConfig& config);

}  // namespace vabs::jobs
