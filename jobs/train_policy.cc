// train_policy: CILRS behaviour cloning on one abstraction of the control set, for one training
// seed (docs/design.md). The mainline reads top to bottom: load the data, build the net, loop over
// minibatches (uniform with replacement), validate, drop the LR on a plateau, checkpoint.
//
// The training seed fixes the initialisation, the minibatch order (indices of iteration i are
// drawn from DeriveSeed(seed, i)) and the dropout masks (torch is reseeded every iteration),
// so a resumed training continues exactly where it stopped and the same seed with the same
// thread count gives the same weights.
//
// A batch of 120 goes through as micro-batches of 30 with gradient accumulation: at 200×88 a
// whole batch is cache-bound (docs/design.md: 52 → 268 samples/s). BatchNorm statistics therefore
// come from micro-batches of 30 — a deliberate choice.
#include <array>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>

#include "jobs/dataset/annotation.h"
#include "jobs/dataset/shard.h"
#include "jobs/kinds.h"
#include "jobs/models/checkpoint.h"
#include "jobs/models/cilrs.h"
#include "jobs/models/photometric.h"
#include "jobs/models/torch_util.h"
#include "jobs/policy_config.h"
#include "jobs/sample_pool.h"
#include "shared/log.h"
#include "shared/rng.h"
#include "sim/expert.h"

namespace vabs::jobs {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

constexpr int kMicroBatch = 30;
constexpr char kResumeKind[] = "cilrs-resume";
constexpr int kDefaultBatch = 120;
constexpr double kDefaultLearningRate = 2e-4;
constexpr int64_t kPoolBytes = int64_t{3} << 30;  // resident training samples at most
constexpr int64_t kWaitsPoolBytes = int64_t{1} << 29;  // resident waits at most
// A speed-control policy's target-speed net also trains on this many waits an iteration
// (drawn from DeriveSeed(seed ^ kWaitsSeedSalt, iteration)), each weighing as much as a
// minibatch sample.
constexpr int kWaitBatch = 30;
constexpr uint64_t kWaitsSeedSalt = 0xa175;
// After the training, the target-speed net is fitted again on the centre-camera frames.
constexpr int kHeadFitEpochs = 4;
constexpr int kHeadFitBatch = 128;
constexpr double kHeadFitLearningRate = 1e-3;
constexpr uint64_t kHeadFitSeedSalt = 0xf17;
// Episodes with index % 10 == 9 are held out for validation (whole episodes: no near
// duplicates of training frames).
constexpr uint32_t kValidationEpisodeEvery = 10;
constexpr int kRotateEvery = 200;           // iterations between two shard rotations
constexpr int kMinEvalEvery = 25;           // iterations; else 20 points over the training
constexpr int kCurvePoints = 20;
constexpr int kValidationSamples = 600;
constexpr int kEvalBatch = 60;              // samples a forward pass in validation
constexpr int kPatience = 5;                // evaluations without improvement before LR × 0.1
constexpr double kLearningRateDrop = 0.1;
constexpr double kImprovement = 0.999;      // a validation loss below best × this improves
constexpr int kReportEvery = 10;            // iterations between two progress reports
constexpr auto kCheckpointInterval = std::chrono::seconds(60);
constexpr uint64_t kDropoutSeedSalt = 0x5eed;
// A lead frame: the ego moves with a vehicle this far ahead in its path.
constexpr float kLeadMinGapM = 5.0f, kLeadMaxGapM = 20.0f;
constexpr float kMovingMps = 0.5f;

// The abstraction a variant's policy sees, and where its data comes from.
Result<PolicyAbstraction> AbstractionOf(const proto::Variant& v, const std::string& data_dir) {
  PolicyAbstraction a;
  if (v.has_rgb()) return a;
  std::ifstream in(data_dir + "/abstraction.json");
  if (!in) return Status::Corruption(data_dir + "/abstraction.json is missing");
  try {
    const auto j = nlohmann::json::parse(in);
    a.kind = j.at("kind").get<std::string>();
    a.classes = static_cast<proto::ClassSet>(j.at("classes").get<int>());
    a.perception_model = j.at("perception_model").get<std::string>();
  } catch (const std::exception& e) {
    return Status::Corruption(data_dir + "/abstraction.json: " + e.what());
  }
  if (ClassCount(a.classes) == 0) {
    return Status::Corruption(data_dir + "/abstraction.json: no class set");
  }
  return a;
}

struct Batch {
  torch::Tensor images;    // [B, C, H, W] (channels-last strides)
  torch::Tensor speed;     // [B, 1] normalised
  torch::Tensor branch;    // [B] int64
  torch::Tensor controls;  // [B, 3]
  torch::Tensor target_speed;  // [B, 1] the expert's, normalised

  Batch To(const torch::Device& d) const {
    if (d.is_cpu()) return *this;
    return {images.to(d), speed.to(d), branch.to(d), controls.to(d), target_speed.to(d)};
  }
};

// `augment` (RGB only): the photometric draw of each sample, in idx order; empty = none.
Batch MakeBatch(const SamplePool& pool, const std::vector<int64_t>& idx, size_t from, size_t n,
                const PolicyAbstraction& a, int width, int height,
                const std::vector<Photometric>& augment = {}) {
  const int c = a.channels();
  Batch b;
  auto images = torch::empty({static_cast<int64_t>(n), height, width, c});  // [B, H, W, C]
  b.speed = torch::empty({static_cast<int64_t>(n), 1});
  b.controls = torch::empty({static_cast<int64_t>(n), 3});
  b.target_speed = torch::empty({static_cast<int64_t>(n), 1});
  std::vector<int64_t> branch(n);
  std::vector<float> scratch(augment.empty() ? 0 : static_cast<size_t>(3) * width * height);
  auto speed = b.speed.accessor<float, 2>();
  auto controls = b.controls.accessor<float, 2>();
  auto target_speed = b.target_speed.accessor<float, 2>();
  for (size_t i = 0; i < n; ++i) {
    const Sample& s = pool.at(idx[from + i]);
    float* image = images[static_cast<int64_t>(i)].data_ptr<float>();
    if (a.kind == "rgb" && !augment.empty()) {
      ApplyPhotometric(augment[from + i], s.rgb.data(), width, height, /*flip=*/false, image,
                       scratch.data());
    } else {
      FillPolicyInput(a, a.kind == "rgb" ? s.rgb.data() : s.labels.data(), width, height, image);
    }
    speed[i][0] = s.speed_mps / kSpeedNormMps;
    controls[i][0] = s.steer;
    controls[i][1] = s.throttle;
    controls[i][2] = s.brake;
    target_speed[i][0] = s.target_speed_mps / kSpeedNormMps;
    branch[i] = CommandBranch(s.command);
  }
  b.images = images.permute({0, 3, 1, 2});
  b.branch = torch::tensor(branch, torch::kInt64);
  return b;
}

CilrsLossOptions LossOptions(const proto::PolicySpec& p) {
  CilrsLossOptions o;
  if (p.brake_loss_weight() > 0) o.brake_weight = p.brake_loss_weight();
  if (p.throttle_quantile() > 0) o.throttle_quantile = p.throttle_quantile();
  if (p.brake_quantile() > 0) o.brake_quantile = p.brake_quantile();
  if (p.quantile_min_speed_mps() > 0) o.quantile_min_speed_mps = p.quantile_min_speed_mps();
  if (p.target_speed_quantile() > 0) o.target_speed_quantile = p.target_speed_quantile();
  return o;
}

// A frame where the expert brakes to slow down (not the brake held while standing, which the
// collector thins out: drawing it more often would teach the policy to stay put).
bool BrakingFrame(const Sample& s) { return s.brake > 0.0f && s.speed_mps >= kMovingMps; }

// The braking frames of `pool` into `braking`, and the share of minibatch draws that come from
// them so that each is drawn `oversample` times as often as any other frame: q with
// (1 + q·N / ((1 − q)·n)) = oversample, n braking frames of N. 0 when oversample <= 1.
double BrakingDraws(const SamplePool& pool, double oversample, std::vector<int64_t>* braking) {
  braking->clear();
  if (oversample <= 1.0) return 0.0;
  for (int64_t i = 0; i < pool.size(); ++i) {
    if (BrakingFrame(pool.at(i))) braking->push_back(i);
  }
  if (braking->empty()) return 0.0;
  const double extra = (oversample - 1.0) * static_cast<double>(braking->size());
  return extra / (extra + static_cast<double>(pool.size()));
}

// Uniform draws over the pool, or, with a braking share q > 0, each draw from the braking
// frames with probability q. With q = 0 the draws are exactly the uniform ones.
void DrawMinibatch(const SamplePool& pool, const std::vector<int64_t>& braking, double q,
                   Rng& rng, std::vector<int64_t>* idx) {
  const auto n = static_cast<uint64_t>(pool.size());
  for (auto& i : *idx) {
    if (q > 0.0 && rng.Uniform() < q) {
      i = braking[rng.Below(braking.size())];
    } else {
      i = static_cast<int64_t>(rng.Below(n));
    }
  }
}

// Loss on up to `max_samples` validation samples, eval mode, no grad.
double ValidationLoss(CilrsNet& net, const SamplePool& val, const PolicyAbstraction& a, int w,
                      int h, int max_samples, const CilrsLossOptions& options) {
  if (val.size() == 0) return 0.0;
  torch::NoGradGuard no_grad;
  net->eval();
  const int64_t n = std::min<int64_t>(val.size(), max_samples);
  std::vector<int64_t> idx(n);
  for (int64_t i = 0; i < n; ++i) idx[i] = i * val.size() / n;
  double total = 0;
  for (int64_t from = 0; from < n; from += kEvalBatch) {
    const size_t m = static_cast<size_t>(std::min<int64_t>(kEvalBatch, n - from));
    const Batch b = MakeBatch(val, idx, static_cast<size_t>(from), m, a, w, h)
                        .To(net->parameters()[0].device());
    const auto out = net->forward(b.images, b.speed);
    total += CilrsLoss(out, b.branch, b.controls, b.speed, options, b.target_speed)
                 .item<double>() *
             m;
  }
  net->train();
  return total / n;
}

// How the trained policy brakes on held-out frames, against the expert: on the frames where
// it moves with a vehicle 5–20 m ahead in its path, and on those where the expert slows down
// (the frames that tell a policy that coasts from one that stops). The policy's controls are
// those it drives with: the commanded branch after CILRS's test-time rule, or, for a policy
// that predicts a target speed, what the speed controller makes of it on this frame alone
// (whether it brakes does not depend on the controller's history; its throttle does, a little).
// With a target speed, also its error against the expert's, on every held-out frame and on
// those two sets.
struct BrakeCheck {
  int64_t lead_frames = 0;
  double lead_expert_brakes = 0, lead_policy_brakes = 0;  // shares of lead_frames with brake > 0
  double lead_expert_throttle = 0, lead_policy_throttle = 0;  // means over lead_frames
  int64_t braking_frames = 0;
  double brake_recall = 0;  // share of braking_frames where the policy brakes too
  bool has_target_speed = false;
  double target_speed_mae = 0, lead_target_speed_mae = 0, braking_target_speed_mae = 0;  // m/s
};

BrakeCheck CheckBraking(CilrsNet& net, const SamplePool& val, const PolicyAbstraction& a, int w,
                        int h) {
  BrakeCheck c;
  c.has_target_speed = net->config().speed_control;
  auto lead = [](const Sample& s) {
    return s.speed_mps >= kMovingMps && s.lead_gap_m >= kLeadMinGapM &&
           s.lead_gap_m < kLeadMaxGapM;
  };
  std::vector<int64_t> idx;
  for (int64_t i = 0; i < val.size(); ++i) {
    if (c.has_target_speed || lead(val.at(i)) || BrakingFrame(val.at(i))) idx.push_back(i);
  }
  if (idx.empty()) return c;
  torch::NoGradGuard no_grad;
  int64_t recalled = 0;
  for (size_t from = 0; from < idx.size(); from += kEvalBatch) {
    const size_t m = std::min<size_t>(kEvalBatch, idx.size() - from);
    const Batch b = MakeBatch(val, idx, from, m, a, w, h);
    // With a target speed the throttle and brake are the speed controller's, and the CILRS
    // part of the net (the steer and its own throttle and brake) is not needed: the
    // target-speed net alone, as the forward pass would run it.
    torch::Tensor chosen, target;
    if (c.has_target_speed) {
      target = (SelectTargetSpeed(net->TargetSpeedOnly(b.images), b.branch) * kSpeedNormMps)
                   .contiguous();
    } else {
      chosen = SelectBranch(net->forward(b.images, b.speed).controls, b.branch).contiguous();
    }
    for (size_t k = 0; k < m; ++k) {
      const Sample& s = val.at(idx[from + k]);
      float throttle = 0, brake = 0;
      double target_error = 0;
      if (c.has_target_speed) {
        const double predicted = target.data_ptr<float>()[k];
        sim::Controls longitudinal;
        sim::SpeedController().Control(TestTimeTargetSpeed(predicted, net->config()),
                                       s.speed_mps, 0, &longitudinal);
        throttle = static_cast<float>(longitudinal.throttle);
        brake = static_cast<float>(longitudinal.brake);
        target_error = std::abs(std::max(0.0, predicted) - s.target_speed_mps);
        c.target_speed_mae += target_error;
      } else {
        const float* p = chosen.data_ptr<float>() + k * 3;
        float steer = p[0];
        throttle = p[1];
        brake = p[2];
        TestTimeControls(&steer, &throttle, &brake);
      }
      if (lead(s)) {
        ++c.lead_frames;
        c.lead_expert_brakes += s.brake > 0.0f;
        c.lead_policy_brakes += brake > 0.0f;
        c.lead_expert_throttle += s.throttle;
        c.lead_policy_throttle += throttle;
        c.lead_target_speed_mae += target_error;
      }
      if (BrakingFrame(s)) {
        ++c.braking_frames;
        recalled += brake > 0.0f;
        c.braking_target_speed_mae += target_error;
      }
    }
  }
  const double n = static_cast<double>(std::max<int64_t>(1, c.lead_frames));
  c.lead_expert_brakes /= n;
  c.lead_policy_brakes /= n;
  c.lead_expert_throttle /= n;
  c.lead_policy_throttle /= n;
  c.lead_target_speed_mae /= n;
  const double braking = static_cast<double>(std::max<int64_t>(1, c.braking_frames));
  c.brake_recall = double(recalled) / braking;
  c.braking_target_speed_mae /= braking;
  c.target_speed_mae /= static_cast<double>(idx.size());
  return c;
}

// A speed-control policy's mean target-speed error (m/s, the prediction clamped at 0 as it
// drives) over every sample of `pool`, in evaluation.
double TargetSpeedError(CilrsNet& net, const SamplePool& pool, const PolicyAbstraction& a, int w,
                        int h) {
  torch::NoGradGuard no_grad;
  std::vector<int64_t> idx(static_cast<size_t>(pool.size()));
  for (int64_t i = 0; i < pool.size(); ++i) idx[static_cast<size_t>(i)] = i;
  double total = 0;
  for (size_t from = 0; from < idx.size(); from += kEvalBatch) {
    const size_t m = std::min<size_t>(kEvalBatch, idx.size() - from);
    const Batch b = MakeBatch(pool, idx, from, m, a, w, h);
    const auto predicted =
        (SelectTargetSpeed(net->TargetSpeedOnly(b.images), b.branch) * kSpeedNormMps)
            .clamp_min(0.0)
            .contiguous();
    for (size_t k = 0; k < m; ++k) {
      total += std::abs(predicted.data_ptr<float>()[k] - pool.at(idx[from + k]).target_speed_mps);
    }
  }
  return total / static_cast<double>(std::max<size_t>(1, idx.size()));
}

// What a resumable checkpoint carries beside the weights and Adam's state.
struct LoopState {
  int64_t iteration = 0;
  double lr = 0;
  double best_val = 1e30;
  int bad_evals = 0;
  std::vector<proto::TrainingPoint> curve;
  // The running train loss since the last curve point: a resumed attempt writes the same curve.
  double loss_sum = 0;
  int loss_count = 0;
};

nlohmann::json LoopStateJson(const LoopState& s, uint64_t seed, const std::string& key) {
  nlohmann::json curve = nlohmann::json::array();
  for (const auto& p : s.curve) {
    curve.push_back({p.step(), p.loss(), p.val_loss(), p.learning_rate()});
  }
  return {{"key", key},          {"seed", seed},          {"iteration", s.iteration},
          {"lr", s.lr},          {"best_val", s.best_val}, {"bad_evals", s.bad_evals},
          {"curve", curve},      {"loss_sum", s.loss_sum}, {"loss_count", s.loss_count}};
}

// The loop state of a resumable checkpoint's document (LoopStateJson). Throws on a malformed
// one (nlohmann's exceptions).
void ParseLoopState(const nlohmann::json& j, LoopState* s) {
  s->iteration = j.at("iteration");
  s->lr = j.at("lr");
  s->best_val = j.at("best_val");
  s->bad_evals = j.at("bad_evals");
  s->loss_sum = j.value("loss_sum", 0.0);
  s->loss_count = j.value("loss_count", 0);
  for (const auto& c : j.at("curve")) {
    auto& pt = s->curve.emplace_back();
    pt.set_step(c[0]);
    pt.set_loss(c[1]);
    pt.set_val_loss(c[2]);
    pt.set_learning_rate(c[3]);
  }
}

// The training data of a policy: what it sees and the split of the dataset into pools.
struct PolicyData {
  PolicyAbstraction abstraction;
  std::unique_ptr<DatasetReader> reader;  // the pools read from it: it stays put
  SamplePool train, val;
  // A speed-control policy's waits (the dataset beside the control set's or abstraction's,
  // "<dir>_waits"), split the same way; empty when there are none.
  std::unique_ptr<DatasetReader> waits_reader;
  SamplePool waits, val_waits;
  int width = 0, height = 0;
};

bool TrainingEpisode(const Sample& s) {
  return s.episode % kValidationEpisodeEvery != kValidationEpisodeEvery - 1;
}

// The waits of the dataset in `data_dir` into `d`, when it has them (an older collection has
// not: the head then learns from the control set alone, as the metric train_wait_samples = 0
// records).
Status LoadWaits(const std::string& data_dir, uint64_t seed, PolicyData* d) {
  const std::string dir = data_dir + "_waits";
  if (!fs::exists(dir + "/index.json")) return Status::Ok();
  auto reader_or = DatasetReader::Open(dir);
  if (!reader_or.ok()) return Status::Corruption(reader_or.status().ToString());
  d->waits_reader = std::make_unique<DatasetReader>(std::move(reader_or).value());
  const DatasetFormat& f = d->waits_reader->format();
  const DatasetFormat& control = d->reader->format();
  if (f.width != control.width || f.height != control.height || f.has_rgb != control.has_rgb ||
      f.has_labels != control.has_labels || f.labels_kind != control.labels_kind) {
    return Status::Corruption(dir + ": its format differs from " + data_dir + "'s");
  }
  auto pools_or = SamplePool::Load(*d->waits_reader, kWaitsPoolBytes, seed, TrainingEpisode);
  if (!pools_or.ok()) return Status::Corruption(pools_or.status().ToString());
  d->waits = std::move(pools_or->first);
  d->val_waits = std::move(pools_or->second);
  return Status::Ok();
}

// The data of `variant` in `data_dir`, at least one `batch` of training samples. Every failure
// is deterministic; its message is the job's error.
Result<PolicyData> LoadPolicyData(const proto::Variant& variant, const std::string& data_dir,
                                  uint64_t seed, int batch, bool waits) {
  PolicyData d;
  auto abstraction_or = AbstractionOf(variant, data_dir);
  if (!abstraction_or.ok()) return Status::Corruption(abstraction_or.status().ToString());
  d.abstraction = *abstraction_or;
  auto reader_or = DatasetReader::Open(data_dir);
  if (!reader_or.ok()) return Status::Corruption(reader_or.status().ToString());
  d.reader = std::make_unique<DatasetReader>(std::move(reader_or).value());
  const DatasetFormat& format = d.reader->format();
  if (d.abstraction.kind == "rgb" ? !format.has_rgb : !format.has_labels) {
    return Status::Corruption(data_dir + ": the dataset lacks the images this policy needs");
  }
  d.width = format.width;
  d.height = format.height;
  auto pools_or = SamplePool::Load(*d.reader, kPoolBytes, seed, TrainingEpisode);
  if (!pools_or.ok()) return Status::Corruption(pools_or.status().ToString());
  d.train = std::move(pools_or->first);
  d.val = std::move(pools_or->second);
  if (waits) VABS_RETURN_IF_ERROR(LoadWaits(data_dir, seed, &d));
  if (d.train.size() < batch) {
    return Status::Corruption(data_dir + ": " + std::to_string(d.train.size()) +
                              " training samples, fewer than one batch of " +
                              std::to_string(batch));
  }
  return d;
}

// The policy's config: its backbone (resnet_small unless named) on the data's images.
PolicyConfig PolicyConfigOf(const proto::PolicySpec& policy, const PolicyData& data) {
  PolicyConfig config;
  config.net.backbone = policy.backbone().empty() ? "resnet_small" : policy.backbone();
  config.net.in_channels = data.abstraction.channels();
  config.net.width = data.width;
  config.net.height = data.height;
  config.net.speed_control = policy.speed_control();
  config.net.stop_below_mps = policy.speed_control_stop_mps();
  config.abstraction = data.abstraction;
  return config;
}

// What the model file records of its training.
nlohmann::json TrainingRecord(const proto::JobSpec& spec, int batch, const LoopState& state,
                              const PolicyData& data, int threads) {
  return {{"seed", spec.seed()},
          {"training_seed", spec.train_policy().training_seed()},
          {"iterations", spec.train_policy().policy().iterations()},
          {"batch", batch},
          {"micro_batch", kMicroBatch},
          {"final_lr", state.lr},
          {"train_samples", data.train.size()},
          {"val_samples", data.val.size()},
          {"threads", threads}};
}

// Where a preempted attempt keeps its checkpoint (outside the output folder, which a failed
// attempt loses).
std::string ResumeDir(const proto::JobSpec& spec, const JobContext& context) {
  return context.store_root.empty() ? context.output_dir + "/.resume"
                                    : context.store_root + "/.resume/" + spec.key();
}

// The net, the optimizer and the loop state where the attempt at `path` stopped; the state
// as it starts (at `lr`) when there is none, or none of this job, or it is unusable.
LoopState Resume(const std::string& path, const proto::JobSpec& spec, double lr, CilrsNet& net,
                 torch::optim::Adam& optimizer) {
  LoopState state;
  state.lr = lr;
  auto ckpt = ReadCheckpoint(path, kResumeKind);
  if (!ckpt.ok()) return state;
  try {
    const auto j = nlohmann::json::parse(ckpt->config_json);
    // The weights load only into a state of this job; a partial parse starts over below.
    if (j.at("key") == spec.key() && j.at("seed") == spec.seed() &&
        LoadModuleBytes(ckpt->payload, path, *net, &optimizer).ok()) {
      ParseLoopState(j, &state);
      SetLearningRate(optimizer, state.lr);
    }
  } catch (const std::exception&) {
    state = LoopState{};  // unusable checkpoint: start over
    state.lr = lr;
  }
  if (state.iteration > 0) {
    VABS_LOG(Info) << "train_policy " << spec.key().substr(0, 12) << ": resuming at iteration "
                   << state.iteration << " of " << spec.train_policy().policy().iterations()
                   << " from " << path;
  }
  return state;
}

// The resumable checkpoint of `state` (the state after its iteration).
Status SaveResume(const std::string& dir, const std::string& path, const LoopState& state,
                  const proto::JobSpec& spec, CilrsNet& net, torch::optim::Adam& optimizer) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  return WriteCheckpoint(path, {kResumeKind, LoopStateJson(state, spec.seed(), spec.key()).dump(),
                                SaveModuleBytes(*net, &optimizer)});
}

// One optimizer step's gradients: the minibatch `idx` through the net as micro-batches,
// accumulated. Returns the minibatch's loss.
double AccumulateGradients(CilrsNet& net, const PolicyData& data, const std::vector<int64_t>& idx,
                           const std::vector<Photometric>& augments,
                           const CilrsLossOptions& loss_options, const torch::Device& device) {
  const int batch = static_cast<int>(idx.size());
  double batch_loss = 0;
  for (int from = 0; from < batch; from += kMicroBatch) {
    const int n = std::min(kMicroBatch, batch - from);
    const Batch b = MakeBatch(data.train, idx, from, n, data.abstraction, data.width,
                              data.height, augments)
                        .To(device);
    const auto out = net->forward(b.images, b.speed);
    const auto loss = CilrsLoss(out, b.branch, b.controls, b.speed, loss_options,
                                b.target_speed) *
                      (double(n) / batch);
    loss.backward();
    batch_loss += loss.item<double>();
  }
  return batch_loss;
}

// The target-speed net's gradients from kWaitBatch waits (CilrsNetImpl::TargetSpeedOnly: the
// rest of the net trains as without them). Returns their share of the minibatch loss.
double AccumulateWaitGradients(CilrsNet& net, const PolicyData& data, uint64_t seed,
                               int64_t iteration, int batch, const CilrsLossOptions& options,
                               const torch::Device& device) {
  Rng rng(DeriveSeed(seed ^ kWaitsSeedSalt, static_cast<uint64_t>(iteration)));
  std::vector<int64_t> idx(kWaitBatch);
  const auto n = static_cast<uint64_t>(data.waits.size());
  for (auto& i : idx) i = static_cast<int64_t>(rng.Below(n));
  const Batch b = MakeBatch(data.waits, idx, 0, idx.size(), data.abstraction, data.width,
                            data.height)
                      .To(device);
  const auto loss = TargetSpeedLoss(net->TargetSpeedOnly(b.images), b.branch, b.target_speed,
                                    options) *
                    (double(kWaitBatch) / batch);
  loss.backward();
  return loss.item<double>();
}

// After the training: the target-speed net fitted again, kHeadFitEpochs epochs, on every
// centre-camera training frame and training wait (the camera the evaluation drives with). In
// the training proper it saw each frame less than once. Sets `frames` to their number.
// With `augment` (RGB), each sample gets a photometric draw, as in the training proper.
Status FitTargetSpeedHead(CilrsNet& net, const PolicyData& data, uint64_t seed,
                          const CilrsLossOptions& options, bool augment,
                          const torch::Device& device, const JobContext& context,
                          int64_t* frames) {
  const std::array<const SamplePool*, 2> pools = {&data.train, &data.waits};
  std::vector<std::pair<int, int64_t>> rows;  // (pool, index)
  for (int p = 0; p < 2; ++p) {
    for (int64_t i = 0; i < pools[p]->size(); ++i) {
      if (pools[p]->at(i).camera == CameraSlot::kCentre) rows.emplace_back(p, i);
    }
  }
  *frames = static_cast<int64_t>(rows.size());
  if (rows.empty()) return Status::Ok();
  net->train();  // the tower's BatchNorm learns the statistics of these frames
  torch::optim::Adam adam(net->TargetSpeedParameters(),
                          torch::optim::AdamOptions(kHeadFitLearningRate));
  Rng rng(DeriveSeed(seed ^ kHeadFitSeedSalt, 0));
  std::array<std::vector<int64_t>, 2> idx;
  std::array<std::vector<Photometric>, 2> augments;
  for (int epoch = 0; epoch < kHeadFitEpochs; ++epoch) {
    for (size_t i = rows.size() - 1; i > 0; --i) std::swap(rows[i], rows[rng.Below(i + 1)]);
    for (size_t from = 0; from < rows.size(); from += kHeadFitBatch) {
      if (context.IsCancelled()) return Status::Cancelled("train_policy cancelled");
      const size_t m = std::min<size_t>(kHeadFitBatch, rows.size() - from);
      for (int p = 0; p < 2; ++p) {
        idx[p].clear();
        augments[p].clear();
      }
      for (size_t r = from; r < from + m; ++r) {
        idx[rows[r].first].push_back(rows[r].second);
        if (augment) augments[rows[r].first].push_back(DrawTrainingLook(rng));
      }
      std::vector<torch::Tensor> images, branches, targets;
      for (int p = 0; p < 2; ++p) {
        if (idx[p].empty()) continue;
        const Batch b = MakeBatch(*pools[p], idx[p], 0, idx[p].size(), data.abstraction,
                                  data.width, data.height, augments[p])
                            .To(device);
        images.push_back(b.images);
        branches.push_back(b.branch);
        targets.push_back(b.target_speed);
      }
      adam.zero_grad();
      TargetSpeedLoss(net->TargetSpeedOnly(torch::cat(images)), torch::cat(branches),
                      torch::cat(targets), options)
          .backward();
      adam.step();
    }
  }
  return Status::Ok();
}

// A curve point after `iteration` (the mean train loss since the last one, the validation
// loss), and the learning rate dropped after `kPatience` points without improvement.
void Evaluate(CilrsNet& net, const PolicyData& data, const CilrsLossOptions& loss_options,
              int64_t iteration, torch::optim::Adam& optimizer, LoopState* state) {
  const double val_loss =
      ValidationLoss(net, data.val.size() > 0 ? data.val : data.train, data.abstraction,
                     data.width, data.height, kValidationSamples, loss_options);
  auto& pt = state->curve.emplace_back();
  pt.set_step(iteration + 1);
  pt.set_loss(state->loss_sum / std::max(1, state->loss_count));
  pt.set_val_loss(val_loss);
  pt.set_learning_rate(state->lr);
  state->loss_sum = 0;
  state->loss_count = 0;
  if (val_loss < state->best_val * kImprovement) {
    state->best_val = val_loss;
    state->bad_evals = 0;
  } else if (++state->bad_evals >= kPatience) {
    state->lr *= kLearningRateDrop;
    state->bad_evals = 0;
    SetLearningRate(optimizer, state->lr);
  }
}

// The minibatches of a training: indices drawn from the training pool (braking frames
// oversampled when asked) and, for RGB with augmentation, a photometric draw per sample, all
// from the seed and the iteration.
class Minibatches {
 public:
  Minibatches(const SamplePool& train, const proto::PolicySpec& p, bool augment, int batch)
      : train_(train),
        oversample_(p.brake_oversample()),
        idx_(batch),
        augments_(augment ? batch : 0) {
    Refresh();
  }
  // After the pool rotated: its braking frames anew.
  void Refresh() { brake_share_ = BrakingDraws(train_, oversample_, &braking_); }
  void Draw(uint64_t seed, int64_t iteration) {
    Rng rng(DeriveSeed(seed, static_cast<uint64_t>(iteration)));
    DrawMinibatch(train_, braking_, brake_share_, rng, &idx_);
    // Drawn after the minibatch, from the same stream: without augmentation nothing changes.
    for (auto& a : augments_) a = DrawTrainingLook(rng);
  }
  const std::vector<int64_t>& idx() const { return idx_; }
  const std::vector<Photometric>& augments() const { return augments_; }

 private:
  const SamplePool& train_;
  const double oversample_;
  std::vector<int64_t> braking_;
  double brake_share_ = 0;
  std::vector<int64_t> idx_;
  std::vector<Photometric> augments_;
};

// The net of `config`, initialised from `seed` on `device`, its conv weights channels last
// like the inputs, in training mode.
CilrsNet MakeNet(const CilrsConfig& config, uint64_t seed, const torch::Device& device) {
  torch::manual_seed(seed);
  CilrsNet net(config);
  net->to(device);
  for (auto& w : net->parameters()) {
    if (w.dim() == 4) w.set_data(w.data().contiguous(torch::MemoryFormat::ChannelsLast));
  }
  net->train();
  return net;
}

void AddMetric(proto::JobResult* r, const char* name, double v) {
  auto* m = r->add_metrics();
  m->set_name(name);
  m->set_value(v);
}

void AddBrakeMetrics(const BrakeCheck& brakes, proto::JobResult* r) {
  AddMetric(r, "val_lead_frames", static_cast<double>(brakes.lead_frames));
  AddMetric(r, "val_lead_expert_brakes", brakes.lead_expert_brakes);
  AddMetric(r, "val_lead_policy_brakes", brakes.lead_policy_brakes);
  AddMetric(r, "val_lead_expert_throttle", brakes.lead_expert_throttle);
  AddMetric(r, "val_lead_policy_throttle", brakes.lead_policy_throttle);
  AddMetric(r, "val_braking_frames", static_cast<double>(brakes.braking_frames));
  AddMetric(r, "val_brake_recall", brakes.brake_recall);
  if (brakes.has_target_speed) {
    AddMetric(r, "val_target_speed_mae_mps", brakes.target_speed_mae);
    AddMetric(r, "val_lead_target_speed_mae_mps", brakes.lead_target_speed_mae);
    AddMetric(r, "val_braking_target_speed_mae_mps", brakes.braking_target_speed_mae);
  }
}

}  // namespace

// The job's mainline, about 110 lines: it reads top to bottom (the data, a resume, the loop of
// minibatches with its validations and checkpoints, the model file and the metrics), and each
// step it calls is named above; splitting the loop further would scatter its shared state.
Result<proto::JobResult> RunTrainPolicy(const proto::JobSpec& spec, const JobContext& context) {
  proto::JobResult result = StartResult(spec);
  const auto& p = spec.train_policy();
  const auto& variant = p.variant();
  const uint64_t seed = spec.seed();
  const int iterations = p.policy().iterations();
  const int batch = p.policy().batch() > 0 ? p.policy().batch() : kDefaultBatch;
  const double lr =
      p.policy().learning_rate() > 0 ? p.policy().learning_rate() : kDefaultLearningRate;
  if (iterations <= 0) return Deterministic(result, "train_policy: iterations must be > 0");
  UseTorchThreads(context.threads);

  // The data: the control set itself for RGB, else the variant's abstraction of it.
  const std::string file = variant.has_rgb() ? "control/index.json" : "abstraction/index.json";
  VABS_ASSIGN_OR_RETURN(const std::string input_dir, InputWithFile(spec, context, file));
  const std::string data_dir = input_dir + "/" + fs::path(file).parent_path().string();
  auto data_or = LoadPolicyData(variant, data_dir, seed, batch, p.policy().speed_control());
  if (!data_or.ok()) return Deterministic(result, data_or.status().message());
  PolicyData& data = *data_or;
  const PolicyAbstraction& abstraction = data.abstraction;
  if (p.policy().speed_control() && data.train.at(0).target_speed_mps < 0) {
    return Deterministic(result, "train_policy: policy.speed_control needs the expert's target "
                                 "speeds, and " + data_dir +
                                     " has none (a dataset from an older collect): collect it "
                                     "again with this build");
  }

  PolicyConfig config = PolicyConfigOf(p.policy(), data);
  if (Status s = CheckCilrsConfig(config.net); !s.ok()) return Deterministic(result, s.ToString());

  if (Status s = CheckComputeDevice(context.device); !s.ok()) return s;
  const torch::Device device(context.device);
  CilrsNet net = MakeNet(config.net, seed, device);
  torch::optim::Adam optimizer(net->parameters(), torch::optim::AdamOptions(lr));

  // Resume a preempted attempt from its last checkpoint.
  const std::string resume_dir = ResumeDir(spec, context);
  const std::string resume_path = resume_dir + "/policy.ckpt";
  LoopState state = Resume(resume_path, spec, lr, net, optimizer);
  const int64_t resumed_from = state.iteration;

  const int eval_every = std::max(kMinEvalEvery, iterations / kCurvePoints);
  const auto start = Clock::now();
  auto last_checkpoint = start;
  const CilrsLossOptions loss_options = LossOptions(p.policy());
  const bool augment_rgb = p.policy().rgb_augment() && abstraction.kind == "rgb";
  Minibatches minibatches(data.train, p.policy(), augment_rgb, batch);
  Clock::duration validation_time{};
  for (; state.iteration < iterations; ++state.iteration) {
    if (context.IsCancelled()) {
      // Preempted: keep the work done so far for the next attempt. A failed write says so in
      // the status, not silently (a full disk would fail the final write anyway).
      const Status saved = SaveResume(resume_dir, resume_path, state, spec, net, optimizer);
      return Status::Cancelled(
          "train_policy cancelled at iteration " + std::to_string(state.iteration) +
          (saved.ok() ? "" : "; its checkpoint was not kept: " + saved.message()));
    }
    const int64_t it = state.iteration;
    // A dataset larger than the memory budget streams: every kRotateEvery iterations the
    // oldest resident shard makes room for the next one.
    if (it > 0 && it % kRotateEvery == 0 && !data.train.complete()) {
      if (Status s = data.train.Rotate(); !s.ok()) return Deterministic(result, s.ToString());
      minibatches.Refresh();
    }
    minibatches.Draw(seed, it);
    torch::manual_seed(DeriveSeed(seed ^ kDropoutSeedSalt, static_cast<uint64_t>(it)));

    optimizer.zero_grad();
    double batch_loss = AccumulateGradients(net, data, minibatches.idx(), minibatches.augments(),
                                            loss_options, device);
    if (data.waits.size() > 0) {
      batch_loss += AccumulateWaitGradients(net, data, seed, it, batch, loss_options, device);
    }
    if (!std::isfinite(batch_loss)) {
      return Deterministic(result, "train_policy diverged: the loss is " +
                                       std::to_string(batch_loss) + " at iteration " +
                                       std::to_string(it) + " (lower policy.learning_rate)");
    }
    optimizer.step();
    state.loss_sum += batch_loss;
    ++state.loss_count;

    const bool last = it + 1 == iterations;
    if ((it + 1) % eval_every == 0 || last) {
      const auto t = Clock::now();
      Evaluate(net, data, loss_options, it, optimizer, &state);
      validation_time += Clock::now() - t;
    }
    const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
    if ((it + 1) % kReportEvery == 0 || last) {
      const double per_it = elapsed / double(it + 1 - resumed_from);
      context.Report({it + 1, iterations, batch_loss, per_it * double(iterations - it - 1),
                      double(batch) / std::max(per_it, 1e-9)});
    }
    if (Clock::now() - last_checkpoint > kCheckpointInterval && !last) {
      ++state.iteration;  // the checkpoint holds the state after this iteration
      const Status saved = SaveResume(resume_dir, resume_path, state, spec, net, optimizer);
      --state.iteration;
      if (!saved.ok()) return Deterministic(result, "train_policy checkpoint: " + saved.message());
      last_checkpoint = Clock::now();
    }
  }
  const auto loop_end = Clock::now();
  int64_t head_fit_frames = 0;
  if (config.net.speed_control) {
    std::vector<torch::Tensor> before;  // the target-speed net as the training left it
    for (const auto& w : net->TargetSpeedState()) before.push_back(w.detach().clone());
    const Status fitted = FitTargetSpeedHead(net, data, seed, loss_options, augment_rgb, device,
                                             context, &head_fit_frames);
    if (fitted.code() == StatusCode::kCancelled) {
      // The training is done: a resumed attempt starts the fit again from the same net.
      torch::NoGradGuard no_grad;
      const auto head = net->TargetSpeedState();
      for (size_t i = 0; i < head.size(); ++i) head[i].copy_(before[i]);
      const Status saved = SaveResume(resume_dir, resume_path, state, spec, net, optimizer);
      return Status::Cancelled("train_policy cancelled while fitting the target-speed net" +
                               (saved.ok() ? "" : "; its checkpoint was not kept: " +
                                                      saved.message()));
    }
    if (!fitted.ok()) return fitted;
  }
  const auto fit_end = Clock::now();
  const auto seconds = [](Clock::duration d) { return std::chrono::duration<double>(d).count(); };
  const double train_s = seconds(fit_end - start);

  config.training = TrainingRecord(spec, batch, state, data, context.threads);
  net->eval();
  net->to(torch::kCPU);  // model files hold CPU tensors: evaluation runs anywhere
  const BrakeCheck brakes = CheckBraking(net, data.val, abstraction, data.width, data.height);
  const double wait_error = data.val_waits.size() > 0
                                ? TargetSpeedError(net, data.val_waits, abstraction, data.width,
                                                   data.height)
                                : 0.0;
  VABS_RETURN_IF_ERROR(WriteCheckpoint(context.output_dir + "/policy.ckpt",
                                       {kPolicyModelKind, PolicyConfigJson(config),
                                        SaveModuleBytes(*net)}));
  std::error_code ec;
  fs::remove_all(resume_dir, ec);

  for (const auto& pt : state.curve) *result.add_curve() = pt;
  const auto& final_point = state.curve.back();
  AddMetric(&result, "train_loss", final_point.loss());
  AddMetric(&result, "val_loss", final_point.val_loss());
  AddMetric(&result, "samples_per_s",
            double(iterations - resumed_from) * batch / std::max(1e-9, train_s));
  AddMetric(&result, "resumed_from", static_cast<double>(resumed_from));
  // Where the job's time went (this attempt): the minibatch loop (its validations among it),
  // the target-speed net's fit, the checks and the model file.
  AddMetric(&result, "loop_s", seconds(loop_end - start));
  AddMetric(&result, "validation_s", seconds(validation_time));
  AddMetric(&result, "head_fit_s", seconds(fit_end - loop_end));
  AddMetric(&result, "checks_s", seconds(Clock::now() - fit_end));
  AddMetric(&result, "gflop_per_sample_forward", net->ForwardFlops() / 1e9);
  AddBrakeMetrics(brakes, &result);
  if (p.policy().speed_control()) {
    AddMetric(&result, "train_wait_samples", static_cast<double>(data.waits.size()));
    AddMetric(&result, "head_fit_frames", static_cast<double>(head_fit_frames));
    if (data.val_waits.size() > 0) {
      AddMetric(&result, "val_wait_frames", static_cast<double>(data.val_waits.size()));
      AddMetric(&result, "val_wait_target_speed_mae_mps", wait_error);
    }
  }
  result.set_ok(true);
  return result;
}

}  // namespace vabs::jobs
