#include "jobs/policy.h"

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "jobs/dataset/annotation.h"
#include "jobs/job.h"
#include "jobs/models/checkpoint.h"
#include "jobs/models/cilrs.h"
#include "jobs/models/torch_util.h"
#include "jobs/policy_config.h"

namespace vabs::jobs {

int PolicyAbstraction::channels() const { return kind == "rgb" ? 3 : ClassCount(classes); }

void FillPolicyInput(const PolicyAbstraction& a, const uint8_t* image, int width, int height,
                     float* out) {
  const size_t px = static_cast<size_t>(width) * height;
  if (a.kind == "rgb") {
    for (size_t i = 0; i < px * 3; ++i) out[i] = image[i] * (1.0f / 255.0f) - 0.5f;
    return;
  }
  const int k = a.channels();
  std::fill(out, out + px * k, 0.0f);
  for (size_t i = 0; i < px; ++i) {
    const uint8_t id = image[i];
    if (id < k) out[i * k + id] = 1.0f;
  }
}

nlohmann::json AbstractionJson(const PolicyAbstraction& a) {
  return {{"kind", a.kind},
          {"classes", static_cast<int>(a.classes)},
          {"perception_model", a.perception_model}};
}

Result<PolicyAbstraction> AbstractionFromJson(const nlohmann::json& j) {
  PolicyAbstraction a;
  a.kind = j.at("kind").get<std::string>();
  a.classes = static_cast<proto::ClassSet>(j.at("classes").get<int>());
  a.perception_model = j.at("perception_model").get<std::string>();
  if (a.kind != "rgb" && a.kind != "privileged" && a.kind != "standard" && a.kind != "hybrid") {
    return Status::InvalidArgument("unknown abstraction kind \"" + a.kind + "\"");
  }
  if (a.kind != "rgb" && ClassCount(a.classes) == 0) {
    return Status::InvalidArgument("abstraction without a class set");
  }
  return a;
}

namespace {

class TorchPolicy : public Policy {
 public:
  TorchPolicy(PolicyAbstraction a, CilrsConfig c, torch::Device device)
      : abstraction_(std::move(a)), net_(c), device_(device) {
    net_->eval();
  }
  void MoveToDevice() { net_->to(device_); }
  const PolicyAbstraction& abstraction() const override { return abstraction_; }
  int width() const override { return net_->config().width; }
  int height() const override { return net_->config().height; }
  bool DrivesBySpeedControl() const override { return net_->config().speed_control; }
  CilrsNet& net() { return net_; }

  Status Act(const std::vector<Observation>& batch, std::vector<PolicyControls>* out) override {
    out->clear();
    if (batch.empty()) return Status::Ok();
    const int b = static_cast<int>(batch.size()), w = width(), h = height();
    const int c = abstraction_.channels();
    c10::InferenceMode inference;
    auto images = torch::empty({b, h, w, c}, torch::kFloat32);  // [B, H, W, C] channels last
    auto speed = torch::empty({b, 1}, torch::kFloat32);
    std::vector<int64_t> branch(b);
    for (int i = 0; i < b; ++i) {
      FillPolicyInput(abstraction_, batch[i].image, w, h, images[i].data_ptr<float>());
      speed[i][0] = batch[i].speed_mps / kSpeedNormMps;
      branch[i] = CommandBranch(batch[i].command);
    }
    // [B, C, H, W] with channels-last strides; built on the CPU, run on the policy's device.
    const auto nchw = images.permute({0, 3, 1, 2}).to(device_);
    const auto branches = torch::tensor(branch, torch::kInt64).to(device_);
    const auto result = net_->Drive(nchw, speed.to(device_), branches);
    const auto chosen = result.controls.to(torch::kCPU).contiguous();
    const float* p = chosen.data_ptr<float>();
    torch::Tensor target;
    if (result.target_speed.defined()) target = result.target_speed.to(torch::kCPU).contiguous();
    out->resize(b);
    for (int i = 0; i < b; ++i) {
      auto& o = (*out)[i];
      auto round = [](float v) { return std::round(v * 1000.0f) / 1000.0f; };
      o.steer = round(p[i * 3]);
      o.throttle = round(p[i * 3 + 1]);
      o.brake = round(p[i * 3 + 2]);
      if (!std::isfinite(o.steer) || !std::isfinite(o.throttle) || !std::isfinite(o.brake)) {
        return Status::FailedPrecondition("the policy output NaN controls");
      }
      TestTimeControls(&o.steer, &o.throttle, &o.brake);
      if (target.defined()) {
        const float t = round(target.data_ptr<float>()[i] * static_cast<float>(kSpeedNormMps));
        if (!std::isfinite(t)) return Status::FailedPrecondition("the policy output a NaN speed");
        o.target_speed_mps = static_cast<float>(TestTimeTargetSpeed(t, net_->config()));
      }
    }
    return Status::Ok();
  }

 private:
  PolicyAbstraction abstraction_;
  CilrsNet net_;
  torch::Device device_;
};

}  // namespace

Result<std::unique_ptr<Policy>> Policy::Load(const std::string& path, const std::string& device) {
  VABS_ASSIGN_OR_RETURN(CheckpointFile file, ReadCheckpoint(path, kPolicyModelKind));
  PolicyConfig config;
  VABS_RETURN_IF_ERROR(ParsePolicyConfig(file.config_json, path, &config));
  VABS_RETURN_IF_ERROR(CheckComputeDevice(device));
  auto policy =
      std::make_unique<TorchPolicy>(config.abstraction, config.net, torch::Device(device));
  VABS_RETURN_IF_ERROR(LoadModuleBytes(file.payload, path, *policy->net()));
  policy->MoveToDevice();
  policy->net()->eval();
  policy->net()->FoldForInference();  // a loaded policy only drives
  return std::unique_ptr<Policy>(std::move(policy));
}

Status ParsePolicyConfig(const std::string& json_text, const std::string& source,
                         PolicyConfig* out) {
  try {
    const auto j = nlohmann::json::parse(json_text);
    const auto& n = j.at("net");
    out->net.backbone = n.at("backbone").get<std::string>();
    out->net.in_channels = n.at("in_channels").get<int>();
    out->net.width = n.at("width").get<int>();
    out->net.height = n.at("height").get<int>();
    out->net.speed_control = n.value("speed_control", false);
    out->net.stop_below_mps = n.value("stop_below_mps", 0.0);
    auto a = AbstractionFromJson(j.at("abstraction"));
    if (!a.ok()) return Status::Corruption(source + ": " + a.status().message());
    out->abstraction = *a;
    if (j.contains("training")) out->training = j.at("training");
  } catch (const std::exception& e) {
    return Status::Corruption(source + ": bad policy config (" + e.what() + ")");
  }
  Status s = CheckCilrsConfig(out->net);
  if (!s.ok()) return Status::Corruption(source + ": " + s.message());
  if (out->net.in_channels != out->abstraction.channels()) {
    return Status::Corruption(source + ": the network takes " +
                              std::to_string(out->net.in_channels) +
                              " channels, its abstraction gives " +
                              std::to_string(out->abstraction.channels()));
  }
  return Status::Ok();
}

std::string PolicyConfigJson(const PolicyConfig& c) {
  nlohmann::json j = {{"net",
                       {{"backbone", c.net.backbone},
                        {"in_channels", c.net.in_channels},
                        {"width", c.net.width},
                        {"height", c.net.height}}},
                      {"abstraction", AbstractionJson(c.abstraction)},
                      {"training", c.training}};
  // Written only when set, so that the model file of a CILRS policy is as before.
  if (c.net.speed_control) j["net"]["speed_control"] = true;
  if (c.net.stop_below_mps > 0) j["net"]["stop_below_mps"] = c.net.stop_below_mps;
  return j.dump(1);
}

}  // namespace vabs::jobs
